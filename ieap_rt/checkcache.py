"""The result cache of ``ieap-rt check EXPERIMENT``: a check that passed is answered again, without
its setup, while nothing it was decided by has changed.

A check of an experiment runs the run's own setup up to the loop (:mod:`ieap_rt.checkcmd`); with
the design cache filled that still costs about 0.2 s of CPU, numpy's import alone a third of it.
An entry keeps the summary a passing check printed, under a key made of everything else the answer
is decided by, and beside it the files the check read, each with the SHA-256 of its content:

- the key (:func:`check_key`): the config's path as given and resolved, the working directory, the
  config's bytes, every ``IEAP_RT_*`` variable of the environment, the source of ``ieap_rt`` and of
  its drivers, where numpy, scipy, python-control, slycot, PyYAML and h5py are installed (path, size
  and time of each one's ``__init__``: an upgrade rewrites it), the Python version; and, asked again
  on every check, the machine: the backend plugins that could be installed (every distribution's
  ``entry_points.txt`` on ``sys.path``, read again: whether a driver's options are checked), its physical memory (the ring's bound), its name and kernel, and
  the environment that chooses the numerical kernels (``OPENBLAS_*``, ``MKL_*``, ...);
- the files (:func:`dependencies`): every file the check opened (:func:`recording`: Python's audit
  events) but code and the interpreter's and the libraries' own files (in the key) and the caches,
  so with the shipped configs (a shipped material, the rig file); and the file
  ``runs/controllers/<name>.npz`` a run would load, present or absent
  (:func:`~ieap_rt.design.build.default_artifact_path`).

A file modified within SETTLE_S (2 s) of the check's start may have changed while the check read
it: that answer is not kept (the next check keeps it). An entry is used only when it reads back whole (its digest), its key is the check's and every file
it lists still has the same content (or is still absent); anything else is a miss: the check runs
in full and the entry is written anew. What a refusal is made of is never cached (a check that fails
runs in full every time, so its line is the run's), nor a check that read a file through a C
library (h5py: a learned table, ``feedforward.initial_table``), which the audit events do not see.
Where: the design cache's directory (:func:`~ieap_rt.design.cache.cache_dir`), ``check-<h>.json``, one
file per config path, working directory and config bytes (the full key inside).
"""

from __future__ import annotations

import hashlib
import json
import os
import stat
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["check_key", "lookup", "store", "recording", "Recorder", "dependencies"]

_FORMAT = 1
#: libraries whose version decides a check (their install is in the key)
_LIBS = ("numpy", "scipy", "control", "slycot", "yaml", "h5py")
#: read by C code that Python's audit events do not see: a check that imported one is not kept
_UNSEEN_READERS = ("h5py",)


def _code_roots() -> list[Path]:
    """The package's directory and its drivers' (outside it in an editable install)."""
    from importlib.util import find_spec

    pkg = Path(__file__).resolve().parent
    roots = [pkg]
    for sub in ("ieap_rt.drivers", "ieap_rt.configs"):  # package-dir maps them from the repository's top
        spec = find_spec(sub)
        for loc in (spec.submodule_search_locations or []) if spec is not None else []:
            p = Path(loc).resolve()
            if pkg not in p.parents and p != pkg and p not in roots:
                roots.append(p)
    return roots


def _libs() -> str:
    from .design.cache import installs

    return "\n".join(installs(_LIBS))


#: where a distribution's entry points are, by the name of its metadata directory's suffix
_ENTRY_POINT_FILES = {".dist-info": "entry_points.txt", ".egg-info": "entry_points.txt",
                      ".egg": os.path.join("EGG-INFO", "entry_points.txt")}


def _plugins() -> str:
    """The backend plugins that could be installed now, as the files they are declared in: every
    distribution's entry points on ``sys.path`` (the path and content of each ``entry_points.txt``,
    as ``importlib.metadata`` finds them; a directory without one counted too) and the import
    finders that could declare others. A driver installed, removed or re-declared since the entry was
    written changes it (the full check then looks the plugins up), without importing
    ``importlib.metadata`` (~30 ms) on every check."""
    h = hashlib.sha256(repr([type(f).__module__ + "." + type(f).__qualname__ for f in sys.meta_path]).encode())
    for entry in sys.path:
        where = entry or "."
        try:
            names = sorted(os.listdir(where))
        except OSError:  # a zip, a missing directory: no distribution directory there
            continue
        for name in names:
            suffix = next((x for x in _ENTRY_POINT_FILES if name.endswith(x)), None)
            if suffix is None:
                continue
            p = os.path.join(where, name, _ENTRY_POINT_FILES[suffix])
            try:
                with open(p, "rb") as fh:
                    data = fh.read()
            except OSError:
                data = b"\0none"
            h.update(f"{os.path.abspath(p)}\0{len(data)}\0".encode("utf-8", "surrogateescape") + data)
    return h.hexdigest()


