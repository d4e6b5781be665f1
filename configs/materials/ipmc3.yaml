# Material parameter set ipmc3: #3 Au-plated IPMC (5 years older): in water; strongly nonlinear, strong sensor drift.
# Every value of the paper's Table 1, in SI units (the unit is in the key name).
# Source: 'An integrated electroactive polymer sensor-actuator: design, model-based control,
# and performance characterization', Table 1 (shared/paper/). Conversions: um, mm -> m; MPa -> Pa.
name: ipmc3
description: "#3 Au-plated IPMC (5 years older): in water; strongly nonlinear, strong sensor drift"
source: "paper Table 1"
thickness_m:                282e-6       # material thickness 2h (Table 1 in um) [m]
youngs_modulus_pa:          658e6        # Young's modulus Y (Table 1 in MPa) [Pa]
surface_resistance_ohm:     0.144        # surface resistance r0 [Ohm]
actuator_width_m:           20.8e-3      # total width of actuators Wa (Table 1 in mm) [m]
sensor_width_m:             2.96e-3      # sensor width Ws (Table 1 in mm) [m]
operational_length_m:       2.22e-3      # operational length L (Table 1 in mm) [m]
elongation_length_m:        58.6e-3      # effective length of elongation Le (Table 1 in mm): clamp to laser height [m]
inertia_kg_m2:              1.66e-07     # moment of inertia about the clamp Ixx [kg m^2]
surface_density_kg_m2:      0.57         # surface density rho [kg m^-2]
natural_frequency_hz:       10           # natural frequency f0 [Hz]
damping_ratio:              0.135        # damping ratio xi [-]
room_temperature_c:         21.6         # room temperature t [degC]
diffusivity_m2_s:           3.32e-11     # ionic diffusivity d (fitted) [m^2 s^-1]
anion_concentration_mol_m3: 1089         # anion concentration C- [mol m^-3]
through_resistance_ohm_m:   1e-05        # resistance through the material r2' [Ohm m]
permittivity_sensor_f_m:    0.00138      # dielectric permittivity, sensor ke_s [F m^-1]
permittivity_actuator_f_m:  1.41e-07     # dielectric permittivity, actuator ke_a [F m^-1]
coupling_sensor_j_c:        318000       # charge-stress coupling, sensor a0_s [J C^-1]
coupling_actuator_j_c:      -0.0828      # charge-stress coupling, actuator a0_a [J C^-1]
