"""The design report: text beside the paper's Table 3, and the ``--json`` summary."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

from .controllers import get_kind
from .paper import table3
from .result import DesignResult, Evaluation
from .robust import robust_summary
from .tracking import tracking_lines, tracking_summary

if TYPE_CHECKING:
    from ..experiment_config import Experiment

__all__ = ["report_text", "summary", "step_table", "robust_lines"]


def _f(x: float | None, fmt: str = "{:.3f}") -> str:
    return "-" if x is None or not math.isfinite(x) else fmt.format(x)


def _row(label: str, d: dict, u_peak: float | None) -> str:
    return (
        f"  {label:<22}{_f(d.get('td_s')):>8}{_f(d.get('tr_s')):>8}{_f(d.get('tp_s')):>8}"
        f"{_f(d.get('po_pct'), '{:.2f}'):>8}{_f(d.get('ts_s')):>8}{_f(u_peak, '{:.2f}'):>11}"
    )


def step_table(kind: str, material: str, ev: "Evaluation") -> list[str]:
    """The step figures: this design (linear and limited) and the paper's Table 3."""
    lin, lim = ev.linear, ev.limited
    lines = [
        f"  {'':<22}{'td [s]':>8}{'tr [s]':>8}{'tp [s]':>8}{'PO [%]':>8}{'ts [s]':>8}{'|u|max [V]':>11}",
        _row("linear (no limit)", lin.metrics.as_dict(), lin.u_peak_v),
    ]
    k = get_kind(kind)
    slot = k.paper_slot or k.name
    paper = table3(slot, material)
    label = "paper Table 3" if slot == k.name else f"paper Table 3 ({slot})"
    lines.append(_row(label, paper, None) if paper else f"  {label:<22}(no entry for {material})")
    if slot != k.name:  # the row is the paper's own design, not this one: say so
        lines.append(f"  {'':<22}(the paper's row is its own {slot} design; this {k.name} controller stands in its slot)")
    lines.append(_row(f"limited |u|<={ev.u_max_v:g} V", lim.metrics.as_dict(), lim.u_peak_v))
    return lines


def _limit_text(ev: "Evaluation") -> str:
    lin, lim = ev.linear, ev.limited
    if lin.u_peak_v <= ev.u_max_v:
        return (
            f"  the unlimited design's peak |u| is {lin.u_peak_v:.2f} V <= {ev.u_max_v:g} V: "
            "the 1 mm step stays within the limit"
        )
    verdict = (
        f"the limited response settles in {lim.metrics.ts_s:.3f} s" if lim.metrics.settled
        else "the limited response does not settle within the simulated horizon"
    )
    return (
        f"  the unlimited design's peak |u| is {lin.u_peak_v:.2f} V > {ev.u_max_v:g} V: a 1 mm step does NOT stay "
        f"within the limit (saturated for {lim.saturated_s:.3f} s; {verdict})"
    )


def _physics_note(material: str, u_max_v: float, ev: "Evaluation") -> str | None:
    """How fast the model can reach 1 mm at full voltage (the open-loop bound on any controller)."""
    import numpy as np

    from .interconnect import interconnect, simulate

    plant = ev.plant
    n = int(round(1.0 / plant.dt_s)) + 1
    no_feedback = (np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.zeros((1, 1)))
    y = simulate(interconnect(plant, no_feedback), 0.0, u_max_v, n=n, outputs=("y",))["y"]  # u = u_ff
    k = np.flatnonzero(y >= 1e-3)
    if k.size == 0:
        return f"  at a constant {u_max_v:g} V the model does not reach 1 mm within 1 s"
    return f"  at a constant {u_max_v:g} V the model reaches 1 mm after {k[0] * plant.dt_s:.3f} s (bound on any controller)"


def _feedforward_line(exp: "Experiment") -> str:
    """What the loop adds to this controller's output (ieap_rt.design.feedforward)."""
    cfg = exp.cfg
    ff = cfg.feedforward
    if not ff.enabled:
        return "  feedforward   off (feedforward.enabled: false): the feedback alone follows the reference"
    from ..inputcurve import curve_of
    from ..models import actuation_tf
    from .feedforward import transition_delay_s

    m = exp.material
    den = actuation_tf(m, reduced=True).den[0][0]
    limit = f"{cfg.u_max_v:g} V" if curve_of(m) is None else f"N({cfg.u_max_v:g} V)"
    return (f"  feedforward   u_ff = advance(Q/G r) added before the limiter, r_s = G u_ff the error's reference; Q a "
            f"Bessel of order {ff.order}, delay {ff.delay_s * 1e3:g} ms (steps from "
            f"{transition_delay_s(ff, den) * 1e3:.0f} ms), slower while the table needs more than "
            f"{ff.peak_fraction:g} x {limit}")


