"""The plant options the measuring scripts share (tracking_table.py, learning_table.py): a model file
per material for the design, and extra keys for the simulated plant's ``sim`` section."""

from __future__ import annotations

import argparse

import yaml


def add_plant_args(ap: argparse.ArgumentParser, material_help: str) -> None:
    ap.add_argument("--material-file", action="append", default=[], help=material_help)
    ap.add_argument("--sim-extra", default="", help="YAML flow mapping added to the plant's sim section "
                                                    "(e.g. 'gain_knee_shape: algebraic')")


def plant_args(a: argparse.Namespace) -> tuple[dict[str, str], dict | None]:
    """``--material-file NAME=PATH`` as {NAME: PATH}, and ``--sim-extra`` as a mapping (None: none)."""
    bad = [x for x in a.material_file if "=" not in x]
    if bad:
        raise SystemExit(f"--material-file {bad[0]!r}: expected NAME=PATH")
    try:
        extra = yaml.safe_load("{" + a.sim_extra + "}") if a.sim_extra else None
    except yaml.YAMLError as exc:
        raise SystemExit(f"--sim-extra {a.sim_extra!r}: not a YAML flow mapping ({str(exc).splitlines()[0]})") from None
    if extra is not None and not isinstance(extra, dict):
        raise SystemExit(f"--sim-extra {a.sim_extra!r}: expected a YAML flow mapping, e.g. 'gain_knee_shape: algebraic'")
    return dict(x.split("=", 1) for x in a.material_file), extra
