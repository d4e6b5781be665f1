"""Reference signals: the schema of an experiment's ``reference`` section, the registry of reference
kinds, and the tables the loop indexes.

A reference is built at setup into float tables the loop indexes: ``head`` is played once, then
``cycle`` repeats (``r = head[k]`` for k < len(head), then ``cycle[j]``, j wrapping). Nothing is
computed or allocated per sample. Every kind is one function registered in :data:`REFERENCE_KINDS`
(adding a kind is one function and one :func:`register` line; an unknown kind is a config error)::

    reference: {kind: step, amplitude_mm: 1.0, start_s: 0.5}
    reference: {kind: sine, amplitude_mm: 1.0, frequency_hz: 1.0}              # 30 s, 30 min or 2 h alike
    reference: {kind: random, band_hz: [0.1, 2.0], peak_mm: 1.0, seed: 2018}   # the paper's Table 5
    reference: {kind: constant, amplitude_mm: 0.5}

Each built :class:`Reference` carries its ``definition`` (kind, every parameter, the seed and what
was derived from them: the period in samples, the random signal's scale): the run file stores it
(root attribute ``reference``, JSON) so that a report can rebuild the signal with
:func:`rebuild_reference` and knows what the run was asked to follow.

A periodic reference's table is one period, whatever the run's length (a 2 h sine at 1 Hz is a
10 000-sample table). The period is rounded to whole samples; the frequency actually played is
``definition["frequency_hz"]`` (3 Hz at 10 kHz: 3333 samples, 3.0003 Hz).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from .config import FieldError, param, parse, to_dict, written
from .errors import ConfigError

__all__ = [
    "ReferenceConfig",
    "Reference",
    "ReferenceKind",
    "REFERENCE_KINDS",
    "register",
    "build_reference",
    "rebuild_reference",
    "bessel_bandpass_sos",
    "check_in_run",
    "check_table",
    "check_playable_sine",
    "MAX_TABLE_SAMPLES",
    "SINE_FREQ_TOL",
]

#: The longest table a signal may build (a 30 min random signal at 10 kHz): ~32 bytes a sample as
#: Python floats in a list, 0.6 GB, built in about a second. Every kind's table (a step's head
#: before start_s, a sine's period, a random signal, an open-loop voltage) is held to it when the
#: config loads, before anything is built: a longer one would hold gigabytes, or take minutes, in
#: the processes of the run.
MAX_TABLE_SAMPLES = 18_000_000
#: The most a sine's played frequency may differ from the asked one (whole samples per period).
SINE_FREQ_TOL = 0.01


@dataclass(frozen=True, kw_only=True)
class ReferenceConfig:
    """The reference the tip should follow (which keys a kind uses: :data:`REFERENCE_KINDS`)."""

    kind: str = param("step", doc="one of REFERENCE_KINDS: step, sine, random, constant")
    amplitude_mm: float = param(1.0, doc="step height, sine amplitude or constant value [mm]")
    start_s: float = param(0.5, ge=0, unit="s", doc="step time, or when the sine starts")
    frequency_hz: float | None = param(None, gt=0, unit="Hz", doc="sine frequency")
    offset_mm: float = param(0.0, doc="added to the signal [mm]")
    band_hz: tuple[float, float] = param((0.1, 2.0), gt=0, unit="Hz", doc="random: the band-pass's -3 dB corners")
    order: int = param(4, ge=1, le=8, doc="random: order of the Bessel low-pass prototype (the band-pass has 2x)")
    rms_mm: float | None = param(None, gt=0, doc="random: scale the signal to this RMS [mm]")
    peak_mm: float | None = param(None, gt=0, doc="random: scale the signal to this peak |r| [mm]")
    seed: int = param(2018, ge=0, doc="random: seed of the random numbers (the same signal for every sample set)")
    period_s: float | None = param(
        None, gt=0, unit="s", doc="random: repeat a table this long (default: one table for the whole run)"
    )

    def validate(self) -> None:
        kind = REFERENCE_KINDS.get(self.kind)
        if kind is None:
            raise FieldError("kind", f"unknown reference kind {self.kind!r}; known: {', '.join(REFERENCE_KINDS)}")
        for name in (f.name for f in fields(self)):
            if name != "kind" and name not in kind.keys and written(self, name):
                raise FieldError(name, f"not used by a {self.kind!r} reference (it uses {', '.join(kind.keys)})")
        if kind.check is not None:
            kind.check(self)

    def period(self) -> float | None:
        """Nominal period [s] of a periodic reference, None otherwise."""
        if self.kind == "sine" and self.frequency_hz:
            return 1.0 / self.frequency_hz
        if self.kind == "random":
            return self.period_s
        return None


@dataclass(frozen=True)
class Reference:
    """A reference sampled at the loop rate [m]: ``head`` is played once, then ``cycle`` repeats.

    ``head`` and ``cycle`` are lists of floats because the loop indexes them (a list item is an
    existing float object: indexing allocates nothing). ``period_s`` is the period actually played
    (whole samples), None for a reference that does not repeat. ``definition`` is what the run file
    records (JSON-able).
    """

    head: list[float]
    cycle: list[float]
    period_s: float | None
    definition: dict[str, Any]

    def samples(self, n: int) -> np.ndarray:
        """The first ``n`` samples [m] as an array, as the loop plays them (setup and analysis)."""
        head = np.asarray(self.head, float)
        if n <= head.size:
            return head[:n].copy()
        cyc = np.asarray(self.cycle, float)
        reps = -(-(n - head.size) // cyc.size)
        return np.concatenate([head, np.tile(cyc, reps)])[:n]


BuildFn = Callable[[ReferenceConfig, float, int], Reference]
#: ``fits(cfg, rate_hz, duration_s)``: raises FieldError (key of the reference section) when the
#: signal cannot be played in that run: it starts after the end, its period is longer than the run,
#: it is at or above Nyquist, or its table is larger than MAX_TABLE_SAMPLES
FitsFn = Callable[[ReferenceConfig, float, float], None]


@dataclass(frozen=True)
class ReferenceKind:
    """A registered reference kind: its builder, the config keys it uses, an optional extra check,
    and the check that it fits a run (:data:`FitsFn`)."""

    name: str
    build: BuildFn
    keys: tuple[str, ...]
    check: Callable[[ReferenceConfig], None] | None = None
    doc: str = ""
    fits: FitsFn | None = None
    #: its steady state is a held level (offset + amplitude): what a setup check of holding asks
    holds_level: bool = False
    #: its steady state is a sine of amplitude_mm at frequency_hz about offset_mm
    periodic_sine: bool = False


#: name -> ReferenceKind; filled by :func:`register` below
REFERENCE_KINDS: dict[str, ReferenceKind] = {}


def register(name: str, keys: tuple[str, ...], check: Callable[[ReferenceConfig], None] | None = None,
             fits: FitsFn | None = None, *, holds_level: bool = False, periodic_sine: bool = False):
    """Decorator: register ``fn(cfg, rate_hz, n_samples) -> Reference`` as reference kind ``name``
    (``holds_level``, ``periodic_sine``: the flags of :class:`ReferenceKind`)."""

    def deco(fn: BuildFn) -> BuildFn:
        REFERENCE_KINDS[name] = ReferenceKind(name, fn, keys, check, (fn.__doc__ or "").strip().split("\n")[0], fits,
                                              holds_level, periodic_sine)
        return fn

    return deco


def check_in_run(cfg: ReferenceConfig, rate_hz: float, duration_s: float) -> None:
    """The reference can be played in a run of ``duration_s`` at ``rate_hz`` (raises FieldError
    naming the key of the ``reference`` section). Called when the experiment config loads, so
    ``check`` and every override (``--duration``) refuse what the run could not play."""
    kind = REFERENCE_KINDS[cfg.kind]  # validated at load
    if kind.fits is not None:
        kind.fits(cfg, float(rate_hz), float(duration_s))


def check_table(n_samples: float, key: str, what: str, rate_hz: float) -> None:
    """A table of ``n_samples`` is within MAX_TABLE_SAMPLES (FieldError naming ``key``)."""
    if n_samples > MAX_TABLE_SAMPLES:
        raise FieldError(key, f"{what} needs a table of {n_samples:.3g} samples at {rate_hz:g} Hz (~{32 * n_samples / 2**30:.3g} "
                              f"GiB), more than {MAX_TABLE_SAMPLES} ({MAX_TABLE_SAMPLES / rate_hz:g} s)")


def check_starts(start_s: float, key: str, duration_s: float) -> None:
    """A signal that starts at ``start_s`` starts within the run."""
    if start_s >= duration_s:
        raise FieldError(key, f"{start_s:g} s is at or after the run's end (duration_s {duration_s:g} s): the signal would "
                              "never start")


def check_playable_sine(f_hz: float, key: str, rate_hz: float, duration_s: float, start_s: float = 0.0) -> None:
    """A sine the loop can play: below Nyquist, with a period of whole samples close to the asked
    frequency, no longer than the table's bound, and at least one period within the run after
    ``start_s``."""
    n = round(min(rate_hz / f_hz, 2.0**62))
    if f_hz >= rate_hz / 2 or n < 3:  # 2 samples a period are sin(0) and sin(pi): 0 V at every sample
        raise FieldError(key, f"{f_hz:g} Hz is at or too near the Nyquist frequency of the {rate_hz:g} Hz loop "
                              f"({rate_hz / 2:g} Hz): a period of {n} samples would play a constant or an alias "
                              f"(at most {rate_hz / 3:.4g} Hz)")
    check_table(rate_hz / f_hz, key, f"a period of {1 / f_hz:g} s", rate_hz)
    played = rate_hz / n
    if abs(played - f_hz) > SINE_FREQ_TOL * f_hz:
        raise FieldError(key, f"{f_hz:g} Hz cannot be played at {rate_hz:g} Hz: a period of {n} whole samples is "
                              f"{played:g} Hz ({abs(played - f_hz) / f_hz:.0%} off); choose rate_hz / N")
    if start_s + 1.0 / f_hz > duration_s:
        after = f" after its start at {start_s:g} s" if start_s else ""
        raise FieldError(key, f"{f_hz:g} Hz is far below what a {duration_s:g} s run can show (one period takes "
                              f"{1 / f_hz:g} s{after}); use at least {1 / (duration_s - start_s):.3g} Hz or a longer "
                              "duration_s")


def _definition(cfg: ReferenceConfig, **derived: Any) -> dict[str, Any]:
    kind = REFERENCE_KINDS[cfg.kind]
    d = {"kind": cfg.kind}
    d.update({k: to_dict(getattr(cfg, k)) for k in kind.keys})
    d.update(derived)
    return d


@register("constant", ("amplitude_mm", "offset_mm"), holds_level=True)
def _constant(cfg: ReferenceConfig, rate_hz: float, n_samples: int) -> Reference:
    """A constant level amplitude_mm + offset_mm from the first sample."""
    return Reference([], [(cfg.amplitude_mm + cfg.offset_mm) * 1e-3], None, _definition(cfg))


def _fits_step(cfg: ReferenceConfig, rate_hz: float, duration_s: float) -> None:
    check_starts(cfg.start_s, "start_s", duration_s)
    check_table(cfg.start_s * rate_hz, "start_s", f"a step at {cfg.start_s:g} s", rate_hz)


@register("step", ("amplitude_mm", "start_s", "offset_mm"), fits=_fits_step, holds_level=True)
def _step(cfg: ReferenceConfig, rate_hz: float, n_samples: int) -> Reference:
    """offset_mm until start_s, then offset_mm + amplitude_mm (paper: 1 mm at 0.5 s, 15 s runs)."""
    k0 = int(round(cfg.start_s * rate_hz))
    off = cfg.offset_mm * 1e-3
    return Reference([off] * k0, [off + cfg.amplitude_mm * 1e-3], None, _definition(cfg, start_sample=k0))


def _check_sine(cfg: ReferenceConfig) -> None:
    if cfg.frequency_hz is None:
        raise FieldError("frequency_hz", "missing: a sine reference needs its frequency (a number > 0, Hz)")


def _fits_sine(cfg: ReferenceConfig, rate_hz: float, duration_s: float) -> None:
    assert cfg.frequency_hz is not None  # _check_sine
    check_starts(cfg.start_s, "start_s", duration_s)
    check_table(cfg.start_s * rate_hz, "start_s", f"a sine from {cfg.start_s:g} s", rate_hz)
    check_playable_sine(cfg.frequency_hz, "frequency_hz", rate_hz, duration_s, cfg.start_s)


@register("sine", ("amplitude_mm", "frequency_hz", "start_s", "offset_mm"), _check_sine, _fits_sine,
          periodic_sine=True)
def _sine(cfg: ReferenceConfig, rate_hz: float, n_samples: int) -> Reference:
    """offset_mm until start_s, then offset + amplitude sin(2 pi f (t - start_s)); one period's table."""
    assert cfg.frequency_hz is not None
    k0 = int(round(cfg.start_s * rate_hz))
    n = int(round(rate_hz / cfg.frequency_hz))
    if n < 2:
        raise ConfigError(f"reference.frequency_hz: {cfg.frequency_hz:g} Hz is at or above the loop's Nyquist rate")
    off, amp = cfg.offset_mm * 1e-3, cfg.amplitude_mm * 1e-3
    cycle = (off + amp * np.sin(2.0 * math.pi * np.arange(n) / n)).tolist()
    return Reference([off] * k0, cycle, n / rate_hz,
                     _definition(cfg, start_sample=k0, period_samples=n, frequency_hz_played=rate_hz / n))


