"""The rig file: how the lab's instruments are wired to the DAQ and how their volts scale to SI.

One file (``configs/rig/lab.yaml``, docs/domain.md §1) that every experiment config shares; an
experiment names it with ``rig:`` (default ``lab``: the shipped file) and may override single values
in its ``lab:`` section::

    rig: lab                                  # shipped configs/rig/lab.yaml, or a path
    lab: {laser_offset_v: 0.12, ai_laser: {range_v: 5}}

The wiring it describes::

    NI PCIe-6343 (device)
      ao  ------------------------------> Kepco BOP 20-10MC analog programming input (gain, offset)
      ai_laser   <------------------------ laser meter analog output (laser preset: V/m, offset, range)
      ai_sensor  <------------------------ sensor current amplifier output (V/A)
      ai_i_mon   <------------------------ Kepco current monitor (V/A)
      ai_v_mon   <------------------------ Kepco voltage monitor (V/V), or null
    Kepco RS-232 (kepco_port) <----------> the PC: SCPI for setup and safety only, or null

:class:`LabConfig` is the schema (the experiment's ``cfg.lab`` and the backends' ``BackendSetup.lab``);
:func:`load_lab` reads a rig file, applies an experiment's overrides and validates the result with
the one-line ``file: key: problem`` errors of :mod:`ieap_rt.config`.

Instrument figures that come from data sheets (or from a sibling model's) are in
:data:`LASER_PRESETS` and :data:`AMPLIFIERS`, each marked ``verified`` or not (docs/domain.md: treat an
unverified figure as a default to be checked on the rig).
"""

from __future__ import annotations

import copy
import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from .config import FieldError, param, parse, read_yaml, written
from .errors import ConfigError

__all__ = [
    "AIChannel",
    "AOChannel",
    "LabConfig",
    "LaserPreset",
    "Amplifier",
    "LASER_PRESETS",
    "AMPLIFIERS",
    "X_SERIES_AI_RANGES_V",
    "load_lab",
    "rig_path",
    "describe_lab",
    "to_measure",
]

#: AI input ranges of the NI X Series (PCIe-6343), +- volts (docs/domain.md §1)
X_SERIES_AI_RANGES_V = (10.0, 5.0, 1.0, 0.2)


@dataclass(frozen=True)
class LaserPreset:
    """An analog displacement meter: output [V] = offset_v + v_per_m * x (x about the rest position)."""

    model: str
    v_per_m: float
    offset_v: float
    range_m: float
    resolution_m: float
    verified: bool
    source: str


@dataclass(frozen=True)
class Amplifier:
    """A bipolar power supply programmed from an analog voltage, and its rating."""

    model: str
    rating_v: float
    rating_a: float
    gain_v_per_v: float
    current_monitor_v_per_a: float
    voltage_monitor_v_per_v: float
    verified: bool
    source: str


LASER_PRESETS: dict[str, LaserPreset] = {
    "omron_z4m_s40": LaserPreset(
        "Omron Z4M-S40", v_per_m=400.0, offset_v=0.0, range_m=10e-3, resolution_m=40e-6, verified=False,
        source="no data sheet of the S40 was found: every figure is the sibling Z4M-W40's (Omron Z4M data "
               "sheet: measuring point 40 mm, range +-10 mm, analog output +-4 V over it, resolution 40 um "
               "at its fastest response of 0.15 ms, 10 um at 2 ms, 1.5 um at 60 ms); the paper gives 40 um. "
               "To measure on the rig: volts per mm and the rest offset (a micrometer stage), the range",
    ),
    "sick_od2_p250w150u0": LaserPreset(
        "SICK OD2-P250W150U0", v_per_m=10.0 / 0.300, offset_v=5.0, range_m=150e-3, resolution_m=50e-6,
        verified=False,
        source="the type code: measuring point 250 mm, range +-150 mm (W150: 100-400 mm), U0 a 0-10 V output, "
               "so 10 V over 300 mm = 33.3 V/m with 5 V at mid-range (the rest position); the 50 um "
               "resolution is a guess (no data sheet here). Young's modulus bench only",
    ),
}

