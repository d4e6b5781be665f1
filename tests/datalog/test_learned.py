"""The learned table read back (:func:`~ieap_rt.datalog.learned.read_learned_table`): what a later run
starts from, the curve's part with it, and a damaged group refused in one line."""

from __future__ import annotations

import numpy as np
import pytest

from ieap_rt.datalog import RunFileWriter
from ieap_rt.datalog.learned import read_learned_table, write_learning
from ieap_rt.errors import RecorderError

from ._synth import controller, expected, meta


def _file(tmp_path, datasets, attrs):
    path = tmp_path / "r.h5"
    w = RunFileWriter(path, meta(), controller(), None)
    w.append(expected(0, 1000))
    w.finish("completed", 0.0999, 0)
    write_learning(path, datasets, dict({"key": {"material": "ipmc3"}}, **attrs))
    return path


def test_the_table_before_the_curve_and_its_c_come_back(tmp_path):
    table = np.sin(np.linspace(0, 2 * np.pi, 100, endpoint=False))
    linear = 0.9 * table
    lt = read_learned_table(_file(tmp_path, {"table_v": table, "table_linear_v": linear}, {"good_curve_c": 0.041}))
    np.testing.assert_array_equal(lt.table_v, table)
    np.testing.assert_array_equal(lt.linear_v, linear)
    assert lt.curve_c == 0.041 and lt.key == {"material": "ipmc3"}


def test_a_file_from_before_the_curve_has_c_0(tmp_path):
    lt = read_learned_table(_file(tmp_path, {"table_v": np.ones(50)}, {}))
    assert lt.curve_c == 0.0 and lt.linear_v is None


@pytest.mark.parametrize("linear", [np.ones(49), np.full(50, np.nan)])
def test_a_damaged_table_before_the_curve_is_refused_in_one_line(tmp_path, linear):
    path = _file(tmp_path, {"table_v": np.ones(50), "table_linear_v": linear}, {"good_curve_c": 0.01})
    with pytest.raises(RecorderError) as exc:
        read_learned_table(path)
    assert str(exc.value) == (f"{path}: the learned table is damaged (its table before the curve is not one period "
                              "of finite voltages)")
