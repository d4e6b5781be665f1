# pi controller, material ipmc3: 1 mm step at 0.5 s, 15 s, laser feedback (issue 3).
material: ipmc3
feedback: laser
controller: {type: pi}
reference: {kind: step, amplitude_mm: 1.0, start_s: 0.5}
duration_s: 15
backend: {driver: nidaq}