AMPLIFIERS: dict[str, Amplifier] = {
    "kepco_bop_20_10mc": Amplifier(
        "Kepco BOP 20-10MC", rating_v=20.0, rating_a=10.0, gain_v_per_v=2.0, current_monitor_v_per_a=1.0,
        voltage_monitor_v_per_v=0.5, verified=False,
        source="rating +-20 V, +-10 A (model name); +-10 V program -> +-20 V out as the BOP family's "
               "fixed gain (rated Eo / 10), monitors +-10 V at full scale: unverified for the 20-10MC",
    ),
}

_AI_NAME = re.compile(r"ai([0-9]|[12][0-9]|3[01])")
_AO_NAME = re.compile(r"ao[0-3]")


@dataclass(frozen=True, kw_only=True)
class AIChannel:
    """One analog input: physical channel, terminal configuration and range."""

    channel: str = param(doc="physical channel of the device: ai0 .. ai31 (PCIe-6343)")
    terminal: Literal["rse", "nrse", "differential", "pseudodifferential"] = param(
        "differential", doc="the amplifiers' outputs are floating: differential rejects the ground loop"
    )
    range_v: float | None = param(None, gt=0, unit="V", doc="+- input range; null: lab.adc_range_v")

    def validate(self) -> None:
        if not _AI_NAME.fullmatch(self.channel):
            raise FieldError("channel", f"expected ai0 .. ai31 (PCIe-6343), got {self.channel!r}")
        if self.range_v is not None and self.range_v not in X_SERIES_AI_RANGES_V:
            raise FieldError("range_v", f"must be one of the X Series ranges {X_SERIES_AI_RANGES_V}, got {self.range_v:g}")
        if self.terminal == "differential" and 8 <= int(self.channel[2:]) % 16:
            raise FieldError("channel", f"{self.channel} is the negative input of a differential pair (use ai0-7 or ai16-23)")


@dataclass(frozen=True, kw_only=True)
class AOChannel:
    """The analog output that programs the amplifier."""

    channel: str = param("ao0", doc="physical channel: ao0 .. ao3 (PCIe-6343)")
    range_v: float | None = param(None, gt=0, le=10.0, unit="V", doc="+- output range; null: lab.dac_range_v")

    def validate(self) -> None:
        if not _AO_NAME.fullmatch(self.channel):
            raise FieldError("channel", f"expected ao0 .. ao3 (PCIe-6343), got {self.channel!r}")


def _ai(name: str) -> Any:
    return param(default_factory=lambda: AIChannel(channel=name))


_PRESET_FIELDS = {"laser_v_per_m": "v_per_m", "laser_offset_v": "offset_v", "laser_range_m": "range_m",
                  "laser_resolution_m": "resolution_m"}


