"""``ieap-rt identify ...``: the identification commands (what the CLI calls).

- ``youngs CSV --length-mm L --width-mm W --thickness-um T``: Young's modulus (eq. 11)
- ``freeosc RUN.h5|CSV [--start S]``: natural frequency and damping ratio
- ``relax RUN.h5 [--material M]``: back-relaxation of a held open-loop step (:mod:`.relax`)
- ``sweep CONFIG [--sim] [--out DIR]``: frequency responses (:mod:`.sweep`)
- ``fit SWEEP [--material START.yaml] [--curve AMPLITUDE_SWEEP] --out FITTED.yaml``: the model's
  parameters (:mod:`.fit`), and with ``--curve`` the actuator's static input curve (:mod:`.curve`)

Every user mistake is one line and exit 2; nothing is overwritten without ``--force``.
"""

from __future__ import annotations

import dataclasses
import math
from datetime import datetime, timezone
from pathlib import Path

from ..errors import ConfigError, IdentifyError
from ..materials import Material
from ..models import load_material
from .fit import LITERATURE, SYMBOLS, FitResult, fit_sweep, misfit_figures
from .curve import CurveFit
from .freeosc import FreeOscillation, free_oscillation_from_file
from .materialfile import material_yaml, write_new
from .relax import Relaxation, relaxation_from_file
from .sweepfile import SweepFile, load_sweep
from .youngs import DIMENSION_RANGE_M, youngs_from_csv

__all__ = ["youngs_command", "freeosc_command", "relax_command", "format_relax", "fit_command", "format_fit",
           "format_freeosc", "fitted_material_text", "start_material"]


def _dimension(value: float | None, flag: str, scale: float, unit: str) -> float:
    """A strip's dimension given in ``unit`` (``scale`` m per unit), within DIMENSION_RANGE_M."""
    lo, hi = (b / scale for b in DIMENSION_RANGE_M)
    if value is None or not (math.isfinite(value) and value > 0):
        raise ConfigError(f"{flag}: must be a finite number > 0, got {value}")
    if not lo <= value <= hi:
        raise ConfigError(f"{flag}: must be from {lo:g} to {hi:g} {unit} (a bench strip), got {value:g}")
    return value * scale


def _uncertainty(value: float, flag: str, of: float, of_flag: str, scale: float) -> float:
    if not (math.isfinite(value) and 0 <= value <= of):
        raise ConfigError(f"{flag}: must be a finite number from 0 to {of_flag} ({of:g}), got {value:g}")
    return value * scale


def youngs_command(csv: str, *, length_mm: float, width_mm: float, thickness_um: float,
                   length_std_mm: float = 0.0, width_std_mm: float = 0.0, thickness_std_um: float = 0.0) -> int:
    """Print Y with its uncertainty; returns 0."""
    length_m = _dimension(length_mm, "--length-mm", 1e-3, "mm")
    width_m = _dimension(width_mm, "--width-mm", 1e-3, "mm")
    thickness_m = _dimension(thickness_um, "--thickness-um", 1e-6, "um")
    r = youngs_from_csv(
        csv, length_m=length_m, width_m=width_m, thickness_m=thickness_m,
        length_std_m=_uncertainty(length_std_mm, "--length-std-mm", length_mm, "--length-mm", 1e-3),
        width_std_m=_uncertainty(width_std_mm, "--width-std-mm", width_mm, "--width-mm", 1e-3),
        thickness_std_m=_uncertainty(thickness_std_um, "--thickness-std-um", thickness_um, "--thickness-um", 1e-6),
    )
    print(
        f"{csv}: Young's modulus Y = {r.youngs_modulus_pa / 1e6:.4g} MPa +- {r.std_pa / 1e6:.2g} MPa (1 sd; 95 %: "
        f"{r.ci95_pa[0] / 1e6:.4g}-{r.ci95_pa[1] / 1e6:.4g} MPa)\n"
        f"  {r.n_points} points: stiffness P/sigma = {r.stiffness_n_m:.5g} +- {r.stiffness_std_n_m:.2g} N/m, "
        f"intercept {r.intercept_n * 1e3:.3g} mN, R^2 = {r.r_squared:.5f}; I_y = {r.area_moment_m4:.4g} m^4\n"
        f"  material file: youngs_modulus_pa: {r.youngs_modulus_pa:.4g}"
    )
    return 0


