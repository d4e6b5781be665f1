# the paper's H-infinity slot (controller kind robust_structured), material ipmc2, IEAP feedback through the observer estimator: a steady-state
# Kalman filter on [G; H G] driven by the applied voltage with a random-walk bias state of the sensor
# current (ieap_rt/design/estimators.py; noise intensities: the EstimatorConfig defaults, the model noise
# chosen at setup so that the estimation error is faster than the control loop).
# 1 mm step at 0.5 s, 15 s; the laser is still recorded, so the summary gives RMS(estimate - laser).
material: ipmc2
feedback: ieap
# the H-infinity slot's robust default, the same controller as configs/hinf_ipmc2.yaml
controller:
  type: robust_structured
  robust_structured: {k_v_per_m: 2162.6, integral_zero_rad_s: 16.474, zero_w_rad_s: 51.999, zero_damping: 0.071696, pole_rad_s: 139.55, pole_w_rad_s: 148.5, pole_damping: 1.4417, prefilter_order: 0}
# On a strip that relaxes back under a held voltage (the observer holds the tip only where its model
# does): `ieap-rt identify relax RUN.h5` on an open-loop step held for several tau prints the keys,
# e.g. estimator: {kind: observer, back_relaxation_fraction: 0.2, back_relaxation_tau_s: 10} (docs/observer.md).
estimator: {kind: observer}
reference: {kind: step, amplitude_mm: 1.0, start_s: 0.5}
duration_s: 15
backend: {driver: nidaq}
sim: {sensor_drift_a_per_sqrt_s: 2.0e-14}
