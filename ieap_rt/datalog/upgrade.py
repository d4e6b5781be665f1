"""Run files of an older format, read as the current one: the one place that knows the differences.

A run file's root attribute ``format_version`` says which format it has (:data:`FORMAT_VERSION`
is the one this version writes); a file without it is format 1 (ieap-rt 0.1.0). The reader
(:func:`ieap_rt.datalog.reader.open_run`) passes every file through :func:`upgrade`, so everything
that reads a run (``report``, ``campaign``, ``identify``, ``info``) sees the current format and
never tests for an attribute to learn how old a file is.

Format 2 against format 1 (docs/runfile.md, "Format versions"):

- ``format_version`` (root attribute, int) is there;
- ``/samples/ref_raw_m``: the reference as sampled; a format-1 file may lack it (written before
  two-degree-of-freedom controllers: its reference was not prefiltered), and ``ref_m`` stands for it;
- ``reference`` (root attribute, JSON): the reference's definition with its planned ``n_samples``;
  a format-1 file may lack it: rebuilt from the reference section and the duration of
  ``config_yaml``;
- ``sim_profile`` (root attribute, simulated runs): the simulated plant's profile; a format-1 file
  may lack it: its config's ``sim.profile``, else ``instruments`` (the simulated plant before
  profiles existed was the design model behind the instruments).

A file of a newer format than this version reads is refused (one line): its meaning may have changed.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

from ..errors import RecorderError
from ..metrics import UPGRADE_NOTE

__all__ = ["FORMAT_VERSION", "file_format", "upgrade"]

#: the format this version of ieap-rt writes
FORMAT_VERSION = 2


def file_format(meta: Mapping[str, Any]) -> int:
    """The format of a file from its root attributes (no ``format_version``: format 1)."""
    v = meta.get("format_version", 1)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or v != int(v) or v < 1:
        raise RecorderError(f"format_version: expected an integer >= 1, got {v!r}")
    return int(v)


def upgrade(meta: Mapping[str, Any], samples: Mapping[str, Any], n_samples: int, *,
            source: str = "run file") -> tuple[dict[str, Any], dict[str, Any]]:
    """The root attributes and sample columns of a file of any format this version reads, in the
    current format (new objects; the file is not changed).

    Raises
    ------
    RecorderError
        The file is of a newer format than :data:`FORMAT_VERSION`, or its ``format_version`` is not
        an integer (one line naming the file).
    """
    try:
        version = file_format(meta)
    except RecorderError as exc:
        raise RecorderError(f"{source}: {exc}") from None
    if version > FORMAT_VERSION:
        raise RecorderError(f"{source}: run file format {version} is newer than this ieap-rt reads "
                            f"(up to {FORMAT_VERSION}): update ieap-rt")
    meta, samples = dict(meta), dict(samples)
    if version < 2:
        _from_1(meta, samples, n_samples)
    return meta, samples


def _config(meta: Mapping[str, Any]) -> dict[str, Any]:
    import yaml

    try:
        cfg = yaml.load(str(meta.get("config_yaml", "")), Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader)) or {}
    except yaml.YAMLError:
        cfg = {}
    return cfg if isinstance(cfg, dict) else {}


def _from_1(meta: dict[str, Any], samples: dict[str, Any], n_samples: int) -> None:
    """Format 1 -> 2, in place (see the module doc)."""
    if "ref_raw_m" not in samples and "ref_m" in samples:
        samples["ref_raw_m"] = samples["ref_m"]
    simulated = str(meta.get("backend", "")).startswith("sim")
    if "reference" in meta and ("sim_profile" in meta or not simulated):
        meta["format_version"] = 2
        return
    cfg = _config(meta)
    rate = float(meta["rate_hz"])
    if simulated and not meta.get("sim_profile"):
        sim = cfg.get("sim") or {}
        meta["sim_profile"] = str(sim.get("profile") or "instruments") if isinstance(sim, dict) else "instruments"
    if "reference" not in meta:
        planned_s = float(cfg.get("duration_s", n_samples / rate) or n_samples / rate)
        planned_n = int(round(planned_s * rate))
        try:
            definition = _rebuilt_reference(cfg, rate, planned_n)
        except (ValueError, KeyError, TypeError) as exc:  # ConfigError is a ValueError
            definition = {"kind": "unknown"}
            meta[UPGRADE_NOTE] = f"reference not rebuilt ({exc}): only the figures of every run"
        definition.setdefault("n_samples", planned_n)
        meta["reference"] = json.dumps(definition)
    meta["format_version"] = 2


def _rebuilt_reference(cfg: Mapping[str, Any], rate_hz: float, planned_n: int) -> dict[str, Any]:
    from ..config import parse
    from ..references import ReferenceConfig, build_reference

    section = cfg.get("reference") or {}
    rc = parse(ReferenceConfig, {k: v for k, v in section.items() if v is not None}, source="run file config_yaml",
               path="reference")
    return dict(build_reference(rc, rate_hz, planned_n if rc.of_kind.run_length else 0).definition)
