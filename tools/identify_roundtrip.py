#!/usr/bin/env python3
"""The paper's workflow on the simulated rig, end to end: identify -> design -> run.

    python3 tools/identify_roundtrip.py [--material ipmc2] [--mismatch-seed 3] [--start-seed 1]
                                        [--out DIR] [--quick]

The plant is the ``rig`` profile of the simulated plant (noise, drift, quantization, back-relaxation,
the rod's bending mode) with a model mismatch *drawn* from the design's uncertainty set (a fixed
seed, so that every run of the round trip meets the same plant). The steps, each through the
commands' own code:

1. **free oscillation**: an open-loop voltage step on that plant (``--stimulus burst``: 1 s of a sine
   at Table 1's f0, then 0 V, for cpc1 whose slow actuator barely excites its resonance with a step); f0 and xi by the damped-sinusoid
   fit (``identify freeosc``). This is how the mismatch in the resonance (``freq``, ``damping``) is
   recovered: the paper measures f0 and xi directly, the fitted Table-1 parameters cannot express them.
2. **sweep**: open-loop sines (``identify sweep``; ``--quick``: 8 frequencies, 10 s each).
   With ``--curve`` also an amplitude sweep (``sweep: {amplitudes_v: ...}``, 0.25-3.5 V at 0.5 and
   2 Hz): the actuator's input curve (:mod:`ieap_rt.identify.curve`), compared with the plant's own,
   and the sweep of step 2 corrected by its describing gain before the fit (``identify fit --curve``).
3. **fit** (``identify fit``): from a *perturbed start* (every fitted Table-1 parameter multiplied by
   e^N(0, ln 2), seeded) with f0 and xi from step 1. The mismatch in gain and slow pole is expressible
   by the fitted parameters (alpha0_a, d, ...) and is recovered here.
4. **compare**: the fitted model's responses G = X/U and H = I/X against the true plant's (the sim's
   own discrete plant, ZOH removed) over the swept band, and the shipped Table-1 model's for scale.
   Pass: within 0.5 dB and 3 deg. What the model cannot express stays as a residual: the
   back-relaxation (a pole-zero pair near 0.1 rad/s: ~1 deg of phase at 0.2 Hz) and the rod's bending
   mode (120 Hz: < 0.01 dB in band).
5. **design and run**: the H-infinity design of ``configs/hinf_<material>.yaml`` (its weights, or
   the shipped material's default weights, for both) on the fitted material and on the shipped one; each controller's 1 mm step (laser feedback) on the same plant,
   the 5 % settling time and overshoot from the run files. Pass: the fitted design settles at least
   as fast.

Prints every figure; exit 0 when both criteria pass, 1 otherwise. Runs niced on a shared machine:
a full sweep is ~10 minutes of simulated time (about a minute of wall time here).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
import time
from pathlib import Path

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from ieap_rt.config import parse  # noqa: E402
from ieap_rt.design.build import design  # noqa: E402
from ieap_rt.experiment_config import Experiment, ExperimentConfig, resolve_config, load_experiment  # noqa: E402
from ieap_rt.metrics import step_metrics  # noqa: E402
from ieap_rt.identify.command import fitted_material_text, format_fit, format_freeosc  # noqa: E402
from ieap_rt.identify.fit import FITTED, fit_sweep, misfit_figures  # noqa: E402
from ieap_rt.identify.freeosc import free_oscillation_from_file  # noqa: E402
from ieap_rt.identify.materialfile import material_yaml, write_new  # noqa: E402
from ieap_rt.identify.plot import plot_fit  # noqa: E402
from ieap_rt.identify.response import actuation_response, sensing_response  # noqa: E402
from ieap_rt.identify.sweep import run_sweep, zoh_factor  # noqa: E402
from ieap_rt.identify.sweepfile import dump_sweep  # noqa: E402
from ieap_rt.models import load_material  # noqa: E402
from ieap_rt.materials import path_of  # noqa: E402
from ieap_rt.rt.setup import replace_plan  # noqa: E402
from ieap_rt.runner import prepare_run, run_config, run_experiment  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
TOL_DB, TOL_DEG = 0.5, 3.0
#: the amplitude sweep of ``--curve``: two low frequencies away from the resonance, 0.25 V (the
#: linear reference) to u_max
CURVE_FREQS_HZ = (0.5, 2.0)
CURVE_AMPS_V = (0.25, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5)


def _cfg(data: dict, name: str) -> Experiment:
    cfg = parse(ExperimentConfig, data, source=f"<roundtrip {name}>")
    return resolve_config(dataclasses.replace(cfg, name=name, source=f"<roundtrip {name}>"))


def knee_map(knee_v: float, shape: str = "tanh"):
    """The sim's N (drivers/sim.py): k tanh(V/k), or V / sqrt(1 + (V/k)^2) (``algebraic``)."""
    if knee_v <= 0:
        return lambda v: np.asarray(v, float)
    if shape == "algebraic":
        return lambda v: np.asarray(v, float) / np.sqrt(1.0 + (np.asarray(v, float) / knee_v) ** 2)
    return lambda v: knee_v * np.tanh(np.asarray(v, float) / knee_v)


