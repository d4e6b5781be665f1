# hinf controller, material cpc1: 1 mm step at 0.5 s, 15 s, laser feedback (issue 3).
material: cpc1
feedback: laser
controller: {type: hinf}
reference: {kind: step, amplitude_mm: 1.0, start_s: 0.5}
duration_s: 15
backend: {driver: nidaq}
# simulated plant (--sim): random-walk drift of the sensor current [A/sqrt(s)], a guess ordered as the
# paper saw it (#3 drifts most; unverified). Other effects: see drivers/sim.py (SimOptions).
sim: {sensor_drift_a_per_sqrt_s: 2.0e-14}
