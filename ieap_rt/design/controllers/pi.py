"""PI controllers: realization and the automatic tuning for the shortest settling time.

    K(s) = kp + ki / s        (error [m] -> voltage [V]);  state: the integral term [V]

Tuning (paper: manually, for the shortest 5 % settling time of a 1 mm step): a numerical search
over (kp, ki) for the shortest t_s of the 1 mm step on the model **with |u| <= u_max in the loop**
and the back-calculation anti-windup the rig uses (Tt = Ti = kp/ki unless configured). Every
candidate is simulated: the saturated loop is evaluated for a whole grid of gains at once (numpy,
vectorized over candidates) at a coarse search step (1 ms, the plant ZOH-discretized there, the PI
by Tustin), first on a log grid spanning 3 decades around kp ~ 1/G(0), then on two successively
finer grids around each of the best local minima of that grid (the settling time is multimodal); the best few are simulated again at the loop rate and the
best of those wins. A settling time that is not reached within the horizon counts as infinite.

Margin floor (on by default: ``gm_min_db`` 6 dB, ``pm_min_deg`` 45 deg, the usual textbook minimums
for a loop that must survive a plant it was not identified on): a candidate whose discrete loop at
the loop rate (ZOH model, Tustin PI, the grid of :func:`~ieap_rt.design.simulate.loop_figures`)
has a smaller gain or phase margin counts as not settling, so the tuner returns the fastest gains
*that keep both margins*. Without it the fastest PI sits where the lightly damped resonance almost
touches -1: pi_cpc1 had a 1.7 dB gain margin and went unstable for a 7 % lower resonance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from typing import TYPE_CHECKING

from ...config import FieldError, param
from ...errors import DesignError
from ...metrics import settling_times
from ..antiwindup import pi_backcalculation_gain
from ..discretize import compare_discretization, dfreqresp, discretize
from . import ControllerKind, ExperimentTerms, KindDesign, check_loop
from ..interconnect import interconnect, step
from ..simulate import loop_figures, margins_batch

if TYPE_CHECKING:
    import control as ct

    from ...materials import Material

__all__ = ["PIConfig", "pi_ss", "PITuning", "tune_pi", "settling_batch", "search_ranges", "pi_margins_batch", "design_pi", "KIND"]


@dataclass(frozen=True, kw_only=True)
class PIConfig:
    """PI gains on the tracking error in metres; both null: tuned automatically."""

    kp_v_per_m: float | None = param(None, doc="proportional gain")
    ki_v_per_m_s: float | None = param(None, doc="integral gain")
    tt_s: float | None = param(
        None, gt=0, unit="s", doc="anti-windup tracking time constant (back-calculation); null: Ti = kp/ki"
    )
    gm_min_db: float = param(
        6.0, ge=0, le=40, unit="dB", doc="auto-tuning keeps at least this gain margin on the model (0: no floor)"
    )
    pm_min_deg: float = param(
        45.0, ge=0, lt=90, unit="deg", doc="auto-tuning keeps at least this phase margin on the model (0: no floor)"
    )

    def validate(self) -> None:
        if (self.kp_v_per_m is None) != (self.ki_v_per_m_s is None):
            raise FieldError("ki_v_per_m_s", "give both kp_v_per_m and ki_v_per_m_s, or neither (auto-tune)")

_MARGIN_SLACK = (0.05, 0.2)  # dB, deg: the coarser search grid's margins against loop_figures' 4000 points


def pi_ss(kp_v_per_m: float, ki_v_per_m_s: float) -> ct.StateSpace:
    """The continuous PI as state space: A = 0, B = ki, C = 1, D = kp."""
    import control as ct

    return ct.ss([[0.0]], [[ki_v_per_m_s]], [[1.0]], [[kp_v_per_m]])


@dataclass(frozen=True)
class PITuning:
    """Result of :func:`tune_pi`."""

    kp_v_per_m: float
    ki_v_per_m_s: float
    ts_search_s: float  # settling time of the winner, verified at the loop rate
    evaluations: int
    dt_search_s: float
    gm_min_db: float = 0.0  # the margin floor the search kept (0: off)
    pm_min_deg: float = 0.0
    rejected: int = 0  # candidates refused by the margin floor


def search_ranges(G: ct.StateSpace) -> tuple[tuple[float, float], tuple[float, float]]:
    """(kp range, ki range) of the first grid, scaled by k0 = 1/|G(0)| [V/m]."""
    import control as ct

    k0 = 1.0 / abs(float(np.real(ct.dcgain(G))))
    return (0.03 * k0, 30.0 * k0), (0.03 * k0, 300.0 * k0)


def settling_batch(
    G: ct.StateSpace,
    kp: np.ndarray,
    ki: np.ndarray,
    u_max_v: float,
    dt_s: float,
    horizon_s: float,
    height_m: float = 1e-3,
    tt_s: float | None = None,
    band: float = 0.05,
) -> np.ndarray:
    """5 % settling times [s] of the limited 1 mm step for arrays of gains (inf: not settled).

    The loop is the rig's: e = r - y; u = x + (kp + ki dt/2) e; u_sat = clip(u);
    x+ = x + ki dt e + (dt/Tt)(u_sat - u); plant ZOH at ``dt_s``. Crossing times are interpolated.
    """
    import control as ct

    P = discretize(ct.ss(G), dt_s, "zoh")
    kp = np.asarray(kp, float).ravel()
    ki = np.asarray(ki, float).ravel()
    tt = kp / ki if tt_s is None else np.full_like(kp, tt_s)
    one = np.ones((kp.size, 1, 1))
    ctrl = (one, (ki * dt_s)[:, None, None], one, (kp + ki * dt_s / 2)[:, None, None])
    loop = interconnect(P, ctrl, L=(dt_s / np.maximum(tt, dt_s))[:, None, None])
    n = int(round(horizon_s / dt_s)) + 1
    res = step(loop, height_m, n, u_max_v=u_max_v, outputs=("y",))
    y = res["y"]
    ts = settling_times(res.t_s, y, height_m, band)
    return np.where(np.isfinite(ts) & np.isfinite(y[-1]), ts, np.inf)


def pi_margins_batch(
    G: ct.StateSpace, kp: np.ndarray, ki: np.ndarray, dt_s: float, n: int = 1000
) -> tuple[np.ndarray, np.ndarray]:
    """(GM [dB], PM [deg]) of the discrete loops (ZOH model, Tustin PI at ``dt_s``) for arrays of gains.

    The band and the crossing interpolation of :func:`~ieap_rt.design.simulate.loop_figures`, on
    ``n`` points (it uses 4000; the tuner checks its winner there).
    """
    import control as ct

    P = discretize(ct.ss(G), dt_s, "zoh")
    f = np.logspace(-3, math.log10(0.49 / dt_s), n)
    w = 2 * np.pi * f
    z = np.exp(1j * w * dt_s)
    g = dfreqresp(P, w)
    integ = (dt_s / 2) * (z + 1) / (z - 1)
    kp = np.asarray(kp, float).ravel()
    ki = np.asarray(ki, float).ravel()
    gm, _, pm, _ = margins_batch(g[None, :] * (kp[:, None] + ki[:, None] * integ[None, :]), f)
    return gm, pm


def tune_pi(
    G: ct.StateSpace,
    u_max_v: float,
    *,
    height_m: float = 1e-3,
    dt_loop_s: float = 1e-4,
    dt_search_s: float = 1e-3,
    horizon_s: float = 2.0,
    tt_s: float | None = None,
    n_coarse: int = 20,
    n_fine: int = 9,
    n_starts: int = 3,
    band_search: float = 0.045,
    n_verify: int = 10,
    gm_min_db: float = 6.0,
    pm_min_deg: float = 45.0,
) -> PITuning:
    """Shortest-settling-time PI gains for the limited 1 mm step (see the module docstring).

    The grids are scored at ``dt_search_s`` against a slightly tighter band (``band_search``): the
    optimum of a settling time sits on the edge where an overshoot just fits in the band, and the
    coarse step would otherwise pick gains that leave the 5 % band at the loop rate. The
    ``n_verify`` best distinct candidates are then simulated at ``dt_loop_s`` with the 5 % band
    and the best of those is returned. With ``gm_min_db`` or ``pm_min_deg`` > 0 every candidate
    must also keep these margins (see the module docstring); the winner is checked once more with
    :func:`~ieap_rt.design.simulate.loop_figures` on the discretized controller.

    Raises
    ------
    DesignError
        No candidate settles within the horizon (while keeping the margin floor).
    """
    floor = gm_min_db > 0 or pm_min_deg > 0
    rejected = 0
    (kp_lo, kp_hi), (ki_lo, ki_hi) = search_ranges(G)
    kp_ax = np.geomspace(kp_lo, kp_hi, n_coarse)
    ki_ax = np.geomspace(ki_lo, ki_hi, n_coarse)
    pool_ts: list[np.ndarray] = []
    pool_kp: list[np.ndarray] = []
    pool_ki: list[np.ndarray] = []
    def run(KP: np.ndarray, KI: np.ndarray) -> np.ndarray:
        nonlocal rejected
        ts = settling_batch(G, KP, KI, u_max_v, dt_search_s, horizon_s, height_m, tt_s, band=band_search)
        if floor:
            # margins only where the step settles (the others are out already)
            live = np.flatnonzero(np.isfinite(ts))
            gm, pm = pi_margins_batch(G, np.ravel(KP)[live], np.ravel(KI)[live], dt_loop_s)
            bad = live[(gm < gm_min_db + _MARGIN_SLACK[0]) | (pm < pm_min_deg + _MARGIN_SLACK[1])]
            rejected += int(bad.size)
            ts[bad] = np.inf
        pool_ts.append(ts)
        pool_kp.append(np.ravel(KP))
        pool_ki.append(np.ravel(KI))
        return ts

    KP, KI = np.meshgrid(kp_ax, ki_ax, indexing="ij")
    ts0 = run(KP, KI).reshape(KP.shape)
    # the settling time is multimodal in (kp, ki): refine around the best local minima of the grid
    padded = np.pad(ts0, 1, constant_values=np.inf)
    neigh = np.min([np.roll(np.roll(padded, i, 0), j, 1) for i in (-1, 0, 1) for j in (-1, 0, 1) if i or j], axis=0)
    is_min = (padded <= neigh)[1:-1, 1:-1] & np.isfinite(ts0)
    idx = np.flatnonzero(is_min.ravel())
    starts = idx[np.argsort(ts0.ravel()[idx])][:n_starts]
    centers = [(float(KP.ravel()[k]), float(KI.ravel()[k])) for k in starts]
    rkp, rki = kp_ax[1] / kp_ax[0], ki_ax[1] / ki_ax[0]
    for _level in range(2 if centers else 0):  # no finite start: nothing to refine (error below)
        # +-1.5 cells of the previous grid around each current best point, all starts in one batch
        u = np.geomspace(rkp**-1.5, rkp**1.5, n_fine)
        v = np.geomspace(rki**-1.5, rki**1.5, n_fine)
        U, V = np.meshgrid(u, v, indexing="ij")
        KPf = np.concatenate([c[0] * U.ravel() for c in centers])
        KIf = np.concatenate([c[1] * V.ravel() for c in centers])
        tsf = run(KPf, KIf).reshape(len(centers), -1)
        for i, row in enumerate(tsf):
            j = int(np.argmin(row))
            if np.isfinite(row[j]):
                centers[i] = (float(KPf[i * row.size + j]), float(KIf[i * row.size + j]))
        rkp, rki = u[1] / u[0], v[1] / v[0]
    evals = sum(t.size for t in pool_ts)
    all_ts = np.concatenate(pool_ts)
    order = np.argsort(all_ts, kind="stable")[:n_verify]
    order = order[np.isfinite(all_ts[order])]
    floor_text = f" keeping GM >= {gm_min_db:g} dB and PM >= {pm_min_deg:g} deg" if floor else ""
    if order.size == 0:
        raise DesignError(
            f"PI auto-tuning: no gains settle a {height_m * 1e3:g} mm step within {horizon_s:g} s at |u| <= {u_max_v:g} V"
            + floor_text
        )
    kp_c, ki_c = np.concatenate(pool_kp)[order], np.concatenate(pool_ki)[order]
    T = min(horizon_s, 1.5 * float(np.max(all_ts[order])) + 0.05)
    ts_v = settling_batch(G, kp_c, ki_c, u_max_v, dt_loop_s, T, height_m, tt_s)
    evals += ts_v.size
    for j in np.argsort(ts_v, kind="stable"):
        if not floor or _keeps_floor(G, float(kp_c[j]), float(ki_c[j]), dt_loop_s, gm_min_db, pm_min_deg):
            break
    else:
        raise DesignError(f"PI auto-tuning: no verified candidate{floor_text} (loop_figures at the loop rate)")
    j = int(j)
    return PITuning(float(kp_c[j]), float(ki_c[j]), float(ts_v[j]), evals, dt_search_s,
                    gm_min_db if floor else 0.0, pm_min_deg if floor else 0.0, rejected)


def _keeps_floor(G: ct.StateSpace, kp: float, ki: float, dt_s: float, gm_min_db: float, pm_min_deg: float) -> bool:
    """The design's own margins (loop_figures on the Tustin-discretized PI) meet the floor."""
    import control as ct

    figs = loop_figures(discretize(ct.ss(G), dt_s, "zoh"), discretize(pi_ss(kp, ki), dt_s, "tustin"))
    return figs.gm_db >= gm_min_db and figs.pm_deg >= pm_min_deg