@dataclass(frozen=True, kw_only=True)
class LabConfig:
    """The rig: channels, the instruments' scales and the Kepco's serial port (see the module doc).

    The loop scales with these numbers; the simulated plant models the world with the same ones, so
    both share one scaling path. ``laser_*`` values left out come from the ``laser`` preset.
    """

    # ---- the DAQ and its wiring
    device: str = param("Dev1", doc="NI-DAQmx device name (as NI MAX / nilsdev lists it)")
    ao: AOChannel = param(default_factory=AOChannel, doc="to the amplifier's analog programming input")
    ai_laser: AIChannel = _ai("ai0")
    ai_sensor: AIChannel = _ai("ai1")
    ai_i_mon: AIChannel = _ai("ai2")
    ai_v_mon: AIChannel | None = param(default_factory=lambda: AIChannel(channel="ai3"),
                                       doc="amplifier voltage monitor; null: not wired")
    dac_range_v: float = param(10.0, gt=0, le=10.0, unit="V", doc="AO range, +-")
    dac_bits: int = param(16, ge=8, le=24)
    adc_range_v: float = param(10.0, gt=0, unit="V", doc="AI range, +- (PCIe-6343: 10, 5, 1, 0.2)")
    adc_bits: int = param(16, ge=8, le=24)
    # ---- the amplifier (analog programming model)
    amplifier: Literal["kepco_bop_20_10mc"] = param("kepco_bop_20_10mc", doc="model: its rating bounds the limits")
    amplifier_gain_v_per_v: float = param(
        2.0, gt=0, doc="Kepco BOP 20-10MC: +-10 V program -> +-20 V out (unverified for the 20-10MC)"
    )
    amplifier_offset_v: float = param(0.0, unit="V", doc="amplifier output at 0 V program (trim it to 0 on the rig)")
    amplifier_limit_v: float = param(20.0, gt=0, unit="V", doc="amplifier output limit (<= the model's rating)")
    amplifier_current_limit_a: float = param(
        2.0, gt=0, unit="A", doc="current limit set over SCPI (<= rating); the actuators draw well under 1 A"
    )
    current_monitor_v_per_a: float = param(1.0, gt=0, doc="amplifier current monitor (unverified)")
    voltage_monitor_v_per_v: float = param(0.5, gt=0, doc="amplifier voltage monitor: +-10 V at +-20 V (unverified)")
    kepco_port: str | None = param(None, doc="serial port of the Kepco (e.g. /dev/ttyS0); null: no SCPI, output "
                                             "switched by hand")
    kepco_baud: int = param(9600, ge=300, le=115200,
                            doc="the PC's serial rate; the unit's own is OFF until set to this on its front panel")
    kepco_timeout_s: float = param(1.0, gt=0, le=30, unit="s", doc="reply timeout of one SCPI query")
    kepco_interface: Literal["BIT 4886", "BIT 232", "MG"] = param(
        "BIT 4886", doc="the BOP's SCPI interface as *IDN? names it: a 200 W BOP 20-10 speaks SCPI only through a "
                        "BIT card (BIT 4886: GPIB and RS-232; BIT 232); MG: a 1 kW unit's own. `ieap-rt rig check` "
                        "prints what the unit reports; a mismatch is refused (unverified for the lab's unit)",
    )
    kepco_output_off_mode: Literal["resistive", "active"] = param(
        "resistive", doc="MG units: what OUTP OFF leaves at the terminals (OUTP:MODE, manual B.17, §3.3.6): resistive, "
                         "voltage mode at 0 V, for a resistive load -- an IEAP strip is a resistive-capacitive "
                         "load storing little energy, which needs no energy sink; active: the stage stays ready "
                         "to absorb a reactive or electronic load's energy. battery (current mode at 0 A) is not "
                         "offered: it leaves the strip floating at its charge",
    )
    # ---- the laser meter
    laser: Literal["omron_z4m_s40", "sick_od2_p250w150u0"] = param(
        "omron_z4m_s40", doc="preset of the laser_* figures (see LASER_PRESETS)"
    )
    # left out: the preset's figures (the defaults None are replaced in __post_init__)
    laser_v_per_m: float = param(None, gt=0, doc="left out: the preset's (Omron Z4M: +-4 V over +-10 mm, unverified)")
    laser_offset_v: float = param(None, doc="laser output at the rest position [V]; left out: the preset's")
    laser_range_m: float = param(None, gt=0, unit="m", doc="measuring range, +- about the rest position")
    laser_resolution_m: float = param(None, gt=0, unit="m")
    # ---- the sensor's current amplifier
    sensor_amp_gain_v_per_a: float = param(
        2e10, gt=0, doc="current-to-voltage amplifier; the paper's '100 000' is ambiguous: set per rig"
    )

    def __post_init__(self) -> None:
        preset = LASER_PRESETS[self.laser]
        for name, attr in _PRESET_FIELDS.items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, getattr(preset, attr))

    @property
    def amplifier_model(self) -> Amplifier:
        """The amplifier's data (rating, analog model)."""
        return AMPLIFIERS[self.amplifier]

    @property
    def laser_preset(self) -> LaserPreset:
        """The laser meter's preset."""
        return LASER_PRESETS[self.laser]

    def ai_channels(self) -> list[tuple[str, AIChannel]]:
        """The wired inputs in the order the DAQ reads them: laser, sensor, i_mon[, v_mon]."""
        chans = [("laser", self.ai_laser), ("sensor", self.ai_sensor), ("i_mon", self.ai_i_mon)]
        if self.ai_v_mon is not None:
            chans.append(("v_mon", self.ai_v_mon))
        return chans

    def ai_range_v(self, ch: AIChannel) -> float:
        """The +- range of an input (its own, else ``adc_range_v``)."""
        return ch.range_v if ch.range_v is not None else self.adc_range_v

    @property
    def ao_range_v(self) -> float:
        """The +- range of the output (its own, else ``dac_range_v``)."""
        return self.ao.range_v if self.ao.range_v is not None else self.dac_range_v

    def validate(self) -> None:
        amp = AMPLIFIERS[self.amplifier]
        if self.amplifier_limit_v > amp.rating_v:
            raise FieldError("amplifier_limit_v", f"must be <= the {amp.model}'s rating of {amp.rating_v:g} V, "
                                                  f"got {self.amplifier_limit_v:g}")
        if self.amplifier_current_limit_a > amp.rating_a:
            raise FieldError("amplifier_current_limit_a", f"must be <= the {amp.model}'s rating of "
                                                          f"{amp.rating_a:g} A, got {self.amplifier_current_limit_a:g}")
        used: dict[str, str] = {}
        for name, ch in self.ai_channels():
            if ch.channel in used:
                raise FieldError(f"ai_{name}.channel", f"{ch.channel} is already wired to ai_{used[ch.channel]}")
            used[ch.channel] = name
        laser_top = self.laser_v_per_m * self.laser_range_m + abs(self.laser_offset_v)
        if laser_top > self.ai_range_v(self.ai_laser) * (1.0 + 1e-12):  # a full-scale output fits (0-10 V on +-10)
            raise FieldError("laser_v_per_m", f"laser range does not fit the ADC range ({laser_top:g} V > "
                                              f"{self.ai_range_v(self.ai_laser):g} V)")
        lsb = 2.0 * self.ai_range_v(self.ai_laser) / 2**self.adc_bits
        if self.laser_v_per_m * self.laser_range_m < lsb:  # a unit error: the whole range within one ADC step
            raise FieldError("laser_v_per_m", f"the laser's whole range (+-{self.laser_range_m * 1e3:g} mm) spans "
                                              f"{self.laser_v_per_m * self.laser_range_m:.3g} V, less than one ADC step "
                                              f"({lsb:.3g} V): it cannot be measured (a unit error?)")
        if abs(self.amplifier_offset_v) >= self.amplifier_limit_v:
            raise FieldError("amplifier_offset_v", f"{self.amplifier_offset_v:g} V at 0 V program is at or beyond the "
                                                   f"amplifier's limit ({self.amplifier_limit_v:g} V)")
        if self.ao_range_v > self.dac_range_v:
            raise FieldError("ao.range_v", f"must be <= dac_range_v ({self.dac_range_v:g} V)")
        if self.kepco_interface.startswith("BIT") and written(self, "kepco_output_off_mode"):
            raise FieldError("kepco_output_off_mode", f"a {self.kepco_interface} card has no OUTP:MODE (its OUTP OFF is "
                                                      "its own; BIT 4886 manual, appendix B): it has no effect (remove "
                                                      "it; it is an MG setting)")
        if self.ai_v_mon is None and written(self, "voltage_monitor_v_per_v"):
            raise FieldError("voltage_monitor_v_per_v", "ai_v_mon is null (the voltage monitor is not wired): its scale "
                                                        "has no effect (remove it, or wire the monitor)")
        if not self.device or any(c in self.device for c in "/ ,"):
            raise FieldError("device", f"expected a device name such as Dev1, got {self.device!r}")


