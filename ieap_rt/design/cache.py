"""The design cache: a controller designed once is reused by every later ``check`` and ``run`` of
the same design, and never when anything it was made from differs.

A design costs seconds (python-control's import alone about one on this project's VM); ``ieap-rt
check`` of an experiment runs the run's own setup, design included, so that it refuses what ``run``
refuses. The cache makes the second command of a config as fast as the setup without the design.

An entry is the controller artifact (:mod:`.artifact`, the file ``ieap-rt design`` writes), named by
:func:`cache_key`, in :func:`cache_dir`, with a ``.sha256`` file beside it holding the digest of
the artifact's bytes. The key is a SHA-256 of everything the design and its report are made from:
the material's parameters, the controller section (with its uncertainty set), the loop rate and
the voltage limit, the config's name, feedback and feedforward section (which the report prints),
the source of every module of ``ieap_rt``, and the installed numpy, scipy, python-control and
slycot. An entry is used only when its digest matches its bytes, it loads and validates as an
artifact (shape, finiteness, stability, the loop's sample period) and its own design key, kind and
material are the config's; anything else (a damaged, truncated or foreign file) is a miss: the
controller is designed again and the entry rewritten. A design that fails is not cached.

The run's feedforward tables (:func:`~ieap_rt.design.feedforward.design_table`: tens of ms for a
table of 10^5 samples, on every ``check`` and ``run``) are kept the same way by :func:`table`: an
``ff-<key>.npz`` of the tables with its ``.sha256``, the key a SHA-256 of every input of
``design_table`` (the model's polynomials, the reference's samples, period and definition, the
sample period, the feedforward section, the voltage limit) and of the code; an entry whose digest,
arrays or attributes do not hold is computed again and rewritten.

Where: ``$IEAP_RT_CACHE_DIR`` when set (empty: no cache), else ``$XDG_CACHE_HOME/ieap-rt/designs``
or ``~/.cache/ieap-rt/designs``. A cache that cannot be written is no error: the command goes on.
"""

from __future__ import annotations

import functools
import hashlib
import io
import json
import os
from importlib.util import find_spec
from pathlib import Path
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np

    from ..experiment_config import Experiment, ExperimentConfig
    from ..references import Reference
    from .controller_artifact import ControllerArtifact
    from .feedforward import FeedforwardConfig, FFDesign

__all__ = ["design_key", "cache_key", "cache_dir", "cached", "store", "table", "table_key", "write_atomic", "arrays", "hash_sources", "installs"]

_LIBS = ("numpy", "scipy", "control", "slycot")


@functools.cache  # once per process: design_key and table_key both ask
def _code_digest() -> bytes:
    """The source of every module of the package and where the numerical libraries are installed
    (path, size and modification time of each one's ``__init__``: an upgrade rewrites it)."""
    h = hashlib.sha256()
    hash_sources(h, Path(__file__).resolve().parent.parent)
    for line in installs(_LIBS):
        h.update(f"{line}\0".encode())
    return h.digest()


def hash_sources(h: Any, root: Path) -> None:
    """Feed ``h`` every ``*.py`` below ``root``: its path relative to ``root`` and its bytes, in order."""
    for src in sorted(root.rglob("*.py")):
        h.update(str(src.relative_to(root)).encode())
        h.update(b"\0")
        h.update(src.read_bytes())


def installs(names: Sequence[str]) -> list[str]:
    """Where each library is installed, one line each (``name: absent``, or the path, size and
    modification time of its ``__init__``: an upgrade rewrites it), without importing it."""
    out = []
    for name in names:
        spec = find_spec(name)
        origin = spec.origin if spec is not None else None
        if origin is None:
            out.append(f"{name}: absent")
            continue
        st = os.stat(origin)
        out.append(f"{name}: {origin} {st.st_size} {st.st_mtime_ns}")
    return out


def design_key(exp: Experiment) -> str:
    """A hash of everything a design depends on: the material's parameters, the controller section,
    the loop rate and voltage limit, and the code (the package's source and the numerical libraries),
    so that a changed default weight, tuner or library never reuses a stale artifact."""
    from .. import __version__
    from ..config import dump_yaml

    cfg = exp.cfg
    h = hashlib.sha256()
    for part in (__version__, dump_yaml(exp.material), dump_yaml(cfg.controller),
                 repr((float(cfg.rate_hz), float(cfg.u_max_v)))):
        h.update(part.encode())
        h.update(b"\0")
    h.update(_code_digest())
    return h.hexdigest()


def cache_key(exp: Experiment, key: str | None = None) -> str:
    """The cache entry's name: :func:`design_key` (``key``, when already computed) and what else the
    artifact's report prints (the config's name, feedback and feedforward section)."""
    from ..config import dump_yaml

    h = hashlib.sha256()
    cfg = exp.cfg
    for part in (key or design_key(exp), str(cfg.name), str(cfg.feedback), dump_yaml(cfg.feedforward)):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()