def format_freeosc(path: str, r: FreeOscillation) -> str:
    """The free-oscillation figures as the lab reads them."""
    check = "agrees" if r.agree else "DISAGREES (> 20 %): check the record (noise, a drifting baseline, too few periods)"
    return (
        f"{path}: free oscillation from {r.start_s:.4g} s ({r.n_samples} samples, {r.baseline} baseline)\n"
        f"  natural frequency f0 = {r.natural_frequency_hz:.4g} +- {r.natural_frequency_std_hz:.2g} Hz, damping ratio "
        f"xi = {r.damping_ratio:.4g} +- {r.damping_ratio_std:.2g} (damped {r.damped_frequency_hz:.4g} Hz, "
        f"amplitude {r.amplitude_m * 1e3:.3g} mm, residual {r.residual_rms_m * 1e6:.3g} um rms)\n"
        f"  logarithmic decrement over {r.n_peaks} extrema: xi = {r.logdec_damping_ratio:.4g}, f0 = "
        f"{r.logdec_natural_frequency_hz:.4g} Hz: {check}\n"
        f"  material file: natural_frequency_hz: {r.natural_frequency_hz:.4g}, damping_ratio: {r.damping_ratio:.4g}"
    )


def freeosc_command(path: str, *, start_s: float | None = None, baseline: str = "auto") -> int:
    """Print f0 and xi of a free response; returns 0."""
    if start_s is not None and not math.isfinite(start_s):
        raise ConfigError(f"--start: must be a finite number of seconds, got {start_s}")
    r = free_oscillation_from_file(path, start_s=start_s, baseline=baseline)  # type: ignore[arg-type]
    print(format_freeosc(path, r))
    return 0


def format_relax(path: str, r: Relaxation, material: str) -> str:
    """The back-relaxation figures as the lab reads them (the config line is :func:`relax_command`'s)."""
    gain = ("agrees" if abs(r.gain - 1.0) <= 0.05 else
            "DIFFERS by more than 5 %: the observer holds the tip where its model's gain puts it; fit the material on a "
            "sweep of this strip (identify sweep, identify fit) or check the amplitude against the sweep's")
    return (
        f"{path}: back-relaxation under {r.held_v:.3g} V (median while on) for {r.duration_s:.4g} s ({r.n_samples} "
        f"valid laser samples), model {material}\n"
        f"  fraction b = {r.fraction:.4g}, time constant tau = {r.tau_s:.4g} s (+- {r.fraction_std:.2g}, "
        f"{r.tau_std_s:.2g} s from the laser noise alone: the model's own error is not in them; residual "
        f"{r.residual_rms_m * 1e6:.3g} um rms)\n"
        f"  gain against the material's G(0): x{r.gain:.4g}: {gain}"
    )


def _run_material_and_stimulus(p: Path) -> tuple[str | None, str | None, str]:
    """From a run file: its material as the run loaded it (path or name), the material's name, and
    what drove it ('open-loop step', or what else)."""
    import yaml

    from ..datalog.reader import open_run

    with open_run(p) as run:
        text = run.meta.get("config_yaml") or ""
        name = run.meta.get("material")
    try:
        cfg = (yaml.safe_load(text) or {}) if text else {}
    except yaml.YAMLError:
        cfg = {}
    from ..design.controllers.openloop import KIND as OPEN_LOOP

    ctl = cfg.get("controller") if isinstance(cfg, dict) else None
    kind = ctl.get("type") if isinstance(ctl, dict) else None
    ol = ctl.get(OPEN_LOOP.name) if isinstance(ctl, dict) else None
    signal = (ol or {}).get("signal", "zero") if isinstance(ol, (dict, type(None))) else None
    stimulus = "open-loop step" if kind == OPEN_LOOP.name and signal == "step" else (
        f"open-loop {signal}" if kind == OPEN_LOOP.name else f"a {kind or 'unknown'} controller in closed loop")
    material = cfg.get("material") if isinstance(cfg, dict) else None
    return (str(material) if material else None), (str(name) if name else None), stimulus


