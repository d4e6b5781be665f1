# IEAP feedback with each position estimator (issue 12): the inverse sensing model against the
# observer, on every sample set, with the H-inf and PI controllers and the paper's short references.
# The estimator kind is a further axis of the matrix: the report's tables come once per kind.
#   ieap-rt campaign configs/campaigns/estimators.yaml --sim [--profile rig]
name: estimators
base: "../{controller}_{material}.yaml"
pause_s: 60
seed: 1
plant_profile: null
matrix:
  - materials: [cpc1, ipmc2, ipmc3]
    controllers: [pi, hinf]
    feedbacks: [ieap]
    references:
      step:           {duration_s: 15, reference: {kind: step, amplitude_mm: 1.0, start_s: 0.5}}
      sine_1hz:       {duration_s: 30, reference: {kind: sine, amplitude_mm: 1.0, frequency_hz: 1.0, start_s: 0.0}}
      random_0.1-2hz: {duration_s: 30, reference: {kind: random, band_hz: [0.1, 2.0], peak_mm: 1.0, seed: 2018}}
    axes:
      estimator.kind: [inverse, observer]
