# hinf controller, material ipmc2: 1 mm step at 0.5 s, 15 s, laser feedback (issue 3).
material: ipmc2
feedback: laser
controller: {type: hinf}
reference: {kind: step, amplitude_mm: 1.0, start_s: 0.5}
duration_s: 15
backend: {driver: nidaq}