#: variables that choose the numerical kernels (a borderline verdict may depend on them)
_KERNEL_ENV = ("OPENBLAS_", "MKL_", "OMP_", "NPY_")


def _machine() -> str:
    """The machine: its name and kernel (a cache on a home shared by several machines), the numerical
    kernels' environment, and what validation reads of it: its physical memory
    (``experiment_config.max_ring_bytes``)."""
    out = [repr(tuple(os.uname())), repr(sorted((k, v) for k, v in os.environ.items() if k.startswith(_KERNEL_ENV)))]
    for name in ("SC_PHYS_PAGES", "SC_PAGE_SIZE"):
        try:
            out.append(f"{name} {os.sysconf(name)}")
        except (ValueError, OSError):
            out.append(f"{name} unknown")
    return ", ".join(out)


def check_key(path: str, raw: bytes) -> str:
    """The key of a check of the config at ``path`` whose bytes are ``raw`` (see the module doc)."""
    h = hashlib.sha256()
    env = sorted((k, v) for k, v in os.environ.items() if k.startswith("IEAP_RT_"))
    for part in (f"check {_FORMAT}", sys.version, path, os.path.realpath(path), os.getcwd(), repr(env),
                 _libs(), _plugins(), _machine()):
        h.update(part.encode("utf-8", "surrogateescape") + b"\0")
    h.update(hashlib.sha256(raw).digest())
    from .design.cache import hash_sources

    for root in _code_roots():
        h.update(str(root).encode() + b"\0")
        hash_sources(h, root)
    return h.hexdigest()


def _entry_path(path: str, raw: bytes) -> Path | None:
    """The entry's file: one per config path, working directory and config bytes (named by a cheap
    hash of them, so that a config never checked costs no key; the full key is inside)."""
    from .design.cache import cache_dir

    d = cache_dir()
    try:
        cwd = os.getcwd()
    except OSError:  # a working directory removed under the command: no entry, the check runs in full
        return None
    if d is None:
        return None
    h = hashlib.sha256(hashlib.sha256(raw).digest())
    h.update("\0".join((path, cwd)).encode("utf-8", "surrogateescape"))
    return d / f"check-{h.hexdigest()}.json"


def _content(path: str) -> str | None:
    """The SHA-256 of the file's bytes now, None when it is absent; raises OSError otherwise."""
    try:
        with open(path, "rb") as fh:
            return hashlib.sha256(fh.read()).hexdigest()
    except FileNotFoundError:
        return None


#: the largest config looked up (config.MAX_CONFIG_BYTES: a larger one the check refuses)
_MAX_BYTES = 1 << 20


