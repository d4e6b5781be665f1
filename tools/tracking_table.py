"""Tracking with and without feedforward on the simulated plant: the figures of docs/tracking.md.

For each material and reference, runs the shipped ``configs/hinf_<material>.yaml`` (the robust
H-infinity slot) with the reference replaced, on the simulated plant of ``--profile`` for
``--seeds`` seeds, measures it with ``ieap-rt report --json`` and recomputes the RMS error from the
run file with h5py (independently of the report's code). Prints a markdown table (worst over the
seeds) and writes the figures as JSON::

    nice -n 10 python3 tools/tracking_table.py --materials ipmc2 ipmc3 --profile rig --out /tmp/track
    nice -n 10 python3 tools/tracking_table.py --materials ipmc2 --no-feedforward --out /tmp/track0
    nice -n 10 python3 tools/tracking_table.py --materials ipmc2 --material-file ipmc2=runs/fit/ipmc2.yaml ...

``--material-file NAME=PATH`` designs the controller and the feedforward with that material file (a
model identified on the plant, ``ieap-rt identify fit``) while the simulated plant stays the shipped
material's (the sim's ``plant_material`` option).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

import yaml
from _plant_args import add_plant_args, plant_args

from ieap_rt.references import reference_kind

ROOT = Path(__file__).resolve().parents[1]
REFS = {
    "step": {"kind": "step", "amplitude_mm": 1.0, "start_s": 0.5},
    "sine_0.5hz": {"kind": "sine", "amplitude_mm": 1.0, "frequency_hz": 0.5, "start_s": 0.0},
    "sine_1hz": {"kind": "sine", "amplitude_mm": 1.0, "frequency_hz": 1.0, "start_s": 0.0},
    "sine_2hz": {"kind": "sine", "amplitude_mm": 1.0, "frequency_hz": 2.0, "start_s": 0.0},
    "sine_3hz": {"kind": "sine", "amplitude_mm": 1.0, "frequency_hz": 3.0, "start_s": 0.0},
    "random_0.1-2hz": {"kind": "random", "band_hz": [0.1, 2.0], "peak_mm": 1.0, "seed": 2018},
    "random_0.1-3hz": {"kind": "random", "band_hz": [0.1, 3.0], "peak_mm": 1.0, "seed": 2018},
    "random_0.1-4hz": {"kind": "random", "band_hz": [0.1, 4.0], "peak_mm": 1.0, "seed": 2018},
}


def _analysis(label: str) -> str:
    """The analysis of a reference of REFS (its kind's: step, sine, random), which figures it has."""
    return reference_kind(REFS[label]["kind"]).analysis


def _rms_h5(path: Path) -> dict:
    """RMS of ref_raw_m - laser_m recomputed from the run file (h5py only): over the sine's whole
    periods from its start, over the whole run otherwise; and the saturated fraction."""
    import h5py
    import numpy as np

    with h5py.File(path, "r") as f:
        s = f["samples"]
        e = np.asarray(s["ref_raw_m"]) - np.asarray(s["laser_m"])
        flags = np.asarray(s["flags"])
        u_ff = np.asarray(s["u_ff_v"]) if "u_ff_v" in s else np.zeros(0)
        ref = json.loads(f.attrs["reference"])
    n = e.size
    if reference_kind(ref["kind"]).periodic_sine:
        k0, p = int(ref["start_sample"]), int(ref["period_samples"])
        m = (n - k0) // p
        e = e[k0:k0 + m * p]
    return {"rms_m": float(np.sqrt(np.mean(e * e))), "saturated_fraction": float(np.mean(flags & 1 != 0)),
            "peak_u_ff_v": float(np.max(np.abs(u_ff))) if u_ff.size else 0.0}


def run_one(out: Path, material: str, rname: str, seed: int, profile: str, feedforward: bool,
            material_file: str | None, duration_s: float, sim_extra: dict | None = None) -> dict:
    base = yaml.safe_load((ROOT / "configs" / f"hinf_{material}.yaml").read_text())
    label = f"{material}_{rname}_{'ff' if feedforward else 'fb'}{'_id' if material_file else ''}"
    base["name"] = label
    base["reference"] = REFS[rname]
    base["duration_s"] = 15.0 if _analysis(rname) == "step" else duration_s
    base["sim"] = dict(base.get("sim") or {}, profile=profile, **(sim_extra or {}))
    base["feedforward"] = {"enabled": feedforward, "accept_saturation": True}
    if material_file:
        base["material"] = str(Path(material_file).resolve())
        base["sim"]["plant_material"] = material
    cfg = out / f"{label}.yaml"
    cfg.write_text(yaml.safe_dump(base))
    runs = out / "runs" / f"{label}_s{seed}"
    p = subprocess.run([sys.executable, "-m", "ieap_rt.cli", "run", str(cfg), "--sim", "--seed", str(seed), "--out",
                        str(runs), "--no-realtime"], cwd=out, capture_output=True, text=True)
    files = sorted(runs.glob("*.h5"))
    if p.returncode != 0 or not files:
        return {"label": label, "seed": seed, "error": (p.stderr or p.stdout).strip().splitlines()[-1:]}
    rep = subprocess.run([sys.executable, "-m", "ieap_rt.cli", "report", str(files[-1]), "--json"], cwd=out,
                         capture_output=True, text=True)
    obj = json.loads(rep.stdout)
    obj = obj[0] if isinstance(obj, list) else obj
    mt = obj.get("metrics", obj)
    return {"label": label, "material": material, "reference": rname, "seed": seed, "feedforward": feedforward,
            "identified": bool(material_file), "file": str(files[-1]), "metrics": mt, "h5": _rms_h5(files[-1])}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--materials", nargs="+", default=["ipmc2", "ipmc3"])
    ap.add_argument("--references", nargs="+", default=list(REFS))
    ap.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3])
    ap.add_argument("--profile", default="rig")
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--no-feedforward", action="store_true")
    add_plant_args(ap, "NAME=PATH: design with this model")
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    files, extra = plant_args(a)
    results = []
    for mat in a.materials:
        for rname in a.references:
            for seed in a.seeds:
                r = run_one(a.out, mat, rname, seed, a.profile, not a.no_feedforward, files.get(mat), a.duration,
                            extra)
                results.append(r)
                print(json.dumps({k: r.get(k) for k in ("label", "seed", "error")} | _figure(r)), flush=True)
    (a.out / "tracking.json").write_text(json.dumps(results, indent=1))
    print(table(results))
    return 0


