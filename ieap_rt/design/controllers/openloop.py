"""Open loop: the controller kind that applies a voltage signal instead of following a position.

::

    controller:
      type: open_loop
      open_loop: {signal: sine, amplitude_v: 2.0, frequency_hz: 1.0}
      # signal: sine (amplitude_v, frequency_hz; until stop_s if given: a burst) | multisine (amplitude_v = the peak, frequencies_hz)
      #         | step (amplitude_v from start_s, back to 0 V at stop_s if given) | zero (the default)

The loop, its backends, its watchdogs and its run file are those of a closed-loop run: the command
goes through the same limiter (|u| <= u_max_v, flagged and watched: a signal that would exceed the
limit is refused at setup, not clipped) and every watchdog stays in force (laser range, NaN, late
samples, stop word). The reference table of the loop holds volts; ``ref_m`` and ``ref_raw_m`` are
recorded as NaN (there is no position reference) and ``u_v`` is the applied voltage.

Periodic signals are one period of whole samples, so the loop replays them exactly: a sine of
``frequency_hz`` is played at ``rate / round(rate / frequency_hz)`` (:func:`played_frequency`); a
multisine's tones are harmonics of its base period ``1 / base_hz`` with Schroeder phases
(phi_k = -pi k (k - 1) / K, a low crest factor), scaled so that its peak is ``amplitude_v``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

from ...config import FieldError, param, written
from . import ControllerKind, ExperimentTerms

if TYPE_CHECKING:
    from ...references import Reference

__all__ = ["OpenLoopConfig", "VoltageSignal", "build_voltage_signal", "played_frequency", "multisine_tones",
           "open_loop_artifact", "voltage_reference", "KIND", "check_voltage_in_run", "SIGNAL_KEYS",
           "MAX_MULTISINE_WORK"]

#: the keys each signal uses (a key given to a signal that ignores it is an error)
SIGNAL_KEYS = {
    "zero": (),
    "step": ("amplitude_v", "start_s", "stop_s"),
    "sine": ("amplitude_v", "frequency_hz", "start_s", "stop_s"),
    "multisine": ("amplitude_v", "frequencies_hz", "base_hz", "start_s"),
}
#: a multisine's table costs (samples per period) x (tones) sine evaluations to build: 2e8 is a few
#: seconds of numpy (a 1000 s period at 10 kHz with 20 tones)
MAX_MULTISINE_WORK = 2e8


@dataclass(frozen=True, kw_only=True)
class OpenLoopConfig:
    """The voltage an open-loop run applies."""

    signal: Literal["sine", "multisine", "step", "zero"] = param(
        "zero", doc="zero (the default: 0 V, a record of the rest) | sine | multisine | step")
    amplitude_v: float = param(2.0, ge=0, unit="V", doc="sine amplitude, multisine peak, step height")
    frequency_hz: float | None = param(None, gt=0, unit="Hz", doc="sine frequency")
    frequencies_hz: tuple[float, ...] | None = param(None, gt=0, unit="Hz", doc="multisine: its tones")
    base_hz: float | None = param(None, gt=0, unit="Hz", doc="multisine: the base frequency (default: the lowest tone)")
    start_s: float = param(0.0, ge=0, unit="s", doc="0 V until then")
    stop_s: float | None = param(None, gt=0, unit="s", doc="step, sine: back to 0 V here (a pulse, a burst)")

    def validate(self) -> None:
        uses = SIGNAL_KEYS[self.signal]
        for field in dataclasses.fields(self):
            if field.name != "signal" and field.name not in uses and written(self, field.name):
                raise FieldError(field.name, f"not used by signal {self.signal!r} (it uses {', '.join(uses) or 'nothing'})")
        if self.signal == "sine" and self.frequency_hz is None:
            raise FieldError("frequency_hz", "missing: a sine needs its frequency (a number > 0, Hz)")
        if self.signal == "multisine":
            if not self.frequencies_hz:
                raise FieldError("frequencies_hz", "missing: a multisine needs its tones (a list of Hz)")
            base = self.base_hz or min(self.frequencies_hz)
            for i, f in enumerate(self.frequencies_hz):
                h = f / base
                if abs(h - round(h)) > 1e-6 * h:
                    raise FieldError(f"frequencies_hz[{i}]", f"{f:g} Hz is not a multiple of the base {base:g} Hz")
            if len({round(f / base) for f in self.frequencies_hz}) != len(self.frequencies_hz):
                raise FieldError("frequencies_hz", "the tones must differ")
        if self.stop_s is not None and self.stop_s <= self.start_s:
            raise FieldError("stop_s", f"must be after start_s ({self.start_s:g} s)")


@dataclass(frozen=True)
class VoltageSignal:
    """The signal sampled at the loop rate [V]: ``head`` once, then ``cycle`` repeated."""

    head: list[float]
    cycle: list[float]
    period_s: float | None
    frequencies_hz: tuple[float, ...]  #: the frequencies actually played (periodic signals)
    peak_v: float


def played_frequency(frequency_hz: float, rate_hz: float) -> float:
    """The frequency of a sine of whole samples per period: rate / round(rate / f)."""
    return rate_hz / max(2, int(round(rate_hz / frequency_hz)))


def multisine_tones(freqs_hz: tuple[float, ...], base_hz: float, rate_hz: float) -> tuple[int, np.ndarray, np.ndarray]:
    """(samples per period, harmonic numbers, played frequencies) of a multisine on ``base_hz``."""
    n = max(2, int(round(rate_hz / base_hz)))
    harmonics = np.array(sorted(int(round(f / base_hz)) for f in freqs_hz))
    return n, harmonics, harmonics * rate_hz / n


def check_voltage_in_run(cfg: OpenLoopConfig, rate_hz: float, duration_s: float, u_max_v: float) -> None:
    """The signal can be played in a run of ``duration_s`` at ``rate_hz`` within ``u_max_v`` (raises
    FieldError naming the key of the ``open_loop`` section): it starts (and stops) within the run, a
    periodic one shows a period in it, below Nyquist, and its table and build are bounded. Called when
    the config loads, before anything is built."""
    from ...references import check_playable_sine, check_starts, check_table

    if cfg.signal == "zero":
        return
    if cfg.amplitude_v > u_max_v:  # every signal's peak is amplitude_v: refused, never clipped
        raise FieldError("amplitude_v", f"the signal's peak {cfg.amplitude_v:g} V is beyond u_max_v ({u_max_v:g} V)")
    check_starts(cfg.start_s, "start_s", duration_s)
    check_table(cfg.start_s * rate_hz, "start_s", f"0 V until {cfg.start_s:g} s", rate_hz)
    if cfg.stop_s is not None:
        if cfg.stop_s > duration_s:
            raise FieldError("stop_s", f"{cfg.stop_s:g} s is after the run's end (duration_s {duration_s:g} s): leave it out")
        check_table(cfg.stop_s * rate_hz, "stop_s", f"a signal until {cfg.stop_s:g} s", rate_hz)
    if cfg.signal == "sine":
        assert cfg.frequency_hz is not None
        check_playable_sine(cfg.frequency_hz, "frequency_hz", rate_hz, cfg.stop_s or duration_s, cfg.start_s)
    elif cfg.signal == "multisine":
        assert cfg.frequencies_hz
        base = cfg.base_hz or min(cfg.frequencies_hz)
        key = "base_hz" if cfg.base_hz else "frequencies_hz"
        top = max(cfg.frequencies_hz)
        if top >= rate_hz / 2:
            raise FieldError("frequencies_hz", f"{top:g} Hz is at or above the Nyquist frequency of the {rate_hz:g} Hz "
                                               f"loop ({rate_hz / 2:g} Hz)")
        n = rate_hz / base
        check_table(n, key, f"a multisine period of {1 / base:g} s", rate_hz)
        if n * len(cfg.frequencies_hz) > MAX_MULTISINE_WORK:
            raise FieldError("frequencies_hz", f"{len(cfg.frequencies_hz)} tones over a period of {n:.3g} samples take "
                                               f"{n * len(cfg.frequencies_hz):.3g} sine evaluations to build, more than "
                                               f"{MAX_MULTISINE_WORK:.3g}: fewer tones or a higher base")
        if cfg.start_s + 1.0 / base > duration_s:
            raise FieldError(key, f"the multisine's period ({1 / base:g} s from {cfg.start_s:g} s) does not fit in the run "
                                  f"(duration_s {duration_s:g} s)")


def build_voltage_signal(cfg: OpenLoopConfig, rate_hz: float) -> VoltageSignal:
    """Sample the configured voltage at ``rate_hz`` (setup)."""
    k0 = int(round(cfg.start_s * rate_hz))
    head = [0.0] * k0
    if cfg.signal == "zero":
        return VoltageSignal(head, [0.0], None, (), 0.0)
    if cfg.signal == "step":
        if cfg.stop_s is None:
            return VoltageSignal(head, [cfg.amplitude_v], None, (), abs(cfg.amplitude_v))
        k1 = int(round(cfg.stop_s * rate_hz))
        return VoltageSignal(head + [cfg.amplitude_v] * (k1 - k0), [0.0], None, (), abs(cfg.amplitude_v))
    if cfg.signal == "sine":
        assert cfg.frequency_hz is not None
        n = max(2, int(round(rate_hz / cfg.frequency_hz)))
        w = 2.0 * math.pi / n
        if cfg.stop_s is not None:  # a burst, then 0 V: the free oscillation after a resonant drive
            k1 = int(round(cfg.stop_s * rate_hz))
            burst = [cfg.amplitude_v * math.sin(w * i) for i in range(k1 - k0)]
            return VoltageSignal(head + burst, [0.0], None, (rate_hz / n,), cfg.amplitude_v)
        cycle = [cfg.amplitude_v * math.sin(w * i) for i in range(n)]
        return VoltageSignal(head, cycle, n / rate_hz, (rate_hz / n,), cfg.amplitude_v)
    assert cfg.frequencies_hz
    base = cfg.base_hz or min(cfg.frequencies_hz)
    n, harmonics, played = multisine_tones(cfg.frequencies_hz, base, rate_hz)
    k = np.arange(n)
    K = len(harmonics)
    y = np.zeros(n)
    for j, h in enumerate(harmonics):
        y += np.sin(2.0 * math.pi * h * k / n - math.pi * (j + 1) * j / K)
    y *= cfg.amplitude_v / float(np.max(np.abs(y)))
    return VoltageSignal(head, y.tolist(), n / rate_hz, tuple(float(f) for f in played), cfg.amplitude_v)


def open_loop_artifact(dt_s: float, material: str):
    """The loop's controller slot for an open-loop run: no states, kind ``open_loop`` (the run file
    records it; the loop's ``open_loop`` emitter applies the voltage signal instead)."""
    from ..controller_artifact import ControllerArtifact

    z = np.zeros
    return ControllerArtifact(A=z((0, 0)), B=z((0, 1)), C=z((1, 0)), D=z((1, 1)), L=z((0, 1)), dt_s=float(dt_s),
                              kind="open_loop", material=material,
                              report="open loop: no controller; the voltage signal of controller.open_loop")