def bessel_bandpass_sos(band_hz: tuple[float, float], rate_hz: float, order: int = 4) -> np.ndarray:
    """The random reference's filter: a digital Bessel band-pass in second-order sections.

    ``scipy.signal.bessel(order, band_hz, "bandpass", fs=rate_hz, norm="mag", output="sos")``: the
    low-pass prototype of ``order`` (the paper's "fourth-order", as MATLAB's and scipy's ``n`` count
    it) moved to the band, so the band-pass has ``2 order`` poles; ``norm="mag"`` puts the -3 dB
    points exactly at the band's corners (bilinear transform, prewarped). Second-order sections
    because the polynomial form of a 0.1-2 Hz band at 10 kHz is numerically unusable (docs/domain.md §4):
    its poles sit within 1e-4 of z = 1.
    """
    from scipy.signal import bessel

    lo, hi = band_hz
    if not 0 < lo < hi < rate_hz / 2:
        raise ConfigError(f"reference.band_hz: need 0 < low < high < {rate_hz / 2:g} Hz (Nyquist), got {lo:g}, {hi:g}")
    return bessel(order, [lo, hi], btype="bandpass", fs=rate_hz, norm="mag", output="sos")


def _check_random(cfg: ReferenceConfig) -> None:
    if (cfg.rms_mm is None) == (cfg.peak_mm is None):
        raise FieldError("rms_mm", "a random reference needs exactly one of rms_mm and peak_mm")
    if not cfg.band_hz[0] < cfg.band_hz[1]:
        raise FieldError("band_hz", f"low corner must be below the high one, got {list(cfg.band_hz)}")


