# Identification of sample set #2 (ipmc2): open-loop frequency-response sweep (paper section 2.5).
# `ieap-rt identify sweep configs/identify_ipmc2.yaml --sim` runs it on the simulated plant; on the
# rig drop --sim. The sweep: sines of 2 V at 16 log-spaced frequencies in 0.2-15 Hz, each measured
# for at least 2 periods and at least 30 s after 5 s of settling (see ieap_rt/identify/sweep.py).
material: ipmc2
controller:
  type: open_loop
  open_loop: {signal: zero}   # (the default) each run of the sweep sets its own sine
u_max_v: 3.5
backend: {driver: nidaq}
sweep: {signal: sine, f_min_hz: 0.2, f_max_hz: 15.0, n_frequencies: 16, amplitude_v: 2.0}
sim: {sensor_drift_a_per_sqrt_s: 2.0e-14}
