"""The laser meter (a rig part): an analog displacement meter read on one of the DAQ's inputs.

Output [V] = ``laser_offset_v`` + ``laser_v_per_m`` x position, valid within +-``laser_range_m``
about the rest position; outside it the meter's output saturates, and the loop's range watchdog
stops the run (``watchdog:range``). The figures come from the rig file, whose ``laser`` preset
(:data:`ieap_rt.rig.LASER_PRESETS`: Omron Z4M-S40 for feedback, SICK OD2-P250W150U0 for the Young's
modulus bench) supplies the ones it leaves out; a preset whose figures are not verified says so.

The meter has no interface of its own: every method here is setup or teardown, and the loop reads
its volts through the DAQ (the core scales them with the same rig file).
"""

from __future__ import annotations

__all__ = ["LaserMeter"]


class LaserMeter:
    """The laser part of the rig backend (nothing to open; scaling and range checks)."""

    def __init__(self, lab) -> None:
        """Setup: keep the rig file's laser figures."""
        self.lab = lab
        self.preset = lab.laser_preset

    def position_m(self, volts: float) -> float:
        """Setup (rig check): the position a reading stands for [m]."""
        return (volts - self.lab.laser_offset_v) / self.lab.laser_v_per_m

    def in_range(self, volts: float) -> bool:
        """Setup (rig check): whether a reading is inside the measuring range (the watchdog's test)."""
        return abs(self.position_m(volts)) < self.lab.laser_range_m

    def configure(self) -> None:
        """Setup: nothing to open (an analog meter)."""

    def arm(self) -> None:
        """Setup: nothing to start."""

    def safe_stop(self) -> None:
        """Teardown: nothing to stop."""

    def close(self) -> None:
        """Teardown: nothing to release."""

    def describe(self) -> str:
        """Setup: one line with the preset and whether its figures are verified."""
        lab = self.lab
        note = "" if self.preset.verified else ", figures unverified"
        return (f"laser {self.preset.model} on {lab.ai_laser.channel} ({lab.laser_v_per_m:g} V/m, "
                f"+-{lab.laser_range_m * 1e3:g} mm{note})")
