"""The controller kinds: one registry, chosen by ``controller.type``.

A kind is one module that owns its schema (the config section ``controller.<name>``), its design
function and its flags, and defines a :class:`ControllerKind` named ``KIND``; registering it is one
line in :data:`REGISTRY` (its name and where ``KIND`` lives). The kind's module is imported when the
config names it (its schema parses the section), so it keeps its heavy imports (python-control,
slycot, scipy) inside its functions. An unknown kind is a config error naming the known ones, never
a silent fallback. A saved controller is not a kind: ``controller.path`` loads the artifact a kind
produced (:mod:`.build`). How to add a kind: ``docs/kinds.md``.

What a kind provides::

    KIND = ControllerKind(
        name="pi", title="PI",
        design=design_pi,                 # (cfg, material, G) -> KindDesign
        schema=PIConfig,                  # the dataclass of controller.pi, or None (no section)
        loop_stage="ss",                  # the loop's controller emitter (ieap_rt.rt.loop.CONTROLLERS)
        closed_loop=True,                 # False: no feedback on the position (an open-loop kind):
    )                                     # the model step and the robustness check are skipped

A kind without feedback gives instead ``artifact`` (the loop's controller slot) and ``reference``
(the table the loop plays, e.g. volts); ``check`` (a test at load beyond the schema) and
``describe`` (the line ``ieap-rt check`` prints for what is applied) are optional.

``KindDesign`` is the discrete feedback part (acting on e = r_f - y), its anti-windup gain, an
optional discrete reference prefilter (r -> r_f, a two-degree-of-freedom controller) and the lines
the report prints for it. Tests and plugins may :func:`register` a kind at run time.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from ...errors import ConfigError, DesignError
from ...registry import Registry

if TYPE_CHECKING:
    import control as ct

    from ...materials import Material
    from ...references import Reference
    from ..controller_artifact import ControllerArtifact
    from ..discretize import DiscreteSS, FreqDeviation

__all__ = ["ControllerKind", "KindDesign", "ExperimentTerms", "ControllerTerms", "REGISTRY", "KINDS", "register", "get_kind", "kind_names", "parse_section",
           "check_loop"]

#: kind name -> "module:attribute" of its ControllerKind (imported on first use)
REGISTRY: dict[str, str] = {
    "pi": "ieap_rt.design.controllers.pi:KIND",
    "hinf": "ieap_rt.design.controllers.hinf:KIND",
    "open_loop": "ieap_rt.design.controllers.openloop:KIND",
    "robust_structured": "ieap_rt.design.controllers.robust_structured:KIND",
}



class ControllerTerms(Protocol):
    """What a kind reads of the config's ``controller`` section
    (:class:`ieap_rt.design.config.ControllerConfig` is one)."""

    @property
    def type(self) -> str: ...
    @property
    def section(self) -> Any: ...  # controller.<type> parsed by the kind's schema
    @property
    def discretization(self) -> str: ...


class ExperimentTerms(Protocol):
    """What a kind reads of an experiment: its controller section, the loop's rate, voltage limit
    and length, and the file it came from (for messages). An
    :class:`ieap_rt.experiment_config.ExperimentConfig` is one; declared here, where the kinds'
    functions are typed, so that the registry imports nothing above it."""

    @property
    def controller(self) -> ControllerTerms: ...
    @property
    def rate_hz(self) -> float: ...
    @property
    def dt_s(self) -> float: ...
    @property
    def u_max_v(self) -> float: ...
    @property
    def duration_s(self) -> float: ...
    @property
    def source(self) -> str: ...


@dataclass(frozen=True)
class KindDesign:
    """What a kind's design hands to :func:`ieap_rt.design.build.design`."""

    Kd: "DiscreteSS"  # the discrete feedback part, input e = r_f - y [m], output u [V]
    L: np.ndarray  # anti-windup gain (n x 1): x+ = A x + B e + L (u_sat - u)
    aw_text: str  # how L was chosen, for the report
    details: list[str] = field(default_factory=list)  # the report's lines specific to the kind
    deviation: "FreqDeviation | None" = None  # the discretization's worst deviation, if continuous first
    gamma: float | None = None
    prefilter: "DiscreteSS | None" = None  # discrete r -> r_f at the loop rate; None: r_f = r


@dataclass(frozen=True)
class ControllerKind:
    """One controller kind (see the module doc)."""

    name: str
    title: str
    design: Callable[["ExperimentTerms", "Material", "ct.StateSpace"], KindDesign]
    #: the dataclass of the section ``controller.<name>``; None: the kind takes no section
    schema: type | None = None
    #: the section has keys without defaults: leaving it out is an error, not the defaults
    section_required: bool = False
    loop_stage: str = "ss"
    closed_loop: bool = True
    #: a kind that is not designed: the loop's controller slot, from (dt_s, material name)
    artifact: Callable[[float, str], "ControllerArtifact"] | None = None
    #: the table the loop plays instead of the position reference (a kind without feedback)
    reference: Callable[["ExperimentTerms"], "Reference"] | None = None
    #: a kind that plays its own signal: the check that it fits the run, (cfg) -> None (raises a
    #: FieldError naming a key of its section), made at load instead of the reference's
    fits: Callable[["ExperimentTerms"], None] | None = None
    #: a check at load beyond the schema, (cfg, material name) -> None; raises a one-line error
    check: Callable[["ExperimentTerms", str], None] | None = None
    #: the line ``ieap-rt check`` prints for what the kind applies, or None: the reference's
    describe: Callable[["ExperimentTerms"], str | None] | None = None
    #: where the controller of a run comes from, when it is not designed (``ieap-rt run`` prints it)
    origin: str = ""
    #: the paper's controller (its Table 3 row) this kind stands in for; None: its own name
    paper_slot: str | None = None


KINDS: "Registry[ControllerKind]" = Registry(
    "controller", ControllerKind, REGISTRY,
    lambda name, known: f"controller.type: unknown controller kind {name!r} (known: {', '.join(sorted(known))})")
#: register(kind, *, replace=False): a controller kind at run time (tests, plugins)
register = KINDS.register
#: the kind registered as ``name``; an unknown name is a ConfigError naming the known ones
get_kind = KINDS.get


def kind_names() -> list[str]:
    """The registered kinds' names, sorted (no module is imported)."""
    return sorted(KINDS.names())


def parse_section(kind: ControllerKind, data: Any, source: str, path: str) -> Any:
    """The kind's section parsed with its schema (one-line ConfigError); None for a kind without one.

    ``data`` None: the section was not given (its defaults, or an error if it has required keys)."""
    from ...config import parse

    if kind.schema is None:
        if data is not None:
            raise ConfigError(f"{source}: {path}: controller kind {kind.name!r} takes no section")
        return None
    if data is None:
        if kind.section_required:
            raise ConfigError(f"{source}: {path}: missing: controller kind {kind.name!r} needs its parameters")
        data = {}
    return parse(kind.schema, data, source=source, path=path)


def check_loop(plant_c: "ct.StateSpace", ctrl: "DiscreteSS", dt_s: float, what: str) -> None:
    """Refuse a discrete controller that does not stabilize the ZOH model (one-line DesignError)."""
    from ..interconnect import interconnect
    from ..discretize import discretize

    rho = float(interconnect(discretize(plant_c, dt_s, "zoh"), ctrl).radius()[0])
    if rho >= 1.0:
        raise DesignError(
            f"{what} discretized at {1 / dt_s:g} Hz gives an unstable loop (max |z| = {rho:.6g}); raise rate_hz"
        )
