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

Where: ``$IEAP_RT_CACHE_DIR`` when set (empty: no cache), else ``$XDG_CACHE_HOME/ieap-rt/designs``
or ``~/.cache/ieap-rt/designs``. A cache that cannot be written is no error: the command goes on.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from importlib.util import find_spec
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..experiment_config import ExperimentConfig
    from .artifact import ControllerArtifact

__all__ = ["design_key", "cache_key", "cache_dir", "cached", "store"]

_LIBS = ("numpy", "scipy", "control", "slycot")


def _code_digest() -> bytes:
    """The source of every module of the package and where the numerical libraries are installed
    (path, size and modification time of each one's ``__init__``: an upgrade rewrites it)."""
    h = hashlib.sha256()
    pkg = Path(__file__).resolve().parent.parent
    for src in sorted(pkg.rglob("*.py")):
        h.update(str(src.relative_to(pkg)).encode())
        h.update(b"\0")
        h.update(src.read_bytes())
    for name in _LIBS:
        spec = find_spec(name)
        origin = spec.origin if spec is not None else None
        if origin is None:
            h.update(f"{name}: absent\0".encode())
            continue
        st = os.stat(origin)
        h.update(f"{name}: {origin} {st.st_size} {st.st_mtime_ns}\0".encode())
    return h.digest()


def design_key(cfg: ExperimentConfig) -> str:
    """A hash of everything a design depends on: the material's parameters, the controller section,
    the loop rate and voltage limit, and the code (the package's source and the numerical libraries),
    so that a changed default weight, tuner or library never reuses a stale artifact."""
    from .. import __version__
    from ..config import dump_yaml
    from ..experiment_config import material_of

    h = hashlib.sha256()
    for part in (__version__, dump_yaml(material_of(cfg)), dump_yaml(cfg.controller),
                 repr((float(cfg.rate_hz), float(cfg.u_max_v)))):
        h.update(part.encode())
        h.update(b"\0")
    h.update(_code_digest())
    return h.hexdigest()


def cache_key(cfg: ExperimentConfig, key: str | None = None) -> str:
    """The cache entry's name: :func:`design_key` (``key``, when already computed) and what else the
    artifact's report prints (the config's name, feedback and feedforward section)."""
    from ..config import dump_yaml

    h = hashlib.sha256()
    for part in (key or design_key(cfg), str(cfg.name), str(cfg.feedback), dump_yaml(cfg.feedforward)):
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
    try:
        data = npz.read_bytes()
        want = digest.read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError):
        return None
    if hashlib.sha256(data).hexdigest() != want:
        return None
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
        text = hashlib.sha256(npz.read_bytes()).hexdigest() + "\n"
        fd, tmp = tempfile.mkstemp(prefix=f".{ckey[:16]}.", suffix=".tmp", dir=npz.parent)
        try:
            with os.fdopen(fd, "w", encoding="ascii") as fh:
                fh.write(text)
            os.replace(tmp, digest)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    except (ArtifactError, OSError):
        return