def cache_dir() -> Path | None:
    """The cache's directory, or None when ``IEAP_RT_CACHE_DIR`` is set empty (no cache)."""
    env = os.environ.get("IEAP_RT_CACHE_DIR")
    if env is not None:
        return Path(env) if env.strip() else None
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "ieap-rt" / "designs"


def _entry(ckey: str) -> tuple[Path, Path] | None:
    d = cache_dir()
    return None if d is None else (d / f"{ckey}.npz", d / f"{ckey}.sha256")


def cached(cfg: ExperimentConfig, key: str, ckey: str) -> ControllerArtifact | None:
    """The cached controller of ``cfg`` (design key ``key``, cache key ``ckey``), or None: no entry,
    or one that fails any check (see the module doc; it is then re-made, never an error)."""
    from ..errors import ArtifactError
    from .artifact import load_artifact

    where = _entry(ckey)
    if where is None:
        return None
    npz, digest = where
    data = _read_checked(npz, digest)
    if data is None:
        return None
    want = hashlib.sha256(data).hexdigest()
    try:
        art = load_artifact(npz, dt_s=cfg.dt_s)
    except ArtifactError:
        return None
    if art.design_key != key or art.kind != cfg.controller.type or hashlib.sha256(npz.read_bytes()).hexdigest() != want:
        return None
    return art


def store(art: ControllerArtifact, ckey: str) -> None:
    """Keep ``art`` under ``ckey`` (atomically: the artifact, then its digest); a cache that cannot
    be written is skipped silently (the command does not depend on it)."""
    from ..errors import ArtifactError
    from .artifact import save_artifact

    where = _entry(ckey)
    if where is None:
        return
    npz, digest = where
    try:
        if npz.is_file() and not npz.is_symlink():
            npz.unlink()  # a damaged entry: save_artifact refuses to replace what is not an artifact
        save_artifact(art, npz)
        write_atomic(digest, (hashlib.sha256(npz.read_bytes()).hexdigest() + "\n").encode("ascii"))
    except (ArtifactError, OSError):
        return


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``path`` atomically (a temporary file beside it, renamed); raises OSError."""
    import tempfile  # only to write (with shutil and random ~5 ms of a command that only reads)

    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name[:16]}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _read_checked(npz: Path, digest: Path) -> bytes | None:
    """The entry's bytes when the digest beside them matches them, else None."""
    try:
        data = npz.read_bytes()
        want = digest.read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError):
        return None
    return data if hashlib.sha256(data).hexdigest() == want else None


# --------------------------------------------------------------------------------------------------
# arrays computed from arrays (a run's Schur forms and its simulated plant's ZOH)


def arrays(what: str, inputs: Sequence[Any], compute: Callable[[], Sequence[Any]]) -> tuple[np.ndarray, ...]:
    """``compute()``'s arrays (setup), from the cache when an intact entry for ``what``, these
    ``inputs`` (arrays and numbers) and the code is there, else computed and kept (``what``: the
    computation, which must be a function of the inputs and of ieap_rt's code and libraries alone).
    An entry is used only when its digest matches, it loads, holds as many arrays as it says and
    every one is finite; a result with a non-finite value is returned, not kept; what ``compute``
    raises propagates (nothing is kept)."""
    import numpy as np

    d = cache_dir()
    if d is None:
        return tuple(np.asarray(a) for a in compute())
    h = hashlib.sha256(f"{what}\0".encode())
    for x in inputs:
        a = np.asarray(x)
        part = repr((a.dtype.str, a.shape)).encode() + a.tobytes()
        h.update(len(part).to_bytes(8, "little"))
        h.update(part)
    h.update(_code_digest())
    npz, digest = d / f"{what}-{h.hexdigest()}.npz", d / f"{what}-{h.hexdigest()}.sha256"
    data = _read_checked(npz, digest)
    hit = None if data is None else _arrays_from(data)
    if hit is not None:
        return hit
    out = tuple(np.asarray(a) for a in compute())
    if all(a.dtype.kind in "biuf" and np.all(np.isfinite(a)) for a in out):
        try:
            buf = io.BytesIO()
            members: dict[str, Any] = {f"a{i}": a for i, a in enumerate(out)}
            np.savez(buf, n=np.array(len(out)), **members)
            write_atomic(npz, buf.getvalue())
            write_atomic(digest, (hashlib.sha256(buf.getvalue()).hexdigest() + "\n").encode("ascii"))
        except OSError:
            pass  # a cache that cannot be written: the run goes on
    return out


