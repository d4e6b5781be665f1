"""The loop's interconnection, written once: plant, controller, estimator, prefilter, feedforward.

The loop as :mod:`ieap_rt.rt` runs it, one sample of computation per period, on the joint state
z = [xg; xk; xe; xf] (plant, controller, estimator, prefilter; the blocks that are present)::

    r_f   = Cf xf + Df r                      reference prefilter (none: r_f = r)
    y     = Cg[0] xg,   s = Cg[1] xg          plant rows: tip position [m], sensor signal (full model)
    est   = Ce xe + De_s s                    estimator on the sensor (and u_applied: no feedthrough)
    fb    = y (feedback "laser") | est (feedback "ieap")
    e     = r_f - fb
    u     = Ck xk + Dk e + u_ff               command before the limit; u_ff: feedforward [V]
    u_sat = clip(u, -u_max, u_max),   d = u_sat - u
    xk+   = Ak xk + Bk e + L d                anti-windup (ieap_rt.design.antiwindup; L = 0: none)
    xg+   = Ag xg + Bg u_sat                  ZOH plant, strictly proper
    xe+   = Ae xe + Be_s s + Be_u u_sat       (u_applied: the limited command)
    xf+   = Af xf + Bf r

With the inputs w = [r, u_ff] (:data:`INPUTS`) and the saturation defect d this is the linear system
z+ = A z + B w + Bd d, o = C z + D w with the outputs :data:`OUTPUTS` (those that exist), exact where
the limit is not reached (d = 0). The feedforward enters where the loop adds it, before the limiter:
the anti-windup sees the limited total command, so a feedforward that saturates the actuator does
not wind the controller up.

API
---
:func:`interconnect` (plant, ctrl, L=, est=, est_inputs=, feedback=, pre=) -> :class:`Loop`
    Any block may carry a leading batch axis (N plants, or N controllers); the others broadcast. The
    same algebra serves continuous systems (x' in place of x+: :func:`closed_loop_poles`).
    ``Loop.radius()`` (N,) spectral radii, ``.poles()``, ``.ss(i, inputs, outputs)`` the linear
    (A, B, C, D) of loop i for dlsim, ``.take(mask)`` a subset of the loops.
:func:`simulate` (loop, r, u_ff=None, u_max_v=inf, outputs=) -> :class:`Response`
    The limited loop over arbitrary sequences r[k], u_ff[k] (shared or per loop), batched, exact:
    closed form over blocks where the limit is not reached, sample by sample where it is.
    ``Response[name]`` is (n, N) (or (n,) for an unbatched loop), ``"u_sat"`` the applied command,
    ``.u_peak_v`` the peak |u_sat|. With feedforward, r is what the error is formed from (the loop
    feeds back r_s - y with the shaped reference r_s) and u_ff the table's voltage.
:func:`step` (loop, height, n, u_max_v=) the same for a constant r (the paper's step).
:func:`reduced_plant`, :func:`full_plant`, :func:`perturbed_plants`
    The discrete plants (ZOH through :mod:`.discretize`): the reduced actuation model (design), the
    sensor + actuation model (rows [position, sensor current]; optionally the back-relaxation input
    filter an observer models), and the reduced model over an uncertainty set, batched.
:func:`closed_loop_poles` the poles of the plain negative feedback loop of G and K (continuous or
    discrete).

Settling times come from :func:`ieap_rt.metrics.settling_times` (the one definition).

Example: the worst RMS tracking error of a 1 Hz sine over an uncertainty set, with feedforward::

    G = perturbed_plants(material, uset.plants(), dt_s)
    loop = interconnect(G, ctrl, L=L)
    res = simulate(loop, r_s, u_ff, u_max_v=3.5, outputs=("y",))
    worst = np.max(np.sqrt(np.mean((res["y"][k0:] - r[k0:, None]) ** 2, axis=0)))
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import DesignError
from .discretize import DiscreteSS, discretize, zoh_batch

if TYPE_CHECKING:
    import control as ct

    from ..materials import Material
    from ..models import Perturbation

__all__ = ["INPUTS", "OUTPUTS", "Plants", "Loop", "Response", "interconnect", "simulate", "step",
           "closed_loop_poles", "reduced_plant", "full_plant", "perturbed_plants", "relaxation_filter"]

INPUTS = ("r", "u_ff")
#: every output the loop can give, in this order (``sensor`` needs a plant row 1, ``est`` an estimator)
OUTPUTS = ("y", "u", "fb", "e", "r_f", "sensor", "est")


@dataclass(frozen=True)
class Plants:
    """Discrete plants of one structure: A (N, n, n), B (N, n, 1), C (N, p, n), no feedthrough.

    Rows of C: 0 the tip position [m], 1 (if present) the sensor signal the estimator reads.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    dt_s: float

    @property
    def n_plants(self) -> int:
        return int(self.A.shape[0])


