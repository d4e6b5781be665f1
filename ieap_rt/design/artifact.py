"""The controller artifact file: what ``ieap-rt design`` writes and the loop loads (the controller
it holds is a :class:`~.controller_artifact.ControllerArtifact`, re-exported here).

An ``.npz`` file (numpy, no pickles) holding::

    format     int, FORMAT_VERSION
    A B C D    discrete state space (n x n, n x 1, 1 x n, 1 x 1), float64
               input: tracking error r - y [m]; output: actuator voltage [V]
    L          anti-windup gain (n x 1): x+ = A x + B e + L (u_sat - u)
    F_A F_B F_C F_D
               optional (format 2): the discrete reference prefilter r -> r_f at the same rate
               (m x m, m x 1, 1 x m, 1 x 1): a two-degree-of-freedom controller; the feedback part
               A..D then acts on e = r_f - y. Without them r_f = r (format 1 files are read so).
    dt_s       sample period [s]
    kind       a registered controller kind (ieap_rt.design.controllers: "pi", "hinf", ...)
    material   the material's name
    report     the design report (text)
    design_key optional: hash of everything the design depended on (see build.design_key); ``ieap-rt
               run`` reuses the artifact ``ieap-rt design`` wrote only while the key matches
"""

from __future__ import annotations

import os
import stat
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ArtifactError
from .controller_artifact import ControllerArtifact
from .controllers import kind_names

__all__ = ["FORMAT_VERSION", "ControllerArtifact", "save_artifact", "load_artifact"]

FORMAT_VERSION = 2
_READS = (1, 2)  # format 1: no prefilter


def _check_kind(kind: Any, where: str) -> None:
    if kind not in kind_names():
        raise ArtifactError(f"{where}: kind must be a registered controller kind ({', '.join(kind_names())}), got {kind!r}")


def save_artifact(art: ControllerArtifact, path: str | Path) -> Path:
    """Write ``art`` to ``path`` (.npz; parent directories are created). Returns the path written.

    Raises
    ------
    ArtifactError
        The artifact is invalid or the file cannot be written (one line).
    """
    p = Path(path)
    _check_kind(art.kind, str(p))
    art.validate(str(p))
    check_target(p)
    tmp = None
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        arrays: dict[str, Any] = dict(
            format=np.int64(FORMAT_VERSION),
            A=art.A, B=art.B, C=art.C, D=art.D, L=art.L,
            dt_s=np.float64(art.dt_s),
            kind=np.str_(art.kind),
            material=np.str_(art.material),
            report=np.str_(art.report),
            design_key=np.str_(art.design_key),
        )
        if art.prefilter is not None:
            arrays.update(zip(("F_A", "F_B", "F_C", "F_D"), art.prefilter))
        fd, tmp_name = tempfile.mkstemp(prefix=f".{p.name[:40]}.", suffix=".tmp", dir=p.parent)
        tmp = Path(tmp_name)
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)  # as open() would have made it, not mkstemp's 0600
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **arrays)
        os.replace(tmp, p)
        tmp = None
    except OSError as exc:
        raise ArtifactError(f"{p}: cannot write the controller artifact: {exc.strerror or exc}") from None
    finally:
        if tmp is not None:
            tmp.unlink(missing_ok=True)
    return p


def check_target(path: str | Path) -> None:
    """Refuse an output path that exists and is not a regular file (a device, a FIFO, a directory, a
    link) or is a file that is not an artifact (an .npz: a zip): writing the artifact replaces the
    path, and must never destroy such a node, nor the config or material it was designed from."""
    p = Path(path)
    if not str(p).strip() or "\0" in str(p):
        raise ArtifactError(f"{str(p)!r}: not a usable path for the controller artifact")
    try:
        st = os.lstat(p)
    except FileNotFoundError:
        return
    except OSError as exc:
        raise ArtifactError(f"{p}: cannot write the controller artifact: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise ArtifactError(f"{p}: is {_node_kind(st.st_mode)}, not a regular file: refusing to replace it "
                            "(give a new path or an existing .npz)")
    import zipfile

    if st.st_size and not zipfile.is_zipfile(p):  # an .npz is a zip: never replace a config, a material, a CSV
        raise ArtifactError(f"{p}: exists and is not a controller artifact (.npz): refusing to replace it (give a "
                            "new path or an existing artifact)")


def _node_kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"),
                       (stat.S_ISLNK, "a symbolic link")):
        if test(mode):
            return name
    return "not a regular file"


def load_artifact(path: str | Path, *, dt_s: float | None = None) -> ControllerArtifact:
    """Read and check a controller artifact.

    Parameters
    ----------
    path
        The ``.npz`` written by :func:`save_artifact`.
    dt_s
        The loop's sample period [s]; when given, the artifact's must match it (1e-9 relative).

    Raises
    ------
    ArtifactError
        Missing or unreadable file, wrong format version, missing keys, wrong shapes, non-finite
        values, an unstable controller or anti-windup, or a sample-period mismatch (one line).
    """
    p = Path(path)
    if not p.is_file():
        raise ArtifactError(f"{p}: no such controller file" if not p.exists() else f"{p}: not a file")
    try:
        with np.load(p, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ArtifactError(f"{p}: not a readable controller artifact (.npz): {exc}") from exc
    need = ("format", "A", "B", "C", "D", "L", "dt_s", "kind", "material", "report")
    missing = [k for k in need if k not in data]
    if missing:
        raise ArtifactError(f"{p}: not a controller artifact: missing {', '.join(missing)}")
    try:
        version = int(data["format"])
    except (TypeError, ValueError) as exc:
        raise ArtifactError(f"{p}: format must be an integer") from exc
    if version not in _READS:
        raise ArtifactError(f"{p}: controller format {version}, this ieap-rt reads formats {', '.join(map(str, _READS))}")
    fkeys = ("F_A", "F_B", "F_C", "F_D")
    has_f = [k in data for k in fkeys]
    if any(has_f) and not all(has_f):
        raise ArtifactError(f"{p}: a prefilter needs all of F_A, F_B, F_C, F_D (missing {', '.join(k for k in fkeys if k not in data)})")
    mats = {}
    for k in ("A", "B", "C", "D", "L", *(fkeys if all(has_f) else ())):
        x = data[k]
        if not np.issubdtype(x.dtype, np.number) or np.iscomplexobj(x):
            raise ArtifactError(f"{p}: {k} must be a real numeric array")
        mats[k] = np.array(x, dtype=float, copy=True)
        if mats[k].ndim == 0 and mats[k].size == 1 and k in ("D", "F_D"):
            mats[k] = mats[k].reshape(1, 1)
    try:
        file_dt = float(data["dt_s"])
    except (TypeError, ValueError) as exc:
        raise ArtifactError(f"{p}: dt_s must be a number") from exc
    art = ControllerArtifact(
        A=mats["A"], B=mats["B"], C=mats["C"], D=mats["D"], L=mats["L"],
        dt_s=file_dt, kind=str(data["kind"]), material=str(data["material"]), report=str(data["report"]),
        design_key=str(data["design_key"]) if "design_key" in data else "",
        prefilter=tuple(mats[k] for k in fkeys) if all(has_f) else None,  # type: ignore[arg-type]
    )
    _check_kind(art.kind, str(p))
    art.validate(str(p))
    if dt_s is not None and abs(file_dt - dt_s) > 1e-9 * dt_s:
        raise ArtifactError(
            f"{p}: controller was discretized at {1 / file_dt:g} Hz, the loop runs at {1 / dt_s:g} Hz"
        )
    return art