def robust_lines(ev: "Evaluation") -> list[str]:
    """The robustness section: the controller over the uncertainty set (measured, per plant)."""
    rep = ev.robust
    if rep is None:
        return []
    n = rep.n_plants
    n_stable = sum(p.stable for p in rep.plants)
    lines = [
        f"robustness: {n} plants ({rep.uset.describe()}), discrete loop, 1 mm step with |u| <= {rep.u_max_v:g} V",
        f"  stable        {n_stable} of {n} ({100 * rep.stable_fraction:.1f} %)"
        + ("" if n_stable == n else f"; e.g. unstable at {next(p for p in rep.plants if not p.stable).pert.describe()}"),
    ]
    g, ph = rep.worst("gm_db"), rep.worst("pm_deg")
    lines.append(
        f"  worst margins gain {_f(g.gm_db, '{:.2f}')} dB ({g.pert.describe()}); "
        f"phase {_f(ph.pm_deg, '{:.1f}')} deg ({ph.pert.describe()})"
    )
    settled = [p for p in rep.plants if math.isfinite(p.ts_s)]
    if settled:
        ts = max(settled, key=lambda p: p.ts_s)
        ts_text = (f"{ts.ts_s:.3f} s ({ts.pert.describe()})" if not rep.n_unsettled else
                   f"- ({rep.n_unsettled} plant(s) unstable or unsettled within {rep.horizon_s:g} s; "
                   f"the slowest settled: {ts.ts_s:.3f} s at {ts.pert.describe()})")
    else:
        ts_text = f"- (no plant settles within {rep.horizon_s:g} s)"
    po = rep.worst("po_pct")
    lines.append(f"  worst step    t_s {ts_text}")
    lines.append(f"                PO {_f(rep.worst_po_pct, '{:.1f}')} % ({po.pert.describe()})")
    if ev.tracking is not None:
        lines += tracking_lines(ev.tracking, rep.u_max_v)
    return lines


def report_text(exp: "Experiment", res: "DesignResult", artifact_path: str | Path | None = None) -> str:
    """The whole report (without the artifact line unless ``artifact_path`` is given)."""
    cfg = exp.cfg
    art, ev = res.artifact, res.evaluation
    lines = [
        f"design {cfg.name}: material {art.material}, {cfg.feedback} feedback, {cfg.rate_hz:g} Hz, |u| <= {cfg.u_max_v:g} V",
        (
            f"  controller    {get_kind(art.kind).title}, order {art.order}, discretized "
            f"{cfg.controller.discretization} at {cfg.rate_hz:g} Hz (state space)"
        ),
        *res.details,
    ]
    if art.prefilter is not None:
        lines.append(
            f"  prefilter     order {art.prefilter[0].shape[0]} (two degrees of freedom: r -> r_f, the feedback "
            f"part acts on e = r_f - y; the loop records r_f as ref_m and r as ref_raw_m)"
        )
    if res.deviation is not None:
        lines.append(f"  discretized   {res.deviation.text()}")
    from ..inputcurve import curve_of

    curve = curve_of(exp.material)
    if curve is not None:
        lines.append(
            f"  input curve   {len(curve.knots_v)} knots to {curve.knots_v[-1]:g} V: the loop commands N's output v and "
            f"writes N^-1(v); every limited figure below is in v, |v| <= N({cfg.u_max_v:g} V) = "
            f"{curve.linear_limit(cfg.u_max_v):.3g} V")
    lines.append(_feedforward_line(exp))
    if ev is None:
        lines.append("  open loop     no feedback on the position: no closed-loop figures")
        if artifact_path is not None:
            lines.append(f"artifact {artifact_path}")
        return "\n".join(lines)
    lf = ev.loop
    gm = "inf (no phase crossover)" if not math.isfinite(lf.gm_db) else f"{lf.gm_db:.2f} dB at {lf.gm_hz:.3g} Hz"
    lines += [
        f"  margins       gain {gm}; phase {lf.pm_deg:.1f} deg at {lf.pm_hz:.3g} Hz (discrete loop)",
        f"  bandwidth     {lf.bandwidth_hz:.3g} Hz (closed loop, -3 dB of T)",
        f"  anti-windup   {res.aw_text}",
        f"step 1 mm: discretized controller with the model (ZOH at {cfg.rate_hz:g} Hz)",
        *step_table(art.kind, art.material, ev),
        _limit_text(ev),
    ]
    if ev.linear.u_peak_v > ev.u_max_v:
        note = _physics_note(art.material, ev.u_max_v, ev)
        if note:
            lines.append(note)
    lines += robust_lines(ev)
    if artifact_path is not None:
        lines.append(f"artifact {artifact_path}")
    return "\n".join(lines)


def summary(art_kind: str, material: str, order: int, gamma: float | None, ev: "Evaluation | None", path: str) -> dict:
    """The ``--json`` object of ``ieap-rt design``."""
    return {
        "controller": art_kind,
        "material": material,
        "order": order,
        "gamma": None if gamma is None else float(gamma),
        "step": None if ev is None else ev.linear.metrics.as_dict(),
        "u_peak_v": None if ev is None else float(ev.linear.u_peak_v),
        "robust": None if ev is None or ev.robust is None else (
            robust_summary(ev.robust) | ({} if ev.tracking is None else {"tracking": tracking_summary(ev.tracking)})),
        "artifact": str(path),
    }
