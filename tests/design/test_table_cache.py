"""The feedforward tables in the design cache (ieap_rt.design.cache.table): a cached table is the one
``design_table`` computes, a change of any of its inputs misses, and a damaged entry is computed
again and rewritten (never a traceback). The truth is ``design_table`` called directly; whether the
cache was hit is observed by counting the calls of ``design_table`` that ``table`` makes."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from ieap_rt.design import cache, feedforward
from ieap_rt.design.feedforward import FeedforwardConfig, design_table
from ieap_rt.models import load_material
from ieap_rt.models import actuation_polynomials
from ieap_rt.references import ReferenceConfig, build_reference

from .cache_damage import FILE_DAMAGE, damage

DT = 1e-4
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture()
def calls(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """A fresh cache directory; the list grows by one per ``design_table`` that ``table`` runs."""
    monkeypatch.setenv("IEAP_RT_CACHE_DIR", str(tmp_path / "cache"))
    made: list[int] = []

    def counted(*args, **kwargs):
        made.append(1)
        return design_table(*args, **kwargs)

    monkeypatch.setattr(feedforward, "design_table", counted)
    return made


def _inputs(**changes):
    m = load_material(ROOT / "configs" / "materials" / "ipmc2.yaml")
    refc = ReferenceConfig(kind="step", amplitude_mm=1.0, start_s=0.2)
    args = dict(G=actuation_polynomials(m, reduced=True), ref=build_reference(refc, 1 / DT, 5000), dt_s=DT,
                cfg=FeedforwardConfig(), u_max_v=3.5)
    args.update(changes)
    return args


def _same(a, b) -> None:
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and np.array_equal(x, y), f.name
        else:
            assert type(x) is type(y) and x == y, f.name


def _entry(tmp_path: Path) -> Path:
    (npz,) = sorted((tmp_path / "cache").glob("ff-*.npz"))
    return npz


def test_a_cached_table_is_the_computed_one(tmp_path: Path, calls: list[int]) -> None:
    first = cache.table(**_inputs())
    again = cache.table(**_inputs())
    assert len(calls) == 1  # the second came from the entry
    _same(again, design_table(**_inputs()))
    _same(first, again)
    assert isinstance(again.ff_head, list) and isinstance(again.ff_head[0], float)


def test_every_input_of_the_table_misses(tmp_path: Path, calls: list[int]) -> None:
    base = _inputs()
    num, den = base["G"]
    ref = base["ref"]
    other_ref = build_reference(ReferenceConfig(kind="step", amplitude_mm=1.5, start_s=0.2), 1 / DT, 5000)
    changed = {
        "G numerator": dict(G=(num * 1.01, den)),
        "G denominator": dict(G=(num, den * np.r_[1.0, np.ones(den.size - 1) * 1.001])),
        "reference samples": dict(ref=other_ref),
        "reference period": dict(ref=dataclasses.replace(ref, period_s=1.0)),
        "reference definition": dict(ref=dataclasses.replace(ref, definition={**ref.definition, "n_samples": 7})),
        "sample period": dict(dt_s=DT / 2),
        "feedforward section": dict(cfg=FeedforwardConfig(peak_fraction=0.8)),
        "voltage limit": dict(u_max_v=3.0),
    }
    key = cache.table_key(**base)
    cache.table(**base)
    for what, change in changed.items():
        args = _inputs(**change)
        assert cache.table_key(**args) != key, what
        n = len(calls)
        got = cache.table(**args)
        assert len(calls) == n + 1, what  # computed, not taken from the base's entry
        _same(got, design_table(**args))


def test_the_code_is_in_the_table_key(tmp_path: Path, calls: list[int], monkeypatch: pytest.MonkeyPatch) -> None:
    key = cache.table_key(**_inputs())
    monkeypatch.setattr(cache, "_code_digest", lambda: b"another version of the code")
    assert cache.table_key(**_inputs()) != key


def _damage(npz: Path, how: str) -> None:
    if how in FILE_DAMAGE:
        damage(npz, how)
    else:  # well-formed npz files whose digest matches, but that are not a table
        import hashlib
        import io

        with np.load(npz) as z:
            arrays = {k: z[k] for k in z.files}
        if how == "short_head":
            arrays["ff_head"] = arrays["ff_head"][:-1]
        elif how == "nan":
            arrays["shaped_head"][3] = np.nan
        elif how == "missing_array":
            del arrays["ff_cycle"]
        elif how == "bad_attrs":
            arrays["attrs"] = np.array("{not json")
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        npz.write_bytes(buf.getvalue())
        npz.with_suffix(".sha256").write_text(hashlib.sha256(buf.getvalue()).hexdigest() + "\n")


@pytest.mark.parametrize("how", [*FILE_DAMAGE, "short_head", "nan", "missing_array", "bad_attrs"])
def test_a_damaged_table_entry_is_computed_again(tmp_path: Path, calls: list[int], how: str) -> None:
    cache.table(**_inputs())
    _damage(_entry(tmp_path), how)
    got = cache.table(**_inputs())
    assert len(calls) == 2
    _same(got, design_table(**_inputs()))
    cache.table(**_inputs())  # the entry was rewritten whole
    assert len(calls) == 2


def test_no_table_cache_when_the_directory_is_empty_or_unwritable(tmp_path: Path, calls: list[int],
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("IEAP_RT_CACHE_DIR", "")
    cache.table(**_inputs())
    cache.table(**_inputs())
    assert len(calls) == 2
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    monkeypatch.setenv("IEAP_RT_CACHE_DIR", str(blocker / "sub"))  # cannot be created: the command goes on
    _same(cache.table(**_inputs()), design_table(**_inputs()))


def test_a_failing_table_is_not_cached(tmp_path: Path, calls: list[int]) -> None:
    from ieap_rt.errors import DesignError

    num, den = _inputs()["G"]
    unstable = (num, den * np.r_[1.0, -np.ones(den.size - 1)])
    for _ in range(2):
        with pytest.raises(DesignError):
            cache.table(**_inputs(G=unstable))
    assert len(calls) == 2 and not list((tmp_path / "cache").glob("ff-*"))
