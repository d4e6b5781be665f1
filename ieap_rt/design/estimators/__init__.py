"""Position estimators for IEAP feedback: sensor current (and applied voltage) -> tip position.

An estimator kind is one module of this package that owns its schema (the keys of the
``estimator`` section it uses), its build function and its flags, and defines an
:class:`EstimatorKind` named ``KIND``; registering it is one line in :data:`REGISTRY`. The kinds:

``inverse`` (:mod:`.inverse`)
    The inverse sensing model F(s), discretized: the paper's estimator.
``observer`` (:mod:`.observer`)
    A steady-state Kalman filter on the joint plant [G; H G] driven by the applied voltage, with a
    random-walk bias state of the sensor current.

The ``estimator`` section is flat (``{kind: observer, sensor_noise_a: 1e-13}``): each key belongs to
the schema of one kind, and ``max_error_time_constant_s`` to the section itself (an acceptance for
whenever an observer runs the file, not a parameter of one kind's model). A key of another kind than
``kind`` is refused, also when written at its default value (it has no effect). Every kind's schema parses its own keys, so a
value's bounds are checked before the kind is known: a null kind is resolved by the experiment from
its feedback (the kind whose ``default_for`` it is). How to add a kind: ``docs/kinds.md``.

Every builder returns a :class:`DiscreteEstimator`; setup (:mod:`ieap_rt.rt.setup`) checks its
stability and the closed loop with it on the full model (:mod:`ieap_rt.design.loopchecks`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ...config import FieldError, keep_written, param, parse, parse_fields, to_dict, unknown_key, written
from ...errors import ConfigError, DesignError
from ...registry import Registry

__all__ = [
    "DiscreteEstimator",
    "EstimatorKind",
    "EstimatorConfig",
    "REGISTRY",
    "KINDS",
    "register",
    "estimator_kind",
    "estimator_kind_names",
    "default_estimator",
    "build_estimator",
    "time_constant_s",
]

#: estimator kind name -> "module:attribute" of its EstimatorKind (imported on first use)
REGISTRY: dict[str, str] = {
    "inverse": "ieap_rt.design.estimators.inverse:KIND",
    "observer": "ieap_rt.design.estimators.observer:KIND",
}


@dataclass(frozen=True)
class DiscreteEstimator:
    """A discrete position estimator at the loop rate.

    ``A, B, C, D``: state space from ``inputs`` (roles of the loop: ``"sensor"`` the sensor current
    [A], ``"u_applied"`` the voltage at the actuator [V]) to the position estimate [m]; the column of
    D of ``u_applied`` is 0 (the voltage is known only after the write). ``error_poles``: eigenvalues
    (z) of the estimation error dynamics. The observer's own figures are typed fields:
    ``model_noise_v_per_sqrt_hz`` (its model noise q; None for the inverse), ``model_noise_chosen``
    (q was chosen at setup, the config gave null) and ``back_relaxation`` ((fraction, tau_s) of the
    back-relaxation in its model, or None).
    """

    kind: str
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    inputs: tuple[str, ...]
    error_poles: np.ndarray
    model_noise_v_per_sqrt_hz: float | None = None
    model_noise_chosen: bool = False
    back_relaxation: tuple[float, float] | None = None

    @property
    def abcd(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return self.A, self.B, self.C, self.D


@dataclass(frozen=True)
class EstimatorKind:
    """One estimator kind: its schema, its builder and the flags the rest of the code asks instead
    of its name."""

    name: str
    #: the dataclass of the keys of the ``estimator`` section this kind uses
    schema: type
    #: build(material, dt_s, section, *, limit_s) -> DiscreteEstimator; ``section`` is a ``schema``
    build: Callable[..., DiscreteEstimator]
    #: the feedback (``laser`` | ``ieap``) whose estimator this kind is when the config leaves it null
    default_for: str | None = None
    #: its error dynamics are chosen against the control loop's and checked at setup (limit_s)
    bounded_by_loop: bool = False
    #: it forgets a held level (a leaky integrator): section -> the leak's corner [Hz]; None: it holds one
    forgets_level: Callable[[Any], float] | None = None
    #: a check of its section beyond the schema when it is the kind chosen (raises FieldError)
    check: Callable[[Any], None] | None = None

    @property
    def keys(self) -> tuple[str, ...]:
        """The keys of the estimator section it takes (its schema's fields)."""
        return tuple(f.name for f in dataclasses.fields(self.schema))


KINDS: "Registry[EstimatorKind]" = Registry(
    "estimator", EstimatorKind, REGISTRY,
    lambda name, known: f"estimator.kind: must be one of {', '.join(known)}, got {name!r}")
#: register(kind, *, replace=False): an estimator kind at run time (tests, plugins)
register = KINDS.register
#: the kind registered as ``name`` (an unknown name: a ConfigError naming the known ones)
estimator_kind = KINDS.get
#: the registered kinds' names, in registration order (no module is imported)
estimator_kind_names = KINDS.names


def default_estimator(feedback: str) -> str:
    """The kind a null ``estimator.kind`` stands for with this feedback."""
    for name in estimator_kind_names():
        if estimator_kind(name).default_for == feedback:
            return name
    raise DesignError(f"no estimator kind is the default of {feedback} feedback")


def _kinds() -> list[EstimatorKind]:
    return [estimator_kind(n) for n in estimator_kind_names()]


def _keys(kind: EstimatorKind) -> list[str]:
    return [f.name for f in dataclasses.fields(kind.schema)]


def _defaults() -> dict[str, Any]:
    return {k.name: k.schema() for k in _kinds()}


@dataclass(frozen=True, kw_only=True)
class EstimatorConfig:
    """The ``estimator`` section: the kind, its keys (parsed by the kind's schema) and the acceptance
    of a slow observer.

    ``sections`` holds every registered kind's schema parsed from that kind's keys (a key not given
    has its default); ``section`` is the one of ``kind``. A key of the section is read as an
    attribute (``cfg.estimator.leak_hz``): the value of ``kind``'s schema, else another kind's
    (its default: a key of another kind is refused at load)."""

    kind: str | None = param(
        None, doc="inverse | observer (ieap_rt.design.estimators.REGISTRY); null: observer with IEAP feedback "
                  "(it holds a level and runs cpc1, where the inverse's integrator drifts and its mirrored zero costs "
                  "phase), inverse with laser feedback (the estimate is only recorded there)")
    max_error_time_constant_s: float | None = param(
        None, gt=0, le=60.0, unit="s",
        doc="observer, IEAP feedback: the slowest estimation error mode must be faster than this; null: the "
            "control loop's slowest mode (laser loop, same controller, the actuation model). A larger value accepts "
            "an observer slower than the loop (a sensor bias jump then shows in the estimate for about that long); "
            "a chosen model noise still aims at the loop",
    )
    sections: dict = param(default_factory=_defaults, doc="set by the loader: each kind's keys, parsed by its schema")

    @classmethod
    def of(cls, kind: str | None = None, **values: Any) -> "EstimatorConfig":
        """A section from its flat keys, as the config writes them (``EstimatorConfig.of("observer",
        sensor_noise_a=1e-13)``), parsed and validated as the file's section is."""
        return parse_estimator({"kind": kind, **values}, source="<estimator>", path="estimator")

    @classmethod
    def from_config(cls, data: Any, *, source: str, path: str) -> "EstimatorConfig":
        """Parse the flat section: each kind's schema parses the keys it owns (one-line ConfigError)."""
        return parse_estimator(data, source=source, path=path)

    def to_data(self) -> dict:
        """The flat section, every kind's keys in registration order (as the run file records it)."""
        out: dict = {"kind": self.kind}
        for name in estimator_kind_names():
            out.update(to_dict(self.sections[name]))
        out["max_error_time_constant_s"] = self.max_error_time_constant_s
        return out

    @property
    def section(self) -> Any:
        """The parsed keys of ``kind`` (its schema's instance)."""
        return self.sections[self.kind_name]

    @property
    def kind_name(self) -> str:
        """The kind; a null kind is resolved by the experiment from its feedback (``ExperimentConfig``)."""
        if self.kind is None:
            raise ConfigError("estimator.kind: null outside an experiment (its feedback picks the kind)")
        return self.kind

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        sections = self.__dict__.get("sections") or {}
        order = [self.__dict__.get("kind"), *sections]
        for kind in order:
            section = sections.get(kind)
            if section is not None and hasattr(section, name):
                return getattr(section, name)
        raise AttributeError(f"{type(self).__name__!s} has no attribute {name!r}")

    def resolved(self, kind: str) -> "EstimatorConfig":
        """This section with ``kind`` set (a null kind resolved from the feedback)."""
        return keep_written(dataclasses.replace(self, kind=kind), self)

    def with_values(self, **values: Any) -> "EstimatorConfig":
        """A copy with keys of its kind's schema replaced (setup records a value it chose)."""
        sections = dict(self.sections)
        sections[self.kind_name] = keep_written(dataclasses.replace(self.section, **values), self.section)
        return keep_written(dataclasses.replace(self, sections=sections), self)

    def validate(self) -> None:
        names = estimator_kind_names()
        if self.kind is not None and self.kind not in names:
            raise FieldError("kind", f"must be one of {', '.join(names)}, got {self.kind!r}")
        if self.kind is None:  # checked once the experiment has resolved it
            return
        kind = estimator_kind(self.kind)
        own = set(_keys(kind))
        for other in _kinds():
            section = self.sections[other.name]
            for f in dataclasses.fields(section):
                if f.name not in own and written(section, f.name):
                    users = [k.name for k in _kinds() if f.name in _keys(k)]
                    raise FieldError(f.name, f"only the {' or '.join(users)} estimator uses it (kind is {self.kind!r}): "
                                             f"set kind: {users[0]}, or remove it")
        if kind.check is not None:
            kind.check(self.section)


def parse_estimator(data: Any, *, source: str, path: str) -> EstimatorConfig:
    """The flat ``estimator`` section parsed: its own keys, then each kind's keys by that kind's
    schema; every error is one line naming the key."""
    if not isinstance(data, Mapping):
        return parse_fields(EstimatorConfig, data, source=source, path=path)  # its one-line "expected a mapping"
    kinds = _kinds()
    own = ["kind", "max_error_time_constant_s"]
    known = ["kind", *(key for k in kinds for key in _keys(k)), "max_error_time_constant_s"]
    for key in data:
        if key not in known:
            raise unknown_key(key, known, source=source, path=path)
    sections: dict[str, Any] = {k.name: parse(k.schema, {key: v for key, v in data.items() if key in _keys(k)}, source=source,
                              path=path) for k in kinds}
    return parse_fields(EstimatorConfig, {**{k: v for k, v in data.items() if k in own}, "sections": sections},
                 source=source, path=path)


def build_estimator(material: Any, dt_s: float, cfg: EstimatorConfig, *, limit_s: float | None = None) -> DiscreteEstimator:
    """The estimator of kind ``cfg.kind``, built from its section; ``limit_s``: the time constant its
    error dynamics must beat (the control loop's), for a builder that tunes itself to it (the observer)."""
    return estimator_kind(cfg.kind_name).build(material, dt_s, cfg.section, limit_s=limit_s)


def time_constant_s(z: np.ndarray, dt_s: float) -> float:
    """Slowest time constant [s] of discrete eigenvalues z (inf if any |z| >= 1)."""
    r = float(np.max(np.abs(z)))
    if r >= 1.0:
        return math.inf
    return 0.0 if r == 0.0 else -dt_s / math.log(r)
