"""Reference signals: the schema of an experiment's ``reference`` section, the registry of reference
kinds, and the tables the loop indexes.

A reference is built at setup into float tables the loop indexes: ``head`` is played once, then
``cycle`` repeats (``r = head[k]`` for k < len(head), then ``cycle[j]``, j wrapping). Nothing is
computed or allocated per sample. Each kind is one module of this package (``constant``, ``step``,
``sine``, ``random``) that owns its builder, the keys of the section it uses, its checks and its
flags, and defines a :class:`ReferenceKind` named ``KIND``; registering it is one line in
:data:`REGISTRY` (an unknown kind is a config error)::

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

import dataclasses
import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from ..config import FieldError, keep_written, param, parse, parse_fields, to_dict, unknown_key, written
from ..errors import ConfigError
from ..registry import Registry

__all__ = [
    "ReferenceConfig",
    "flat_keys",
    "amplitude_param",
    "start_param",
    "offset_param",
    "Reference",
    "ReferenceKind",
    "REGISTRY",
    "KINDS",
    "register",
    "reference_kind",
    "reference_kind_names",
    "describe_reference",
    "definition",
    "build_reference",
    "rebuild_reference",
    "check_in_run",
    "check_table",
    "check_starts",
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


def amplitude_param(doc: str) -> Any:
    """The ``amplitude_mm`` key of a kind's schema (its meaning is the kind's)."""
    return param(1.0, doc=doc)


def start_param(doc: str) -> Any:
    """The ``start_s`` key of a kind's schema."""
    return param(0.5, ge=0, unit="s", doc=doc)


def offset_param() -> Any:
    """The ``offset_mm`` key every kind has."""
    return param(0.0, doc="added to the signal [mm]")


#: the section's keys in the order the run file's config records them; a new kind's own keys follow
_FLAT_ORDER = ("amplitude_mm", "start_s", "frequency_hz", "offset_mm", "band_hz", "order", "rms_mm", "peak_mm", "seed",
               "period_s")


def _kinds() -> list["ReferenceKind"]:
    return [reference_kind(n) for n in reference_kind_names()]


def flat_keys() -> list[str]:
    """Every key of the ``reference`` section (besides ``kind``): the union of the kinds' schemas."""
    keys = list(_FLAT_ORDER)
    for k in _kinds():
        keys += [key for key in k.keys if key not in keys]
    return keys


def _with_keys(section: Any, keys: dict[str, Any]) -> Any:
    own = {k: v for k, v in keys.items() if k in {f.name for f in fields(section)}}
    return keep_written(dataclasses.replace(section, **own), section) if own else section


@dataclass(frozen=True, kw_only=True, init=False)
class ReferenceConfig:
    """The reference the tip should follow: its kind and the keys of the section, each parsed by the
    schema of the kinds that use it (``sections``: every registered kind's schema, a key not given at
    its default). A key reads as an attribute (``cfg.reference.amplitude_mm``): the value of
    ``kind``'s schema, else another kind's default (a key ``kind`` does not use is refused at load).

    ``ReferenceConfig(kind="sine", amplitude_mm=1.0, frequency_hz=2.0)`` builds one from its keys,
    ``dataclasses.replace(ref, start_s=0.1)`` replaces a key."""

    kind: str = param("step", doc="a registered reference kind (ieap_rt.references.REGISTRY): step, sine, random, constant")
    sections: dict = param(default_factory=dict, doc="set by the loader: each kind's keys, parsed by its schema")

    def __init__(self, kind: str = "step", sections: dict | None = None, **keys: Any) -> None:
        if sections is None:
            unknown = set(keys) - set(flat_keys())
            if unknown:
                raise TypeError(f"ReferenceConfig: unknown keys {sorted(unknown)}")
            sections = {k.name: k.schema(**{key: v for key, v in keys.items() if key in k.keys}) for k in _kinds()}
        elif keys:  # dataclasses.replace(ref, start_s=...): the key replaced in every schema that has it
            unknown = set(keys) - set(flat_keys())
            if unknown:
                raise TypeError(f"ReferenceConfig: unknown keys {sorted(unknown)}")
            sections = {name: _with_keys(sec, keys) for name, sec in sections.items()}
        object.__setattr__(self, "kind", kind)
        object.__setattr__(self, "sections", sections)

    @classmethod
    def from_config(cls, data: Any, *, source: str, path: str) -> "ReferenceConfig":
        """Parse the flat section: each kind's schema parses the keys it owns (one-line ConfigError)."""
        if not isinstance(data, Mapping):
            return parse_fields(cls, data, source=source, path=path)  # its one-line "expected a mapping"
        known = ["kind", *flat_keys()]
        for key in data:
            if key not in known:
                raise unknown_key(key, known, source=source, path=path)
        sections: dict[str, Any] = {k.name: parse(k.schema, {key: v for key, v in data.items() if key in k.keys},
                                                  source=source, path=path) for k in _kinds()}
        base = {"kind": data["kind"]} if "kind" in data else {}
        return parse_fields(cls, {**base, "sections": sections}, source=source, path=path)

    def to_data(self) -> dict:
        """The flat section, every kind's keys (as the run file records it)."""
        return {"kind": self.kind, **{key: to_dict(getattr(self, key)) for key in flat_keys()}}

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        sections = self.__dict__.get("sections") or {}
        for kind in [self.__dict__.get("kind"), *sections]:
            section = sections.get(kind)
            if section is not None and hasattr(section, name):
                return getattr(section, name)
        raise AttributeError(f"{type(self).__name__} has no attribute {name!r}")

    def validate(self) -> None:
        names = reference_kind_names()
        if self.kind not in names:
            raise FieldError("kind", f"unknown reference kind {self.kind!r}; known: {', '.join(names)}")
        kind = reference_kind(self.kind)
        for name in flat_keys():
            if name not in kind.keys and any(written(sec, name) for sec in self.sections.values()
                                             if name in {f.name for f in fields(sec)}):
                raise FieldError(name, f"not used by a {self.kind!r} reference (it uses {', '.join(kind.keys)})")
        if kind.check is not None:
            kind.check(self)

    @property
    def section(self) -> Any:
        """The parsed keys of ``kind`` (its schema's instance)."""
        return self.sections[self.kind]

    @property
    def of_kind(self) -> "ReferenceKind":
        """The :class:`ReferenceKind` named by ``kind``."""
        return reference_kind(self.kind)

    def period(self) -> float | None:
        """Nominal period [s] of a periodic reference, None otherwise."""
        return self.of_kind.period(self)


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