def _figure(r: dict) -> dict:
    m = r.get("metrics") or {}
    analysis = _analysis(r["reference"]) if "reference" in r else ""
    if analysis == "sine":
        return {"rms_pct": m.get("rms_error_pct"), "h5_rms_pct": r["h5"]["rms_m"] * 1e5 if "h5" in r else None,
                "sat": r.get("h5", {}).get("saturated_fraction")}
    if analysis == "step":
        return {"ts_s": m.get("ts_s"), "po_pct": m.get("po_pct"), "sat": r.get("h5", {}).get("saturated_fraction")}
    return {"rms_mm": m.get("rms_error_mm"), "h5_rms_mm": r["h5"]["rms_m"] * 1e3 if "h5" in r else None,
            "sat": r.get("h5", {}).get("saturated_fraction")}


def table(results: list[dict]) -> str:
    """Worst over the seeds, per material and reference."""
    rows: dict[tuple, list] = {}
    for r in results:
        if "metrics" in r:
            rows.setdefault((r["material"], r["reference"]), []).append(_figure(r))
    lines = ["| material | reference | worst (report) | worst (h5py) | saturated |", "|---|---|---|---|---|"]
    for (mat, ref), figs in rows.items():
        def worst(key, figs=figs):
            v = [f[key] for f in figs if f.get(key) is not None and math.isfinite(f[key])]
            return max(v) if v else math.nan
        sat = worst("sat")
        if _analysis(ref) == "sine":
            lines.append(f"| {mat} | {ref} | {worst('rms_pct'):.2f} % | {worst('h5_rms_pct'):.2f} % | {sat:.1%} |")
        elif _analysis(ref) == "step":
            lines.append(f"| {mat} | {ref} | t_s {worst('ts_s'):.3f} s, PO {worst('po_pct'):.1f} % | | {sat:.1%} |")
        else:
            lines.append(f"| {mat} | {ref} | {worst('rms_mm'):.4f} mm | {worst('h5_rms_mm'):.4f} mm | {sat:.1%} |")
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
