# the paper's H-infinity slot (controller kind robust_structured), material ipmc2: 1 mm step at 0.5 s, 15 s, laser feedback.
material: ipmc2
feedback: laser
# The robust default of the H-infinity slot: a fixed-structure controller
# (ieap_rt/design/robust_structured.py: PI, a zero pair near the resonance, roll-off) whose numbers minimize
# the worst 1 mm settling time over the default uncertainty set under H-infinity bounds on S (nominal
# and over the set) and a noise bound, found by
#   nice -n 10 python3 tools/robust_search.py ipmc2 --order 0 --s-set 3 --random 2000 --starts 2 --maxfev 400
# then refined (its worst plant crept along the 5 % band's edge) by
#   nice -n 10 python3 tools/robust_search.py ipmc2 --start configs/hinf_ipmc2.yaml --order 0 --s-set 3 --band-search 0.04 --maxfev 300
# giving {k_v_per_m: 1841.3, integral_zero_rad_s: 17.702, zero_w_rad_s: 52.604, zero_damping: 0.073086,
# pole_rad_s: 100.37, pole_w_rad_s: 211.87, pole_damping: 1.4334}; then, with that section in this file,
# refined once more under a bound on what the 2-DOF loop leaves of a slow sine with the model's
# feedforward (worst over the search set of |S (1 - G_p/G)| / sqrt(2) at 0.5 Hz <= 3.9 %; docs/design.md) by
#   nice -n 10 python3 tools/robust_search.py ipmc2 --start configs/hinf_ipmc2.yaml --order 0 --s-set 3 --band-search 0.04 --maxfev 300 --track-pct 3.9
# (the figures before and after: docs/design.md), and re-measured over both sets by `python3 tools/robust_search.py ipmc2 --check configs/hinf_ipmc2.yaml`.
# One degree of freedom (prefilter_order 0): the search found feedback alone that meets the worst-case
# targets (the loop applies the Bessel prefilter where prefilter_order > 0). The nominal-optimal
# mixed-sensitivity H-infinity design is `controller: {type: hinf}` (configs/hinf_ipmc2_fast.yaml).
controller:
  type: robust_structured
  robust_structured: {k_v_per_m: 2162.6, integral_zero_rad_s: 16.474, zero_w_rad_s: 51.999, zero_damping: 0.071696, pole_rad_s: 139.55, pole_w_rad_s: 148.5, pole_damping: 1.4417, prefilter_order: 0}
reference: {kind: step, amplitude_mm: 1.0, start_s: 0.5}
duration_s: 15
backend: {driver: nidaq}
# simulated plant (--sim): random-walk drift of the sensor current [A/sqrt(s)], a guess ordered as the
# paper saw it (#3 drifts most; unverified). Other effects: see drivers/sim.py (SimOptions).
sim: {sensor_drift_a_per_sqrt_s: 2.0e-14}
