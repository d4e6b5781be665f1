"""The discrete controller the loop runs, as ``ieap-rt design`` hands it over: its matrices, the
anti-windup gain, the optional reference prefilter, the kind and material it was made for, and the
checks of its shape, finiteness and stability. The file it is saved in is :mod:`.artifact`; a kind
that is not designed builds one itself (:mod:`.controllers`), so this module imports no kind.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import ArtifactError
from .antiwindup import spectral_radius
from .discretize import DiscreteSS

__all__ = ["ControllerArtifact"]


@dataclass(frozen=True)
class ControllerArtifact:
    """A discrete SISO controller ready for the loop (see the module docstring for the contract)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    L: np.ndarray
    dt_s: float
    kind: str
    material: str
    report: str = field(default="", repr=False)
    design_key: str = field(default="", repr=False)
    #: (F_A, F_B, F_C, F_D) of the discrete prefilter r -> r_f, or None (r_f = r)
    prefilter: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = field(default=None, repr=False)

    def prefilter_ss(self) -> DiscreteSS | None:
        """The prefilter as a DiscreteSS at the controller's rate, or None."""
        if self.prefilter is None:
            return None
        return DiscreteSS(*self.prefilter, self.dt_s)

    @property
    def order(self) -> int:
        """Number of controller states."""
        return int(self.A.shape[0])

    def validate(self, where: str = "controller") -> None:
        """Shape, finiteness and stability checks; raises ArtifactError (one line). (That ``kind`` is
        a registered kind is checked where an artifact file is read or written, :mod:`.artifact`.)"""
        _check(self.A, self.B, self.C, self.D, self.L, self.dt_s, where)
        if self.prefilter is not None:
            _check_prefilter(self.prefilter, where)


def _check_prefilter(F, where: str) -> None:
    if not (isinstance(F, tuple) and len(F) == 4):
        raise ArtifactError(f"{where}: the prefilter must be (F_A, F_B, F_C, F_D)")
    for name, x in zip(("F_A", "F_B", "F_C", "F_D"), F):
        if not isinstance(x, np.ndarray) or x.ndim != 2 or not np.issubdtype(x.dtype, np.floating):
            raise ArtifactError(f"{where}: {name} must be a 2-D float array")
        if not np.all(np.isfinite(x)):
            raise ArtifactError(f"{where}: {name} has non-finite entries")
    m = F[0].shape[0]
    for name, x, shape in zip(("F_A", "F_B", "F_C", "F_D"), F, ((m, m), (m, 1), (1, m), (1, 1))):
        if x.shape != shape:
            raise ArtifactError(f"{where}: {name} has shape {x.shape}, expected {shape} (SISO prefilter of order {m})")
    rho = spectral_radius(F[0])
    if rho >= 1.0:
        raise ArtifactError(f"{where}: the prefilter is not stable (max |eig(F_A)| = {rho:.9g})")


def _check(A, B, C, D, L, dt_s, where: str) -> None:  # arrays of unknown shape
    for name, x in (("A", A), ("B", B), ("C", C), ("D", D), ("L", L)):
        if not isinstance(x, np.ndarray) or x.ndim != 2 or not np.issubdtype(x.dtype, np.floating):
            raise ArtifactError(f"{where}: {name} must be a 2-D float array")
        if not np.all(np.isfinite(x)):
            raise ArtifactError(f"{where}: {name} has non-finite entries")
    n = A.shape[0]
    shapes = {"A": (n, n), "B": (n, 1), "C": (1, n), "D": (1, 1), "L": (n, 1)}
    for name, x in (("A", A), ("B", B), ("C", C), ("D", D), ("L", L)):
        if x.shape != shapes[name]:
            raise ArtifactError(
                f"{where}: {name} has shape {x.shape}, expected {shapes[name]} (SISO controller of order {n})"
            )
    if not (isinstance(dt_s, float) and math.isfinite(dt_s) and dt_s > 0):
        raise ArtifactError(f"{where}: dt_s must be a positive number, got {dt_s!r}")
    rho = spectral_radius(A)
    # PI: one integrator at z = 1 exactly; anything beyond the unit circle is unstable
    if rho > 1.0 + 1e-12:
        raise ArtifactError(f"{where}: controller is unstable (max |eig(A)| = {rho:.9g})")
    rho_aw = spectral_radius(A - L @ C)
    if rho_aw >= 1.0:
        raise ArtifactError(f"{where}: anti-windup dynamics A - L C are not stable (max |eig| = {rho_aw:.9g})")