def relax_command(path: str, *, material: str | None = None) -> int:
    """Print the back-relaxation of a held open-loop step: 0 with the config line, 1 when the record
    resolves none (no line to copy)."""
    p = Path(path)
    if not p.exists():
        raise ConfigError(f"{p}: no such run file")
    if p.suffix.lower() not in (".h5", ".hdf5"):
        raise ConfigError(f"{p}: not a run file (.h5)")
    run_material, run_name, stimulus = _run_material_and_stimulus(p)
    if stimulus != "open-loop step":
        raise ConfigError(f"{p}: the record is driven by {stimulus}; identify relax needs an open-loop voltage step "
                          "held for several tau (controller: {type: open_loop, open_loop: {signal: step, ...}})")
    if material is None:
        if not run_material:
            raise ConfigError(f"{p}: the run file names no material: give --material")
        try:
            mat = load_material(run_material)
        except ConfigError:
            raise ConfigError(f"{p}: the run's material {run_material} does not load from here (a path relative to "
                              "where the run was started?): give --material") from None
        if run_name and mat.name != run_name:
            raise ConfigError(f"{p}: {run_material} here is material {mat.name!r}, the run's was {run_name!r}: "
                              "give --material")
    else:
        mat = load_material(material)
    r = relaxation_from_file(p, mat)
    print(format_relax(str(p), r, mat.name))
    if r.at_bound:
        print(f"  no back-relaxation resolved: tau = {r.tau_s:.3g} s is at an end of the search (0.5 s to the "
              f"record's length; b = {r.fraction:.3g}); hold the step longer than a few tau, or leave "
              "estimator.back_relaxation_fraction at 0")
        return 1
    from ..design.estimators.observer import BACK_RELAXATION_MAX, BACK_RELAXATION_TAU_MAX_S

    if not (0.0 <= r.fraction <= BACK_RELAXATION_MAX) or r.tau_s > BACK_RELAXATION_TAU_MAX_S:
        print(f"  no back-relaxation the observer can take: b = {r.fraction:.3g}, tau = {r.tau_s:.3g} s (it takes "
              f"0 <= b <= {BACK_RELAXATION_MAX:g}, tau <= {BACK_RELAXATION_TAU_MAX_S:g} s; b < 0: the tip creeps "
              "forward under the held voltage); leave estimator.back_relaxation_fraction at 0")
        return 1
    print(f"  config: estimator: {{kind: observer, back_relaxation_fraction: {r.fraction:.4g}, "
          f"back_relaxation_tau_s: {r.tau_s:.4g}}}")
    return 0


def start_material(sw: SweepFile, material: str | None) -> tuple[Material, str]:
    """The fit's start: ``material`` (measured and start values), else the sweep's material's measured
    values with the literature start values of :data:`~ieap_rt.identify.fit.LITERATURE`."""
    if material:
        return load_material(material), f"start values from {material}"
    base = load_material(sw.material)
    return base.replace(**LITERATURE), f"measured values from {sw.material}, start values from the literature (fit.LITERATURE)"


