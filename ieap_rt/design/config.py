"""Schema of an experiment's ``controller`` section: ``type`` and that kind's own section.

::

    controller:
      type: hinf            # a registered kind (ieap_rt.design.controllers: pi, hinf, open_loop, ...)
      hinf: {order: 5}      # the kind's section, named as the kind, parsed by the kind's schema
      path: null            # a saved controller artifact (.npz from `ieap-rt design`) of this kind:
                            # loaded instead of designed
      discretization: tustin
      uncertainty: {freq: [0.9, 1.1], gain: [0.8, 1.2], damping: [0.7, 1.5], slow_pole: [0.8, 1.2],
                    n_random: 200, seed: 0}   # the robustness check's plants (ieap_rt.uncertainty)

Each kind's section is documented in its module: ``pi`` (:class:`ieap_rt.design.controllers.pi.PIConfig`),
``hinf`` (:class:`ieap_rt.design.controllers.hinf.HinfConfig`), ``open_loop``
(:class:`ieap_rt.design.controllers.openloop.OpenLoopConfig`), ``robust_structured``
(:class:`ieap_rt.design.controllers.robust_structured.RobustStructuredConfig`). A section of another kind than ``type`` is an
error (it would be ignored).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

from ..config import close_match, param, parse_fields
from ..errors import ConfigError
from ..uncertainty import UncertaintySet

__all__ = ["ControllerConfig"]


@dataclass(frozen=True, kw_only=True)
class ControllerConfig:
    """Which controller the loop runs: a kind (``type``) with its section, designed or loaded."""

    type: str = param(doc="a registered controller kind (ieap_rt.design.controllers: pi, hinf, open_loop, ...)")
    path: str | None = param(
        None, doc="a controller artifact (.npz written by `ieap-rt design`) of this kind, loaded instead of designed"
    )
    discretization: Literal["tustin", "zoh", "foh"] = param("tustin", doc="state-space methods only")
    uncertainty: UncertaintySet = param(
        default_factory=UncertaintySet,
        doc="the plants the design's robustness is evaluated over (see ieap_rt.uncertainty)",
    )
    section: Any = param(None, doc="set by the loader: controller.<type> parsed by the kind's schema")

    @property
    def kind(self) -> Any:
        """The :class:`~ieap_rt.design.controllers.ControllerKind` named by ``type``."""
        from .controllers import get_kind

        return get_kind(self.type)

    @classmethod
    def from_config(cls, data: Any, *, source: str, path: str) -> "ControllerConfig":
        """Parse the section: ``type`` picks the kind, whose schema parses ``controller.<type>``.

        Raises
        ------
        ConfigError
            One line: an unknown kind (with the known ones), a section of another kind, the kind's
            own section's problem.
        """
        from .controllers import get_kind, kind_names, parse_section

        if not isinstance(data, Mapping):
            return parse_fields(cls, data, source=source, path=path)  # its one-line "expected a mapping"
        kp = f"{path}." if path else ""
        name = data.get("type")
        known = kind_names()
        if isinstance(name, str) and name not in known:
            near = close_match(name, known)
            hint = f" (did you mean {near[0]!r}?)" if near else (
                " (a saved controller: give its kind as type and the file as path)" if data.get("path") else "")
            raise ConfigError(f"{source}: {kp}type: unknown controller kind {name!r}; known: {', '.join(known)}{hint}")
        if "section" in data:
            raise ConfigError(f"{source}: {kp}section: unknown key (set by the loader: write the kind's section "
                              f"under its name, {kp}{name})")
        own = {f.name for f in dataclasses.fields(cls)} - {"section"}
        base = {k: v for k, v in data.items() if k in own or k not in known}
        for other in (k for k in data if k in known and k != name):
            raise ConfigError(f"{source}: {kp}{other}: a section of controller kind {other!r}, but type is {name!r}")
        cfg = parse_fields(cls, base, source=source, path=path)
        kind = get_kind(cfg.type)
        section = parse_section(kind, data.get(cfg.type), source, f"{kp}{cfg.type}")
        return dataclasses.replace(cfg, section=section)

    def to_data(self) -> dict:
        """The section as the config writes it (``type``, the kind's section under its name, ...)."""
        from ..config import to_dict

        out: dict = {"type": self.type}
        if self.section is not None:
            out[self.type] = to_dict(self.section)
        out.update(path=self.path, discretization=self.discretization, uncertainty=to_dict(self.uncertainty))
        return out