def _none(cfg: ReferenceConfig) -> None:
    return None


def _at_once(cfg: ReferenceConfig) -> float:
    return 0.0


@dataclass(frozen=True)
class ReferenceKind:
    """A registered reference kind: its builder, the config keys it uses, its checks, and the flags
    the rest of the code asks instead of its name."""

    name: str
    build: BuildFn
    #: the dataclass of the keys of the reference section it uses (in the order its definition records them)
    schema: type
    #: the words of one-line messages ("random 0.1-2 Hz reference (peak 5 mm)"), and of ``ieap-rt check``
    describe: Callable[[ReferenceConfig], str]
    summary: Callable[[ReferenceConfig], str]
    check: Callable[[ReferenceConfig], None] | None = None
    fits: FitsFn | None = None
    #: its steady state is a held level (offset + amplitude): what a setup check of holding asks
    holds_level: bool = False
    #: its steady state is a sine of amplitude_mm at frequency_hz about offset_mm
    periodic_sine: bool = False
    #: its nominal period [s], None: it does not repeat
    period: Callable[[ReferenceConfig], float | None] = _none
    #: the key that makes it repeat, where one does (a learning run needs a period)
    period_key: str | None = None
    #: when the signal leaves its initial value [s]
    start_s: Callable[[ReferenceConfig], float] = _at_once
    #: its table is as long as the run (built for the run's samples, not a fixed table)
    run_length: bool = False
    #: the analysis of its runs (:mod:`ieap_rt.metrics`: the paper's table it is compared with)
    analysis: str = ""

    @property
    def keys(self) -> tuple[str, ...]:
        """The keys of the section it uses (its schema's fields)."""
        return tuple(f.name for f in fields(self.schema))


#: reference kind name -> "module:attribute" of its ReferenceKind (imported on first use)
REGISTRY: dict[str, str] = {
    "constant": "ieap_rt.references.constant:KIND",
    "step": "ieap_rt.references.step:KIND",
    "sine": "ieap_rt.references.sine:KIND",
    "random": "ieap_rt.references.random:KIND",
}
KINDS: "Registry[ReferenceKind]" = Registry(
    "reference", ReferenceKind, REGISTRY,
    lambda name, known: f"reference.kind: unknown reference kind {name!r}; known: {', '.join(known)}")
#: register(kind, *, replace=False): a reference kind at run time (tests, plugins)
register = KINDS.register
#: the kind registered as ``name`` (an unknown name: a ConfigError naming the known ones)
reference_kind = KINDS.get
#: the registered kinds' names, in registration order (no module is imported)
reference_kind_names = KINDS.names


def describe_reference(cfg: ReferenceConfig) -> str:
    """A reference config in a few words (for one-line messages)."""
    return cfg.of_kind.describe(cfg)


def check_in_run(cfg: ReferenceConfig, rate_hz: float, duration_s: float) -> None:
    """The reference can be played in a run of ``duration_s`` at ``rate_hz`` (raises FieldError
    naming the key of the ``reference`` section). Called when the experiment config loads, so
    ``check`` and every override (``--duration``) refuse what the run could not play."""
    kind = cfg.of_kind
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


def definition(cfg: ReferenceConfig, **derived: Any) -> dict[str, Any]:
    """What the run file records of a reference built from ``cfg``: its kind, its keys and what was
    derived from them (a kind's builder adds the derived values)."""
    d = {"kind": cfg.kind}
    d.update({k: to_dict(getattr(cfg, k)) for k in cfg.of_kind.keys})
    d.update(derived)
    return d


def build_reference(cfg: ReferenceConfig, rate_hz: float, n_samples: int = 0) -> Reference:
    """Sample the configured reference at ``rate_hz`` for a run of ``n_samples`` (setup).

    Raises
    ------
    ConfigError
        The reference cannot be built at this rate or length (one line).
    """
    ref = cfg.of_kind.build(cfg, float(rate_hz), int(n_samples))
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
    name = d.get("kind", "")
    if name not in reference_kind_names():
        raise ConfigError(f"reference definition: unknown kind {d.get('kind')!r}")
    kind = reference_kind(name)
    cfg = parse(ReferenceConfig, {k: v for k, v in d.items() if k == "kind" or k in kind.keys},
                source="reference definition")
    return build_reference(cfg, rate_hz, n)
