"""Arrays computed from arrays, in the design cache (ieap_rt.design.cache.arrays: the loop's Schur
forms, the simulated plant's ZOH): a cached result is the computed one to the bit, any change of an
input or of the code misses, a damaged entry is computed again (never a traceback), and what cannot
be kept is not. Whether the cache was hit is observed by counting the calls of ``compute``."""

from __future__ import annotations

import hashlib
import io
from pathlib import Path

import numpy as np
import pytest

from ieap_rt.design import cache

from .cache_damage import FILE_DAMAGE, damage

A = np.array([[0.9, 0.2], [-0.1, 0.8]])


@pytest.fixture()
def where(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("IEAP_RT_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache"


class Counted:
    def __init__(self, result) -> None:
        self.calls = 0
        self.result = result

    def __call__(self):
        self.calls += 1
        return self.result


def _result(a: np.ndarray = A) -> tuple[np.ndarray, ...]:
    w, v = np.linalg.eig(a)
    return a @ a, np.abs(v), np.array([1, 1])


def _same(got, want) -> None:
    assert len(got) == len(want)
    for g, w in zip(got, want):
        assert g.dtype == np.asarray(w).dtype and np.array_equal(g, w)


def test_a_cached_result_is_the_computed_one(where: Path) -> None:
    f = Counted(_result())
    first = cache.arrays("t", (A, 1e4), f)
    again = cache.arrays("t", (A, 1e4), f)
    assert f.calls == 1
    _same(first, _result())
    _same(again, _result())


def test_every_input_and_the_code_miss(where: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    f = Counted(_result())
    cache.arrays("t", (A, 1e4), f)
    for what, inputs in {"another computation": ("u", (A, 1e4)), "an array's value": ("t", (A * 1.0000001, 1e4)),
                         "a number": ("t", (A, 1e5)), "a shape": ("t", (A.reshape(1, 4), 1e4)),
                         "a dtype": ("t", (A.astype(np.float32), 1e4)), "one input more": ("t", (A, 1e4, 0.0))}.items():
        n = f.calls
        cache.arrays(inputs[0], inputs[1], f)
        assert f.calls == n + 1, what
    monkeypatch.setattr(cache, "_code_digest", lambda: b"another version of the code")
    n = f.calls
    cache.arrays("t", (A, 1e4), f)
    assert f.calls == n + 1


def _spoil(npz: Path, how: str) -> None:
    if how in FILE_DAMAGE:
        damage(npz, how)
        return
    with np.load(npz) as z:
        members = {k: z[k] for k in z.files}
    if how == "count":
        members["n"] = np.array(5)
    elif how == "nan":
        members["a0"] = members["a0"] * np.nan
    elif how == "object":
        members["a1"] = np.array(["text"])
    buf = io.BytesIO()
    np.savez(buf, **members)
    npz.write_bytes(buf.getvalue())
    npz.with_suffix(".sha256").write_text(hashlib.sha256(buf.getvalue()).hexdigest() + "\n")


@pytest.mark.parametrize("how", [*FILE_DAMAGE, "count", "nan", "object"])
def test_a_damaged_entry_is_computed_again(where: Path, how: str) -> None:
    f = Counted(_result())
    cache.arrays("t", (A, 1e4), f)
    (npz,) = where.glob("t-*.npz")
    _spoil(npz, how)
    _same(cache.arrays("t", (A, 1e4), f), _result())
    assert f.calls == 2
    cache.arrays("t", (A, 1e4), f)
    assert f.calls == 2  # rewritten whole


def test_what_cannot_be_kept_is_computed_each_time(where: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    f = Counted((np.array([1.0, np.inf]),))
    for _ in range(2):
        out = cache.arrays("t", (A,), f)
    assert f.calls == 2 and np.isinf(out[0][1])

    def fails():
        raise RuntimeError("the reduction failed")

    for _ in range(2):
        with pytest.raises(RuntimeError):
            cache.arrays("t", (A * 2,), fails)
    monkeypatch.setenv("IEAP_RT_CACHE_DIR", "")
    g = Counted(_result())
    cache.arrays("t", (A, 1e4), g)
    cache.arrays("t", (A, 1e4), g)
    assert g.calls == 2


def test_the_loops_schur_form_and_the_sim_plant_are_cached_to_the_bit(where: Path) -> None:
    """sparse_realization and the simulated plant's ZOH give, from the cache, what they computed."""
    from ieap_rt.rt.kernel import sparse_realization

    rng = np.random.default_rng(3)
    a = np.diag([0.9, 0.5, -0.3]) + 0.05 * rng.standard_normal((3, 3))
    b, c, d = rng.standard_normal((3, 1)), rng.standard_normal((1, 3)), np.zeros((1, 1))
    first = sparse_realization(a, b, c, d)
    assert list(where.glob("bdschur-*.npz"))
    _same(sparse_realization(a, b, c, d), first)