def describing_gain(knee_v: float, amplitude_v: float, shape: str = "tanh") -> float:
    """The fundamental's gain of the sim's N for a sine of ``amplitude_v`` (1 when linear)."""
    if knee_v <= 0:
        return 1.0
    th = np.linspace(0.0, 2.0 * math.pi, 4001)[:-1]
    v = amplitude_v * np.sin(th)
    return float(2.0 * np.mean(knee_map(knee_v, shape)(v) * np.sin(th)) / amplitude_v)


def true_responses(material, sim: dict, freqs_hz: np.ndarray, rate_hz: float,
                   amplitude_v: float) -> tuple[np.ndarray, np.ndarray]:
    """G = X/U and H = I/X of the sim's own plant (its exact discrete form, the DAC's hold removed).

    With the rig profile's gain nonlinearity N (ipmc3) the plant is N followed by a linear part; a
    sine of the sweep's amplitude then sees N's describing gain, exactly, on the fundamental."""
    from ieap_rt.experiment_config import LabConfig
    from ieap_rt.rt.backend import BackendSetup, load_backend

    cls = load_backend("sim")
    be = cls(BackendSetup(rate_hz=rate_hz, lab=LabConfig(), material=material, seed=0, source="<roundtrip>"),
             parse(cls.options_schema, sim, source="<roundtrip>", path="sim"))
    A, B2, C, D2 = be.discrete_plant_2()  # inputs [N(V), V]
    n_gain = describing_gain(be.effects.gain_knee_v, amplitude_v, be.effects.gain_knee_shape)
    B = B2[:, :1] * n_gain + B2[:, 1:]
    D = D2[:, :1] * n_gain + D2[:, 1:]
    z = np.exp(2j * math.pi * freqs_hz / rate_hz)
    P = np.array([(C @ np.linalg.solve(zk * np.eye(A.shape[0]) - A, B) + D).ravel() for zk in z])
    return P[:, 0] / zoh_factor(freqs_hz, rate_hz), P[:, 1] / P[:, 0]


