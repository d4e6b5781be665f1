"""Mixed-sensitivity H-infinity synthesis, balanced reduction and its checks.

    minimize || [W_e S ; W_u K S] ||_inf      S = 1 / (1 + G K)

The generalized plant is python-control's ``augw(G, W_e, W_u)`` and the solver SLICOT's SB10AD,
exactly as in ``control.mixsyn(G, W_e, W_u, None)`` -- except for the start of the gamma iteration:
mixsyn starts it at gamma = 1e100, which costs 0.5-1 s here (measured) against ~15 ms from
``GAMMA_MAX`` = 1e3 by bisection (JOB = 1, tolerance ``GAMMA_TOL``; mixsyn uses bisection then a
scan, JOB = 3, slower again); the optimal gamma is the same to 1e-5 (tested against
mixsyn). A problem with no controller below ``GAMMA_MAX`` is reported as infeasible. At the optimum the
central controller has a pole heading to infinity (here ~1e8-1e10 rad/s), which is useless and
numerically harmful at 10 kHz; the controller implemented is therefore the suboptimal central
controller at ``gamma_backoff`` x gamma_opt (SB10AD with JOB = 4 on the same generalized plant,
``control.augw(G, W_e, W_u)``). ``gamma_backoff = 1`` keeps the optimal central controller.

The synthesis runs in millimetres (G in mm/V): the SI plant's gains of ~1e-4 m/V would make the
Riccati equations badly scaled. Inputs and outputs are SI: G in m/V, W_u bounds KS in V/m, and the
controller returned maps metres to volts.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from typing import TYPE_CHECKING

from ...config import param
from ...errors import DesignError
from ..antiwindup import antiwindup_gain
from ..discretize import compare_discretization, discretize, freqresp
from ..interconnect import closed_loop_poles
from . import ControllerKind, ExperimentTerms, KindDesign, check_loop
from .weights import WeightConfig, default_weights, describe_weight, weight_tf

if TYPE_CHECKING:
    import control as ct

    from ...materials import Material

__all__ = ["HinfConfig", "HinfResult", "synthesize", "reduce_controller", "Reduction", "design_hinf", "KIND"]

_MM = 1e3  # metres -> millimetres
GAMMA_MAX = 1e3  # start of SB10AD's gamma iteration
GAMMA_TOL = 1e-6  # its tolerance


@dataclass(frozen=True, kw_only=True)
class HinfConfig:
    """Mixed-sensitivity H-infinity design options."""

    order: int = param(5, ge=1, doc="order of the reduced controller")
    we: WeightConfig | None = param(None, doc="performance weight on S; null: material default")
    wu: WeightConfig | None = param(None, doc="control weight on KS [per V/m]; null: material default")
    gamma_backoff: float = param(
        1.1, ge=1.0, le=10.0, doc="implement the central controller at this multiple of the optimal gamma"
    )


@dataclass(frozen=True)
class HinfResult:
    """A full-order H-infinity controller (continuous, m -> V) and its gammas."""

    K: ct.StateSpace
    gamma_opt: float
    gamma: float  # the gamma the implemented controller was computed for


def _slycot_errors() -> tuple[type[BaseException], ...]:
    try:
        from slycot.exceptions import SlycotError
    except ImportError:  # pragma: no cover - slycot is a dependency
        return ()
    return (SlycotError,)


def synthesize(G: ct.StateSpace, We: ct.StateSpace, Wu: ct.StateSpace, gamma_backoff: float = 1.1) -> HinfResult:
    """Mixed-sensitivity synthesis.

    Parameters
    ----------
    G
        Plant, actuator voltage [V] -> position [m], continuous, strictly proper.
    We, Wu
        Weights on S and on KS (KS in V/m), continuous, proper and stable (checked by the caller).
    gamma_backoff
        >= 1: the implemented central controller is computed for this multiple of the optimal gamma.

    Raises
    ------
    DesignError
        The synthesis is infeasible (SLICOT's reason is named) or the controller does not stabilize G.
    """
    from slycot import sb10ad
    import control as ct

    Gmm = ct.ss(G) * _MM
    Wumm = ct.ss(Wu) * _MM
    We = ct.ss(We)
    # SB10AD's assumption (A2): D12 = W_u(inf) must have full rank. With D12 = 0 the problem is
    # singular -- and SB10AD's gamma iteration does not return (measured), so check it here.
    d12 = float(np.asarray(Wumm.D).ravel()[0]) if np.asarray(Wumm.D).size else 0.0
    wu_scale = float(np.max(np.abs(freqresp(Wumm, np.array([1e-3, 1.0, 1e3])))))
    if abs(d12) <= 1e-9 * max(wu_scale, 1e-300):
        raise DesignError(
            "H-infinity synthesis infeasible with these weights: W_u is strictly proper (W_u(inf) = 0, "
            "D12 rank-deficient); give W_u a nonzero high-frequency gain"
        )
    errs = _slycot_errors() + (ValueError, np.linalg.LinAlgError, ArithmeticError)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        P = ct.augw(Gmm, We, Wumm, None)
    args = (P.nstates, P.ninputs, P.noutputs, 1, 1)
    mats = tuple(np.asarray(x, float) for x in (P.A, P.B, P.C, P.D))
    try:
        out = sb10ad(*args, GAMMA_MAX, *mats, job=1, gtol=GAMMA_TOL)  # bisection
    except errs as exc:
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise DesignError(f"H-infinity synthesis infeasible with these weights (gamma <= {GAMMA_MAX:g}): {reason}") from exc
    gamma_opt = float(out[0])
    Kmm = ct.ss(out[1], out[2], out[3], out[4])
    gamma = gamma_opt
    if gamma_backoff > 1.0:
        try:
            out = sb10ad(*args, gamma_opt * gamma_backoff, *mats, job=4)
        except errs as exc:
            reason = " ".join(str(exc).split()) or type(exc).__name__
            raise DesignError(f"H-infinity suboptimal controller at {gamma_backoff:g} x gamma failed: {reason}") from exc
        Kmm = ct.ss(out[1], out[2], out[3], out[4])
        gamma = gamma_opt * gamma_backoff
    K = _balanced(ct.ss(Kmm) * _MM)
    if not np.all(np.isfinite(np.asarray(K.A))) or not math.isfinite(gamma_opt):
        raise DesignError("H-infinity synthesis returned a non-finite controller")
    poles = closed_loop_poles(G, K)
    if np.max(poles.real) >= 0:
        raise DesignError("H-infinity controller does not stabilize the model (synthesis failed numerically)")
    return HinfResult(K, gamma_opt, gamma)


def _balanced(K: ct.StateSpace) -> ct.StateSpace:
    """K with its A matrix diagonally scaled (LAPACK's balancing; same transfer function).

    SB10AD's realization can be badly scaled (ipmc2's default: cond(A) ~1e13 against ~2e6 balanced),
    which costs digits in every frequency response computed from it (measured: 1e-8 relative at DC,
    1 % of the reduction error there).
    """
    import control as ct
    import scipy.linalg

    A, B, C, D = (np.asarray(x, float) for x in (K.A, K.B, K.C, K.D))
    if not np.all(np.isfinite(A)):
        return K
    _, (scale, _) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
    return ct.ss(A * (1.0 / scale)[:, None] * scale[None, :], B / scale[:, None], C * scale[None, :], D)


@dataclass(frozen=True)
class Reduction:
    """A balanced truncation and its relative H-infinity error."""

    Kr: ct.StateSpace
    order_full: int
    order: int
    rel_error: float  # ||K - Kr||_inf / ||K||_inf
    method: str  # how the norm was computed


def _hinf_norm(sys: ct.StateSpace, w: np.ndarray, grid_resp: np.ndarray | None = None) -> tuple[float, str]:
    """H-infinity (L-infinity) norm: the larger of SLICOT AB13DD's and the peak over the grid.

    ``grid_resp`` is the response on [0, *w] when the caller has it more accurately than from
    ``sys`` (for a difference K - Kr: the two responses subtracted, not the 2n-state system's).
    """
    import control as ct

    if grid_resp is None:
        grid_resp = freqresp(sys, np.concatenate([[0.0], w]))
    grid = float(np.max(np.abs(grid_resp)))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            val = float(ct.norm(sys, p="inf", method="slycot"))
        if math.isfinite(val):
            return max(val, grid), "SLICOT AB13DD"
    except Exception:  # any failure of the optional routine falls back to the grid
        pass
    return grid, "peak over a dense frequency grid"


def reduce_controller(G: ct.StateSpace, K: ct.StateSpace, order: int) -> Reduction:
    """Balanced truncation of K to ``order`` states (no-op when K is not larger), checked on the loop.

    Raises
    ------
    DesignError
        The reduction fails, or the reduced controller no longer stabilizes G (names the order).
    """
    import control as ct

    n = K.nstates
    if n <= order:
        return Reduction(K, n, n, 0.0, "no reduction")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            Kr = ct.balred(K, order)
    except _slycot_errors() + (ValueError, np.linalg.LinAlgError) as exc:
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise DesignError(f"balanced reduction of the {n}-state controller to order {order} failed: {reason}") from exc
    poles = closed_loop_poles(G, Kr)
    if np.max(poles.real) >= 0:
        raise DesignError(
            f"reduced controller of order {order} (from {n}) destabilizes the loop "
            f"(closed-loop pole at {np.max(poles.real):+.3g} rad/s real part); raise controller.hinf.order"
        )
    w = np.logspace(-4, 6, 3000)
    w0 = np.concatenate([[0.0], w])
    # K - Kr on the grid from the two responses: the difference system's own response at low
    # frequency loses digits to its near-integrator poles (measured: 1 % low at DC for ipmc2)
    num, how = _hinf_norm(K - Kr, w, freqresp(K, w0) - freqresp(Kr, w0))
    den, how2 = _hinf_norm(K, w)
    method = how if how == how2 else f"{how} / {how2}"
    return Reduction(Kr, n, order, num / den, method)


def hinf_weights(cfg: ExperimentTerms, material_name: str) -> tuple:
    """(W_e, W_u, we_cfg, wu_cfg) of an H-infinity config: the config's weights or the material's
    defaults, checked (proper, stable, no pole on the axis); a problem names its key (design, check)."""
    h: HinfConfig = cfg.controller.section
    we_d, wu_d = default_weights(material_name)
    we_cfg = h.we or we_d
    wu_cfg = h.wu or wu_d
    src = cfg.source or "<config>"
    out = []
    for key, w, name in (("we", we_cfg, "W_e"), ("wu", wu_cfg, "W_u")):
        try:
            out.append(weight_tf(w, name))
        except DesignError as exc:
            raise DesignError(f"{src}: controller.hinf.{key}: {exc}") from None
    return out[0], out[1], we_cfg, wu_cfg


def design_hinf(cfg: ExperimentTerms, m: "Material", G: ct.StateSpace) -> KindDesign:
    """The H-infinity kind: mixed-sensitivity synthesis, balanced reduction, discretization, Riccati anti-windup."""
    h: HinfConfig = cfg.controller.section
    src = cfg.source or "<config>"
    We, Wu, we_cfg, wu_cfg = hinf_weights(cfg, m.name)
    which = " and ".join(k for k, v in (("we", h.we), ("wu", h.wu)) if v) or "the default weights"
    try:  # a synthesis that fails names the weights that made it fail
        res = synthesize(G, We, Wu, h.gamma_backoff)
    except DesignError as exc:
        raise DesignError(f"{src}: controller.hinf ({which}): {exc}") from None
    except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
        raise DesignError(f"{src}: controller.hinf ({which}): the synthesis failed numerically with these weights "
                          f"({type(exc).__name__}: {exc})") from None
    red: Reduction = reduce_controller(G, res.K, h.order)
    Kd = discretize(red.Kr, cfg.dt_s, cfg.controller.discretization)
    check_loop(G, Kd, cfg.dt_s, f"the order-{red.order} H-infinity controller")
    dev = compare_discretization(red.Kr, Kd)
    src_e = "config" if h.we else f"default for {m.name}"
    src_u = "config" if h.wu else f"default for {m.name}"
    details = [
        f"  W_e (on S)    {describe_weight(we_cfg)}  [{src_e}]",
        f"  W_u (on KS)   {describe_weight(wu_cfg)}  [{src_u}; 1/|W_u| in V/m]",
        f"  gamma         {res.gamma_opt:.4g} optimal (SB10AD on augw(G, W_e, W_u), as mixsyn); controller at {res.gamma:.4g} "
        f"({h.gamma_backoff:g} x, central suboptimal controller)"
        + ("" if res.gamma_opt <= 1.0 else
           f"; gamma > 1: the weights' bounds |W_e S| <= 1, |W_u K S| <= 1 are exceeded by up to {res.gamma_opt:.3g} x"),
    ]
    if red.order < red.order_full:
        details.append(
            f"  reduction     {red.order_full} -> {red.order} states (balanced truncation, balred); "
            f"||K - Kr||inf / ||K||inf = {red.rel_error:.3g} ({red.method}); reduced loop stable"
        )
    else:
        details.append(f"  reduction     none needed: the full controller has {red.order_full} <= {h.order} states")
    L = antiwindup_gain(Kd.A, Kd.B, Kd.C, Kd.D)
    aw = np.linalg.eigvals(Kd.A - L @ Kd.C).astype(complex)
    shown = ", ".join(f"{abs(s):.3g}" for s in sorted(np.log(aw) / cfg.dt_s, key=abs))
    aw_text = (
        f"conditioned observer form, L from the dual Riccati equation (Q = BB', R = D^2): "
        f"eig(A - L C) at |s| = {shown} rad/s"
    )
    return KindDesign(Kd=Kd, L=L, aw_text=aw_text, details=details, deviation=dev, gamma=res.gamma_opt)


def _check_weights(cfg: ExperimentTerms, material_name: str) -> None:
    """At load (``ieap-rt check``): the weights themselves; the synthesis runs at design and run."""
    hinf_weights(cfg, material_name)


KIND = ControllerKind(name="hinf", title="H-infinity mixed sensitivity", design=design_hinf, schema=HinfConfig,
                      check=_check_weights)