def rig_path(name: str, relative_to: str | Path | None = None) -> Path:
    """The file of a rig: a shipped name (``lab`` -> ``configs/rig/lab.yaml``) or a path.

    A relative path is taken relative to ``relative_to``'s directory (the experiment config).
    """
    if "/" in name or name.endswith((".yaml", ".yml")):
        p = Path(name)
        if not p.is_absolute() and relative_to is not None:
            p = Path(relative_to).parent / p
        return p
    shipped = Path(str(resources.files("ieap_rt.configs"))) / "rig"
    path = shipped / f"{name}.yaml"
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in shipped.glob("*.yaml"))) or "none"
        raise ConfigError(f"rig {name!r}: no such shipped rig file (shipped: {known}); give a path to a YAML file")
    return path


def _merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def load_lab(rig: str | Path, overrides: dict | None = None, *, source: str = "<config>",
             relative_to: str | Path | None = None) -> LabConfig:
    """Read a rig file, apply an experiment's ``lab:`` overrides and validate (setup).

    The rig file is validated on its own first (errors name it); the overrides are then checked
    with the experiment's ``source`` and the key path ``lab.<key>``.

    Raises
    ------
    ConfigError
        One line naming the file, the key path and what was expected.
    """
    path = rig_path(str(rig), relative_to)
    base = read_yaml(path)
    lab = parse(LabConfig, base, source=str(path))
    if overrides:
        if not isinstance(overrides, dict):
            raise ConfigError(f"{source}: lab: expected a mapping of rig-file values to override, got {overrides!r}")
        lab = parse(LabConfig, _merge(base, overrides), source=source, path="lab")
    return lab