def worst(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    r = a / b
    return float(np.max(np.abs(20 * np.log10(np.abs(r))))), float(np.max(np.abs(np.degrees(np.angle(r)))))


def step_run(prep, out: Path, label: str):
    res = run_experiment(prep, out_dir=out, live=False)
    from ieap_rt.datalog.reader import open_run

    with open_run(res.path) as r:
        t, x, u = r.array("t_s"), r.array("laser_m"), r.array("u_v")
    ref = prep.cfg.reference
    sm = step_metrics(t, x, ref.amplitude_mm * 1e-3, t0=ref.start_s)
    return res, sm, float(np.max(np.abs(u)))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--material", default="ipmc2")
    ap.add_argument("--mismatch-seed", type=int, default=3, help="seed of the plant's drawn mismatch")
    ap.add_argument("--rig-mismatch", action="store_true",
                    help="the rig profile's own fixed mismatch instead of a draw (docs/observer.md's identified model)")
    ap.add_argument("--sim-extra", default="", help="YAML flow mapping added to the plant's sim section "
                                                    "(e.g. 'gain_knee_v: 0')")
    ap.add_argument("--start-seed", type=int, default=1, help="seed of the fit's perturbed start")
    ap.add_argument("--seed", type=int, default=11, help="seed of the runs' noise")
    ap.add_argument("--out", default="runs/roundtrip")
    ap.add_argument("--quick", action="store_true", help="8 frequencies of 10 s (a check, not the criterion)")
    ap.add_argument("--curve", action="store_true",
                    help="also an amplitude sweep (0.25-3.5 V at 0.5 and 2 Hz): the actuator's input curve, fitted "
                         "first (identify fit --curve); writes NAME_table1_curve.yaml too (Table 1 plus that curve)")
    ap.add_argument("--stimulus", choices=("step", "burst"), default="step",
                    help="free oscillation after a 2 V step, or after 1 s of a 2 V sine at Table 1's f0 "
                         "(a burst: for an actuator slower than its resonance, cpc1)")
    args = ap.parse_args(argv)
    t_all = time.monotonic()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    name = args.material
    shipped = load_material(name)
    sim = {"profile": "rig"} if args.rig_mismatch else {"profile": "rig", "mismatch": {"draw": True, "seed": args.mismatch_seed}}
    if args.sim_extra:
        import yaml

        sim.update(yaml.safe_load("{" + args.sim_extra + "}"))
    base = {"material": str(path_of(name)), "sim": sim, "backend": {"driver": "nidaq"}}

    # the plant
    probe = prepare_run(_cfg({**base, "controller": {"type": "open_loop"}}, "probe"), sim=True, seed=args.seed)
    be = probe.backend_cls(probe.backend_setup, probe.backend_options)
    print(f"plant: {name}, {be.describe()}")

    # 1. free oscillation: an open-loop step of 2 V at 0.5 s
    if args.stimulus == "step":
        stim = {"signal": "step", "amplitude_v": 2.0, "start_s": 0.5}
    else:
        stim = {"signal": "sine", "amplitude_v": 2.0, "frequency_hz": shipped.natural_frequency_hz, "start_s": 0.5,
                "stop_s": 1.5}
    step = _cfg({**base, "duration_s": 3.5, "controller": {"type": "open_loop", "open_loop": stim}},
                f"{name}_freeosc")
    res = run_config(step, sim=True, out_dir=out / "runs", seed=args.seed)
    assert res.path is not None and res.reason == "completed", res.reason
    fo = free_oscillation_from_file(res.path)
    print("\n1. " + format_freeosc(str(res.path), fo))
    pert = getattr(getattr(be, "effects", None), "mismatch", None)
    if pert is not None:
        print(f"   true plant: f0 = {shipped.natural_frequency_hz * pert.freq:.4g} Hz, xi = "
              f"{shipped.damping_ratio * pert.damping:.4g} (Table 1 x mismatch {pert.describe()})")

    # 2. sweep
    sweep = {} if not args.quick else {"n_frequencies": 8, "min_duration_s": 10.0}
    scfg = _cfg({**base, "controller": {"type": "open_loop"}, "sweep": sweep}, f"{name}_roundtrip")
    t0 = time.monotonic()
    print("\n2. sweep")
    sw, paths = run_sweep(scfg, sim=True, out_dir=out, seed=args.seed)
    sweep_path = out / f"{name}_roundtrip_sweep.yaml"
    write_new(sweep_path, dump_sweep(sw), force=True, what="sweep file")
    print(f"   {len(sw.points)} frequencies, {len(paths)} runs, {time.monotonic() - t0:.0f} s wall; {sweep_path}")

    cfit = None
    if args.curve:  # 2b. the amplitude sweep and the input curve, as identify fit --curve does
        from ieap_rt.identify.curve import fit_curve, format_curve, linearize_sweep

        asweep = {"frequencies_hz": list(CURVE_FREQS_HZ), "amplitudes_v": list(CURVE_AMPS_V),
                  "min_duration_s": 10.0 if args.quick else 30.0}
        acfg = _cfg({**base, "controller": {"type": "open_loop"}, "sweep": asweep}, f"{name}_amplitudes")
        t0 = time.monotonic()
        asw, apaths = run_sweep(acfg, sim=True, out_dir=out, seed=args.seed + 100)
        asweep_path = out / f"{name}_amplitudes_sweep.yaml"
        write_new(asweep_path, dump_sweep(asw), force=True, what="sweep file")
        cfit = fit_curve(asw, where=str(asweep_path))
        print(f"\n2b. amplitude sweep: {len(apaths)} runs, {time.monotonic() - t0:.0f} s wall; {asweep_path}")
        print("   " + format_curve(cfit, str(asweep_path)).replace("\n", "\n   "))
        knee, shape = be.effects.gain_knee_v, be.effects.gain_knee_shape
        v = np.linspace(0.05, 3.5, 200)
        true_n = knee_map(knee, shape)(v) / describing_gain(knee, CURVE_AMPS_V[0], shape)
        err = np.max(np.abs(cfit.curve.n(v) - true_n) / true_n)
        what = "linear" if knee <= 0 else (f"{knee:g} tanh(V/{knee:g})" if shape == "tanh" else
                                           f"V/sqrt(1 + (V/{knee:g})^2)")
        print(f"   against the plant's own curve ({what}, scaled to its gain at {CURVE_AMPS_V[0]:g} V): worst "
              f"{100 * err:.2f} % over 0.05-3.5 V")
        sw = linearize_sweep(sw, cfit.curve)

    # 3. fit from a perturbed start, f0 and xi from the free oscillation
    rng = np.random.default_rng(args.start_seed)
    start = shipped.replace(**{n: getattr(shipped, n) * math.exp(rng.normal(0.0, math.log(2.0))) for n in FITTED})
    start = start.replace(natural_frequency_hz=fo.natural_frequency_hz, damping_ratio=fo.damping_ratio)
    start_path = out / f"{name}_start.yaml"
    write_new(start_path, material_yaml(dataclasses.replace(start, name=f"{name}_start"),
                                        [f"the round trip's perturbed start (seed {args.start_seed})"], {}),
              force=True, what="start material")
    fit = fit_sweep(sw, start)
    misfit = misfit_figures(fit.material, sw)
    fitted_path = out / f"{name}_fitted.yaml"
    write_new(fitted_path, fitted_material_text(fit, name=f"{name}_fitted", sweep_path=str(sweep_path),
                                                start_where=f"start values from {start_path}",
                                                freeosc=(str(res.path), fo), misfit=misfit,
                                                curve=None if cfit is None else (str(asweep_path), cfit)),
              force=True, what="material file")
    if cfit is not None:  # Table 1's linear model with the identified curve: what learning may start from
        t1c = out / f"{name}_table1_curve.yaml"
        c = cfit.curve
        write_new(t1c, material_yaml(dataclasses.replace(shipped, name=f"{name}_table1_curve",
                                                         input_curve_v=c.knots_v, input_curve_n_v=c.values_v),
                                     [(f"Table 1's {name} (the shipped file, unchanged) plus the input curve fitted "
                                       f"from the amplitude sweep {asweep_path} (tools/identify_roundtrip.py --curve).")],
                                     {"input_curve_v": "FITTED: the amplitude sweep", "input_curve_n_v": "FITTED"}),
                  force=True, what="material file")
        print(f"   wrote {t1c} (Table 1 plus the identified curve)")
    plot_fit(sw, [("start", start), ("fitted", fit.material), ("Table 1", shipped)], out / f"{name}_fitted.png")
    print("\n3. " + format_fit(fit, sw, str(sweep_path), misfit_figures(start, sw), misfit))
    print(f"   wrote {fitted_path} and {out / f'{name}_fitted.png'}")
    fitted = load_material(fitted_path)

    # 4. against the true plant over the swept band
    f = np.logspace(math.log10(sw.freqs_hz[0]), math.log10(sw.freqs_hz[-1]), 200)
    Gt, Ht = true_responses(shipped, sim, f, scfg.cfg.rate_hz, sw.amplitude_v)
    w = 2 * math.pi * f
    from ieap_rt.inputcurve import curve_of

    def df(m) -> float:  # a model with an input curve: its fundamental at the sweep's amplitude
        c = curve_of(m)
        return 1.0 if c is None else c.describing_gain(sw.amplitude_v)

    rows = [(label, worst(actuation_response(m, w) * df(m), Gt), worst(sensing_response(m, w), Ht))
            for label, m in (("fitted", fitted), ("start", start), ("Table 1", shipped))]
    print(f"\n4. responses against the true plant, {f[0]:.3g}-{f[-1]:.3g} Hz (200 frequencies): worst |error|")
    for label, (ga, gp), (ha, hp) in rows:
        print(f"   {label:8s} actuation G {ga:7.3f} dB {gp:6.2f} deg   sensing H {ha:7.3f} dB {hp:6.2f} deg")
    (ga, gp), (ha, hp) = rows[0][1], rows[0][2]
    ok_fit = max(ga, ha) <= TOL_DB and max(gp, hp) <= TOL_DEG
    print(f"   criterion: within {TOL_DB} dB and {TOL_DEG} deg: {'PASS' if ok_fit else 'FAIL'}")

    # 5. design on each material, a 1 mm step on the same plant
    hinf = load_experiment(REPO / "configs" / f"hinf_{name}.yaml")
    # the same weights for both designs: the shipped material's defaults (a material of another name,
    # as the fitted one is, would otherwise get ipmc2's; see ieap_rt.design.controllers.weights.default_weights)
    from ieap_rt.design.controllers.weights import default_weights

    from ieap_rt.design.controllers.hinf import HinfConfig

    # the mixed-sensitivity design itself (the config's slot runs a fixed-structure controller, whose
    # numbers do not depend on the material file: it would be the same controller twice)
    we, wu = default_weights(name)
    ctl = dataclasses.replace(hinf.cfg.controller, type="hinf", section=HinfConfig(we=we, wu=wu), path=None)
    hinf = hinf.replace(controller=ctl)
    run_exp = hinf.replace(sim=sim, duration_s=4.0, name=f"{name}_step")
    print(f"\n5. H-infinity designs ({hinf.cfg.source}), 1 mm step at {hinf.cfg.reference.start_s:g} s on the plant, "
          "laser feedback")
    results = {}
    for label, mat in (("Table 1", str(path_of(name))), ("fitted", str(fitted_path))):
        d = design(hinf.replace(material=mat, name=f"{name}_{label.replace(' ', '')}"))
        art = d.artifact
        prep = prepare_run(run_exp, sim=True, seed=args.seed)  # the plant's material; the controller swapped in
        prep = dataclasses.replace(prep, controller=art)
        prep = replace_plan(prep, ctrl=(art.A, art.B, art.C, art.D), ctrl_L=np.asarray(art.L, float).reshape(-1, 1))
        rres, sm, peak = step_run(prep, out / "runs", label)
        results[label] = sm
        design_ts = d.evaluation.limited.metrics.ts_s
        print(f"   {label:8s} design t_s {design_ts:.3f} s (on its own model) | on the plant: t_s {sm.ts_s:.3f} s, "
              f"PO {sm.po_pct:.1f} %, t_r {sm.tr_s:.3f} s, peak |u| {peak:.2f} V ({rres.reason}; {rres.path})")
    a, b = results["fitted"].ts_s, results["Table 1"].ts_s
    ok_step = math.isfinite(a) and (not math.isfinite(b) or a <= b)
    print(f"   criterion: the fitted design settles at least as fast: {a:.3f} s vs {b:.3f} s: "
          f"{'PASS' if ok_step else 'FAIL'}")
    print(f"\nround trip: {'PASS' if ok_fit and ok_step else 'FAIL'} ({time.monotonic() - t_all:.0f} s wall)")
    return 0 if ok_fit and ok_step else 1


if __name__ == "__main__":
    sys.exit(main())
