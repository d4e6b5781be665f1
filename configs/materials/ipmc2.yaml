# Material parameter set ipmc2: #2 Pt-plated IPMC: Nafion 117, Li+ counter-ions; in water.
# Every value of the paper's Table 1, in SI units (the unit is in the key name).
# Source: 'An integrated electroactive polymer sensor-actuator: design, model-based control,
# and performance characterization', Table 1 (shared/paper/). Conversions: um, mm -> m; MPa -> Pa.
name: ipmc2
description: "#2 Pt-plated IPMC: Nafion 117, Li+ counter-ions; in water"
source: "paper Table 1"
thickness_m:                353e-6       # material thickness 2h (Table 1 in um) [m]
youngs_modulus_pa:          154e6        # Young's modulus Y (Table 1 in MPa) [Pa]
surface_resistance_ohm:     64           # surface resistance r0 [Ohm]
actuator_width_m:           20.8e-3      # total width of actuators Wa (Table 1 in mm) [m]
sensor_width_m:             3.72e-3      # sensor width Ws (Table 1 in mm) [m]
operational_length_m:       2.53e-3      # operational length L (Table 1 in mm) [m]
elongation_length_m:        59.64e-3     # effective length of elongation Le (Table 1 in mm): clamp to laser height [m]
inertia_kg_m2:              1.71e-07     # moment of inertia about the clamp Ixx [kg m^2]
surface_density_kg_m2:      0.65         # surface density rho [kg m^-2]
natural_frequency_hz:       8.7          # natural frequency f0 [Hz]
damping_ratio:              0.1          # damping ratio xi [-]
room_temperature_c:         22.9         # room temperature t [degC]
diffusivity_m2_s:           3.48e-11     # ionic diffusivity d (fitted) [m^2 s^-1]
anion_concentration_mol_m3: 1068         # anion concentration C- [mol m^-3]
through_resistance_ohm_m:   9.99e-06     # resistance through the material r2' [Ohm m]
permittivity_sensor_f_m:    0.00152      # dielectric permittivity, sensor ke_s [F m^-1]
permittivity_actuator_f_m:  5.07e-07     # dielectric permittivity, actuator ke_a [F m^-1]
coupling_sensor_j_c:        335000       # charge-stress coupling, sensor a0_s [J C^-1]
coupling_actuator_j_c:      -0.022       # charge-stress coupling, actuator a0_a [J C^-1]