def voltage_reference(cfg: ExperimentTerms) -> "Reference":
    """The voltage table an open-loop run plays (setup); a signal beyond the voltage limit is
    refused, not clipped: the limiter and the saturation watchdog are for what a controller asks."""
    from ...config import to_dict
    from ...errors import ConfigError
    from ...references import Reference

    ol: OpenLoopConfig = cfg.controller.section
    sig = build_voltage_signal(ol, cfg.rate_hz)
    if sig.peak_v > cfg.u_max_v:
        raise ConfigError(f"{cfg.source or 'config'}: controller.open_loop.amplitude_v: the signal's peak "
                          f"{sig.peak_v:g} V is beyond u_max_v ({cfg.u_max_v:g} V)")
    # the run file's reference: what was applied (volts), marked as no position reference
    definition = {"kind": "open_loop", "unit": "V", **to_dict(ol), "played_hz": list(sig.frequencies_hz)}
    return Reference(sig.head, sig.cycle, sig.period_s, definition)


def _describe(cfg: ExperimentTerms) -> str:
    ol: OpenLoopConfig = cfg.controller.section
    return f"open-loop {ol.signal} voltage {ol.amplitude_v:g} V" + (
        f" at {ol.frequency_hz:g} Hz" if ol.signal == "sine" else "")


def _design_open_loop(cfg, m, G):
    from ...errors import DesignError

    raise DesignError(f"{cfg.source or 'config'}: controller type 'open_loop' applies a voltage signal: nothing to design")


def _fits(cfg: ExperimentTerms) -> None:
    check_voltage_in_run(cfg.controller.section, cfg.rate_hz, cfg.duration_s, cfg.u_max_v)


KIND = ControllerKind(name="open_loop", title="open loop (a voltage signal)", design=_design_open_loop,
                      schema=OpenLoopConfig, loop_stage="open_loop", closed_loop=False, artifact=open_loop_artifact,
                      reference=voltage_reference, describe=_describe, fits=_fits,
                      origin="none: open loop, the voltage signal of controller.open_loop")
