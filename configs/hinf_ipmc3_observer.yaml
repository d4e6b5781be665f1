# hinf controller, material ipmc3, IEAP feedback through the observer estimator (issue 12): a steady-state
# Kalman filter on [G; H G] driven by the applied voltage with a random-walk bias state of the sensor
# current (ieap_rt/design/estimators.py; noise intensities: the EstimatorConfig defaults).
# 1 mm step at 0.5 s, 15 s; the laser is still recorded, so the summary gives RMS(estimate - laser).
material: ipmc3
feedback: ieap
controller: {type: hinf}
estimator: {kind: observer}
reference: {kind: step, amplitude_mm: 1.0, start_s: 0.5}
duration_s: 15
backend: {driver: nidaq}
sim: {sensor_drift_a_per_sqrt_s: 2.0e-13}
