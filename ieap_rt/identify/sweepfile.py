"""The sweep file: measured frequency responses, as ``ieap-rt identify sweep`` writes them.

One YAML file, readable by people and by ``ieap-rt identify fit``::

    kind: ieap-rt-sweep
    version: 1
    config: configs/identify_ipmc2.yaml     # the experiment config the sweep ran
    material: ipmc2                         # its material (a name or a path)
    backend: "sim (ipmc2; ...)"             # what the runs ran on (the simulated plant's profile)
    signal: sine                            # sine | multisine
    amplitude_v: 2.0
    amplitudes_v: null                      # an amplitude sweep: its amplitudes (rows of one frequency
                                            # then follow each other, amplitude increasing)
    created_utc: 2026-12-15T16:00:00Z
    points:
      - {frequency_hz: 0.2, ...}            # one row per drive frequency (SweepPoint)

Per point: the actuation response G = X/U [m/V], the voltage-to-current response I/U [A/V] and the
sensing response H = I/X [A/m], each as magnitude, phase (deg, continuous along frequency) and the
blocks' scatter (std of the magnitude in dB and of the phase in deg), the number of blocks, and
the run file it came from. The voltage is the applied one (the DAC's zero-order hold corrected).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import yaml

from ..config import param, parse, read_yaml, to_dict
from ..errors import ConfigError

__all__ = ["SweepPoint", "SweepFile", "load_sweep", "dump_sweep", "CHANNELS"]

#: the responses of a point: (key prefix, unit of the magnitude, what it is)
CHANNELS = (
    ("position", "m/V", "actuation G = X/U"),
    ("current", "A/V", "voltage to sensor current I/U = H G"),
    ("sensing", "A/m", "sensing H = I/X"),
)


@dataclass(frozen=True, kw_only=True)
class SweepPoint:
    """The measured responses at one drive frequency."""

    frequency_hz: float = param(gt=0, unit="Hz")
    amplitude_v: float = param(gt=0, unit="V", doc="drive amplitude of this tone")
    position_mag_m_v: float = param(gt=0)
    position_phase_deg: float = param()
    position_mag_std_db: float = param(ge=0)
    position_phase_std_deg: float = param(ge=0)
    current_mag_a_v: float = param(gt=0)
    current_phase_deg: float = param()
    current_mag_std_db: float = param(ge=0)
    current_phase_std_deg: float = param(ge=0)
    sensing_mag_a_m: float = param(gt=0)
    sensing_phase_deg: float = param()
    sensing_mag_std_db: float = param(ge=0)
    sensing_phase_std_deg: float = param(ge=0)
    n_blocks: int = param(ge=2)
    run_file: str = param("")

    def value(self, channel: str) -> complex:
        """The complex response of ``channel`` (position, current or sensing)."""
        unit = {"position": "m_v", "current": "a_v", "sensing": "a_m"}[channel]
        mag = getattr(self, f"{channel}_mag_{unit}")
        return mag * complex(math.cos(math.radians(getattr(self, f"{channel}_phase_deg"))),
                             math.sin(math.radians(getattr(self, f"{channel}_phase_deg"))))


@dataclass(frozen=True, kw_only=True)
class SweepFile:
    """A whole sweep (see the module docstring)."""

    kind: Literal["ieap-rt-sweep"] = param(doc="marks the file as a sweep")
    version: int = param(1, ge=1, le=1)
    config: str = param("", doc="the experiment config the sweep ran")
    material: str = param(doc="the material of that config (a shipped name or a path)")
    backend: str = param("", doc="what the runs ran on")
    signal: Literal["sine", "multisine"] = param("sine")
    amplitude_v: float = param(gt=0, unit="V", doc="the drive amplitude (an amplitude sweep's largest)")
    amplitudes_v: tuple[float, ...] | None = param(None, gt=0, unit="V", doc="an amplitude sweep's amplitudes")
    created_utc: str = param("")
    seed: int | None = param(None)
    points: tuple[SweepPoint, ...] = param(doc="one row per drive frequency")

    def validate(self) -> None:
        from ..config import FieldError

        if len(self.points) < 3:
            raise FieldError("points", f"need at least 3 frequencies to fit, got {len(self.points)}")
        f = [(p.frequency_hz, p.amplitude_v) for p in self.points]
        if any(b <= a for a, b in zip(f, f[1:])):
            raise FieldError("points", "frequencies must increase from row to row (an amplitude sweep's rows of one "
                             "frequency: the amplitudes)")

    @property
    def freqs_hz(self) -> np.ndarray:
        return np.array([p.frequency_hz for p in self.points])

    def response(self, channel: str) -> np.ndarray:
        """Complex responses of a channel at :attr:`freqs_hz`."""
        return np.array([p.value(channel) for p in self.points])

    def scatter(self, channel: str) -> tuple[np.ndarray, np.ndarray]:
        """(std of the magnitude [dB], std of the phase [deg]) of a channel per frequency."""
        return (np.array([getattr(p, f"{channel}_mag_std_db") for p in self.points]),
                np.array([getattr(p, f"{channel}_phase_std_deg") for p in self.points]))


def load_sweep(path: str | Path) -> SweepFile:
    """Read and validate a sweep file (one-line ConfigError on any problem)."""
    data = read_yaml(path)
    if data.get("kind") != "ieap-rt-sweep":
        raise ConfigError(f"{path}: not a sweep file of ieap-rt identify sweep (kind: {data.get('kind')!r})")
    sw = parse(SweepFile, data, source=str(path))
    material = sw.material
    if ("/" in material or material.endswith((".yaml", ".yml"))) and not Path(material).is_absolute():
        import dataclasses

        sw = dataclasses.replace(sw, material=str(Path(path).parent / material))
    return sw


def dump_sweep(sw: SweepFile) -> str:
    """The sweep as YAML text (one flow-style row per point)."""
    data = to_dict(sw)
    points = data.pop("points")
    head = yaml.safe_dump(data, sort_keys=False)
    rows = "".join("  - " + yaml.safe_dump(p, default_flow_style=True, sort_keys=False, width=10_000).strip() + "\n"
                   for p in points)
    intro = ("# ieap-rt identify sweep: measured frequency responses (see ieap_rt/identify/sweepfile.py)\n"
             "# position = X/U [m/V], current = I/U [A/V], sensing = I/X [A/m]; phases in deg; *_std_*: the\n"
             "# scatter of the blocks (std of the magnitude in dB and of the phase in deg)\n")
    return intro + head + "points:\n" + rows