def fitted_material_text(res: FitResult, *, name: str, sweep_path: str, start_where: str,
                         freeosc: tuple[str, FreeOscillation] | None, misfit: dict,
                         curve: tuple[str, CurveFit] | None = None) -> str:
    """The fitted material file's text: complete, with provenance in comments. ``curve``: the input
    curve fitted from that amplitude sweep (the keys ``input_curve_v``/``input_curve_n_v``)."""
    m = res.material
    if curve is not None:
        c = curve[1].curve
        m = m.replace(input_curve_v=c.knots_v, input_curve_n_v=c.values_v)
    now = datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    (ga, gp), (ha, hp) = misfit["actuation"], misfit["sensing"]
    header = [
        f"Material parameter set {name}: identified by ieap-rt identify fit on {now}.",
        (f"Fitted to the sweep {sweep_path}: {len(res.names)} parameters by Nelder-Mead (log-parameters, "
        f"{res.n_starts} starts, {res.n_evaluations} evaluations);"),
        f"worst misfit: actuation {ga:.3g} dB / {gp:.3g} deg, sensing {ha:.3g} dB / {hp:.3g} deg.",
        f"{start_where}.",
        "Not every fitted parameter is determined by the data (see each line); the responses are.",
    ]
    notes = {}
    for d in res.determination:
        start = getattr(res.start, d.name)
        notes[d.name] = (f"FITTED (start {start:.4g}; sd {_pct(d.sd_free)} with the others free, "
                         f"{_pct(d.sd_fixed)} alone: {d.verdict})")
    if freeosc is not None:
        src, fo = freeosc
        notes["natural_frequency_hz"] = f"MEASURED: free oscillation {src} (+- {fo.natural_frequency_std_hz:.2g} Hz)"
        notes["damping_ratio"] = f"MEASURED: free oscillation {src} (+- {fo.damping_ratio_std:.2g}; log decrement {fo.logdec_damping_ratio:.4g})"
    if curve is not None:
        src, cf = curve
        notes["input_curve_v"] = (f"FITTED: the amplitude sweep {src} ({len(cf.freqs_hz)} frequencies; worst misfit of a "
                                  f"describing gain {100 * cf.residual:.2g} %, spread over the frequencies "
                                  f"{100 * cf.spread:.2g} %)")
        notes["input_curve_n_v"] = "FITTED with input_curve_v (piecewise linear, odd, slope 1 below the first knot)"
    for f in dataclasses.fields(Material):
        if f.name not in notes and f.name not in ("name", "description", "source"):
            notes[f.name] = "carried over from the start material"
    mm = dataclasses.replace(m, name=name, description=(m.description or m.name) + " (identified)",
                             source=f"ieap-rt identify fit {sweep_path}")
    return material_yaml(mm, header, notes)


def _pct(sd: float) -> str:
    if not math.isfinite(sd) or sd > 5:
        return "> x100"
    return f"{100 * (math.exp(sd) - 1):.2g} %"


def format_fit(res: FitResult, sw: SweepFile, sweep_path: str, start_misfit: dict, misfit: dict) -> str:
    """The fit's report: misfit, parameters, what the data determine."""
    f = sw.freqs_hz
    lines = [
        f"ieap-rt identify fit {sweep_path}: {len(f)} frequencies {f[0]:.3g}-{f[-1]:.3g} Hz ({sw.backend or 'backend ?'})",
        (f"  Nelder-Mead over {', '.join(SYMBOLS[n] for n in res.names)}: {res.n_starts} starts, {res.n_evaluations} "
        f"evaluations, {res.seconds:.1f} s, cost {res.start_cost:.4g} -> {res.cost:.4g}"),
    ]
    for key in ("actuation", "sensing"):
        (a0, p0), (a1, p1) = start_misfit[key], misfit[key]
        lines.append(f"  {key:9s} worst misfit {a1:7.3f} dB {p1:7.2f} deg   (start: {a0:.3f} dB {p0:.2f} deg)")
    lines.append(f"  residual sd {res.residual_sd:.3g} (the sweep's own scatter: {res.scatter_sd:.3g}; nepers / radians)")
    lines.append(f"  {'parameter':10s} {'start':>11s} {'fitted':>11s} {'sd, others free':>16s} {'sd, alone':>10s}  verdict")
    for d in res.determination:
        lines.append(f"  {SYMBOLS[d.name]:10s} {getattr(res.start, d.name):11.4g} {getattr(res.material, d.name):11.4g} "
                     f"{_pct(d.sd_free):>16s} {_pct(d.sd_fixed):>10s}  {d.verdict}")
    lines.append(f"  the data determine {len(res.combinations)} of {len(res.names)} combinations (products of powers, to "
                 "1 sd):")
    lines += [f"    {c}" for c in res.combinations]
    names = [SYMBOLS[n] for n in res.names]
    pairs = [(abs(res.correlation[i, j]), names[i], names[j], res.correlation[i, j])
             for i in range(len(names)) for j in range(i + 1, len(names))]
    strong = sorted((p for p in pairs if p[0] >= 0.95), reverse=True)
    if strong:
        lines.append("  correlations >= 0.95: " + ", ".join(f"{a}-{b} {c:+.3f}" for _, a, b, c in strong[:8]))
    return "\n".join(lines)


