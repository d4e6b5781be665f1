"""Disk space reserved ahead of the run file, so that a full disk stops a run cleanly.

HDF5 handles a failed write badly (measured with HDF5 2.0 on a full tmpfs: some datasets' extents
reach the disk ahead of their data, and closing the file afterwards can crash). So the writer keeps
``reserve_bytes`` allocated past the end of the file with ``fallocate(FALLOC_FL_KEEP_SIZE)`` (the file
size does not change; HDF5's later writes land in blocks that already exist). When the
reservation cannot be renewed, the disk is nearly full while there is still room to finish: the
writer stops the run and closes the file properly, with ``end_reason = error:disk-full``.

On a filesystem without ``fallocate`` (EOPNOTSUPP) the reservation is off and a full disk is a
write error as before.
"""

from __future__ import annotations

import ctypes
import errno
import os
from typing import Any

__all__ = ["SpaceReserve"]

_FALLOC_FL_KEEP_SIZE = 1
_NO_SPACE = (errno.ENOSPC, errno.EDQUOT)

_fallocate: Any
try:
    _libc = ctypes.CDLL(None, use_errno=True)
    _fallocate = _libc.fallocate
    _fallocate.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int64, ctypes.c_int64]
    _fallocate.restype = ctypes.c_int
except (OSError, AttributeError):  # not glibc/Linux: no reservation
    _fallocate = None


def _call(fd: int, mode: int, offset: int, length: int) -> int:
    """fallocate(2); 0 or the errno."""
    if _fallocate is None:
        return errno.EOPNOTSUPP
    if _fallocate(fd, mode, offset, length) == 0:
        return 0
    return ctypes.get_errno()


class SpaceReserve:
    """Keeps ``reserve_bytes`` allocated past the end of an open file.

    Parameters
    ----------
    fd
        The file's descriptor (HDF5's own, from ``File.id.get_vfd_handle()``).
    reserve_bytes
        How much to keep allocated ahead; 0 disables the reservation.
    """

    def __init__(self, fd: int, reserve_bytes: int) -> None:
        self.fd = fd
        self.reserve_bytes = int(reserve_bytes)
        self.supported = self.reserve_bytes > 0 and _fallocate is not None
        self.reserved_end = 0  # file offset up to which blocks are allocated

    def ensure(self) -> bool:
        """Renew the reservation when half of it is used; False if the disk has no room for it."""
        if not self.supported:
            return True
        size = os.fstat(self.fd).st_size
        if self.reserved_end - size >= self.reserve_bytes // 2:
            return True
        start = max(size, self.reserved_end)
        end = size + self.reserve_bytes
        err = _call(self.fd, _FALLOC_FL_KEEP_SIZE, start, end - start)
        if err == 0:
            self.reserved_end = end
            return True
        if err in _NO_SPACE:
            return False
        self.supported = False  # EOPNOTSUPP, ENOSYS, ...: this filesystem cannot reserve
        return True

    def release(self, path: str | os.PathLike) -> None:
        """Give back the blocks past the end of the (closed) file; best effort."""
        if not self.supported or self.reserved_end == 0:
            return
        try:
            fd = os.open(path, os.O_WRONLY)
        except OSError:
            return
        try:
            # truncating to the same size frees blocks past the end (a punch hole there does not:
            # measured on ext4, it only acts inside the file's size)
            os.ftruncate(fd, os.fstat(fd).st_size)
            self.reserved_end = 0
        except OSError:
            pass
        finally:
            os.close(fd)
