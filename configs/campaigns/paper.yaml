# The paper's characterization (sections 2.6 and 3): every sample set x {PI, H-inf} x {laser, IEAP}
# feedback x {1 mm step (Table 2), 1 mm sines at 0.5/1/2/3 Hz (Table 4), random 0.1-2/3/4 Hz (Table 5)},
# and the long H-inf runs of Table 6 (1 Hz, 1 mm: 2 h with laser, 30 min with IEAP feedback).
#   ieap-rt campaign configs/campaigns/paper.yaml          # on the rig: ~10 h with the pauses
#   ieap-rt campaign configs/campaigns/paper.yaml --sim    # simulated, to plan it
name: paper
# each run starts from the shipped experiment config of its controller and material (its tuned
# controller section and the simulated sensor drift of that material)
base: "../{controller}_{material}.yaml"
pause_s: 60          # rig: between runs, the materials relax to rest (the paper gives no figure)
seed: 1
# --sim: the simulated plant's profile: ideal | instruments | rig (null: the plugin's default);
# `--profile rig` overrides it for one invocation. The report says which profile its runs had.
plant_profile: null
# feedforward.accept_saturation on the faster references: by the Table 1 models cpc1 needs 6.5 V for a
# 1 mm sine at 2 Hz, 9.6 V at 3 Hz and 5-11 V for the random ones (ipmc2's 0.1-4 Hz one 3.5-3.6 V),
# beyond the 3.5 V limit: those runs saturate, and the report says how much (`ieap-rt check` on a
# config of one of them without the key names the voltage it needs).
matrix:
  - materials: [cpc1, ipmc2, ipmc3]
    controllers: [pi, hinf]
    feedbacks: [laser, ieap]
    references:
      step:          {duration_s: 15, reference: {kind: step, amplitude_mm: 1.0, start_s: 0.5}}
      sine_0.5hz:    {duration_s: 30, reference: {kind: sine, amplitude_mm: 1.0, frequency_hz: 0.5, start_s: 0.0}}
      sine_1hz:      {duration_s: 30, reference: {kind: sine, amplitude_mm: 1.0, frequency_hz: 1.0, start_s: 0.0}}
      sine_2hz:      {duration_s: 30, reference: {kind: sine, amplitude_mm: 1.0, frequency_hz: 2.0, start_s: 0.0}, feedforward: {accept_saturation: true}}
      sine_3hz:      {duration_s: 30, reference: {kind: sine, amplitude_mm: 1.0, frequency_hz: 3.0, start_s: 0.0}, feedforward: {accept_saturation: true}}
      # the same signals for every sample set: one seed; peak 1 mm like the other references (the
      # paper does not give the random signals' level)
      random_0.1-2hz: {duration_s: 30, reference: {kind: random, band_hz: [0.1, 2.0], peak_mm: 1.0, seed: 2018}, feedforward: {accept_saturation: true}}
      random_0.1-3hz: {duration_s: 30, reference: {kind: random, band_hz: [0.1, 3.0], peak_mm: 1.0, seed: 2018}, feedforward: {accept_saturation: true}}
      random_0.1-4hz: {duration_s: 30, reference: {kind: random, band_hz: [0.1, 4.0], peak_mm: 1.0, seed: 2018}, feedforward: {accept_saturation: true}}
  - materials: [cpc1, ipmc2, ipmc3]
    controllers: [hinf]
    feedbacks: [laser]
    references:
      long_2h:       {duration_s: 7200, reference: {kind: sine, amplitude_mm: 1.0, frequency_hz: 1.0, start_s: 0.0}}
  - materials: [cpc1, ipmc2, ipmc3]
    controllers: [hinf]
    feedbacks: [ieap]
    references:
      long_30min:    {duration_s: 1800, reference: {kind: sine, amplitude_mm: 1.0, frequency_hz: 1.0, start_s: 0.0}}
  # the H-inf laser sines again, learning the feedforward across periods (feedforward: {learning: true},
  # docs/tracking.md): what removes the error the model's gain leaves (on the rig profile's plant 20 % off,
  # |S| x 0.2 of the amplitude, e.g. 2.6 % RMS at 0.5 Hz on ipmc2 besides the laser's 1.5 % floor); the
  # RMS error over the whole 30 s counts the periods before the table is learned
  - materials: [ipmc2, ipmc3]
    controllers: [hinf]
    feedbacks: [laser]
    references:
      sine_0.5hz:    {duration_s: 30, reference: {kind: sine, amplitude_mm: 1.0, frequency_hz: 0.5, start_s: 0.0}}
      sine_1hz:      {duration_s: 30, reference: {kind: sine, amplitude_mm: 1.0, frequency_hz: 1.0, start_s: 0.0}}
      sine_2hz:      {duration_s: 30, reference: {kind: sine, amplitude_mm: 1.0, frequency_hz: 2.0, start_s: 0.0}}
      sine_3hz:      {duration_s: 30, reference: {kind: sine, amplitude_mm: 1.0, frequency_hz: 3.0, start_s: 0.0}}
    axes:
      feedforward.learning: [true]
