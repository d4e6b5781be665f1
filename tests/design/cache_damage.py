"""Damage to a cache entry (an ``.npz`` and the ``.sha256`` beside it), shared by the cache tests."""

from __future__ import annotations

from pathlib import Path

#: what :func:`damage` does to the files themselves
FILE_DAMAGE = ("truncated", "garbage", "digest", "no_digest")


def damage(npz: Path, how: str) -> None:
    """Truncate or overwrite the entry, or spoil or remove its digest (``how`` in FILE_DAMAGE)."""
    digest = npz.with_suffix(".sha256")
    if how == "truncated":
        npz.write_bytes(npz.read_bytes()[: npz.stat().st_size // 2])
    elif how == "garbage":
        npz.write_bytes(b"\x00not a zip" * 50)
    elif how == "digest":
        digest.write_text("0" * 64 + "\n")
    elif how == "no_digest":
        digest.unlink()
    else:
        raise ValueError(how)