def _config_bytes(path: str) -> bytes | None:
    """The bytes of a regular file of at most _MAX_BYTES, else None (a FIFO is not waited on, a
    device not read: the check itself says what is wrong with such a path)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except (OSError, ValueError):
        return None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or st.st_size > _MAX_BYTES:
            return None
        with os.fdopen(os.dup(fd), "rb") as fh:
            raw = fh.read(_MAX_BYTES + 1)
        return raw if len(raw) <= _MAX_BYTES else None
    except OSError:
        return None
    finally:
        os.close(fd)


def lookup(path: str) -> str | None:
    """The summary a passing check of ``path`` printed, when an intact entry for it holds (every
    file it lists unchanged); None: a miss (no entry, a damaged one, a changed input)."""
    raw = _config_bytes(path)
    if raw is None:
        return None
    where = _entry_path(path, raw)
    if where is None:
        return None
    try:
        entry = json.loads(where.read_bytes())
        body, digest = entry["body"], entry["sha256"]
        if hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest() != digest:
            return None
        if body["key"] != check_key(path, raw):
            return None
        for file, want in body["files"]:
            if _content(file) != want:
                return None
        summary = body["summary"]
    except (OSError, ValueError, KeyError, TypeError):  # unreadable, not JSON, not an entry's shape
        return None
    return summary if isinstance(summary, str) else None


class Recorder:
    """The files opened while it records (:func:`recording`)."""

    def __init__(self) -> None:
        #: when it started recording (``time.time()``, the clock of file modification times)
        self.started = time.time()
        self.opened: set[str] = set()
        self.probed: set[str] = set()
        #: the check says its answer may be kept (an experiment's: see the module doc)
        self.keep = False
        #: the C readers imported before (in one process, several commands): the check tells itself
        #: whether it read through one (``feedforward.initial_table``)
        self.preloaded = {m for m in _UNSEEN_READERS if m in sys.modules}

    def probe(self, path: str | Path) -> None:
        """Add a file whose presence or absence decides the answer (it may never be opened)."""
        self.probed.add(os.path.abspath(path))


_ACTIVE: list[Recorder] = []
_HOOKED = False


def _audit(event: str, args: tuple) -> None:
    if event == "open" and _ACTIVE and isinstance(args[0], (str, bytes, os.PathLike)):
        _ACTIVE[-1].opened.add(os.path.abspath(os.fsdecode(args[0])))


@contextmanager
def recording() -> Iterator[Recorder]:
    """Record the files opened inside the block (an audit hook, added once per process: it cannot be
    removed, and does nothing while no recording is active)."""
    global _HOOKED
    if not _HOOKED:
        sys.addaudithook(_audit)
        _HOOKED = True
    rec = Recorder()
    _ACTIVE.append(rec)
    try:
        yield rec
    finally:
        _ACTIVE.remove(rec)


#: code: ieap_rt's is in the key (its source), the libraries' too (their installs)
_CODE_SUFFIXES = (".py", ".pyc", ".so", ".pyd")


def _under(f: str, roots: list[str]) -> bool:
    return any(f == r or f.startswith(r.rstrip("/") + "/") for r in roots)


def dependencies(rec: Recorder) -> list[str]:
    """The files of ``rec`` an entry lists: every file opened but code, the libraries' and the
    interpreter's own files, the caches and the kernel's pseudo-files; with ieap_rt's own data files
    (the shipped configs beside its code, wherever it is installed) and the probed files always."""
    import site

    from .design.cache import cache_dir

    ours = [str(r) for r in _code_roots()]
    libs = [os.path.abspath(r) for r in {sys.prefix, sys.base_prefix, sys.exec_prefix, *site.getsitepackages(),
                                          site.getusersitepackages()} if r]
    d = cache_dir()
    user_caches = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")  # matplotlib's
    skip = ["/proc", "/sys", "/dev", os.path.abspath(user_caches), *([os.path.abspath(d)] if d is not None else [])]
    kept = set(rec.probed)
    for f in rec.opened:
        if f.endswith(_CODE_SUFFIXES) or _under(f, skip) or (_under(f, libs) and not _under(f, ours)):
            continue
        kept.add(f)
    return sorted(kept)


#: a file modified later than this before the check started may have changed while it was read: the
#: answer is then not kept (file systems keep times to 1-2 s at worst; ccache's "too new" rule)
SETTLE_S = 2.0


def store(path: str, summary: str, rec: Recorder) -> None:
    """Keep the summary of a passing check of ``path`` with the files ``rec`` saw (see the module
    doc); a check that imported a C reader, one that read a file modified since
    ``rec.started`` - SETTLE_S, or a cache that cannot be written, keeps nothing."""
    if any(m in sys.modules for m in _UNSEEN_READERS if m not in rec.preloaded):
        return
    try:
        raw = _config_bytes(path)
        where = None if raw is None else _entry_path(path, raw)
        if raw is None or where is None:
            return
        files = dependencies(rec)
        for f in (path, *files):
            try:
                if os.stat(f).st_mtime >= rec.started - SETTLE_S:
                    return
            except FileNotFoundError:
                pass
        key = check_key(path, raw)
        body = {"key": key, "summary": summary, "files": [[f, _content(f)] for f in files]}
        text = json.dumps({"body": body, "sha256": hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()})
        from .design.cache import write_atomic

        write_atomic(where, text.encode())
    except (OSError, ValueError):
        return
