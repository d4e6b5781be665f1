"""Add attributes to a run file after its writer is gone: the guardian's record of what it did.

A writer killed while it had the file open leaves the HDF5 superblock's file-consistency flags set
("open for write / SWMR write"), and HDF5 then refuses every later open for writing (``h5clear -s``
clears them). :func:`amend_run_file` does what ``h5clear -s`` does — flags to 0, the superblock's
Jenkins lookup3 checksum recomputed — but only for a superblock of version 2 or 3 (what the writer
makes: ``libver="latest"``), then adds the attributes with the SWMR-write flag set, as
:meth:`~ieap_rt.datalog.runfile.RunFileWriter.finish` does, so that readers keep working throughout.
The samples are not touched.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path


from ..errors import RecorderError
from .runfile import one_line, reopen_swmr_write

__all__ = ["amend_run_file", "clear_open_flags", "lookup3"]

_SIGNATURE = b"\x89HDF\r\n\x1a\n"
_M = 0xFFFFFFFF


def _rot(x: int, k: int) -> int:
    return ((x << k) | (x >> (32 - k))) & _M


#: lookup3's mix (per 12-byte block) and final rounds: (x, y, rotation) for x -= y; x ^= rot(y); ...
_MIX = (("a", "c", 4, "c", "b"), ("b", "a", 6, "a", "c"), ("c", "b", 8, "b", "a"),
        ("a", "c", 16, "c", "b"), ("b", "a", 19, "a", "c"), ("c", "b", 4, "b", "a"))
_FINAL = (("c", "b", 14), ("a", "c", 11), ("b", "a", 25), ("c", "b", 16), ("a", "c", 4), ("b", "a", 14),
          ("c", "b", 24))


def lookup3(data: bytes, initval: int = 0) -> int:
    """Bob Jenkins' lookup3 ``hashlittle``, HDF5's metadata checksum (H5_checksum_lookup3)."""
    n = len(data)
    v = dict.fromkeys("abc", (0xDEADBEEF + n + initval) & _M)
    padded = data + bytes(-n % 12 if n else 0)

    def add(i: int) -> None:
        for j, key in enumerate("abc"):
            v[key] = (v[key] + int.from_bytes(padded[i + 4 * j : i + 4 * j + 4], "little")) & _M

    i = 0
    while n > 12:
        add(i)
        for x, y, k, z, w in _MIX:  # x -= y; x ^= rot(y, k); z += w
            v[x] = ((v[x] - v[y]) & _M) ^ _rot(v[y], k)
            v[z] = (v[z] + v[w]) & _M
        n -= 12
        i += 12
    if n == 0:
        return v["c"]
    add(i)
    for x, y, k in _FINAL:  # x ^= y; x -= rot(y, k)
        v[x] = ((v[x] ^ v[y]) - _rot(v[y], k)) & _M
    return v["c"]


def clear_open_flags(path: Path) -> bool:
    """Clear a v2/v3 superblock's file-consistency flags (``h5clear -s``); True if they were set."""
    with open(path, "r+b") as fh:
        head = fh.read(12)
        if len(head) < 12 or head[:8] != _SIGNATURE or head[8] not in (2, 3):
            raise RecorderError(f"{path}: not a run file this version writes (HDF5 superblock v2/v3 expected)")
        size_o = head[9]
        n = 12 + 4 * size_o  # flags byte at 11, then 4 addresses, then the checksum
        fh.seek(0)
        sb = bytearray(fh.read(n + 4))
        if len(sb) != n + 4 or lookup3(bytes(sb[:n])) != int.from_bytes(sb[n:], "little"):
            raise RecorderError(f"{path}: the superblock's checksum does not match: not amended")
        # a writer killed between allocating and writing leaves a file shorter than the end-of-file
        # address in the superblock, which HDF5 refuses as truncated: pad with zeros to it (the
        # padding is space nothing refers to; the samples flushed before are untouched)
        eof = int.from_bytes(sb[12 + 2 * size_o : 12 + 3 * size_o], "little")
        size = os.fstat(fh.fileno()).st_size
        if size < eof < size + (1 << 30):
            os.ftruncate(fh.fileno(), eof)
        if sb[11] == 0:
            return False
        sb[11] = 0
        sb[n:] = lookup3(bytes(sb[:n])).to_bytes(4, "little")
        fh.seek(0)
        fh.write(sb)
        fh.flush()
        os.fsync(fh.fileno())
    return True


def amend_run_file(path: str | os.PathLike, attrs: Mapping[str, str | float | int], *, only_missing: bool = False) -> None:
    """Add root attributes to a run file whose writer is gone (killed or finished).

    ``only_missing``: leave attributes that are already there (e.g. an ``end_reason`` the writer
    wrote). Raises :class:`~ieap_rt.errors.RecorderError` in one line.
    """
    p = Path(path)
    try:
        clear_open_flags(p)
        with reopen_swmr_write(p) as f:
            for k, v in attrs.items():
                if only_missing and k in f.attrs:
                    continue
                f.attrs[k] = v
            f.flush()
            os.fsync(f.id.get_vfd_handle())
    except (OSError, RuntimeError, ValueError, KeyError) as exc:
        if isinstance(exc, RecorderError):
            raise
        raise RecorderError(f"{p}: cannot add {', '.join(attrs)}: {one_line(exc)}") from None
