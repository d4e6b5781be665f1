"""The paper's simulated closed-loop step results (Table 3), as data.

Source: "An integrated electroactive polymer sensor-actuator: design, model-based control, and
performance characterization", Table 3 (identified actuation models in closed loop, 1 mm step, no
saturation, no noise); transcribed in shared/paper/tables.yaml of this project. Copied here so an
installed ieap-rt needs no file from the repository. Materials: 1 = cpc1, 2 = ipmc2, 3 = ipmc3.
"""

from __future__ import annotations

__all__ = ["TABLE3_COLUMNS", "TABLE3", "table3"]

TABLE3_COLUMNS = ("td_s", "tr_s", "tp_s", "po_pct", "ts_s")

TABLE3: dict[str, dict[str, tuple[float, float, float, float, float]]] = {
    "pi": {
        "cpc1": (0.053, 0.074, 0.188, 49.4, 0.781),
        "ipmc2": (0.070, 0.073, 0.201, 14.7, 0.252),
        "ipmc3": (0.054, 0.055, 0.190, 8.74, 0.404),
    },
    "hinf": {
        "cpc1": (0.023, 0.021, 0.045, 3.07, 0.036),
        "ipmc2": (0.026, 0.019, 0.047, 11.5, 0.071),
        "ipmc3": (0.021, 0.016, 0.037, 7.59, 0.042),
    },
}


def table3(kind: str, material: str) -> dict[str, float] | None:
    """The paper's figures for this controller kind and material, or None if it has none."""
    row = TABLE3.get(kind, {}).get(material)
    return None if row is None else dict(zip(TABLE3_COLUMNS, row))