def _arrays_from(data: bytes) -> tuple[np.ndarray, ...] | None:
    import zipfile

    import numpy as np

    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            n = int(z["n"])
            if sorted(z.files) != sorted(["n", *(f"a{i}" for i in range(n))]):
                return None
            out = tuple(z[f"a{i}"] for i in range(n))
    except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile):
        return None
    if not all(a.dtype.kind in "biuf" and np.all(np.isfinite(a)) for a in out):
        return None
    return out


# --------------------------------------------------------------------------------------------------
# the feedforward tables

#: the arrays of an FFDesign entry: (name, which length it shares: the head's or the cycle's)
_TABLE_ARRAYS = (("ref_head", "head"), ("ff_head", "head"), ("shaped_head", "head"),
                 ("ref_cycle", "cycle"), ("ff_cycle", "cycle"), ("shaped_cycle", "cycle"))


def table_key(G: tuple[np.ndarray, np.ndarray], ref: Reference, dt_s: float, cfg: FeedforwardConfig,
              u_max_v: float) -> str:
    """A SHA-256 of every input of :func:`~ieap_rt.design.feedforward.design_table` and of the code."""
    import numpy as np

    from ..config import dump_yaml

    h = hashlib.sha256()
    parts: list[bytes] = [np.asarray(x, float).tobytes() for x in (*G, ref.head, ref.cycle)]
    parts += [repr((len(G[0]), len(G[1]), len(ref.head), len(ref.cycle))).encode(),
              repr((ref.period_s, float(dt_s), float(u_max_v))).encode(),
              json.dumps(ref.definition, sort_keys=True, default=repr).encode(), dump_yaml(cfg).encode(),
              _code_digest()]
    for part in parts:
        h.update(len(part).to_bytes(8, "little"))
        h.update(part)
    return h.hexdigest()


def table(G: tuple[np.ndarray, np.ndarray], ref: Reference, dt_s: float, cfg: FeedforwardConfig,
          u_max_v: float) -> FFDesign:
    """``design_table(G, ref, dt_s, cfg, u_max_v)`` (setup), from the cache when an intact entry for
    these inputs is there, else computed and kept. Raises what ``design_table`` raises (a failure
    is not cached)."""
    from .feedforward import design_table

    d = cache_dir()
    key = table_key(G, ref, dt_s, cfg, u_max_v) if d is not None else ""
    npz, digest = (d / f"ff-{key}.npz", d / f"ff-{key}.sha256") if d is not None else (None, None)
    if npz is not None and digest is not None:
        data = _read_checked(npz, digest)
        hit = None if data is None else _table_from(data)
        if hit is not None:
            return hit
    ffd = design_table(G, ref, dt_s, cfg, u_max_v)
    if npz is not None and digest is not None:
        try:
            data = _table_bytes(ffd)
            write_atomic(npz, data)
            write_atomic(digest, (hashlib.sha256(data).hexdigest() + "\n").encode("ascii"))
        except (OSError, TypeError, ValueError):
            pass  # a cache that cannot be written (or attributes that are not JSON): the command goes on
    return ffd


def _table_bytes(ffd: FFDesign) -> bytes:
    import numpy as np

    buf = io.BytesIO()
    arrays: dict[str, Any] = {name: np.asarray(getattr(ffd, name), float) for name, _ in _TABLE_ARRAYS}
    arrays["scalars"] = np.array([ffd.delay_s, ffd.advance_samples, ffd.need_v, ffd.peak_v], float)
    arrays["attrs"] = np.array(json.dumps(ffd.attrs, allow_nan=False))
    np.savez(buf, **arrays)
    return buf.getvalue()


def _table_from(data: bytes) -> FFDesign | None:
    """The FFDesign of an entry's bytes, or None when they are not one (any damage: a miss)."""
    import numpy as np

    from .feedforward import FFDesign

    import zipfile

    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            arrays = {name: z[name] for name, _ in _TABLE_ARRAYS}
            scalars, attrs = z["scalars"], json.loads(str(z["attrs"][()]))
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):  # a damaged zip, member or JSON
        return None
    sizes = {"head": arrays["ref_head"].shape, "cycle": arrays["ref_cycle"].shape}
    if (not isinstance(attrs, dict) or scalars.shape != (4,) or not np.all(np.isfinite(scalars))
            or float(scalars[1]) != int(scalars[1]) or sizes["cycle"][:1] == (0,)
            or any(a.dtype != np.float64 or a.ndim != 1 or a.shape != sizes[which] or not np.all(np.isfinite(a))
                   for (name, which), a in zip(_TABLE_ARRAYS, arrays.values()))):
        return None
    return FFDesign(arrays["ref_head"].tolist(), arrays["ref_cycle"].tolist(), arrays["ff_head"].tolist(),
                    np.ascontiguousarray(arrays["ff_cycle"]), arrays["shaped_head"].tolist(),
                    arrays["shaped_cycle"].tolist(), float(scalars[0]), int(scalars[1]), float(scalars[2]),
                    float(scalars[3]), attrs)