def fit_command(sweep: str, *, out: str, material: str | None = None, plot: str | None = None,
                freeosc: str | None = None, starts: int = 6, seed: int = 0, force: bool = False,
                max_evaluations: int = 6000, curve: str | None = None) -> int:
    """Fit, report, write the material file and its Bode plot; returns 0.

    ``curve``: an amplitude sweep (:mod:`.curve`): the input curve N is fitted from it first, the
    sweep's voltage responses are divided by N's describing gain at their amplitude, the linear
    model is fitted to them, and the curve goes into the material file. The outputs are checked
    before the fit (so a refusal costs nothing) and written after it.
    """
    out_p = Path(out)
    if out_p.suffix.lower() not in (".yaml", ".yml"):
        raise ConfigError(f"--out {out}: expected a .yaml material file")
    plot_p = Path(plot) if plot else out_p.with_suffix(".png")
    for p in (out_p, plot_p):
        if p.exists() and not force:
            raise ConfigError(f"{p}: exists; not overwritten (use --force)")
    if not 1 <= starts <= 100:
        raise ConfigError(f"--starts: must be between 1 and 100, got {starts}")
    if not 1 <= max_evaluations <= 10_000_000:
        raise ConfigError(f"--max-evaluations: must be between 1 and 10000000, got {max_evaluations}")
    sw = load_sweep(sweep)
    if len({p.frequency_hz for p in sw.points}) < len(sw.points):
        raise ConfigError(f"{sweep}: an amplitude sweep (several amplitudes per frequency): give it as --curve, and a "
                          "frequency sweep as the sweep to fit")
    cfit = None
    if curve is not None:
        from .curve import fit_curve, format_curve, linearize_sweep

        cfit = fit_curve(load_sweep(curve), where=curve)
        print(format_curve(cfit, curve))
        sw = linearize_sweep(sw, cfit.curve)
    start, start_where = start_material(sw, material)
    from ..inputcurve import curve_of

    if cfit is None and curve_of(start) is not None:  # the start's curve, carried over, linearizes the sweep
        from .curve import linearize_sweep

        sw = linearize_sweep(sw, curve_of(start))  # type: ignore[arg-type]
    fo = None
    if freeosc:
        r = free_oscillation_from_file(freeosc)
        fo = (freeosc, r)
        start = start.replace(natural_frequency_hz=r.natural_frequency_hz, damping_ratio=r.damping_ratio)
        start_where += f"; f0 and xi from the free oscillation {freeosc}"
    start_misfit = misfit_figures(start, sw)
    res = fit_sweep(sw, start, n_starts=starts, seed=seed, max_fev=max_evaluations)
    if not res.converged:
        raise IdentifyError(
            f"fit: Nelder-Mead did not converge (cost {res.cost:.4g} after {res.n_evaluations} evaluations); "
            "try another --material start or more --starts"
        )
    misfit = misfit_figures(res.material, sw)
    text = fitted_material_text(res, name=out_p.stem, sweep_path=sweep, start_where=start_where, freeosc=fo,
                                misfit=misfit, curve=None if cfit is None or curve is None else (curve, cfit))
    write_new(out_p, text, force=force, what="material file")
    from .plot import plot_fit

    plot_fit(sw, [("start", start), ("fitted", res.material)], plot_p)
    print(format_fit(res, sw, sweep, start_misfit, misfit))
    print(f"wrote {out_p} (material {out_p.stem}) and {plot_p}")
    return 0