@dataclass(frozen=True)
class Loop:
    """The interconnection z+ = A z + B w + Bd d, o = C z + D w (see the module doc), batched.

    ``A`` (N, n, n), ``B`` (N, n, 2) on :data:`INPUTS`, ``Bd`` (N, n) where d = u_sat - u enters,
    ``C`` (N, p, n) and ``D`` (N, p, 2) on ``outputs``; ``states`` names the blocks of z
    (``plant``, ``ctrl``, ``est``, ``pre``). ``batched`` False: built from unbatched blocks (N = 1).
    """

    A: np.ndarray
    B: np.ndarray
    Bd: np.ndarray
    C: np.ndarray
    D: np.ndarray
    outputs: tuple[str, ...]
    states: dict[str, slice]
    dt_s: float | None
    batched: bool

    @property
    def n(self) -> int:
        """Number of loops (N)."""
        return int(self.A.shape[0])

    def index(self, name: str) -> int:
        """Row of output ``name`` in C, D."""
        try:
            return self.outputs.index(name)
        except ValueError:
            raise DesignError(f"the loop has no output {name!r} (it has {', '.join(self.outputs)})") from None

    def radius(self) -> np.ndarray:
        """Spectral radius of each loop's A (N,); < 1: the discrete linear loop is stable."""
        if self.A.shape[1] == 0:
            return np.zeros(self.n)
        return np.max(np.abs(np.linalg.eigvals(self.A)), axis=1)

    def take(self, which: np.ndarray) -> "Loop":
        """The loops selected by a boolean mask or indices (N'), still batched."""
        return Loop(self.A[which], self.B[which], self.Bd[which], self.C[which], self.D[which], self.outputs,
                    self.states, self.dt_s, True)

    def poles(self) -> np.ndarray:
        """Eigenvalues of each loop's A (N, n)."""
        return np.linalg.eigvals(self.A)

    def ss(self, i: int = 0, inputs: tuple[str, ...] = INPUTS, outputs: tuple[str, ...] | None = None
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, C, D) of loop ``i``, linear (no limit), on the chosen inputs and outputs."""
        cols = [INPUTS.index(k) for k in inputs]
        rows = [self.index(k) for k in (outputs or self.outputs)]
        return self.A[i], self.B[i][:, cols], self.C[i][rows], self.D[i][rows][:, cols]


def _mats(sys: Any, what: str) -> tuple[list[np.ndarray], bool]:
    """(A, B, C, D) of a block as float arrays with a leading batch axis (size 1 when unbatched),
    and whether the block came batched. 1-D B is a column, 1-D C a row; D None: zero."""
    raw = list(sys) if isinstance(sys, (tuple, list)) else [sys.A, sys.B, sys.C, getattr(sys, "D", None)]
    raw += [None] * (4 - len(raw))
    A, B, C, D = (None if x is None else np.asarray(x, float) for x in raw[:4])
    if A is None or B is None or C is None:
        raise DesignError(f"interconnect: the {what} needs A, B and C")
    batched = any(x is not None and x.ndim == 3 for x in (A, B, C, D))

    def lead(a: np.ndarray) -> np.ndarray:
        if a.ndim > 3:
            raise DesignError(f"interconnect: the {what}'s matrices have more than one batch axis")
        return a if a.ndim == 3 else a[None]

    if D is not None:
        D = lead(D.reshape(1, 1) if D.ndim < 2 else D)
    if A.size == 0:  # a static block: y = D u
        p, mi = (1, 1) if D is None else D.shape[-2:]
        A, B, C = np.zeros((1, 0, 0)), np.zeros((1, 0, mi)), np.zeros((1, p, 0))
    else:
        A = lead(A)
        B = lead(B.reshape(-1, 1) if B.ndim == 1 else B)
        C = lead(C.reshape(1, -1) if C.ndim == 1 else C)
    if D is None:
        D = np.zeros((1, C.shape[-2], B.shape[-1]))
    return [A, B, C, D], batched


def _batch(*arrays: np.ndarray) -> int:
    sizes = {a.shape[0] for a in arrays} - {1}
    if len(sizes) > 1:
        raise DesignError(f"interconnect: blocks batched over different numbers of loops ({sorted(sizes)})")
    return sizes.pop() if sizes else 1


def interconnect(
    plant: Any,
    ctrl: Any,
    *,
    L: np.ndarray | None = None,
    est: Any = None,
    est_inputs: tuple[str, ...] = ("sensor",),
    feedback: str = "laser",
    pre: Any = None,
    dt_s: float | None = None,
) -> Loop:
    """The loop of the module doc from its blocks.

    Parameters
    ----------
    plant
        Input u_sat [V]; outputs row 0 the position y [m], row 1 (if any) the sensor signal.
        A :class:`~.discretize.DiscreteSS`, :class:`Plants`, an object with ``A, B, C[, D]`` or a tuple
        of them; the arrays may carry a leading batch axis. D must be zero (strictly proper).
    ctrl
        The feedback controller (A, B, C, D) on e = r_f - fb [m] -> u_fb [V] (may be batched).
    L
        Anti-windup gain (nk x 1, or batched (N, nk, 1)); None: no anti-windup term.
    est
        The estimator (A, B, C, D) with inputs ``est_inputs`` (``"sensor"``, optionally
        ``"u_applied"``, in the order of its B columns), output the position estimate [m]; its
        ``u_applied`` column must have no feedthrough (the loop computes u from the estimate).
    feedback
        ``"laser"``: the controller acts on y; ``"ieap"``: on the estimate (needs ``est``).
    pre
        Reference prefilter r -> r_f (A, B, C, D); None: r_f = r.
    dt_s
        The period, when no block carries one (else the plant's, or the controller's).

    Returns
    -------
    Loop
        With outputs y, u, fb, e, r_f, and sensor (plant row 1), est (with an estimator).
    """
    if feedback not in ("laser", "ieap"):
        raise DesignError(f"interconnect: feedback must be 'laser' or 'ieap', got {feedback!r}")
    if feedback == "ieap" and est is None:
        raise DesignError("interconnect: IEAP feedback needs an estimator")
    (Ag, Bg, Cg, Dg), batched = _mats(plant, "plant")
    if np.any(Dg != 0):
        raise DesignError("the discretized plant has a feedthrough term; expected a strictly proper model")
    (Ak, Bk, Ck, Dk), bk = _mats(ctrl, "controller")
    blocks = [Ag, Bg, Cg, Ak, Bk, Ck, Dk]
    if est is not None:
        (Ae, Be, Ce, De), be = _mats(est, "estimator")
        batched |= be
        if "sensor" not in est_inputs or Be.shape[-1] != len(est_inputs):
            raise DesignError(f"interconnect: estimator inputs {est_inputs} do not match its {Be.shape[-1]} columns")
        if Cg.shape[1] < 2:
            raise DesignError("interconnect: an estimator needs the plant's sensor row (row 1)")
        js = est_inputs.index("sensor")
        Be_s, De_s = Be[..., js:js + 1], De[..., js:js + 1]
        if "u_applied" in est_inputs:
            ju = est_inputs.index("u_applied")
            Be_u = Be[..., ju:ju + 1]
            if np.any(De[..., ju] != 0):
                raise DesignError("interconnect: the estimator's u_applied input has a feedthrough term")
        else:
            Be_u = np.zeros(Be.shape[:-1] + (1,))
        blocks += [Ae, Be, Ce, De]
    else:
        Ae = np.zeros((1, 0, 0))
        Be_s = Be_u = np.zeros((1, 0, 1))
        Ce = np.zeros((1, 1, 0))
        De_s = np.zeros((1, 1, 1))
    if pre is not None:
        (Af, Bf, Cf, Df), bf = _mats(pre, "prefilter")
        batched |= bf
        blocks += [Af, Bf, Cf, Df]
    else:
        Af, Bf, Cf, Df = np.zeros((1, 0, 0)), np.zeros((1, 0, 1)), np.zeros((1, 1, 0)), np.ones((1, 1, 1))
    batched |= bk or (L is not None and np.ndim(L) == 3)
    Lm = np.zeros((1, Ak.shape[1], 1)) if L is None else np.asarray(L, float).reshape((-1, Ak.shape[1], 1))
    N = _batch(*blocks, Lm)
    ng, nk, ne, nf = Ag.shape[1], Ak.shape[1], Ae.shape[1], Af.shape[1]
    n = ng + nk + ne + nf
    g, k, e, f = slice(0, ng), slice(ng, ng + nk), slice(ng + nk, ng + nk + ne), slice(ng + nk + ne, n)
    Cy, Cs = Cg[:, 0:1], Cg[:, 1:2]

    def row(**parts: np.ndarray) -> np.ndarray:
        out = np.zeros((N, 1, n))
        for name, m in parts.items():
            out[:, :, {"g": g, "k": k, "e": e, "f": f}[name]] += m
        return out

    # the signals as rows on z, and their parts on w = [r, u_ff]
    fb = row(g=Cy) if feedback == "laser" else row(g=De_s @ Cs, e=Ce)
    err = row(f=Cf) - fb
    d_err = np.concatenate([np.broadcast_to(Df, (N, 1, 1)), np.zeros((N, 1, 1))], axis=2)
    cu = row(k=Ck) + Dk @ err
    d_u = Dk @ d_err + np.array([0.0, 1.0])[None, None, :]
    A = np.zeros((N, n, n))
    B = np.zeros((N, n, 2))
    A[:, g, g] = Ag
    A[:, g] += Bg @ cu
    B[:, g] = Bg @ d_u
    A[:, k, k] = Ak
    A[:, k] += Bk @ err
    B[:, k] = Bk @ d_err
    if ne:
        A[:, e, g] = Be_s @ Cs
        A[:, e, e] = Ae
        A[:, e] += Be_u @ cu
        B[:, e] = Be_u @ d_u
    if nf:
        A[:, f, f] = Af
        B[:, f, 0:1] = Bf
    Bd = np.zeros((N, n))
    Bd[:, g] = Bg[..., 0]
    Bd[:, k] = Lm[..., 0]
    if ne:
        Bd[:, e] = Be_u[..., 0]
    zero = np.zeros((N, 1, 2))
    rows = [("y", row(g=Cy), zero), ("u", cu, d_u), ("fb", fb, zero), ("e", err, d_err),
            ("r_f", row(f=Cf), d_err)]
    if Cg.shape[1] > 1:
        rows.append(("sensor", row(g=Cs), zero))
    if est is not None:
        rows.append(("est", row(g=De_s @ Cs, e=Ce), zero))
    C = np.concatenate([r[1] for r in rows], axis=1)
    D = np.concatenate([r[2] for r in rows], axis=1)
    if dt_s is None:
        dt_s = next((s.dt_s for s in (plant, ctrl) if getattr(s, "dt_s", None) is not None), None)
    states = {"plant": g, "ctrl": k}
    if ne:
        states["est"] = e
    if nf:
        states["pre"] = f
    return Loop(A, B, Bd, C, D, tuple(r[0] for r in rows), states, dt_s, bool(batched))


def closed_loop_poles(G: Any, K: Any) -> np.ndarray:
    """Poles of the negative feedback loop of G and K, u = -K y (continuous or discrete, one loop)."""
    return interconnect(G, K).poles()[0]


@dataclass(frozen=True)
class Response:
    """A simulated loop: each requested output (n, N), or (n,) for an unbatched loop.

    ``u_sat`` is the applied (limited) command; ``u_peak_v`` the peak |u_sat| (N,), or a float.
    """

    t_s: np.ndarray
    outputs: dict[str, np.ndarray]
    u_peak_v: Any

    def __getitem__(self, name: str) -> np.ndarray:
        return self.outputs[name]


def _inputs(loop: Loop, r: Any, u_ff: Any, n: int | None) -> tuple[np.ndarray, bool]:
    """The input sequences as (N or 1, n, 2) and whether they are shared by every loop."""
    given = [np.asarray(x, float) for x in (r, 0.0 if u_ff is None else u_ff)]
    lengths = {a.shape[0] for a in given if a.ndim}
    if len(lengths) > 1:
        raise DesignError(f"simulate: r and u_ff have different lengths ({sorted(lengths)})")
    if lengths:
        n = lengths.pop()
    elif n is None:
        raise DesignError("simulate: constant inputs need the number of samples n")
    seqs = [np.full(n, float(a)) if a.ndim == 0 else a for a in given]
    for a in seqs:
        if a.ndim > 2 or (a.ndim == 2 and a.shape[1] != loop.n):
            raise DesignError(f"simulate: an input of shape {a.shape}; expected (n,) or (n, {loop.n})")
    shared = all(a.ndim == 1 for a in seqs)
    W = np.empty((1 if shared else loop.n, n, 2))
    for j, a in enumerate(seqs):
        W[:, :, j] = a[None, :] if a.ndim == 1 else a.T
    if not np.all(np.isfinite(W)):
        raise DesignError("simulate: the input sequences are not finite")
    return W, shared


def _blocks(W: np.ndarray, active: list[int], m: int) -> tuple[np.ndarray, np.ndarray]:
    """The active input columns cut into blocks of m samples, (N|1, nb, m q) with the samples of a
    block in order [w_0 (q), w_1 (q), ...], and per block its row in the unique blocks (shared
    inputs: blocks with the same inputs have the same forced part, computed once)."""
    wa = W[..., active]
    q = len(active)
    nb = -(-wa.shape[1] // m)
    pad = np.zeros((wa.shape[0], nb * m, q))
    pad[:, : wa.shape[1]] = wa
    Wb = pad.reshape(wa.shape[0], nb, m * q)
    if wa.shape[0] == 1:
        uniq, inv = np.unique(Wb[0], axis=0, return_inverse=True)
        return uniq[None], np.asarray(inv).ravel()
    return Wb, np.arange(nb)


def simulate(
    loop: Loop,
    r: Any,
    u_ff: Any = None,
    *,
    u_max_v: float = math.inf,
    outputs: tuple[str, ...] = ("y", "u_sat"),
    n: int | None = None,
    block: int = 64,
) -> Response:
    """The loop from rest with the limit |u| <= ``u_max_v`` and its anti-windup, exactly.

    Parameters
    ----------
    loop
        From :func:`interconnect` (discrete).
    r, u_ff
        The reference [m] and the feedforward [V] per sample: (n,) shared by every loop, (n, N) per
        loop, or a constant (then give ``n``). ``u_ff`` None: no feedforward.
    u_max_v
        The voltage limit; ``inf``: the linear loop.
    outputs
        Names of :attr:`Loop.outputs`, and ``"u_sat"`` (the limited command, the one applied).
    block
        Samples per block of the closed form (speed only: a block in which a loop reaches the limit
        runs sample by sample for that loop; 64 measured fastest for the design's steps and the PI
        tuner's grids, against 50-200).

    Notes
    -----
    Block by block: the outputs of a block of m samples are O_j z + sum_i T_{j-i} w_i (O_j = C A^j,
    T the Markov parameters), computed for all blocks at once from the inputs; a loop whose linear
    prediction of a block keeps |u| <= u_max takes it in closed form (z <- A^m z + its forced part);
    a loop that reaches the limit in a block runs that block sample by sample with the limit and
    d = u_sat - u. The same numbers as the plain sample-by-sample recursion to rounding, many
    times faster where saturation is short (a step: early).
    """
    if loop.dt_s is None:
        raise DesignError("simulate: the loop has no sample period (a continuous interconnection)")
    for o in outputs:
        if o != "u_sat":
            loop.index(o)
    W, shared = _inputs(loop, r, u_ff, n)
    n_s = W.shape[1]
    rows = sorted({loop.index(o) for o in outputs if o != "u_sat"} | {loop.index("u")})
    iu = rows.index(loop.index("u"))
    want = {o: rows.index(loop.index(o)) for o in outputs if o != "u_sat"}
    A, B, Bd = loop.A, loop.B, loop.Bd
    C, D = loop.C[:, rows], loop.D[:, rows]
    N, nx, p = A.shape[0], A.shape[1], len(rows)
    active = [j for j in range(2) if np.any(W[..., j] != 0)]
    m = max(1, min(block, n_s))
    rho = float(np.max(loop.radius()))
    if rho > 10.0:  # an unstable loop: keep A^m finite (0 * inf would poison the block's prediction)
        m = max(1, min(m, int(200.0 / math.log10(rho))))
    nb = -(-n_s // m)
    P = np.empty((N, m + 1, nx, nx))  # A^j, j = 0..m
    P[:, 0] = np.eye(nx)
    for j in range(1, m + 1):
        P[:, j] = A @ P[:, j - 1]
    Obs = C[:, None] @ P[:, :m]  # (N, m, p, nx): the block's outputs from its initial state
    Am = P[:, m]
    if active:
        # the forced part of every distinct block: the loop from rest over m samples, all at once
        Wu, inv = _blocks(W, active, m)
        q = len(active)
        Wq = Wu.reshape(Wu.shape[0], -1, m, q).transpose(2, 0, 3, 1)  # (m, N|1, q, nu)
        Ba, Da = B[..., active], D[..., active]
        Zf = np.zeros((N, nx, Wu.shape[1]))
        Yf = np.empty((N, m, p, Wu.shape[1]))
        for i in range(m):
            Yf[:, i] = C @ Zf + Da @ Wq[i]
            Zf = A @ Zf + Ba @ Wq[i]
    Y = {o: np.empty((n_s, N)) for o in outputs}
    upk = np.zeros(N)
    z = np.zeros((N, nx))
    lim = float(u_max_v)
    limited = math.isfinite(lim)
    for b in range(nb):
        k0 = b * m
        j = min(m, n_s - k0)
        pred = np.einsum("njpa,na->njp", Obs[:, :j], z)
        if active:
            pred += Yf[:, :j, :, inv[b]]
        u_lin = pred[:, :, iu]
        sat = np.any(np.abs(u_lin) > lim, axis=1) if limited else np.zeros(N, bool)
        if not sat.any():  # every loop in closed form
            for o, i in want.items():
                Y[o][k0:k0 + j] = pred[:, :, i].T
            if "u_sat" in Y:
                Y["u_sat"][k0:k0 + j] = u_lin.T
            np.maximum(upk, np.max(np.abs(u_lin), axis=1), out=upk)
            if j == m:
                z = np.einsum("nab,nb->na", Am, z)
                if active:
                    z += Zf[:, :, inv[b]]
            continue
        lin = ~sat
        if lin.any():
            for o, i in want.items():
                Y[o][k0:k0 + j, lin] = pred[lin, :, i].T
            if "u_sat" in Y:
                Y["u_sat"][k0:k0 + j, lin] = u_lin[lin].T
            upk[lin] = np.maximum(upk[lin], np.max(np.abs(u_lin[lin]), axis=1))
            if j == m:
                zl = np.einsum("nab,nb->na", Am[lin], z[lin])
                if active:
                    zl += Zf[lin, :, inv[b]]
                z[lin] = zl
        # sample by sample: [o; z+] = [C; A] z + [D; B] w, then the limit and d = u_sat - u into z+
        zs, bw = z[sat], Bd[sat]
        M = np.concatenate([C[sat], A[sat]], axis=1)  # (ns, p + nx, nx)
        E = np.concatenate([D[sat], B[sat]], axis=1)  # (ns, p + nx, 2)
        if shared:
            EW = np.einsum("nkq,iq->ink", E, W[0, k0:k0 + j])
        else:
            EW = np.einsum("nkq,niq->ink", E, W[sat, k0:k0 + j])
        ob = np.empty((j, zs.shape[0], p))
        ub = np.empty((j, zs.shape[0]))
        for i in range(j):
            oz = np.einsum("nka,na->nk", M, zs)
            oz += EW[i]
            u = oz[:, iu]
            us = ub[i]
            np.clip(u, -lim, lim, out=us)
            ob[i] = oz[:, :p]
            zs = oz[:, p:]
            zs += bw * (us - u)[:, None]
        for o, i in want.items():
            Y[o][k0:k0 + j, sat] = ob[:, :, i]
        if "u_sat" in Y:
            Y["u_sat"][k0:k0 + j, sat] = ub
        upk[sat] = np.maximum(upk[sat], np.max(np.abs(ub), axis=0))
        z[sat] = zs
    t = np.arange(n_s) * loop.dt_s
    if not loop.batched:
        return Response(t, {o: v[:, 0] for o, v in Y.items()}, float(upk[0]))
    return Response(t, Y, upk)


def step(loop: Loop, height: float, n: int, *, u_max_v: float = math.inf,
         outputs: tuple[str, ...] = ("y", "u_sat")) -> Response:
    """The response to r = ``height`` from k = 0 (the paper's step), n samples."""
    return simulate(loop, height, None, u_max_v=u_max_v, outputs=outputs, n=n)


def reduced_plant(m: "Material", dt_s: float) -> DiscreteSS:
    """The reduced actuation model G (the design's model), ZOH at ``dt_s``: V -> position [m]."""
    import control as ct

    from ..models import actuation_tf

    return discretize(ct.ss(actuation_tf(m, reduced=True)), dt_s, "zoh")


def relaxation_filter(b: float, tau_s: float) -> "ct.StateSpace":
    """The back-relaxation input filter 1 - b / (tau s + 1): the strip relaxes back by the fraction
    ``b`` of a held voltage with time constant ``tau_s`` (as an observer with that model assumes)."""
    import control as ct

    return ct.ss([[-1.0 / tau_s]], [[1.0 / tau_s]], [[-b]], [[1.0]])


def full_plant(m: "Material", dt_s: float, relaxation: tuple[float, float] | None = None) -> DiscreteSS:
    """The sensor + actuation model (:func:`~ieap_rt.models.sensor_actuation_ss`), ZOH at ``dt_s``:
    V -> [position [m], sensor current [A]]; ``relaxation`` (b, tau_s): behind
    :func:`relaxation_filter` (the filter's state first, as ``control.series`` orders them)."""
    from ..models import sensor_actuation_abcd

    A, B, C, D = sensor_actuation_abcd(m)
    if relaxation is not None:
        b, tau_s = relaxation
        Ar, Br, Cr, Dr = np.array([[-1.0 / tau_s]]), np.array([[1.0 / tau_s]]), np.array([[-b]]), np.array([[1.0]])
        n = A.shape[0]
        A = np.block([[Ar, np.zeros((1, n))], [B @ Cr, A]])
        B, C, D = np.vstack((Br, B @ Dr)), np.hstack((D @ Cr, C)), D @ Dr
    return discretize((A, B, C, D), dt_s, "zoh")


def perturbed_plants(m: "Material", perts: "list[Perturbation]", dt_s: float) -> Plants:
    """The reduced perturbed G of every plant of a set, ZOH at ``dt_s`` (exact, batched).

    States [M, x, v]: the moment through the slow pole, the tip position, its velocity::

        M' = ws' (gain p0 u - M),  x' = v,  v' = b' M - wn'^2 x - 2 xi' wn' v,  y = x

    with b' = (Le / Ixx) freq^2, the realization of :func:`~ieap_rt.models.perturbed_actuation_tf`.
    """
    from ..models import actuation_constants
    from ..uncertainty import as_array

    c = actuation_constants(m)
    F = as_array(perts)
    freq, gain, damp, slow = F[:, 0], F[:, 1], F[:, 2], F[:, 3]
    ws = slow * -c.slow_pole_rad_s
    wn = freq * 2.0 * math.pi * m.natural_frequency_hz
    xi = damp * m.damping_ratio
    b = freq**2 * m.elongation_length_m / m.inertia_kg_m2
    N = len(perts)
    A = np.zeros((N, 3, 3))
    A[:, 0, 0] = -ws
    A[:, 1, 2] = 1.0
    A[:, 2, 0] = b
    A[:, 2, 1] = -wn * wn
    A[:, 2, 2] = -2.0 * xi * wn
    B = np.zeros((N, 3, 1))
    B[:, 0, 0] = ws * gain * c.p0_nm_v
    Ad, Bd = zoh_batch(A, B, dt_s)
    C = np.broadcast_to(np.array([[[0.0, 1.0, 0.0]]]), (N, 1, 3))
    return Plants(Ad, Bd, C, float(dt_s))
