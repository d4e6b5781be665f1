#!/usr/bin/env python3
"""Inverse vs observer with IEAP feedback on the simulated plant, side by side.

Runs ``ieap-rt run --sim --no-realtime`` (nice 10, one at a time) on configs built from the shipped
ones, reads the run files and prints one JSON line per run; each run file is deleted once analysed
(a 2 h run is ~7 GB). ``table --table OUT.jsonl ...`` turns such output into the markdown tables of
docs/observer.md. Parts:

``step``   1 mm step at 0.5 s, 15 s; cpc1/ipmc2/ipmc3 x hinf/pi x {laser, ieap+inverse, ieap+observer}:
           end reason, time of the first trip, tip (laser) within +-10 % of 1 mm from 1 s to 15 s,
           t_s (5 %) of the tip, RMS(estimate - laser)
``sine``   1 Hz 1 mm sine, hinf, 60 s; cpc1/ipmc2 x {laser, inverse, observer}: RMS(tip - reference)
           in % of the amplitude's RMS
``long``   1 Hz 1 mm sine, hinf, IEAP + observer (or ``--estimator inverse``), DURATION s (default 7200):
           trip or not, RMS error per period: first and last 10 min, slope of a line fit [%/h]

Usage::

    python3 tools/observer_table.py step [--seeds 1 2 3] [--profile rig]
    python3 tools/observer_table.py sine
    python3 tools/observer_table.py long --materials cpc1 ipmc2 --duration 7200 --seeds 1

``--profile rig`` runs on the simulated plant's rig-like profile (model mismatch, back-relaxation,
...; default: ``instruments``); ``--sim-extra 'KEY: VALUE, ...'`` adds keys to every run's ``sim:``
section. The plant profile is printed with every line.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
CONFIGS = REPO / "configs"


def make_config(tmp: Path, material: str, controller: str, feedback: str, estimator: str, reference: dict,
                duration_s: float, sim_extra: dict, est_extra: dict[str, dict] | None = None,
                identified: Path | None = None) -> Path:
    base = yaml.safe_load((CONFIGS / f"{controller}_{material}.yaml").read_text())
    base["feedback"] = feedback
    # the shipped config's own estimator keys stay (pi_cpc1 accepts a slower observer explicitly)
    base["estimator"] = {**(base.get("estimator") or {}), **(est_extra or {}).get(estimator, {}), "kind": estimator}
    base["reference"] = reference
    base["duration_s"] = duration_s
    base.setdefault("sim", {}).update(sim_extra)
    base.setdefault("watchdog", {})
    suffix = ""
    if identified is not None:
        # the model identified on the plant (part `identify`): the run's material (controller design,
        # observer) is the fitted file, the observer has the measured back-relaxation, and the simulated
        # strip stays the shipped material with its profile's effects
        ident = yaml.safe_load((identified / f"{material}.yaml").read_text())
        base["material"] = str((identified / ident["material"]).resolve())
        base["estimator"].update(_own_keys(estimator, ident["estimator"]))
        base["sim"]["plant_material"] = material
        suffix = "_identified"
    # a controller designed once per config name and reused (runs/controllers/NAME.npz)
    name = f"{controller}_{material}_{feedback}_{estimator}{suffix}"
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(base))
    return path


def _own_keys(estimator: str, keys: dict) -> dict:
    """The entries of ``keys`` that the estimator kind ``estimator`` takes (its schema's keys): the
    identified back-relaxation reaches the runs of a kind that models it, not the others."""
    from ieap_rt.design.estimators import estimator_kind

    own = estimator_kind(estimator).keys
    return {k: v for k, v in keys.items() if k in own}


def run(cfg: Path, seed: int, out: Path) -> tuple[int, Path | None, str]:
    """One free-running run; returns (exit code, run file, the summary line)."""
    before = set(out.glob("*.h5"))
    p = subprocess.run(["nice", "-n", "10", sys.executable, "-m", "ieap_rt.cli", "run", str(cfg), "--sim",
                        "--no-realtime", "--seed", str(seed), "--out", str(out)],
                       capture_output=True, text=True, cwd=cfg.parent)
    new = sorted(set(out.glob("*.h5")) - before)
    line = (p.stdout.strip().splitlines() or [""])[-1] if p.returncode == 0 else p.stderr.strip().splitlines()[-1]
    return p.returncode, (new[0] if new else None), line


def _cols(path: Path, names: tuple[str, ...]) -> dict[str, np.ndarray]:
    from ieap_rt.datalog import open_run

    with open_run(path) as r:
        return {n: np.asarray(r.samples[n]) for n in names} | {"_reason": r.end_reason, "_trip": r.meta.get("trip_t_s")}


def step_figures(path: Path) -> dict:
    from ieap_rt.metrics import step_metrics

    c = _cols(path, ("t_s", "ref_m", "laser_m", "est_m", "u_v"))
    t, x, est = c["t_s"], c["laser_m"], c["est_m"]
    # from 1 s to the end, the closing ramp to 0 V of a completed run (the last 10 ms) left out
    win = (t >= 1.0) & (t <= 15.0 - 0.02)
    within = bool(win.any() and np.all(np.abs(x[win] - 1e-3) <= 0.1e-3) and t[-1] >= 15.0 - 0.02)
    lo_hi = (float(x[win].min() * 1e3), float(x[win].max() * 1e3)) if win.any() else (math.nan, math.nan)
    m = step_metrics(t, x, 1e-3, t0=0.5)
    ok = np.isfinite(est) & np.isfinite(x)
    return {"end": c["_reason"], "trip_t_s": c["_trip"], "end_t_s": float(t[-1]), "tip_within_10pct": within,
            "ts_s": m.ts_s if m.settled else None, "tip_at_end_mm": float(x[-1] * 1e3),
            "tip_min_mm": lo_hi[0], "tip_max_mm": lo_hi[1],
            "rms_est_minus_laser_mm": float(np.sqrt(np.mean((est[ok] - x[ok]) ** 2)) * 1e3)}


def sine_figures(path: Path, period_s: float = 1.0, skip_s: float = 2.0, minutes: float = 10.0) -> dict:
    """Per-period RMS of tip - reference [% of the reference's RMS], read in blocks (2 h runs)."""
    from ieap_rt.datalog import open_run

    with open_run(path) as r:
        rate = r.rate_hz
        n_per = int(round(period_s * rate))
        per, est_sq, n_est = [], 0.0, 0
        cols = [r.samples[c] for c in ("ref_m", "laser_m", "est_m")]
        block = n_per * 1000
        for k in range(0, r.n_samples, block):
            ref, x, est = (c[k:k + block] for c in cols)
            m = (len(ref) // n_per) * n_per
            e = (x[:m] - ref[:m]).reshape(-1, n_per)
            per.extend(np.sqrt(np.mean(e**2, axis=1)))
            d = est - x
            d = d[np.isfinite(d)]
            est_sq += float(d @ d)
            n_est += d.size
        reason, trip, end_t = r.end_reason, r.meta.get("trip_t_s"), r.n_samples / rate
    per_a = np.asarray(per)
    ref_rms = 1e-3 / math.sqrt(2.0)
    pct = per_a / ref_rms * 100.0
    t_mid = (np.arange(pct.size) + 0.5) * period_s
    keep = t_mid >= skip_s
    pct, t_mid = pct[keep], t_mid[keep]
    nwin = max(1, int(minutes * 60 / period_s))
    slope = float(np.polyfit(t_mid / 3600.0, pct, 1)[0]) if pct.size > 10 else math.nan
    return {"end": reason, "trip_t_s": trip, "end_t_s": end_t, "rms_pct_all": float(np.sqrt(np.mean(pct**2))),
            "rms_pct_first": float(np.sqrt(np.mean(pct[:nwin] ** 2))), "rms_pct_last": float(np.sqrt(np.mean(pct[-nwin:] ** 2))),
            "slope_pct_per_h": slope, "rms_est_minus_laser_mm": math.sqrt(est_sq / n_est) * 1e3 if n_est else math.nan}


def _fmt(v: object, spec: str = ".3g") -> str:
    return "–" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def markdown(paths: list[str]) -> str:
    """The side-by-side tables from the JSON lines of earlier invocations (one row per case, the
    seeds' figures joined with '/')."""
    rows: dict[tuple, list[dict]] = {}
    for p in paths:
        for line in Path(p).read_text().splitlines():
            if line.startswith("{"):
                r = json.loads(line)
                r["profile"] = {"default": "instruments"}.get(r["profile"], r["profile"])  # before the sim had profiles
                if r.get("sim_extra"):
                    r["profile"] += " (" + ", ".join(f"{k} {v}" for k, v in r["sim_extra"].items()) + ")"
                if r.get("model") == "identified":
                    r["profile"] += ", identified model"
                if r["part"] == "identify":
                    continue
                key = (r["part"], r["profile"], r["material"], r["controller"], r["feedback"], r["estimator"], r["duration_s"])
                rows.setdefault(key, []).append(r)
    out = []
    for part in ("step", "sine", "long"):
        keys = [k for k in rows if k[0] == part]
        if not keys:
            continue
        span = part == "step" and any("tip_min_mm" in r for k in keys for r in rows[k])
        if part == "step":
            out += ["| profile | material | controller | feedback | seeds | end (trip at s) | tip within ±10 % 1–15 s | t_s 5 % [s] | tip, last sample [mm] | RMS(est − laser) [mm] |"
                    + (" tip min–max 1–15 s [mm] |" if span else ""),
                    "|---|---|---|---|---|---|---|---|---|---|" + ("---|" if span else "")]
        else:
            out += ["| profile | material | feedback | duration | seeds | end (at s) | RMS(tip − ref) [% of ref RMS] | first / last 10 min [%] | trend [%/h] | RMS(est − laser) [mm] |",
                    "|---|---|---|---|---|---|---|---|---|---|"]
        for k in keys:
            rs = sorted(rows[k], key=lambda r: r["seed"])
            fb = k[4] if k[4] == "laser" else f"ieap + {k[5]}"
            seeds = "/".join(str(r["seed"]) for r in rs)
            if any("end" not in r for r in rs):
                why = rs[0]["summary"].split(": ")[-1][:90]
                ends = f"refused at setup ({why})"
                figs = ["–"] * 4
            else:
                trip = part == "step"
                ends = "/".join(r["end"].replace("watchdog:", "") + (f" {r['trip_t_s']:.1f}" if trip and r.get("trip_t_s") else "")
                                for r in rs)
                if part == "step":
                    figs = ["/".join("yes" if r["tip_within_10pct"] else "no" for r in rs),
                            "/".join(_fmt(r["ts_s"]) for r in rs), "/".join(_fmt(r["tip_at_end_mm"]) for r in rs),
                            "/".join(_fmt(r["rms_est_minus_laser_mm"]) for r in rs)]
                    if span:
                        figs.append("/".join(f"{_fmt(r.get('tip_min_mm'))}–{_fmt(r.get('tip_max_mm'))}" for r in rs))
                else:
                    figs = ["/".join(_fmt(r["rms_pct_all"]) for r in rs),
                            "; ".join(f"{_fmt(r['rms_pct_first'])} / {_fmt(r['rms_pct_last'])}" for r in rs),
                            "/".join(_fmt(r["slope_pct_per_h"], ".2g") for r in rs),
                            "/".join(_fmt(r["rms_est_minus_laser_mm"]) for r in rs)]
            if part == "step":
                out.append(f"| {k[1]} | {k[2]} | {k[3]} | {fb} | {seeds} | {ends} | " + " | ".join(figs) + " |")
            else:
                ends = "/".join(e + (f" {r['end_t_s']:.0f}" if "end" in r else "") for e, r in zip(ends.split("/"), rs)) if "refused" not in ends else ends
                out.append(f"| {k[1]} | {k[2]} | {fb} | {k[6]:.0f} s | {seeds} | {ends} | " + " | ".join(figs) + " |")
        out.append("")
    return "\n".join(out)


def identify(material: str, out: Path, seed: int, profile: str, sim_extra: dict | None = None) -> dict:
    """The lab's identification on the simulated strip (``profile``'s effects): the round trip's
    free oscillation, sweep and fit (``tools/identify_roundtrip.py --rig-mismatch``: the profile's own
    mismatch), then a 1.5 V open-loop step held 120 s and ``identify relax`` on it with the fitted
    material. Writes ``out/<material>.yaml`` (the fitted material's path and the observer's keys)."""
    from ieap_rt.identify.relax import relaxation_from_file
    from ieap_rt.models import load_material

    if profile != "rig":
        raise SystemExit("identify: the round trip runs on the rig profile only (--profile rig)")
    rt = out / f"roundtrip_{material}"
    cmd = ["nice", "-n", "10", sys.executable, str(REPO / "tools" / "identify_roundtrip.py"), "--material", material,
           "--rig-mismatch", "--out", str(rt), "--seed", str(seed)]
    extra = {k: v for k, v in (sim_extra or {}).items() if k != "profile"}
    if extra:
        cmd += ["--sim-extra", yaml.safe_dump(extra, default_flow_style=True).strip()[1:-1]]
    if material == "cpc1":  # its slow actuator barely excites the resonance with a step (the round trip's doc)
        cmd += ["--stimulus", "burst"]
    p = subprocess.run(cmd, capture_output=True, text=True)
    fitted = rt / f"{material}_fitted.yaml"
    if not fitted.exists():
        raise SystemExit(f"identify {material}: the round trip wrote no fitted material:\n{p.stdout[-2000:]}{p.stderr[-2000:]}")
    misfit = [ln.strip() for ln in p.stdout.splitlines() if ln.strip().startswith("fitted   actuation")]
    hold = {"material": str(fitted.resolve()), "controller": {"type": "open_loop", "open_loop": {
        "signal": "step", "amplitude_v": 1.5, "start_s": 0.5}}, "u_max_v": 3.5, "duration_s": 120.0,
        "backend": {"driver": "nidaq"}, "sim": {**extra, "profile": profile, "plant_material": material}}
    cfg = out / f"hold_{material}.yaml"
    cfg.write_text(yaml.safe_dump(hold))
    runs = out / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    code, path, line = run(cfg, seed, runs)
    if code != 0 or path is None:
        raise SystemExit(f"identify {material}: the held step failed: {line}")
    r = relaxation_from_file(path, load_material(fitted))
    from ieap_rt.design.estimators.observer import BACK_RELAXATION_MAX

    if r.at_bound or not (0.0 <= r.fraction <= BACK_RELAXATION_MAX):
        raise SystemExit(f"identify {material}: the held step resolves no back-relaxation the observer can take "
                         f"(b = {r.fraction:.3g}, tau = {r.tau_s:.3g} s, at a bound: {r.at_bound})")
    ident = {"material": str(fitted.resolve().relative_to(out.resolve())),
             "estimator": {"back_relaxation_fraction": float(f"{r.fraction:.4g}"),
                           "back_relaxation_tau_s": float(f"{r.tau_s:.4g}")}}
    (out / f"{material}.yaml").write_text(
        f"# identified on the simulated strip {material}, profile {profile}, seed {seed} (tools/observer_table.py "
        f"identify)\n# {misfit[0] if misfit else ''}\n# relax: gain x{r.gain:.4g} against the fitted G(0), residual "
        f"{r.residual_rms_m * 1e6:.3g} um rms\n" + yaml.safe_dump(ident))
    return {"fitted": ident["material"], "misfit_vs_true_plant": misfit[0] if misfit else None,
            "relax_fraction": r.fraction, "relax_tau_s": r.tau_s, "relax_gain": r.gain,
            "relax_residual_um": r.residual_rms_m * 1e6}


def _feedbacks(names: list[str]) -> list[tuple[str, str]]:
    """(feedback, estimator) pairs of --feedbacks, in the table's order."""
    pairs = {"laser": ("laser", "inverse"), "inverse": ("ieap", "inverse"), "observer": ("ieap", "observer")}
    return [pairs[k] for k in ("laser", "inverse", "observer") if k in names]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("part", choices=["identify", "step", "sine", "long", "table"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--materials", nargs="+", default=None)
    ap.add_argument("--controllers", nargs="+", default=None)
    ap.add_argument("--estimator", default="observer", help="long: the estimator kind")
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--profile", default=None, choices=["ideal", "instruments", "rig"],
                    help="the simulated plant's profile (default: the sim plugin's, instruments)")
    ap.add_argument("--sim-extra", default="", help="YAML flow mapping added to every run's sim section")
    ap.add_argument("--observer", default="", help="YAML flow mapping added to every observer run's estimator section")
    ap.add_argument("--keep", action="store_true", help="keep the run files")
    ap.add_argument("--feedbacks", nargs="+", choices=("laser", "inverse", "observer"),
                    default=["laser", "inverse", "observer"], help="step, sine: which feedbacks to run")
    ap.add_argument("--identified", metavar="DIR", default=None,
                    help="identify: where to write the identified models; step, sine, long: run with them "
                         "(the fitted material and the observer's back-relaxation of DIR/<material>.yaml)")
    ap.add_argument("--table", nargs="+", metavar="JSONL", help="print the markdown tables of earlier output and exit")
    args = ap.parse_args(argv)
    if args.table:
        print(markdown(args.table))
        return 0
    sim_extra = yaml.safe_load("{" + args.sim_extra + "}") if args.sim_extra else {}
    # by the estimator kind whose runs they go to (the option names it)
    est_extra = {"observer": yaml.safe_load("{" + args.observer + "}") if args.observer else {}}
    if args.profile:
        sim_extra["profile"] = args.profile
    profile = sim_extra.get("profile", "instruments")
    tmp = Path(tempfile.mkdtemp(prefix="observer_table_"))
    out = tmp / "runs"
    out.mkdir()
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    identified = Path(args.identified).resolve() if args.identified else None
    if args.part == "identify":
        if identified is None:
            raise SystemExit("identify: give --identified DIR")
        identified.mkdir(parents=True, exist_ok=True)
        for mat in args.materials or ["cpc1", "ipmc2", "ipmc3"]:
            rec = {"part": "identify", "material": mat, "seed": args.seeds[0], "profile": profile,
                   **identify(mat, identified, args.seeds[0], profile, sim_extra)}
            print(json.dumps(rec), flush=True)
        return 0
    cases = []
    if args.part == "step":
        ref = {"kind": "step", "amplitude_mm": 1.0, "start_s": 0.5}
        for mat in args.materials or ["cpc1", "ipmc2", "ipmc3"]:
            for ctl in args.controllers or ["hinf", "pi"]:
                for fb, est in _feedbacks(args.feedbacks):
                    cases.append((mat, ctl, fb, est, ref, args.duration or 15.0, step_figures))
    elif args.part == "sine":
        ref = {"kind": "sine", "amplitude_mm": 1.0, "frequency_hz": 1.0}
        for mat in args.materials or ["cpc1", "ipmc2"]:
            for fb, est in _feedbacks(args.feedbacks):
                cases.append((mat, "hinf", fb, est, ref, args.duration or 60.0, sine_figures))
    else:
        ref = {"kind": "sine", "amplitude_mm": 1.0, "frequency_hz": 1.0}
        for mat in args.materials or ["cpc1", "ipmc2", "ipmc3"]:
            cases.append((mat, "hinf", "ieap", args.estimator, ref, args.duration or 7200.0, sine_figures))
    for mat, ctl, fb, est, ref, dur, fig in cases:
        cfg = make_config(tmp, mat, ctl, fb, est, ref, dur, sim_extra, est_extra, identified)
        for seed in args.seeds:
            code, path, line = run(cfg, seed, out)
            rec = {"part": args.part, "material": mat, "controller": ctl, "feedback": fb,
                   "estimator": est if fb == "ieap" else "-", "seed": seed, "duration_s": dur,
                   "profile": profile, "model": "identified" if identified else "table 1", "exit": code,
                   "summary": line}
            if any(k != "profile" for k in sim_extra):
                rec["sim_extra"] = {k: v for k, v in sim_extra.items() if k != "profile"}
            if path is not None:
                rec.update(fig(path))
                if not args.keep:
                    path.unlink()
            print(json.dumps(rec), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
