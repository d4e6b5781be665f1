"""Learning across periods on the simulated plant: the figures of docs/tracking.md's learning section.

For each material, frequency and feedback, runs the shipped ``configs/hinf_<material>.yaml`` (the
robust H-infinity slot; with ``ieap``: IEAP feedback through the observer, learning from the estimate;
``ieap_laser``: the same feedback, learning from the laser) with a 1 mm sine of that
frequency and ``feedforward: {learning: true}``, on the simulated plant of ``--profile`` for each
seed, and measures every run from its file with h5py alone (not the learner's own record): the RMS of
ref_raw_m - laser_m per period of the reference's cycle, from the ``--from-period``-th period on (the
worst period and the mean), the saturated fraction, and the learner's verdicts. Prints a markdown
table (worst over the seeds) and writes the figures as JSON::

    nice -n 10 python3 tools/learning_table.py --materials ipmc2 ipmc3 --freqs 1 3 --feedback laser ieap \\
        --seeds 1 2 3 --duration 60 --out /tmp/learn
    nice -n 10 python3 tools/learning_table.py --materials ipmc2 --freqs 1 --feedback laser --seeds 1 \\
        --duration 7200 --trend 600 --out /tmp/learn2h

``--trend S`` adds the per-period RMS averaged over windows of S seconds (a 2 h run's drift, if any).
``--material-file NAME=PATH`` designs, feeds forward and learns with that material file (Table 1's
model plus an identified input curve, tools/identify_roundtrip.py's ``NAME_table1_curve.yaml``); the
simulated plant stays the shipped material's (the sim's ``plant_material``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import yaml
from _plant_args import add_plant_args, plant_args

from ieap_rt.errors import IeapError
from ieap_rt.experiment_config import load_experiment
from ieap_rt.runner.run import prepare_run, run_experiment

ROOT = Path(__file__).resolve().parents[1]


def periods_h5(path: Path, from_period: int) -> dict:
    """Per-period RMS of ref_raw_m - laser_m over the cycle's whole periods, from the run file (h5py)."""
    import h5py
    import numpy as np

    with h5py.File(path, "r") as f:
        s = f["samples"]
        e = np.asarray(s["ref_raw_m"]) - np.asarray(s["laser_m"])
        flags = np.asarray(s["flags"])
        ff = json.loads(f.attrs["feedforward"])
        verdicts = f["learning/verdict"][:] if "learning" in f else np.zeros(0, int)
        end = str(f.attrs.get("end_reason", ""))
    head, n = int(ff["head_samples"]), int(ff["cycle_samples"])
    m = (e.size - head) // n
    per = np.sqrt(np.mean(e[head:head + m * n].reshape(m, n) ** 2, axis=1))
    tail = per[from_period - 1:]
    return {"file": str(path), "end_reason": end, "periods": int(m), "per_period_rms_m": per.tolist(),
            "worst_rms_m": float(tail.max()) if tail.size else float("nan"),
            "mean_rms_m": float(tail.mean()) if tail.size else float("nan"),
            "saturated_fraction": float(np.mean(flags & 1 != 0)),
            "verdicts": {str(k): int(v) for k, v in zip(*np.unique(verdicts, return_counts=True))}}


def run_one(out: Path, material: str, freq_hz: float, feedback: str, seed: int, profile: str, duration_s: float,
            from_period: int, material_file: str | None = None, sim_extra: dict | None = None) -> dict:
    name = f"hinf_{material}" + ("_observer" if feedback.startswith("ieap") else "")
    base = yaml.safe_load((ROOT / "configs" / f"{name}.yaml").read_text())
    label = f"{material}_{feedback}_{freq_hz:g}hz_learn" + ("_mf" if material_file else "")
    base["name"] = label
    base["reference"] = {"kind": "sine", "amplitude_mm": 1.0, "frequency_hz": freq_hz, "start_s": 0.0}
    base["duration_s"] = duration_s
    base["sim"] = dict(base.get("sim") or {}, profile=profile, **(sim_extra or {}))
    if material_file:  # the design's (and feedforward's, learning's) model; the plant stays the shipped strip
        base["material"] = str(Path(material_file).resolve())
        base["sim"]["plant_material"] = material
    base["feedforward"] = {"learning": True, "learn_from": "laser" if feedback == "ieap_laser" else "feedback"}
    cfg_path = out / f"{label}.yaml"
    cfg_path.write_text(yaml.safe_dump(base))
    try:  # in this process, as `ieap-rt run CONFIG --sim --seed S --no-realtime --out DIR` does
        exp = load_experiment(cfg_path)
        res_run = run_experiment(prepare_run(exp, sim=True, seed=seed, realtime=False),
                                 out_dir=out / "runs" / f"{label}_s{seed}", live=False)
    except IeapError as exc:
        return {"label": label, "seed": seed, "error": str(exc)}
    if res_run.path is None:
        return {"label": label, "seed": seed, "error": res_run.reason}
    files = [res_run.path]
    res = periods_h5(files[-1], from_period)
    res.update(label=label, material=material, freq_hz=freq_hz, feedback=feedback, seed=seed, profile=profile,
               learning_line=res_run.learning)
    return res


def trend(per: list[float], period_s: float, window_s: float) -> list[float]:
    """Mean per-period RMS [m] over consecutive windows of ``window_s``."""
    k = max(1, int(round(window_s / period_s)))
    return [sum(per[i:i + k]) / len(per[i:i + k]) for i in range(0, len(per) - k + 1, k)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--materials", nargs="+", default=["ipmc2", "ipmc3"])
    ap.add_argument("--freqs", nargs="+", type=float, default=[1.0, 3.0])
    ap.add_argument("--feedback", nargs="+", choices=["laser", "ieap", "ieap_laser"], default=["laser", "ieap"],
                    help="ieap: IEAP feedback through the observer, learning from the estimate; ieap_laser: the same "
                         "feedback, learning from the laser (feedforward.learn_from: laser)")
    ap.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3])
    ap.add_argument("--profile", default="rig")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--from-period", type=int, default=10, help="the first period measured (1-based)")
    ap.add_argument("--trend", type=float, default=0.0, help="also the mean per-period RMS over windows of S s")
    add_plant_args(ap, "NAME=PATH: design, feed forward and learn with this model (e.g. Table 1 plus an identified "
                         "input curve); the plant stays NAME's")
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    files, extra = plant_args(a)
    rows = []
    for material in a.materials:
        for freq in a.freqs:
            for fb in a.feedback:
                res = [run_one(a.out, material, freq, fb, s, a.profile, a.duration, a.from_period, files.get(material),
                               extra) for s in a.seeds]
                for r in res:
                    if a.trend and "per_period_rms_m" in r:
                        r["trend_mm"] = [x * 1e3 for x in trend(r["per_period_rms_m"], 1.0 / freq, a.trend)]
                rows.append(res)
                ok = [r for r in res if "worst_rms_m" in r]
                worst = max((r["worst_rms_m"] for r in ok), default=float("nan"))
                mean = max((r["mean_rms_m"] for r in ok), default=float("nan"))
                print(f"| {material} | {fb} | {freq:g} Hz | {100 * worst / 1e-3:.2f} % | {100 * mean / 1e-3:.2f} % | "
                      f"{', '.join(r.get('end_reason', 'setup failed') for r in res)} |", flush=True)
    (a.out / "learning_table.json").write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
