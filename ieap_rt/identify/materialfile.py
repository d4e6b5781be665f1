"""Writing a complete material file, every value with where it came from.

The file has the shipped materials' layout (``configs/materials/*.yaml``): one key per parameter of
:class:`~ieap_rt.materials.Material`, the unit in the key, and a comment per line saying whether
the value was fitted (with its start value and how well the data determine it), measured by a
step of the identification (free oscillation, Young's modulus) or carried over from the start
material. An optional key that is not set (the input curve, :mod:`ieap_rt.inputcurve`) is left out. It loads back with :func:`ieap_rt.materials.load`.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

from ..errors import ConfigError, OutputError
from ..materials import Material
from ..outputs import write_file

__all__ = ["material_yaml", "write_new"]


def _fmt(value: object) -> str:
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, tuple):
        return "[" + ", ".join(_fmt(float(x)) for x in value) + "]"
    if isinstance(value, float):
        text = f"{value:.6g}"
        # YAML 1.1 (and our loader) reads 1e-06 as a float; keep a mantissa dot-free form like the shipped files
        return text
    return str(value)


def material_yaml(m: Material, header: list[str], notes: dict[str, str]) -> str:
    """The YAML text of ``m``: ``header`` lines as comments first, ``notes[field]`` after each value."""
    lines = [f"# {h}" if h else "#" for h in header]
    for f in dataclasses.fields(Material):
        value = getattr(m, f.name)
        if value is None:  # an optional key not set (the input curve: a linear actuator)
            continue
        doc = f.metadata.get("doc", "")
        unit = f.metadata.get("unit", "")
        note = notes.get(f.name, "")
        comment = "; ".join(x for x in (f"{doc}" + (f" [{unit}]" if unit else ""), note) if x)
        lines.append(f"{f.name + ':':28s}{_fmt(value):14s}" + (f" # {comment}" if comment else ""))
    return "\n".join(lines) + "\n"


def write_new(path: Path, text: str, *, force: bool, what: str = "output") -> None:
    """Write ``text`` to ``path`` (atomically, :func:`ieap_rt.outputs.write_file`: never through a
    link, never over a FIFO or a device), refusing to overwrite a file without ``force``.

    Raises
    ------
    ConfigError
        The file exists and ``force`` is not set.
    OutputError
        It cannot be written, or something that is not a regular file is in its place (one line).
    """
    if os.path.lexists(path) and not force:
        raise ConfigError(f"{path}: exists; not overwritten (use --force)")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write the {what}: {exc.strerror or exc}") from None
    write_file(path, text, what)
