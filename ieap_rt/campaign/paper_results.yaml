# Source: the paper "An integrated electroactive polymer sensor-actuator: design, model-based control,
# and performance characterization", Tables 2-6, as transcribed in shared/paper/tables.yaml (the
# project's copy of the paper's text). Shipped so that 'ieap-rt campaign' can put the paper's number
# beside each of ours. Do not edit the numbers: they are the paper's.
#
# The paper's result tables in machine-readable form, transcribed from the text of
# 000_71448ca4c6aa8377.txt (Tables 2-6). Materials: 1 = cpc1, 2 = ipmc2, 3 = ipmc3.
# null = not reported ("-" in the paper). Times in seconds, overshoot in percent.
# Table 1 (parameters) is in docs/domain.md §2 and belongs in configs/materials/.

table2_step_experimental:   # 1 mm step at t = 0.5 s, 15 s runs; measured by the laser
  columns: [td_s, tr_s, tp_s, po_pct, ts_s]
  notes:
    a: overdamped system
    b: following the reference failed before the intended end
    ts_10pct: "PI/laser #3 never settles to the 5 % band: its t_s is for the 10 % band"
  pi:
    laser: {1: [0.096, 1.066, 4.762, 1.52, 2.440], 2: [0.060, 0.120, 0.290, 63.4, 0.800], 3: [0.087, 0.132, 0.221, 12.4, 2.500]}
    ieap:  {1: [0.144, 1.164, null, null, null],   2: [0.060, 0.120, 0.270, 51.1, null],  3: [0.114, 0.127, 0.280, 216, null]}
  hinf:
    laser: {1: [0.074, 0.096, 0.154, 8.82, 0.212], 2: [0.080, 0.080, 0.220, 70.2, 0.350], 3: [0.054, 0.052, 0.099, 83.3, 0.768]}
    ieap:  {1: [0.072, 0.088, 0.192, 5.79, 0.781], 2: [0.080, 0.110, 0.270, 53.0, 0.914], 3: [0.057, 0.667, 0.990, 195, null]}
  marks: {pi/laser/1/tp: a, pi/ieap/1: a, pi/laser/3/ts: b, pi/ieap/3: b, hinf/laser/3/ts: b, hinf/ieap/3: b}
  ipmc3_saturated_after_s: {pi/laser: 5.627, pi/ieap: 2.354, hinf/laser: 11.291, hinf/ieap: 1.550}  # at the 3.5 V limit

table3_step_simulated:      # identified actuation models in closed loop, no saturation, no noise
  columns: [td_s, tr_s, tp_s, po_pct, ts_s]
  pi:   {1: [0.053, 0.074, 0.188, 49.4, 0.781], 2: [0.070, 0.073, 0.201, 14.7, 0.252], 3: [0.054, 0.055, 0.190, 8.74, 0.404]}
  hinf: {1: [0.023, 0.021, 0.045, 3.07, 0.036], 2: [0.026, 0.019, 0.047, 11.5, 0.071], 3: [0.021, 0.016, 0.037, 7.59, 0.042]}

table4_sine:                # 30 s runs; amplitude in % of the reference, phase in degrees,
  columns: [amplitude_pct, phase_deg, rms_error_pct]   # RMS error in % of the reference amplitude
  0.5:
    pi:   {laser: {1: [74.8, -22.8, 30.5], 2: [105, -1.90, 4.64], 3: [102, -13.6, 15.4]},
           ieap:  {1: [66.9, -23.1, 35.3], 2: [94.9, -0.986, 106], 3: [200, -75.2, 380]}}
    hinf: {laser: {1: [98.5, -3.75, 4.87], 2: [103, -1.46, 2.94], 3: [100, -2.94, 4.51]},
           ieap:  {1: [89.5, -6.29, 29.3], 2: [90.5, -0.881, 99.3], 3: [112, -10.4, 143]}}
  1:
    pi:   {laser: {1: [64.5, -35.6, 42.7], 2: [113, -4.70, 12.3], 3: [101, -22.2, 26.9]},
           ieap:  {1: [58.7, -33.5, 43.9], 2: [106, -3.48, 15.3], 3: [22.7, -92.0, 226]}}
    hinf: {laser: {1: [98.0, -6.20, 7.71], 2: [108, -4.45, 8.57], 3: [101, -7.13, 8.81]},
           ieap:  {1: [89.9, -8.07, 84.7], 2: [103, -3.92, 39.9], 3: [72.8, -3.89, 212]}}
  2:
    pi:   {laser: {1: [49.3, -51.2, 55.4], 2: [166, -105, 155], 3: [80.6, -47.8, 52.8]},
           ieap:  {1: [48.6, -51.8, 95.9], 2: [124, -84.7, 211], 3: [80.0, -35.8, 112]}}
    hinf: {laser: {1: [99.4, -10.7, 13.5], 2: [115, -12.3, 19.6], 3: [98.9, -13.2, 18.3]},
           ieap:  {1: [83.9, -13.4, 226], 2: [114, -14.9, 59.8], 3: [108, -33.8, 59.8]}}
  3:
    pi:   {laser: {1: [37.8, -58.3, 61.5], 2: [125, -120, 141], 3: [61.9, -65.9, 66.2]},
           ieap:  {1: [36.4, -57.0, 134], 2: [121, -110, 136], 3: [66.6, -88.7, 162]}}
    hinf: {laser: {1: [87.4, -14.1, 26.6], 2: [117, -27.6, 41.1], 3: [97.4, -24.6, 30.4]},
           ieap:  {1: [67.3, -33.1, 386], 2: [112, -45.8, 67.3], 3: [64.0, -76.6, 191]}}

table5_random:              # RMS tracking error in mm over the run (30 s unless aborted)
  # In the text, the 0.1-2 Hz and 0.1-3 Hz rows are merged into value pairs; they are read here as
  # (0.1-2, 0.1-3) in that order. One value was lost (H-inf / laser / #1, 0.1-3 Hz): null.
  bands_hz: ["0.1-2", "0.1-3", "0.1-4"]
  pi:
    laser: {1: [0.190, 0.233, 0.223], 2: [0.167, 0.363, 0.348], 3: [0.189, 0.257, 0.251]}
    ieap:  {1: [0.219, 0.327, 0.297], 2: [1.32, 0.507, 0.309],  3: [0.637, 1.06, 1.90]}
  hinf:
    laser: {1: [0.0541, null, 0.0986], 2: [0.0884, 0.156, 0.156], 3: [0.0793, 0.127, 0.165]}
    ieap:  {1: [0.170, 1.19, 0.989],   2: [0.470, 0.201, 0.543],  3: [1.08, 1.78, 1.46]}
  aborted_at_s:             # "to prevent harming materials with saturated driving voltage"
    pi/ieap/3/0.1-2: 17.0
    hinf/ieap/3/0.1-2: 14.7
    pi/ieap/3/0.1-3: 4.56
    hinf/ieap/3/0.1-3: 5.82
    pi/ieap/3/0.1-4: 6.88
    hinf/ieap/3/0.1-4: 3.90

table6_long_sine:           # H-inf only, 1 Hz, 1 mm; planned 2 h (laser) and 30 min (IEAP)
  duration_s:
    laser: {1: 7200, 2: 4513.3, 3: 76.82}   # #2 halted by an external disturbance
    ieap:  {1: 300, 2: 1800, 3: 4.295}      # #1 halted at 300 s to protect the actuators
