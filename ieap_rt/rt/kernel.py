"""State-space updates as straight-line scalar Python, generated at setup.

At 10 kHz a numpy ``A @ x`` costs ~2.7 us per 5-state update on this machine, straight-line scalar
code ~0.8 us (docs/domain.md §6). This module turns a discrete state-space system into source
lines that keep the states in local variables and the coefficients as literal constants (exact:
``repr`` of a float round-trips), skipping exact zeros. A real modal (block-diagonal) similarity
transform first makes most coefficients zero when it is well conditioned.

The generated code is compiled once, before the loop starts; the loop then does no numpy, no
attribute look-ups and no allocation beyond CPython's float free list.
"""

from __future__ import annotations

import hashlib
import linecache
import math
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..design import cache
from ..errors import DesignError

__all__ = ["check_finite", "Fragments", "sparse_realization", "ss_fragments", "update_lines", "compile_source",
           "linear_expr"]


@dataclass
class Fragments:
    """Source lines of one state-space system (no indentation; the caller indents)."""

    states: list[str]
    init: list[str] = field(default_factory=list)
    output: list[str] = field(default_factory=list)
    update: list[str] = field(default_factory=list)


def sparse_realization(
    A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, condmax: float = 1e4, *, prune: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A similar realization with a block-diagonal (real modal) A where that is well conditioned.

    Returns (A, B, C, D, T) with x_original = T x_new. Falls back to the identity when the modal
    transform's condition number exceeds ``condmax`` (near-repeated eigenvalues), so that rounding
    stays at the level of a few ulps times ``condmax``. Where bdschur's own block-diagonal A is zero
    (outside its blocks, and inside them below the quasi-triangle) A is set to zero: the recomputed
    T^-1 A T holds rounding residue there, which would be code multiplying by 1e-15. (No threshold on
    the size of an entry: a small one may carry a state of large units.)

    ``prune``: also drop the blocks whose part of the output is rounding residue. A stable block
    with eigenvectors V (A_b = V diag(lambda) V^-1) contributes from input j at most
    sum_i |C_b v_i| |(V^-1 B_b)_ij| / (1 - |lambda_i|), a bound on the l1 norm of its impulse
    response that holds for any diagonalizable block, normal or not; a block with |lambda| >= 1,
    or one whose V is ill-conditioned (cond > 1e8: defective or clustered), is always kept. A
    block below ``PRUNE_REL`` of the largest finite bound (and of |D_j|) for every input j that has
    any path is left out; inputs without any are not counted. T then has only the kept columns
    (for callers that need no inverse: the estimator; a controller's anti-windup maps through T).
    """
    A = np.atleast_2d(np.asarray(A, float))
    n = A.shape[0]
    eye = np.eye(n)
    if n <= 1:
        return A, np.asarray(B, float), np.asarray(C, float), np.asarray(D, float), eye
    try:  # kept in the design cache: a warm run imports neither scipy.linalg nor slycot for it (~0.2 s)
        Am, T, blocks = cache.arrays("bdschur", (A, condmax), lambda: bdschur(A, condmax))
    except Exception:  # slycot missing or the reduction failed: keep the dense form
        return A, np.asarray(B, float), np.asarray(C, float), np.asarray(D, float), eye
    T = np.asarray(T, float)
    if not np.all(np.isfinite(T)) or np.linalg.cond(T) > condmax:
        return A, np.asarray(B, float), np.asarray(C, float), np.asarray(D, float), eye
    Ti = np.linalg.inv(T)
    Ab = Ti @ A @ T
    Ab[np.asarray(Am) == 0.0] = 0.0  # bdschur's structure: zero outside the blocks and below them
    edges = np.concatenate([[0], np.cumsum(np.asarray(blocks, int))])
    outside = np.ones((n, n), bool)
    for lo, hi in zip(edges[:-1], edges[1:]):
        outside[lo:hi, lo:hi] = False
    Ab[outside] = 0.0
    Bb, Cb, Db = Ti @ np.asarray(B, float), np.asarray(C, float) @ T, np.asarray(D, float)
    if not prune:
        return Ab, Bb, Cb, Db, T
    Bb2, Cb2 = Bb.reshape(n, -1), Cb.reshape(-1, n)
    Db2 = np.asarray(Db, float).reshape(Cb2.shape[0], Bb2.shape[1])
    spans = list(zip(edges[:-1], edges[1:]))
    bound = np.array([_block_bound(Ab[lo:hi, lo:hi], Bb2[lo:hi], Cb2[:, lo:hi]) for lo, hi in spans])
    # per input (their units differ by many decades): the largest finite bound, or |D_j|
    finite = np.where(np.isfinite(bound), bound, 0.0)
    scale = np.maximum(finite.max(axis=0), np.abs(Db2).max(axis=0))
    live = scale > 0.0  # an input with no path at all says nothing about any block
    small = (bound < PRUNE_REL * scale) | ~live
    negligible = np.all(small, axis=1) & np.any(live)
    keep = np.array([k for i, (lo, hi) in enumerate(spans) if not negligible[i] for k in range(lo, hi)], int)
    if keep.size == n:
        return Ab, Bb, Cb, Db, T
    return (Ab[np.ix_(keep, keep)], Bb2[keep].reshape((keep.size,) + np.shape(Bb)[1:]),
            Cb2[:, keep].reshape(np.shape(Cb)[:-1] + (keep.size,)), Db, T[:, keep])


_IM_ZERO_TOL = np.finfo(np.float64).eps ** 0.5  # python-control's, for a 2 x 2 block of a real pair
_PMAX_SEARCH_TOL = 1.001


def bdschur(a: np.ndarray, condmax: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``control.bdschur(a, condmax)`` (unsorted): the real Schur form (scipy.linalg.schur), then
    slycot's mb03rd block diagonalization with the largest bound on its transform's condition number
    that stays within ``condmax`` and gives no defective block; the same calls in the same order, so
    the same result, without importing python-control (~1 s: the loop process builds its code with
    this at every run; ``tests/rt/test_kernel_bdschur.py`` compares it with python-control's)."""
    from scipy.linalg import schur
    from slycot import mb03rd

    aschur, tschur = schur(a)
    n = aschur.shape[0]

    def defective(blksizes: np.ndarray, eigvals: np.ndarray) -> bool:
        if np.any(blksizes > 2):
            return True
        if np.all(blksizes == 1):
            return False
        first = np.cumsum(np.hstack([0, blksizes[:-1]]))[blksizes == 2]
        return bool(np.any(np.abs(eigvals[first].imag) < _IM_ZERO_TOL * np.abs(eigvals[first].real)))

    def run(pmax: float) -> tuple[tuple[Any, ...], float]:
        res = mb03rd(n, aschur, tschur, pmax=pmax)
        return res, float(np.linalg.cond(res[1]))

    lower_p = condmax ** 0.5
    res, cond = run(lower_p)
    if cond <= condmax:
        lower = res
    else:
        lower_p = 1.0
        lower, cond = run(lower_p)
        if cond > condmax:
            raise RuntimeError(f"minimum cond={cond} > condmax={condmax}; try increasing condmax")
    pmax = lower_p
    for _ in range(50):  # an upper bound on pmax
        res, cond = run(pmax)
        if cond >= condmax:
            upper_p = pmax
            break
        lower_p, lower = pmax, res
        if not defective(res[2], res[3]):
            return res[0], res[1], res[2]
        pmax *= 2
    else:
        return lower[0], lower[1], lower[2]
    for _ in range(50):  # bisection
        pmax = (lower_p * upper_p) ** 0.5
        res, cond = run(pmax)
        if cond < condmax:
            if not defective(res[2], res[3]):
                return res[0], res[1], res[2]
            lower_p, lower = pmax, res
        else:
            upper_p = pmax
        if upper_p / lower_p < _PMAX_SEARCH_TOL:
            return lower[0], lower[1], lower[2]
    raise ValueError(f"bdschur: bisection failed to converge (pmax in [{lower_p}, {upper_p}])")


def _block_bound(Ab: np.ndarray, Bb: np.ndarray, Cb: np.ndarray) -> np.ndarray:
    """Per input, a bound on the l1 norm of a modal block's impulse response (inf: never prune)."""
    lam, V = np.linalg.eig(Ab)
    if float(np.max(np.abs(lam))) >= 1.0 or not np.all(np.isfinite(V)) or np.linalg.cond(V) > 1e8:
        return np.full(Bb.shape[1], math.inf)
    W = np.linalg.solve(V, Bb.astype(complex))  # V^-1 B
    cv = np.linalg.norm(Cb @ V, axis=0)  # |C v_i| over the outputs
    return np.array([float(np.sum(cv * np.abs(W[:, j]) / (1.0 - np.abs(lam)))) for j in range(Bb.shape[1])])


#: ``sparse_realization(prune=True)``: a block whose output bound is below this fraction of the
#: largest (or of |D|) is rounding residue
PRUNE_REL = 1e-12


def check_finite(what: str, **matrices) -> None:
    """Refuse a non-finite coefficient before it becomes generated code: DesignError naming the entry."""
    for name, M in matrices.items():
        M = np.atleast_1d(np.asarray(M, float))
        bad = np.argwhere(~np.isfinite(M))
        if bad.size:
            idx = ",".join(str(int(i)) for i in bad[0])
            raise DesignError(f"loop generation: {what}: {name}[{idx}] is {float(M[tuple(bad[0])])!r}, "
                              "not a finite number")


def _lit(v: float) -> str:
    return repr(float(v))


def linear_expr(terms: list[tuple[float, str]]) -> str:
    """``c1*v1 + c2*v2 ...`` skipping zero coefficients; ``0.0`` if nothing is left."""
    parts = []
    for c, name in terms:
        c = float(c)
        if c == 0.0:
            continue
        if c == 1.0:
            parts.append(name)
        elif c == -1.0:
            parts.append(f"-{name}")
        else:
            parts.append(f"{_lit(c)}*{name}")
    if not parts:
        return "0.0"
    text = parts[0]
    for p in parts[1:]:
        text += f" - {p[1:]}" if p.startswith("-") else f" + {p}"
    return text


def ss_fragments(
    prefix: str,
    A: np.ndarray,
    B: np.ndarray,
    C: np.ndarray,
    D: np.ndarray,
    inputs: list[str],
    outputs: list[str],
    x0: np.ndarray | None = None,
    what: str = "system",
) -> Fragments:
    """Source lines for y = C x + D u (``output``) and x <- A x + B u (``update``).

    Parameters
    ----------
    prefix
        Prefix of the state variables' names (``{prefix}0``, ``{prefix}1``...).
    A, B, C, D
        The discrete system (n x n, n x m, p x n, p x m).
    inputs, outputs
        Names (or expressions, for inputs) of u's and y's components.
    x0
        Initial state (default 0).
    what
        The system's name in the error raised for a non-finite coefficient.
    """
    A = np.atleast_2d(np.asarray(A, float))
    n = A.shape[0] if A.size else 0
    B = np.asarray(B, float).reshape(n, len(inputs)) if n else np.zeros((0, len(inputs)))
    C = np.asarray(C, float).reshape(len(outputs), n)
    D = np.asarray(D, float).reshape(len(outputs), len(inputs))
    check_finite(what, A=A, B=B, C=C, D=D, x0=np.zeros(n) if x0 is None else x0)
    x = [f"{prefix}{i}" for i in range(n)]
    init = [f"{x[i]} = {_lit(0.0 if x0 is None else x0[i])}" for i in range(n)]
    out = []
    for j, y in enumerate(outputs):
        terms = [(C[j, i], x[i]) for i in range(n)] + [(D[j, i], f"({u})") for i, u in enumerate(inputs)]
        out.append(f"{y} = {linear_expr(terms)}")
    upd = update_lines(x, [f"{prefix}n{i}" for i in range(n)], A, B, [f"({u})" for u in inputs])
    return Fragments(states=x, init=init, output=out, update=upd)


def update_lines(states: list[str], temps: list[str], A: np.ndarray, B: np.ndarray, inputs: list[str]) -> list[str]:
    """Source lines of x <- A x + B u: in order, a state whose old value a later line still reads
    goes through its temporary and is assigned at the end, any other in place (a modal A: every 1x1
    block and one of each 2x2 pair); no tuple packing, so nothing is allocated. An input expression
    that names one of the states reads them all old: then every state goes through its temporary."""
    n = len(states)
    names = set(states)
    reads_states = any(names & set(re.findall(r"[A-Za-z_][A-Za-z_0-9]*", u)) for u in inputs)
    upd, late = [], []
    for i in range(n):
        terms = [(A[i, j], states[j]) for j in range(n)] + [(B[i, j], u) for j, u in enumerate(inputs)]
        if reads_states or np.any(A[i + 1:, i] != 0.0):
            upd.append(f"{temps[i]} = {linear_expr(terms)}")
            late.append(f"{states[i]} = {temps[i]}")
        else:
            upd.append(f"{states[i]} = {linear_expr(terms)}")
    return upd + late


def compile_source(source: str, name: str, namespace: dict, filename: str) -> Any:
    """Compile generated source and return the object it defines under ``name`` (setup).

    The source is registered with :mod:`linecache` under ``filename`` plus a digest of the source
    (``<ieap_rt loop 1a2b3c4d5e>``), so a traceback from the generated code shows its lines.
    """
    filename = f"{filename[:-1]} {hashlib.sha1(source.encode()).hexdigest()[:10]}>" if filename.endswith(">") else filename
    linecache.cache[filename] = (len(source), None, source.splitlines(True), filename)  # mtime None: kept
    code = compile(source, filename, "exec")
    exec(code, namespace)  # source generated by ieap-rt from numeric matrices only
    return namespace[name]