def _fits_random(cfg: ReferenceConfig, rate_hz: float, duration_s: float) -> None:
    if cfg.band_hz[1] >= rate_hz / 2:
        raise FieldError("band_hz", f"the high corner {cfg.band_hz[1]:g} Hz is at or above the Nyquist frequency of the "
                                    f"{rate_hz:g} Hz loop ({rate_hz / 2:g} Hz)")
    if cfg.period_s is not None:
        if cfg.period_s > duration_s:  # the scale is computed over the table: the played part would not have it
            raise FieldError("period_s", f"{cfg.period_s:g} s is longer than the run (duration_s {duration_s:g} s): the "
                                         "table would not be played to its end (leave period_s out for one table "
                                         "of the run's length)")
        check_table(cfg.period_s * rate_hz, "period_s", f"a random period of {cfg.period_s:g} s", rate_hz)
    else:
        check_table(duration_s * rate_hz, "period_s", f"a random signal of the run's {duration_s:g} s (no period_s)",
                    rate_hz)


@register("random", ("band_hz", "order", "rms_mm", "peak_mm", "seed", "period_s", "offset_mm"), _check_random,
          _fits_random)
def _random(cfg: ReferenceConfig, rate_hz: float, n_samples: int) -> Reference:
    """Gaussian random numbers through a Bessel band-pass (from rest), scaled to rms_mm or peak_mm.

    ``numpy.random.default_rng(seed).standard_normal(n)`` filtered by :func:`bessel_bandpass_sos`
    with zero initial state, so the signal starts at 0 and builds up smoothly (no jump at t = 0).
    The scale is computed over the table (the run's duration, or ``period_s``), so one config gives
    the same signal, sample for sample, to every material, controller and feedback.
    """
    from scipy.signal import sosfilt

    n = int(round(cfg.period_s * rate_hz)) if cfg.period_s is not None else max(1, n_samples)
    if n > MAX_TABLE_SAMPLES:
        raise ConfigError(
            f"reference: a random table of {n / rate_hz:g} s is longer than {MAX_TABLE_SAMPLES / rate_hz:g} s; "
            "set reference.period_s to repeat a shorter one"
        )
    sos = bessel_bandpass_sos(cfg.band_hz, rate_hz, cfg.order)
    y = sosfilt(sos, np.random.default_rng(cfg.seed).standard_normal(n))
    if cfg.rms_mm is not None:
        norm, target_m = float(np.sqrt(np.mean(y * y))), cfg.rms_mm * 1e-3
    else:
        assert cfg.peak_mm is not None  # validated: exactly one of the two
        norm, target_m = float(np.max(np.abs(y))), cfg.peak_mm * 1e-3
    scale = target_m / norm if norm > 0 else 0.0
    table = (cfg.offset_mm * 1e-3 + scale * y).tolist()
    if cfg.period_s is not None:
        return Reference([], table, n / rate_hz, _definition(cfg, table_samples=n, scale=scale))
    return Reference(table, [table[-1]], None, _definition(cfg, table_samples=n, scale=scale))


