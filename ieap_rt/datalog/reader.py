"""Reading run files back: :func:`open_run` returns the samples (read on demand) and the metadata.

Works on finished files and on files left by a ``kill -9`` or a full disk (opened with
``swmr=True``, never modified). A file whose ``end_reason`` is absent did not finish:
:attr:`Run.finished` is False and :attr:`Run.end_reason` is None.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ..errors import RecorderError
from ..shm.ring import CHANNELS
from .runfile import DTYPES, FILLS, REQUIRED_META, is_fill, one_line
from .upgrade import upgrade

__all__ = ["open_run", "Run", "Column"]


def _py(value: Any) -> Any:
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray) and value.dtype.kind in "OSU":
        return [_py(v) for v in value.tolist()]
    return value


class Column:
    """One ``/samples`` channel: sliced on demand from the file, clipped to the run's length.

    ``col[a:b]`` (or any h5py-style index) returns a numpy array; ``np.asarray(col)`` reads it
    all; :meth:`blocks` iterates over it without holding it in memory.
    """

    def __init__(self, ds: h5py.Dataset, n: int) -> None:
        self._ds = ds
        self.name = ds.name.rsplit("/", 1)[-1]
        self.dtype = ds.dtype
        self.unit = _py(ds.attrs.get("unit", ""))
        self.shape = (n,)

    def __len__(self) -> int:
        return self.shape[0]

    def __getitem__(self, index: Any) -> np.ndarray:
        n = self.shape[0]
        if isinstance(index, slice):
            return self._ds[slice(*index.indices(n))]
        if isinstance(index, (int, np.integer)):
            i = int(index) + (n if index < 0 else 0)
            if not 0 <= i < n:
                raise IndexError(f"{self.name}: index {index} out of range for {n} samples")
            return self._ds[i]
        if index is Ellipsis:
            return self._ds[:n]
        arr = np.asarray(index)
        if arr.dtype == bool:
            return self._ds[:n][arr]
        if arr.size and (arr.max() >= n or arr.min() < -n):
            raise IndexError(f"{self.name}: index out of range for {n} samples")
        return self._ds[:n][arr]

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        out = self._ds[: self.shape[0]]
        return out if dtype is None else out.astype(dtype)

    def blocks(self, rows: int = 1 << 20) -> Iterator[np.ndarray]:
        """Consecutive slices of at most ``rows`` samples."""
        for k in range(0, self.shape[0], rows):
            yield self._ds[k : min(k + rows, self.shape[0])]

    def __repr__(self) -> str:
        return f"<Column {self.name} [{self.unit}] {self.shape[0]} x {self.dtype}>"


class Run:
    """An open run file (use as a context manager, or call :meth:`close`).

    Attributes
    ----------
    path
        The file.
    meta
        Every root attribute as plain Python values (str, int, float), end attributes included
        when present.
    samples
        ``{channel: Column}`` in ring order; every column has :attr:`n_samples` rows.
    controller, estimator
        ``{"A", "B", "C", "D": ndarray, "dt_s": float, ...}`` or None when the run had none.
    learning
        The ``/learning`` group (:mod:`.learned`: per period its RMS error, verdict and gain; the
        last good table), or None: no learning, or the run was killed before the learner wrote it.
    n_samples
        Samples in the file (for an unfinished file: up to the last completed flush).
    end_reason
        ``completed``, ``interrupted``, ``watchdog:...``, ``error:...``; None if the run did not
        finish (killed, disk full).
    """

    def __init__(self, path: Path, f: h5py.File) -> None:
        self.path = path
        self._f = f
        self.meta: dict[str, Any] = {k: _py(v) for k, v in f.attrs.items()}
        self.end_reason: str | None = self.meta.get("end_reason")
        grp = f["samples"]
        names = [c for c in CHANNELS if c in grp] + sorted(c for c in grp if c not in CHANNELS)
        n = min((grp[c].shape[0] for c in names), default=0)
        # finished files too: the end reason of a file whose writer failed is added afterwards
        n = _trim_unwritten(grp, names, n)
        self.n_samples = n
        samples: dict[str, Column] = {c: Column(grp[c], n) for c in names}
        # an older format is read as the current one, here and only here (ieap_rt.datalog.upgrade)
        self.meta, self.samples = upgrade(self.meta, samples, n, source=str(path))
        self.controller = _read_group(f, "controller")
        self.estimator = _read_group(f, "estimator")
        self.learning = _read_group(f, "learning")

    @property
    def finished(self) -> bool:
        """True if the writer finished the file (``end_reason`` present)."""
        return self.end_reason is not None

    @property
    def rate_hz(self) -> float:
        return float(self.meta["rate_hz"])

    @property
    def duration_s(self) -> float:
        """Recorded time: samples / rate."""
        return self.n_samples / self.rate_hz

    def __getitem__(self, channel: str) -> Column:
        return self.samples[channel]

    def array(self, channel: str) -> np.ndarray:
        """A whole channel as one numpy array (reads it all into memory)."""
        return np.asarray(self.samples[channel])

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> Run:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<Run {self.path.name}: {self.n_samples} samples, end_reason={self.end_reason!r}>"


#: rows at the end of an unfinished file that are checked for unwritten data: far more than can
#: be unflushed (one flush interval plus the chunk cache, ~1 s at 10 kHz)
TAIL_CHECK_ROWS = 1 << 17


def _trim_unwritten(grp: h5py.Group, names: list[str], n: int) -> int:
    """Cut an unfinished file before its first unwritten row (fill value) near the end.

    After a write that failed half-way (disk error), a dataset's extent can be on disk while some
    of its rows are not; they read as the fill value, which no sample can equal.
    """
    k0 = max(0, n - TAIL_CHECK_ROWS)
    for name in names:
        if name not in FILLS:
            continue
        holes = np.flatnonzero(is_fill(name, grp[name][k0:n]))
        if holes.size:
            n = k0 + int(holes[0])
    return n


def _read_group(f: h5py.File, name: str) -> dict[str, Any] | None:
    if name not in f:
        return None
    g = f[name]
    out: dict[str, Any] = {k: _py(v) for k, v in g.attrs.items()}
    for k in g:  # a member that is not a dataset (a crafted file) reads as None: its reader says it is unreadable
        out[k] = g[k][()] if isinstance(g[k], h5py.Dataset) else None
    return out


_STR_ATTRS = ("config_yaml", "material", "controller", "feedback", "backend", "config_name", "end_reason",
              "start_utc", "host", "ieap_rt_version", "guardian")
_NUM_ATTRS = ("rate_hz", "end_t_s", "trip_t_s")
_INT_ATTRS = ("late_samples", "seed")


def _check_types(p: Path, f: h5py.File) -> None:
    """The attributes and datasets a reader relies on have the types the writer gives them: a
    crafted or damaged file is one line naming what is wrong, not an error deep in a reader."""
    a = f.attrs
    for k in _STR_ATTRS:
        if k in a and not isinstance(_py(a[k]), str):
            raise RecorderError(f"{p}: attribute {k}: expected a string, got {type(_py(a[k])).__name__}")
    for k in _NUM_ATTRS + _INT_ATTRS:
        if k not in a:
            continue
        v = _py(a[k])
        ok = isinstance(v, (int, float)) and not isinstance(v, bool)
        if ok and k in _INT_ATTRS:
            ok = isinstance(v, int) or float(v).is_integer()
        if not ok:
            raise RecorderError(f"{p}: attribute {k}: expected a number, got {type(v).__name__}")
    rate = _py(a["rate_hz"])
    if not (math.isfinite(rate) and 0 < rate <= MAX_RATE_HZ):  # the configs' own bound (rate_hz)
        raise RecorderError(f"{p}: attribute rate_hz: expected a number > 0 and <= {MAX_RATE_HZ:g} Hz, got {rate!r}")
    if "reference" in a:
        _check_reference(p, _py(a["reference"]))
    _check_datasets(p, f)


#: the largest loop rate a config takes (experiment_config: rate_hz <= 100 kHz); a file beyond it is crafted
MAX_RATE_HZ = 100_000.0

#: channels every run file has had (ref_raw_m and u_ff_v came later: files without them read as
#: ieap_rt.datalog.upgrade says); a channel added to the ring is not required of older files
REQUIRED_CHANNELS = ("t_s", "ref_m", "laser_m", "sensor_a", "est_m", "fb_m", "u_v", "i_act_a", "flags",
                     "compute_ns", "lateness_ns")
#: rows a dataset may have beyond what its allocated chunks hold: those the writer had extended but
#: not flushed when it was killed (one append block and the chunk cache), read as fill and trimmed
SLACK_ROWS = 1 << 17
#: elements of a controller or estimator matrix at most (a realization of order ~100 has 1e4)
MAX_MATRIX_ELEMENTS = 1 << 20


def _stored_rows(p: Path, where: str, ds: h5py.Dataset, file_bytes: int) -> int:
    """The rows ``ds`` can hold in the storage the file really has for it; refuses storage the file
    cannot hold (a crafted or damaged file). A compressed dataset (a repacked archive) is allowed
    a generous ratio."""
    stored = int(ds.id.get_storage_size())
    if stored > file_bytes:
        raise RecorderError(f"{p}: {where}: claims {stored} bytes of storage in a file of {file_bytes}: damaged")
    ratio = 64 if ds.compression is not None else 1
    return stored * ratio // max(1, ds.dtype.itemsize)


def _check_datasets(p: Path, f: h5py.File) -> None:
    """Every ``/samples`` channel is a 1-D dataset of its channel's kind (float, or integer for
    flags and the counters), every channel a reader relies on is there, no dataset has more rows
    than the storage the file holds for it (a sparse 1e10-row dataset would be read as 80 GB of
    fill), and the datasets agree in length (only a file whose writer died may differ, by what it
    had not flushed)."""
    file_bytes = p.stat().st_size
    grp = f["samples"]
    missing = [c for c in REQUIRED_CHANNELS if c not in grp]
    if missing:
        raise RecorderError(f"{p}: samples/{missing[0]}: missing (a run file has "
                            f"{', '.join(REQUIRED_CHANNELS)})")
    lengths: dict[str, int] = {}
    for name in grp:
        ds = grp[name]
        where = f"samples/{name}"
        if not isinstance(ds, h5py.Dataset) or ds.ndim != 1 or ds.dtype.kind not in "fiu":
            raise RecorderError(f"{p}: {where}: expected a 1-D numeric dataset")
        want = DTYPES.get(name)
        if want is not None and (want.kind == "f") != (ds.dtype.kind == "f"):
            raise RecorderError(f"{p}: {where}: expected {'floats' if want.kind == 'f' else 'integers'} ({want}), "
                                f"got {ds.dtype}")
        n = int(ds.shape[0])
        cap = _stored_rows(p, where, ds, file_bytes) + (SLACK_ROWS if ds.chunks else 0)
        if n > cap:
            raise RecorderError(f"{p}: {where}: {n} rows, but the file stores at most {cap - SLACK_ROWS if ds.chunks else cap}"
                                " of them: damaged or crafted (not read)")
        lengths[name] = n
    if len(set(lengths.values())) > 1:
        lo, hi = min(lengths, key=lengths.__getitem__), max(lengths, key=lengths.__getitem__)
        end = _py(f.attrs.get("end_reason"))
        died = end is None or str(end).startswith("error:")
        if not died or lengths[hi] - lengths[lo] > SLACK_ROWS:
            raise RecorderError(f"{p}: samples/{hi} has {lengths[hi]} rows, samples/{lo} {lengths[lo]}: the datasets "
                                f"disagree in length (damaged or crafted)")
    for gname in ("controller", "estimator"):
        if gname not in f:
            continue
        g = f[gname]
        if not isinstance(g, h5py.Group):
            raise RecorderError(f"{p}: {gname}: expected a group")
        for k in g:
            ds = g[k]
            where = f"{gname}/{k}"
            if not isinstance(ds, h5py.Dataset) or ds.dtype.kind not in "fiu" or ds.size > MAX_MATRIX_ELEMENTS:
                raise RecorderError(f"{p}: {where}: expected a numeric matrix of at most {MAX_MATRIX_ELEMENTS} elements")


#: keys of a reference definition that hold numbers (or lists of numbers, band_hz): units in the names
_NUMERIC_SUFFIXES = ("_mm", "_hz", "_s", "_v", "_sample", "_samples", "_pct")


def _check_reference(p: Path, text: Any) -> None:
    """The ``reference`` attribute: JSON of a mapping with a ``kind`` and numbers where the names say
    numbers (what :mod:`ieap_rt.metrics` rebuilds the reference from)."""
    where = f"{p}: attribute reference"
    if not isinstance(text, str):
        raise RecorderError(f"{where}: expected JSON text, got {type(text).__name__}")
    try:
        d = json.loads(text)
    except ValueError as exc:
        raise RecorderError(f"{where}: not JSON ({exc})") from None
    if not isinstance(d, dict) or not isinstance(d.get("kind"), str):
        raise RecorderError(f"{where}: expected a mapping with a kind, got {text[:60]!r}")
    for k, v in d.items():
        if k == "kind":
            continue
        numeric = str(k).endswith(_NUMERIC_SUFFIXES) or k in ("scale", "seed")
        vals = v if isinstance(v, list) else [v]
        for x in vals:
            if x is None and k not in ("rate_hz", "n_samples"):
                continue
            bad_num = isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x)
            if (numeric and bad_num) or isinstance(x, (dict, list)):
                raise RecorderError(f"{where}: {k}: expected a finite number, got {x!r}")


def _superblock_eof(path: Path) -> int | None:
    """The end-of-file address a v2/v3 superblock records (None for another layout)."""
    with open(path, "rb") as fh:
        head = fh.read(48)
    if len(head) < 12 or head[:8] != b"\x89HDF\r\n\x1a\n" or head[8] not in (2, 3):
        return None
    so = head[9]
    if len(head) < 12 + 3 * so:
        return None
    return int.from_bytes(head[12 + 2 * so : 12 + 3 * so], "little")


def _check_not_truncated(path: Path) -> None:
    """A file shorter than its superblock says is truncated: HDF5's SWMR reader would retry reading
    beyond the end for minutes. A live file is shorter only for an instant (measured: by at most
    2 kB, in 0.1 % of looks), so look twice."""
    for attempt in range(2):
        eof = _superblock_eof(path)
        size = path.stat().st_size
        if eof is None or size >= eof:
            return
        if attempt == 0:
            time.sleep(0.05)
    raise RecorderError(f"{path}: truncated or damaged: {size} bytes of the {eof} its header records")


def _open_h5(path: Path) -> h5py.File:
    if not path.exists():
        raise RecorderError(f"{path}: no such file")
    if path.is_dir():
        raise RecorderError(f"{path}: is a directory, not a run file")
    if not os.access(path, os.R_OK):
        raise RecorderError(f"{path}: permission denied")
    if not path.is_file():
        raise RecorderError(f"{path}: not a regular file, not a run file")
    if not h5py.is_hdf5(path):
        raise RecorderError(f"{path}: not an HDF5 file")
    _check_not_truncated(path)
    try:
        return h5py.File(path, "r", swmr=True)
    except (OSError, RuntimeError, ValueError):
        pass  # not a SWMR-capable (libver latest) file: try a plain open, for the message at least
    try:
        return h5py.File(path, "r")
    except (OSError, RuntimeError, ValueError) as exc:
        raise RecorderError(f"{path}: cannot open: {one_line(exc)}") from exc


def open_run(path: str | os.PathLike) -> Run:
    """Open a run file for reading, without modifying it.

    Raises
    ------
    RecorderError
        No such file, not HDF5, or not an ieap-rt run file (no ``/samples`` or no run metadata).
    """
    p = Path(path)
    f = _open_h5(p)
    try:
        missing = [k for k in REQUIRED_META if k not in f.attrs]
        if "samples" not in f or not isinstance(f["samples"], h5py.Group) or missing:
            what = "no /samples group" if "samples" not in f else f"no {', '.join(missing)} attribute"
            raise RecorderError(f"{p}: not an ieap-rt run file ({what})")
        _check_types(p, f)
        return Run(p, f)
    except RecorderError:
        f.close()
        raise
    except (OSError, RuntimeError, ValueError, KeyError) as exc:
        f.close()
        raise RecorderError(f"{p}: unreadable run file: {one_line(exc)}") from exc
