# The paper campaign's matrix (paper.yaml) with short durations: every table and figure of the
# report, in simulation in a few minutes (`ieap-rt campaign configs/campaigns/quick.yaml --sim`).
# Steps 3 s, sines and random 4 s (the 0.5 Hz sine: two periods, the second one from 2 s is Fig. 13's),
# long runs 60 s (the shortest a report counts as a long run).
name: quick
base: "../{controller}_{material}.yaml"
pause_s: 10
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
      step:          {duration_s: 3, reference: {kind: step, amplitude_mm: 1.0, start_s: 0.5}}
      sine_0.5hz:    {duration_s: 4, reference: {kind: sine, amplitude_mm: 1.0, frequency_hz: 0.5, start_s: 0.0}}
      sine_1hz:      {duration_s: 4, reference: {kind: sine, amplitude_mm: 1.0, frequency_hz: 1.0, start_s: 0.0}}
      sine_2hz:      {duration_s: 4, reference: {kind: sine, amplitude_mm: 1.0, frequency_hz: 2.0, start_s: 0.0}, feedforward: {accept_saturation: true}}
      sine_3hz:      {duration_s: 4, reference: {kind: sine, amplitude_mm: 1.0, frequency_hz: 3.0, start_s: 0.0}, feedforward: {accept_saturation: true}}
      random_0.1-2hz: {duration_s: 4, reference: {kind: random, band_hz: [0.1, 2.0], peak_mm: 1.0, seed: 2018}, feedforward: {accept_saturation: true}}
      random_0.1-3hz: {duration_s: 4, reference: {kind: random, band_hz: [0.1, 3.0], peak_mm: 1.0, seed: 2018}, feedforward: {accept_saturation: true}}
      random_0.1-4hz: {duration_s: 4, reference: {kind: random, band_hz: [0.1, 4.0], peak_mm: 1.0, seed: 2018}, feedforward: {accept_saturation: true}}
  - materials: [cpc1, ipmc2, ipmc3]
    controllers: [hinf]
    feedbacks: [laser, ieap]
    references:
      long:          {duration_s: 60, reference: {kind: sine, amplitude_mm: 1.0, frequency_hz: 1.0, start_s: 0.0}}
  # the H-inf laser sines learning the feedforward across periods (paper.yaml's last block), 12 periods
  # each (learning needs periods: a 4 s run at 0.5 Hz has two, and the first learned table plays in the third)
  - materials: [ipmc2, ipmc3]
    controllers: [hinf]
    feedbacks: [laser]
    references:
      sine_0.5hz:    {duration_s: 24, reference: {kind: sine, amplitude_mm: 1.0, frequency_hz: 0.5, start_s: 0.0}}
      sine_1hz:      {duration_s: 12, reference: {kind: sine, amplitude_mm: 1.0, frequency_hz: 1.0, start_s: 0.0}}
      sine_2hz:      {duration_s: 6, reference: {kind: sine, amplitude_mm: 1.0, frequency_hz: 2.0, start_s: 0.0}}
      sine_3hz:      {duration_s: 4, reference: {kind: sine, amplitude_mm: 1.0, frequency_hz: 3.0, start_s: 0.0}}
    axes:
      feedforward.learning: [true]
