"""The loop's modal realization (``rt.kernel.sparse_realization``): the same system, block-diagonal
exactly, and with ``prune`` without the blocks that only carry rounding residue."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
from scipy.linalg import block_diag

from ieap_rt.rt.kernel import PRUNE_REL, sparse_realization

DT = 1e-4


def _freqresp(A, B, C, D, w):
    z = np.exp(1j * w * DT)
    n = A.shape[0]
    return np.array([C @ np.linalg.solve(zk * np.eye(n) - A, B) + D for zk in z])


def _system(rng):
    """A stable discrete system with a slow pair, fast poles, a z = 0 mode and two inputs whose
    scales differ by 1e15 (as the observer's sensor current [A] and voltage [V] do), mixed by a
    random similarity so that nothing is diagonal to start with."""
    blocks = [np.array([[0.9995, 0.002], [-0.002, 0.9995]]), np.array([[0.7]]), np.array([[0.95]]), np.array([[0.0]])]
    Am = block_diag(*blocks)
    Bm = np.array([[1e6, 1e-15], [2e6, 0.0], [5e5, 3e-15], [0.0, 1e-14], [0.0, 1e-9]])
    Cm = np.array([[1e-5, 2e-5, -1e-5, 3e-5, 1e-3]])
    Dm = np.array([[1e-3, 0.0]])
    S = rng.normal(size=(5, 5)) + 3 * np.eye(5)
    Si = np.linalg.inv(S)
    return S @ Am @ Si, S @ Bm, Cm @ Si, Dm


def test_the_modal_form_is_the_same_system_and_exactly_block_diagonal():
    A, B, C, D = _system(np.random.default_rng(4))
    Ab, Bb, Cb, Db, T = sparse_realization(A, B, C, D)
    w = np.logspace(-2, np.log10(np.pi / DT), 50)
    ref, got = _freqresp(A, B, C, D, w), _freqresp(Ab, Bb, Cb, Db, w)
    for j in range(2):
        assert np.max(np.abs(got[..., j] - ref[..., j])) <= 1e-9 * np.max(np.abs(ref[..., j]))
    nz = np.abs(Ab) > 0
    assert nz.sum() <= 5 + 2  # four blocks (a 2x2 pair and three 1x1): 4 + 1 + 1 + 1 entries at most
    np.testing.assert_allclose(T @ Ab @ np.linalg.inv(T), A, atol=1e-12)


def test_prune_drops_only_a_block_that_carries_nothing_to_the_output():
    """The z = 0 mode (driven by the second input only) is given an output weight of 1e-20: pruned.
    Each input is judged against its own scale, so the second input's small but real paths
    (1e-15..1e-14 through the slow pair: negligible against the first input's, not against
    its own) stay; the pruned system's response equals the full one."""
    rng = np.random.default_rng(5)
    A, B, C, D = _system(rng)
    Ab, Bb, Cb, Db, T = sparse_realization(A, B, C, D)
    k0 = int(np.argmin(np.abs(np.diag(Ab))))  # the z = 0 mode
    Cb = Cb.copy()
    Cb[0, k0] = 1e-20
    A2, B2, C2, D2, T2 = sparse_realization(T @ Ab @ np.linalg.inv(T), T @ Bb, Cb @ np.linalg.inv(T), Db, prune=True)
    assert A2.shape == (4, 4) and T2.shape == (5, 4)
    w = np.logspace(-2, np.log10(np.pi / DT), 50)
    full = _freqresp(Ab, Bb, Cb, Db, w)
    got = _freqresp(A2, B2, C2, D2, w)
    for j in range(2):
        assert np.max(np.abs(got[..., j] - full[..., j])) <= 1e-9 * np.max(np.abs(full[..., j]))
    # nothing negligible: nothing pruned, whatever the input scales
    A3, *_ = sparse_realization(A, B, C, D, prune=True)
    assert A3.shape == (5, 5)
    assert PRUNE_REL <= 1e-12


def test_the_observer_loses_its_decoupled_fast_state_but_not_its_response():
    """The shipped observer (ipmc2, current-estimate form) has a z ~ 0 mode with no weight on the
    estimate (the electrical model's fast pole): pruned; the estimate's response from both inputs
    (python-control's frequency response of the unpruned filter) is unchanged."""
    from ieap_rt import materials
    from ieap_rt.design.estimators.observer import ObserverConfig, observer_estimator

    est = observer_estimator(materials.load("ipmc2"), DT, ObserverConfig())
    A, B, C, D = est.abcd
    A2, B2, C2, D2, _ = sparse_realization(A, B, C, D, prune=True)
    assert A2.shape[0] == A.shape[0] - 1
    w = np.logspace(-2, 4, 40)
    ref = ct.ss(A, B, C, D, DT)(np.exp(1j * w * DT))
    got = ct.ss(A2, B2, C2, D2, DT)(np.exp(1j * w * DT))
    ref, got = np.asarray(ref).reshape(2, -1), np.asarray(got).reshape(2, -1)
    for j in range(2):
        assert np.max(np.abs(got[j] - ref[j])) <= 1e-9 * np.max(np.abs(ref[j]))


def test_generated_updates_in_place_equal_the_recursion_for_dense_and_modal_forms():
    """ss_fragments writes a state in place unless a later update reads its old value: run the
    generated lines against numpy's x <- A x + B u for a dense A, a modal one and a triangular one."""
    from ieap_rt.rt.kernel import ss_fragments

    rng = np.random.default_rng(7)
    dense = 0.3 * rng.normal(size=(4, 4))
    modal, *_ = sparse_realization(*_system(rng))
    lower = np.tril(0.2 * rng.normal(size=(4, 4)))
    for A in (dense, modal, lower):
        n = A.shape[0]
        B = rng.normal(size=(n, 1))
        C = rng.normal(size=(1, n))
        fr = ss_fragments("x", A, B, C, np.zeros((1, 1)), ["u"], ["y"])
        ns: dict = {}
        exec("\n".join(fr.init), ns)
        x = np.zeros(n)
        for k in range(20):
            ns["u"] = float(np.sin(k))
            exec("\n".join(fr.output + fr.update), ns)
            x = A @ x + B[:, 0] * ns["u"]
            np.testing.assert_allclose([ns[f"x{i}"] for i in range(n)], x, rtol=1e-12, atol=1e-12)
    assert sum(line.startswith("xn") for line in ss_fragments("x", modal, np.ones((5, 1)), np.ones((1, 5)),
                                                             np.zeros((1, 1)), ["u"], ["y"]).update) == 1


def _pruned_matches(A, B, C, D, rel=1e-9):
    A2, B2, C2, D2, _ = sparse_realization(A, B, C, D, prune=True)
    w = np.r_[1e-3, np.logspace(-2, np.log10(np.pi / DT), 80)]
    ref, got = _freqresp(A, B, C, D, w), _freqresp(A2, B2, C2, D2, w)
    for j in range(np.shape(B)[1]):
        peak = np.max(np.abs(ref[..., j]))
        assert np.max(np.abs(got[..., j] - ref[..., j])) <= rel * peak, j
    return A2.shape[0]



@pytest.mark.parametrize("material", ["cpc1", "ipmc2", "ipmc3"])
@pytest.mark.parametrize("extra", [{}, {"back_relaxation_fraction": 0.3, "back_relaxation_tau_s": 10.0},
                                   {"model_noise_v_per_sqrt_hz": 1e-5}, {"model_noise_v_per_sqrt_hz": 1.0}])
def test_pruning_keeps_the_response_of_every_observer(material, extra):
    """Against the unpruned filter's frequency response (both inputs, each to 1e-9 of its peak, up
    to Nyquist): what is pruned carries nothing; the bias and back-relaxation modes stay."""
    from ieap_rt import materials
    from ieap_rt.design.estimators.observer import ObserverConfig, observer_estimator

    est = observer_estimator(materials.load(material), DT, ObserverConfig(**extra))
    A, B, C, D = est.abcd
    n = _pruned_matches(A, B, C, D)
    assert n < A.shape[0]
    A2, *_ = sparse_realization(A, B, C, D, prune=True)
    slow = np.sort(np.abs(np.linalg.eigvals(A)))[-2:]
    for z in slow:  # the slowest modes (bias separation, relaxation) are never pruned
        assert np.min(np.abs(np.abs(np.linalg.eigvals(A2)) - z)) < 1e-9


def test_a_marginal_block_is_kept_and_does_not_hide_the_others():
    """An integrator (|z| = 1, reachable or not) has no finite bound: it is kept, and the stable
    blocks are judged against the finite bounds only."""
    assert _pruned_matches(np.diag([1.0, 0.5]), np.array([[1e-3], [1.0]]), np.array([[1.0, 1.0]]),
                           np.zeros((1, 1))) == 2
    assert _pruned_matches(np.diag([1.0, 0.5, 0.9]), np.array([[0.0], [1.0], [1.0]]), np.ones((1, 3)),
                           np.array([[1.0]])) == 3


def test_a_non_normal_block_is_bounded_by_its_eigenvectors_not_its_norms():
    """A repeated pole at 0.99 with states 1e12 apart in units (|C_b||B_b|/(1 - rho) = 1e-4 against
    1e5 for the 0.5 pole) carries 98 % of the DC gain: kept. A complex pair made non-normal the
    same way, too."""
    A = np.array([[0.99, 1e12, 0.0], [0.0, 0.99, 0.0], [0.0, 0.0, 0.5]])
    assert _pruned_matches(A, np.array([[0.0], [1e-9], [1.0]]), np.array([[1.0, 0.0, 1e5]]), np.zeros((1, 1))) == 3
    A = np.array([[0.9, 1e12, 0.0], [-1e-14, 0.9, 0.0], [0.0, 0.0, 0.9]])
    assert _pruned_matches(A, np.array([[0.0], [1.0], [1.0]]), np.array([[1.0, 0.0, 1e12]]), np.zeros((1, 1))) == 3


def test_an_input_without_any_path_does_not_stop_pruning():
    A = np.diag([0.9, 0.0])
    B = np.array([[1.0, 0.0], [1.0, 0.0]])
    C = np.array([[1.0, 1e-20]])
    assert _pruned_matches(A, B[:, :1], C, np.zeros((1, 1))) == 1
    assert _pruned_matches(A, B, C, np.zeros((1, 2))) == 1


def test_an_input_expression_naming_a_state_reads_them_all_old():
    from ieap_rt.rt.kernel import update_lines

    A = np.diag([0.5, 0.5])
    lines = update_lines(["x0", "x1"], ["t0", "t1"], A, np.array([[1.0], [1.0]]), ["(x0 - r)"])
    ns = {"x0": 1.0, "x1": 1.0, "r": 0.0}
    exec("\n".join(lines), ns)
    assert (ns["x0"], ns["x1"]) == (1.5, 1.5)
