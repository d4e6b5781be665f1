"""Step responses of the shipped configs on a simulated-plant profile, beside the paper's tables.

Runs each shipped config's 1 mm step (its own duration, free-running, through ``run_config``: the
same loop, controller artifact and run file as ``ieap-rt run --sim``) on the given profile for a
few seeds (on ``rig`` each seed draws another model mismatch) and prints, per config, t_s (5 %) and
PO measured on the laser channel, with the paper's measured (Table 2) and simulated (Table 3)
figures for the same controller and material::

    python tools/rig_steps.py --profile rig --seeds 1 2 3 4 5
    python tools/rig_steps.py --profile instruments --configs hinf_ipmc2

t_s is NaN ("-") when the response ends outside the 5 % band (never settles, or drifts out).
"""

from __future__ import annotations

import argparse
import math
import tempfile
from importlib import resources
from pathlib import Path

import numpy as np
import yaml

from ieap_rt.datalog import open_run
from ieap_rt.experiment_config import load_experiment
from ieap_rt.metrics import step_metrics
from ieap_rt.runner import run_config

CONFIGS = ("hinf_cpc1", "hinf_ipmc2", "hinf_ipmc3", "pi_cpc1", "pi_ipmc2", "pi_ipmc3")
MAT_NO = {"cpc1": 1, "ipmc2": 2, "ipmc3": 3}
TABLES = Path(__file__).resolve().parents[2] / "shared" / "paper" / "tables.yaml"


def _fmt(v: float, unit: str = "") -> str:
    return "-" if not math.isfinite(v) else f"{v:.3g}{unit}"


def paper_figures(kind: str, material: str) -> tuple[str, str]:
    """(Table 2 laser 't_s / PO', Table 3 't_s / PO') for the controller kind and material."""
    for p in (TABLES, Path("/work/shared/paper/tables.yaml")):
        if p.exists():
            t = yaml.safe_load(p.read_text())
            break
    else:
        return "?", "?"
    k = MAT_NO[material]
    m2 = t["table2_step_experimental"][kind]["laser"][k]
    m3 = t["table3_step_simulated"][kind][k]
    return f"{_fmt(m2[4] or math.nan)} s / {_fmt(m2[3])} %", f"{_fmt(m3[4])} s / {_fmt(m3[3])} %"


def one(name: str, profile: str, seed: int, out: Path, duration_s: float | None) -> tuple[float, float, float, str]:
    exp = load_experiment(str(resources.files("ieap_rt.configs") / f"{name}.yaml"))
    sim = dict(exp.cfg.sim, profile=profile)
    exp = exp.with_changes(sim=sim, **({"duration_s": duration_s} if duration_s else {}))
    cfg = exp.cfg
    res = run_config(exp, sim=True, out_dir=out, seed=seed, realtime=False)
    with open_run(res.path) as run:
        t, y = run.array("t_s"), run.array("laser_m")
        u = run.array("u_v")
    t0 = cfg.reference.start_s
    h = cfg.reference.amplitude_mm * 1e-3
    sel = t >= t0
    m = step_metrics(t[sel] - t0, y[sel], h)
    return m.ts_s, m.po_pct, float(np.max(np.abs(u))), res.reason


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="rig", choices=("ideal", "instruments", "rig"))
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--configs", nargs="+", default=list(CONFIGS))
    ap.add_argument("--duration", type=float, default=None, help="override the configs' duration [s]")
    a = ap.parse_args()
    print(f"profile {a.profile}, seeds {a.seeds}; t_s (5 %) / PO on the laser, peak |u|, end")
    with tempfile.TemporaryDirectory() as tmp:
        for name in a.configs:
            kind, material = name.split("_", 1)
            t2, t3 = paper_figures(kind, material)
            print(f"{name}: paper measured (Table 2) {t2}; simulated (Table 3) {t3}")
            tss, pos = [], []
            for seed in a.seeds:
                ts, po, peak, reason = one(name, a.profile, seed, Path(tmp), a.duration)
                tss.append(ts)
                pos.append(po)
                print(f"  seed {seed}: t_s {_fmt(ts, ' s')}, PO {po:.1f} %, peak |u| {peak:.2f} V, {reason}")
            ts_ok = [v for v in tss if math.isfinite(v)]
            print(f"  median t_s {_fmt(float(np.median(ts_ok)) if ts_ok else math.nan, ' s')} "
                  f"({len(tss) - len(ts_ok)} of {len(tss)} unsettled), median PO {np.median(pos):.1f} %")


if __name__ == "__main__":
    main()
