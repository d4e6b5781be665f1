# The lab rig (docs/domain.md §1; paper 2.1-2.4): every experiment config uses this file (`rig: lab`, the
# default) and may override single values in its `lab:` section. Check it: `ieap-rt check configs/rig/lab.yaml`;
# on the lab PC, `ieap-rt rig check` compares it with what NI-DAQmx finds. Schema: ieap_rt/rig.py (LabConfig).
#
#   NI PCIe-6343 "Dev1"
#     ao0  -> Kepco BOP 20-10MC analog programming input        (BOP output = gain x ao0 + offset)
#     ai0  <- Omron Z4M-S40 analog output        differential    (laser: V = offset + V/m x position)
#     ai1  <- sensor current amplifier output    differential    (V = gain x sensor short-circuit current)
#     ai2  <- Kepco current monitor              differential
#     ai3  <- Kepco voltage monitor              differential
#     (differential pairs: ai0/ai8, ai1/ai9, ai2/ai10, ai3/ai11; wire each minus input to its pair)
#   Kepco RS-232 -> the PC's serial port (kepco_port), SCPI for setup and safety only
#
# Figures marked unverified are data-sheet guesses (or a sibling model's): measure them on the rig.
device: Dev1
ao: {channel: ao0, range_v: null}                                  # null: dac_range_v
ai_laser:  {channel: ai0, terminal: differential, range_v: null}   # null: adc_range_v
ai_sensor: {channel: ai1, terminal: differential, range_v: null}
ai_i_mon:  {channel: ai2, terminal: differential, range_v: null}
ai_v_mon:  {channel: ai3, terminal: differential, range_v: null}   # null: not wired
dac_range_v: 10.0
dac_bits: 16
adc_range_v: 10.0
adc_bits: 16

amplifier: kepco_bop_20_10mc
amplifier_gain_v_per_v: 2.0          # +-10 V program -> +-20 V out (BOP family's fixed gain; unverified for the 20-10MC)
amplifier_offset_v: 0.0              # output at 0 V program
amplifier_limit_v: 20.0              # <= the rating (+-20 V); the experiment's u_max_v (3.5 V) is the loop's limit
amplifier_current_limit_a: 2.0       # CURR:PROT over SCPI, read back: the voltage-mode clamp; <= the rating (+-10 A)
current_monitor_v_per_a: 1.0         # unverified
voltage_monitor_v_per_v: 0.5         # +-10 V monitor at +-20 V out; unverified
kepco_port: null                     # e.g. /dev/ttyS0 (Linux) or COM1 (Windows); null: output switched by hand
kepco_baud: 9600                     # the unit's own baud rate is OFF until set to this on its front panel
kepco_timeout_s: 1.0
kepco_interface: BIT 4886            # the SCPI card *IDN? names (BIT 4886 | BIT 232 | MG); unverified: rig check says
# kepco_output_off_mode: resistive  # MG units only (OUTP:MODE): a BIT card's OUTP OFF is its own

laser: omron_z4m_s40                 # preset: 400 V/m, 0 V at rest, +-10 mm, 40 um (sibling Z4M-W40's figures; unverified)
# laser_v_per_m: 400.0              # left out: the preset's figures; set them here once measured
# laser_offset_v: 0.0
# laser_range_m: 0.010
# laser_resolution_m: 40.0e-6

sensor_amp_gain_v_per_a: 2.0e10      # two-stage current-to-voltage amplifier; the paper's "100 000" is ambiguous
