"""The learned feedforward in a run file: the ``/learning`` group, and reading a learned table back.

A run that learns across periods (``feedforward: {learning: true}``) records per sample the
feedforward it played (``/samples/u_ff_v``, crash-safe like every channel). What the learner decided
is added when the run's writer has closed the file (:func:`write_learning`, the way
:mod:`.amend` adds attributes: reopened with the SWMR-write flag set, so readers keep working)::

    /learning/              attrs: key (JSON: what the table is valid for), filter (the design's line),
                                   verdicts ("0=learned, 1=grew, ..."), first_gain, good_table_id, ...
        table_v       float64 (n,)    the last good table, one period [V]: what a later run can start from
        start_sample  int64   (P,)    first sample of each period
        rms_m         float64 (P,)    RMS of the error learned from (ref_raw_m - fb_m, or - laser_m) [m]
        rms_laser_m   float64 (P,)    RMS of ref_raw_m - laser_m over the period (what a report measures) [m]
        verdict       int8    (P,)    what the period did (the ``verdicts`` legend)
        gain          float64 (P,)    the learning gain after the period
        table_id      int64   (P,)    the table the period played (0: the run's first, -1: not known)
        curve_c       float64 (P,)    the curve's c of that table [1/V^2] (nan: not known; 0: no curve)
        table_linear_v float64 (n,)   the last good table before the curve: v in ``table_v = v + c B[v^3]``

``table_v`` is what the loop played: the table v the learner keeps, in the linear model's input
domain, predistorted by the curve's c (the attribute ``good_curve_c``, 0 without curve learning;
``curve``: the curve step's line, or why it is not learned; :mod:`ieap_rt.design.learning`). A file
written before the curve has neither: its table is v, its c 0.

A run killed before the end has no ``/learning`` group; its ``u_ff_v`` still holds every table played.
:func:`read_learned_table` gives the table and its key back, for ``feedforward.initial_table``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ..errors import RecorderError
from .amend import clear_open_flags
from .runfile import one_line, reopen_swmr_write

__all__ = ["GROUP", "LearnedTable", "write_learning", "read_learned_table"]

GROUP = "learning"
_DTYPES = {"table_v": np.float64, "start_sample": np.int64, "rms_m": np.float64, "rms_laser_m": np.float64,
           "verdict": np.int8, "gain": np.float64, "table_id": np.int64,
           "curve_c": np.float64, "table_linear_v": np.float64}


@dataclass(frozen=True)
class LearnedTable:
    """A learned table read back: one period [V], what it was learned for (``key``), and the run's
    controller and estimator matrices (``A, B, C, D``; empty when the file has none); ``curve_c`` the
    curve's c the table holds and ``linear_v`` its table before the curve (None: a file without it)."""

    path: Path
    table_v: np.ndarray
    key: dict[str, Any]
    controller: dict[str, np.ndarray]
    estimator: dict[str, np.ndarray]
    curve_c: float = 0.0
    linear_v: np.ndarray | None = None


def write_learning(path: str | os.PathLike, datasets: Mapping[str, Any], attrs: Mapping[str, Any]) -> None:
    """Add the ``/learning`` group to a run file whose writer has closed it (finished or killed).

    ``datasets``: the arrays of the module doc (each name in it); ``attrs``: text and numbers (a mapping
    value is stored as JSON text). Raises :class:`~ieap_rt.errors.RecorderError` in one line.
    """
    p = Path(path)
    unknown = set(datasets) - set(_DTYPES)
    if unknown:
        raise ValueError(f"learning: unknown datasets {sorted(unknown)}")
    try:
        clear_open_flags(p)  # a no-op on a finished file; a killed writer's flags otherwise
        with reopen_swmr_write(p) as f:
            if GROUP in f:
                del f[GROUP]
            g = f.create_group(GROUP)
            for name, v in datasets.items():
                g.create_dataset(name, data=np.asarray(v, dtype=_DTYPES[name]))
            for k, v in attrs.items():
                g.attrs[k] = json.dumps(v) if isinstance(v, Mapping) else v
            f.flush()
            os.fsync(f.id.get_vfd_handle())
    except (OSError, RuntimeError, ValueError, KeyError, TypeError) as exc:
        if isinstance(exc, RecorderError):
            raise
        raise RecorderError(f"{p}: cannot add the learned table: {one_line(exc)}") from None


def read_learned_table(path: str | os.PathLike) -> LearnedTable:
    """The last good table of a run that learned, and its key.

    Raises
    ------
    RecorderError
        Not a readable run file, or one without a learned table (one line).
    """
    p = Path(path)
    if not p.is_file():
        raise RecorderError(f"{p}: no such run file" if not p.exists() else f"{p}: not a regular file")
    try:
        with h5py.File(p, "r", swmr=True) as f:
            g = f.get(GROUP)
            if not isinstance(g, h5py.Group) or "table_v" not in g or "key" not in g.attrs:
                raise RecorderError(f"{p}: the run did not record a learned table (a run with feedforward: "
                                    "{learning: true} that ended writes one)")
            table = np.asarray(g["table_v"][()], dtype=float)
            raw = g.attrs["key"]
            key = json.loads(raw.decode() if isinstance(raw, bytes) else str(raw))
            curve_c = float(g.attrs.get("good_curve_c", 0.0))
            linear_v = np.asarray(g["table_linear_v"][()], dtype=float) if "table_linear_v" in g else None
            mats = {name: {k: np.asarray(f[name][k][()], float) for k in "ABCD" if k in f.get(name, {})}
                    for name in ("controller", "estimator")}
    except RecorderError:
        raise
    except (OSError, RuntimeError, ValueError, KeyError, TypeError) as exc:
        raise RecorderError(f"{p}: cannot read the learned table: {one_line(exc)}") from None
    if table.ndim != 1 or table.size < 2 or not np.all(np.isfinite(table)) or not isinstance(key, dict):
        raise RecorderError(f"{p}: the learned table is damaged (not one period of finite voltages)")
    if linear_v is not None and (linear_v.shape != table.shape or not np.all(np.isfinite(linear_v))):
        raise RecorderError(f"{p}: the learned table is damaged (its table before the curve is not one period of "
                            "finite voltages)")
    return LearnedTable(p, table, key, mats["controller"], mats["estimator"], curve_c, linear_v)