def build_reference(cfg: ReferenceConfig, rate_hz: float, n_samples: int = 0) -> Reference:
    """Sample the configured reference at ``rate_hz`` for a run of ``n_samples`` (setup).

    Raises
    ------
    ConfigError
        The reference cannot be built at this rate or length (one line).
    """
    kind = REFERENCE_KINDS[cfg.kind]  # validated at load
    ref = kind.build(cfg, float(rate_hz), int(n_samples))
    ref.definition.update(rate_hz=float(rate_hz), n_samples=int(n_samples))
    return ref


def rebuild_reference(definition: str | Mapping[str, Any]) -> Reference:
    """The reference a run file's ``reference`` attribute (JSON text or mapping) describes.

    Raises
    ------
    ConfigError
        The definition is not one this version can build (unknown kind or key).
    """
    d = dict(json.loads(definition) if isinstance(definition, str) else definition)
    rate_hz, n = float(d.pop("rate_hz")), int(d.pop("n_samples"))
    kind = REFERENCE_KINDS.get(d.get("kind", ""))
    if kind is None:
        raise ConfigError(f"reference definition: unknown kind {d.get('kind')!r}")
    cfg = parse(ReferenceConfig, {k: v for k, v in d.items() if k == "kind" or k in kind.keys},
                source="reference definition")
    return build_reference(cfg, rate_hz, n)
