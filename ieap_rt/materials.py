"""Material parameter sets (the paper's Table 1) as typed, immutable objects.

``load("ipmc2")`` reads the shipped ``configs/materials/ipmc2.yaml``; ``load("my/file.yaml")`` reads a
user's file (anything with a ``/`` or a ``.yaml``/``.yml`` suffix is a path). Every value is SI; the
unit is in the key name.

This module is the schema and the reading; :func:`ieap_rt.models.load_material` reads a material
and checks that its models build. Interpretations of the paper written down here (and used by
:mod:`ieap_rt.models`):

- ``surface_resistance_ohm`` (r0): the paper gives Ω; the sensing model uses it as the electrode
  resistance per unit length and width (Chen & Tan's r0 [Ω], sheet resistance), used as is.
- ``through_resistance_ohm_m`` (r2'): Ω·m, the through-thickness resistance times area per unit width,
  as in Chen et al.'s actuation model; used as is.
- κ0 of the paper is the model's own permittivity: ``permittivity_actuator_f_m`` (κe_a) in the actuation
  model, ``permittivity_sensor_f_m`` (κe_s) in the sensing model.
- Signs: the charge-stress couplings keep the paper's signs (α0_a < 0, so p(0) = α0 κe Wa (1 − γ) > 0:
  a positive voltage bends toward positive laser readings).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from .config import load as _load_config
from .config import param
from .errors import ConfigError

__all__ = ["Material", "load", "shipped", "path_of"]


@dataclass(frozen=True, kw_only=True)
class Material:
    """Parameters of one IEAP sample set (one row of the paper's Table 1), SI units."""

    name: str = param(doc="short name, e.g. ipmc2")
    description: str = param("", doc="free text: material, electrodes, electrolyte")
    source: str = param("", doc="where the numbers come from")
    thickness_m: float = param(gt=0, unit="m", doc="material thickness 2h")
    youngs_modulus_pa: float = param(gt=0, unit="Pa", doc="Young's modulus Y")
    surface_resistance_ohm: float = param(gt=0, unit="Ohm", doc="surface resistance r0")
    actuator_width_m: float = param(gt=0, unit="m", doc="total width of the actuators Wa")
    sensor_width_m: float = param(gt=0, unit="m", doc="sensor width Ws")
    operational_length_m: float = param(gt=0, unit="m", doc="operational (free) length L")
    elongation_length_m: float = param(gt=0, unit="m", doc="effective length of elongation Le")
    inertia_kg_m2: float = param(gt=0, unit="kg m^2", doc="moment of inertia about the clamp Ixx")
    surface_density_kg_m2: float = param(gt=0, unit="kg m^-2", doc="surface density rho")
    natural_frequency_hz: float = param(gt=0, unit="Hz", doc="natural frequency f0")
    damping_ratio: float = param(gt=0, lt=1, doc="damping ratio xi")
    room_temperature_c: float = param(gt=-273.15, unit="degC", doc="room temperature t")
    diffusivity_m2_s: float = param(gt=0, unit="m^2 s^-1", doc="ionic diffusivity d (fitted)")
    anion_concentration_mol_m3: float = param(gt=0, unit="mol m^-3", doc="anion concentration C-")
    through_resistance_ohm_m: float = param(gt=0, unit="Ohm m", doc="resistance through the material r2'")
    permittivity_sensor_f_m: float = param(gt=0, unit="F m^-1", doc="dielectric permittivity, sensor ke_s")
    permittivity_actuator_f_m: float = param(gt=0, unit="F m^-1", doc="dielectric permittivity, actuator ke_a")
    coupling_sensor_j_c: float = param(nonzero=True, unit="J C^-1", doc="charge-stress coupling, sensor a0_s")
    coupling_actuator_j_c: float = param(nonzero=True, unit="J C^-1", doc="charge-stress coupling, actuator a0_a")
    #: optional (absent: a linear actuator): the static input nonlinearity N, knots and N there
    #: (:mod:`ieap_rt.inputcurve`; fitted by ``identify fit`` from a sweep at several amplitudes)
    input_curve_v: tuple[float, ...] | None = param(
        None, gt=0, unit="V", doc="knots of the static input curve N (optional; absent: linear)")
    input_curve_n_v: tuple[float, ...] | None = param(
        None, gt=0, unit="V", doc="N at the knots: the linear model's input for those voltages")

    def validate(self) -> None:
        from .config import FieldError

        if (self.input_curve_v is None) != (self.input_curve_n_v is None):
            raise FieldError("input_curve_n_v" if self.input_curve_n_v is None else "input_curve_v",
                             "input_curve_v and input_curve_n_v go together (or neither: linear)")
        if self.input_curve_v is not None:
            from .inputcurve import curve_of

            try:
                curve_of(self)
            except ValueError as exc:
                raise FieldError("input_curve_v", str(exc).removeprefix("input curve: ")) from None

    @property
    def half_thickness_m(self) -> float:
        """h = (2h)/2 [m]."""
        return self.thickness_m / 2.0

    @property
    def temperature_k(self) -> float:
        """Absolute temperature T = t + 273.15 [K]."""
        return self.room_temperature_c + 273.15

    def replace(self, **changes: Any) -> "Material":
        """A copy with some parameters changed (identification, sensitivity studies)."""
        return dataclasses.replace(self, **changes)


def _materials_dir() -> Path:
    return Path(str(resources.files("ieap_rt.configs"))) / "materials"


def shipped() -> list[str]:
    """Names of the material files shipped with ieap-rt."""
    return sorted(p.stem for p in _materials_dir().glob("*.yaml"))


def path_of(name_or_path: str | Path) -> Path:
    """The file a material name or path refers to (a name is a shipped material)."""
    text = str(name_or_path)
    if "/" in text or text.endswith((".yaml", ".yml")) or isinstance(name_or_path, Path):
        return Path(name_or_path)
    path = _materials_dir() / f"{text}.yaml"
    if not path.exists():
        raise ConfigError(
            f"material {text!r}: not a shipped material (known: {', '.join(shipped())}) nor a path to a file"
        )
    return path


def load(name_or_path: str | Path) -> Material:
    """Read a material: a shipped name (``"ipmc2"``) or a path to a user's YAML file.

    The schema only (every key, its type and its bounds); whether the models build with these
    values is :func:`ieap_rt.models.load_material`'s check, which every command uses.

    Raises
    ------
    ConfigError
        One line naming the file, the key and what was expected.
    """
    return _load_config(Material, path_of(name_or_path))