def design_pi(cfg: ExperimentTerms, m: "Material", G: ct.StateSpace) -> KindDesign:
    """The PI kind: gains from the config or the tuner (with its margin floor), Tustin, back-calculation."""
    p: PIConfig = cfg.controller.section
    if p.kp_v_per_m is None:
        tun: PITuning = tune_pi(G, cfg.u_max_v, height_m=1e-3, dt_loop_s=cfg.dt_s, tt_s=p.tt_s,
                                gm_min_db=p.gm_min_db, pm_min_deg=p.pm_min_deg)
        kp, ki = tun.kp_v_per_m, tun.ki_v_per_m_s
        floor = (
            f"keeping GM >= {tun.gm_min_db:g} dB and PM >= {tun.pm_min_deg:g} deg ({tun.rejected} candidates refused)"
            if tun.gm_min_db > 0 or tun.pm_min_deg > 0 else "no margin floor (gm_min_db = pm_min_deg = 0)"
        )
        how = (
            f"auto-tuned: shortest 5 % settling of the 1 mm step with |u| <= {cfg.u_max_v:g} V "
            f"and anti-windup, {floor}; {tun.evaluations} simulations, grids at {tun.dt_search_s * 1e3:g} ms, "
            f"best ones verified at the loop rate"
        )
    else:
        kp = p.kp_v_per_m
        ki = p.ki_v_per_m_s if p.ki_v_per_m_s is not None else 0.0  # the config gives both or neither
        how = "from the config"
    if not (kp > 0 and ki > 0):
        raise DesignError(f"PI gains must be positive (kp {kp:g} V/m, ki {ki:g} V/(m s))")
    K = pi_ss(kp, ki)
    Kd = discretize(K, cfg.dt_s, cfg.controller.discretization)
    check_loop(G, Kd, cfg.dt_s, "the PI controller")
    dev = compare_discretization(K, Kd)
    details = [
        f"  gains         kp = {kp:.5g} V/m ({kp * 1e-3:.4g} V/mm), ki = {ki:.5g} V/(m s), Ti = {kp / ki:.4g} s",
        f"  tuning        {how}",
    ]
    tt = p.tt_s if p.tt_s is not None else kp / ki
    L = pi_backcalculation_gain(cfg.dt_s, tt)
    aw_text = f"back-calculation, L = dt/Tt with Tt = {tt:.4g} s ({'config' if p.tt_s else 'Ti'})"
    return KindDesign(Kd=Kd, L=L, aw_text=aw_text, details=details, deviation=dev)


KIND = ControllerKind(name="pi", title="PI", design=design_pi, schema=PIConfig)
