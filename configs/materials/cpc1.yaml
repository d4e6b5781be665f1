# Material parameter set cpc1: #1 CPC: Nafion 117, carbon electrodes with gold foil, EMI-Tf ionic liquid; works in air.
# Every value of the paper's Table 1, in SI units (the unit is in the key name).
# Source: 'An integrated electroactive polymer sensor-actuator: design, model-based control,
# and performance characterization', Table 1 (shared/paper/). Conversions: um, mm -> m; MPa -> Pa.
name: cpc1
description: "#1 CPC: Nafion 117, carbon electrodes with gold foil, EMI-Tf ionic liquid; works in air"
source: "paper Table 1"
thickness_m:                277e-6       # material thickness 2h (Table 1 in um) [m]
youngs_modulus_pa:          140e6        # Young's modulus Y (Table 1 in MPa) [Pa]
surface_resistance_ohm:     0.543        # surface resistance r0 [Ohm]
actuator_width_m:           18.9e-3      # total width of actuators Wa (Table 1 in mm) [m]
sensor_width_m:             1.95e-3      # sensor width Ws (Table 1 in mm) [m]
operational_length_m:       3.03e-3      # operational length L (Table 1 in mm) [m]
elongation_length_m:        61e-3        # effective length of elongation Le (Table 1 in mm): clamp to laser height [m]
inertia_kg_m2:              1.79e-07     # moment of inertia about the clamp Ixx [kg m^2]
surface_density_kg_m2:      0.46         # surface density rho [kg m^-2]
natural_frequency_hz:       15.9         # natural frequency f0 [Hz]
damping_ratio:              0.0611       # damping ratio xi [-]
room_temperature_c:         22.4         # room temperature t [degC]
diffusivity_m2_s:           3.44e-12     # ionic diffusivity d (fitted) [m^2 s^-1]
anion_concentration_mol_m3: 1064         # anion concentration C- [mol m^-3]
through_resistance_ohm_m:   9.98e-06     # resistance through the material r2' [Ohm m]
permittivity_sensor_f_m:    0.00376      # dielectric permittivity, sensor ke_s [F m^-1]
permittivity_actuator_f_m:  2.99e-06     # dielectric permittivity, actuator ke_a [F m^-1]
coupling_sensor_j_c:        139000       # charge-stress coupling, sensor a0_s [J C^-1]
coupling_actuator_j_c:      -0.213       # charge-stress coupling, actuator a0_a [J C^-1]