#: rig-file values still at a figure nobody measured: (key, the figure's source) -- the laser's come from its preset
_UNVERIFIED_DEFAULTS = {
    "amplifier_gain_v_per_v": (2.0, "the BOP family's fixed gain (rated Eo / 10), unverified for the 20-10MC"),
    "amplifier_offset_v": (0.0, "trim the output to 0 V at 0 V program"),
    "current_monitor_v_per_a": (1.0, "a guess: +-10 V monitor at full scale"),
    "voltage_monitor_v_per_v": (0.5, "a guess: +-10 V monitor at +-20 V out"),
    "sensor_amp_gain_v_per_a": (2e10, "the paper's '100 000' is ambiguous"),
}


def to_measure(lab: LabConfig) -> list[str]:
    """The rig file's values still at unverified data-sheet figures (or a sibling model's), one line
    each with where the figure came from: what ``ieap-rt rig check`` lists as "to measure" (setup).
    A value set in the rig file to anything else counts as measured."""
    out = []
    preset = lab.laser_preset
    if not preset.verified:
        for key, attr in _PRESET_FIELDS.items():
            if getattr(lab, key) == getattr(preset, attr):
                out.append(f"{key}: {getattr(lab, key):g} (the {preset.model} preset, unverified)")
    amp = lab.amplifier_model
    if not amp.verified:
        for key, (value, why) in _UNVERIFIED_DEFAULTS.items():
            if getattr(lab, key) == value:
                out.append(f"{key}: {value:g} ({why})")
    return out


def describe_lab(lab: LabConfig, where: str) -> str:
    """A short summary of a rig file for ``ieap-rt check`` (setup)."""
    ai = ", ".join(f"{n} {c.channel} {c.terminal} +-{lab.ai_range_v(c):g} V" for n, c in lab.ai_channels())
    amp = lab.amplifier_model
    las = lab.laser_preset
    unverified = [m for m, ok in ((amp.model, amp.verified), (las.model, las.verified)) if not ok]
    return (
        f"{where}: rig: {lab.device}, {lab.ao.channel} -> {amp.model} (x{lab.amplifier_gain_v_per_v:g}, "
        f"limit {lab.amplifier_limit_v:g} V / {lab.amplifier_current_limit_a:g} A, SCPI "
        f"{lab.kepco_port or 'none'})\n  inputs: {ai}\n  laser {las.model}: {lab.laser_v_per_m:g} V/m, "
        f"+-{lab.laser_range_m * 1e3:g} mm; sensor amplifier {lab.sensor_amp_gain_v_per_a:g} V/A"
        + (f"\n  unverified figures: {', '.join(unverified)} (check them on the rig)" if unverified else "")
    )
