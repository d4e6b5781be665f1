"""Tracking over the uncertainty set, with and without the feedforward: the step/tracking trade-off.

A robust feedback loop follows a sine no better than |S(j w)| allows on each plant; the feedforward
(:mod:`.feedforward`, built from the nominal model as the loop builds it) leaves only the model's
error, ~ S (1 - G/G_model). This module measures both over every plant of an
:class:`~ieap_rt.uncertainty.UncertaintySet` (and the nominal model), with the voltage limit and the
anti-windup, on the one interconnection (:func:`.interconnect.simulate`, u_ff added before the
limiter):

- the RMS tracking error of 1 mm sines (1 Hz and 3 Hz by default) in % of the amplitude, over the
  last whole period of a horizon of the feedforward's head and as many periods as the slowest loop of
  the set needs for its start to decay to :data:`SETTLED` (at least two: the periodic steady
  state; the start is the run's business, not the controller's);
- the 1 mm step with the feedforward's shaped transition (step at 0.2 s, preview before it), its
  5 % settling time from the step and its overshoot, beside the robustness section's step without.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..materials import Material
from ..metrics import settling_times
from ..models import NOMINAL, Perturbation, actuation_tf
from ..uncertainty import UncertaintySet
from .discretize import DiscreteSS
from .feedforward import FeedforwardConfig, design_table
from .interconnect import interconnect, perturbed_plants, simulate

__all__ = ["TrackingFigures", "TrackingReport", "evaluate_tracking", "tracking_summary", "TRACK_FREQS_HZ"]

#: the sines of the robustness section (the paper's Table 4 range)
TRACK_FREQS_HZ = (1.0, 3.0)
STEP_AT_S = 0.2
#: the sines are measured once the slowest stable loop's start has decayed to this fraction (its
#: spectral radius to the samples simulated), and at most after this long
SETTLED = 1e-4
MAX_SETTLE_S = 20.0


@dataclass(frozen=True)
class TrackingFigures:
    """One sine over the set: the worst RMS error [%] with and without feedforward, and where."""

    frequency_hz: float
    nominal_fb_pct: float
    nominal_ff_pct: float
    worst_fb_pct: float
    worst_fb_plant: Perturbation
    worst_ff_pct: float
    worst_ff_plant: Perturbation
    ff_need_v: float  # the feedforward's steady-state peak (the nominal model's)
    ff_saturating_plants: int  # plants whose limited command reached u_max with feedforward


@dataclass(frozen=True)
class TrackingReport:
    """Tracking and the feedforward's step over the set (NaN: a plant unstable)."""

    sines: list[TrackingFigures]
    step_nominal_ts_s: float
    step_worst_ts_s: float
    step_worst_ts_plant: Perturbation
    step_worst_po_pct: float
    step_worst_po_plant: Perturbation
    step_delay_s: float  # the shaping delay the ladder chose for the step
    n_plants: int


def _rms_last_period(r: np.ndarray, Y: np.ndarray, n: int) -> np.ndarray:
    e = r[-n:, None] - Y[-n:]
    return 100.0 * np.sqrt(np.mean(e * e, axis=0)) / 1e-3


def evaluate_tracking(ctrl: DiscreteSS, L: np.ndarray, m: Material, uset: UncertaintySet, u_max_v: float, *,
                      ff: FeedforwardConfig | None = None, freqs_hz: tuple[float, ...] = TRACK_FREQS_HZ,
                      prefilter: DiscreteSS | None = None) -> TrackingReport:
    """The figures of the module doc for the controller (ctrl, L) over the nominal model and ``uset``."""
    from ..references import ReferenceConfig, build_reference

    ff = ff or FeedforwardConfig()
    dt = ctrl.dt_s
    rate = 1.0 / dt
    perts = [NOMINAL] + uset.plants()
    G = perturbed_plants(m, perts, dt)
    loop = interconnect(G, ctrl, L=L, pre=prefilter)
    radius = loop.radius()
    stable = radius < 1.0
    sl = loop.take(stable)
    # the periodic steady state: the slowest stable loop's start decayed to SETTLED (a robust loop's
    # slowest mode can take ~0.5 s: two periods after the head left several per cent of it), at most MAX_SETTLE_S
    rho = float(np.max(radius[stable], initial=0.0))
    settle_n = int(min(MAX_SETTLE_S * rate, math.ceil(math.log(SETTLED) / math.log(rho)) if 0.0 < rho < 1.0 else 0))
    Gm = actuation_tf(m, reduced=True)
    idx = np.flatnonzero(stable)

    def spread(vals: np.ndarray) -> np.ndarray:
        out = np.full(len(perts), np.nan)
        out[idx] = vals
        return out

    def worst(vals: np.ndarray) -> tuple[float, Perturbation]:
        if not np.all(stable):
            return math.nan, perts[int(np.flatnonzero(~stable)[0])]
        i = int(np.nanargmax(vals))
        return float(vals[i]), perts[i]

    sines = []
    for f in freqs_hz:
        ref = build_reference(ReferenceConfig(kind="sine", amplitude_mm=1.0, frequency_hz=f, start_s=0.0), rate)
        d = design_table(Gm, ref, dt, ff, u_max_v)
        n = len(d.ref_cycle)
        cycles = max(2, -(-settle_n // n) + 1)  # the start settled, then the period measured
        N = len(d.ref_head) + cycles * n
        r = np.concatenate([d.ref_head, np.tile(d.ref_cycle, cycles)])[:N]
        rs = np.concatenate([d.shaped_head, np.tile(d.shaped_cycle, cycles)])[:N]
        uf = np.concatenate([d.ff_head, np.tile(d.ff_cycle, cycles)])[:N]
        with_ff = simulate(sl, rs, uf, u_max_v=u_max_v, outputs=("y", "u_sat"))
        without = simulate(sl, r, None, u_max_v=u_max_v, outputs=("y",))
        e_ff = spread(_rms_last_period(r, with_ff["y"], n))
        e_fb = spread(_rms_last_period(r, without["y"], n))
        sat = int(np.count_nonzero(np.max(np.abs(with_ff["u_sat"][-n:]), axis=0) >= u_max_v * (1 - 1e-12)))
        wfb, pfb = worst(e_fb)
        wff, pff = worst(e_ff)
        sines.append(TrackingFigures(float(rate / n), float(e_fb[0]), float(e_ff[0]), wfb, pfb, wff, pff,
                                     float(d.need_v), sat))
    # the step, shaped by the feedforward (preview before the step time)
    k0 = int(round(STEP_AT_S * rate))
    ref = build_reference(ReferenceConfig(kind="step", amplitude_mm=1.0, start_s=STEP_AT_S), rate)
    d = design_table(Gm, ref, dt, ff, u_max_v)
    N = max(len(d.ref_head), k0 + int(round(2.0 * rate)))
    pad = N - len(d.ref_head)
    rs = np.concatenate([d.shaped_head, np.full(pad, d.shaped_cycle[0])])[:N]
    uf = np.concatenate([d.ff_head, np.full(pad, float(d.ff_cycle[0]))])[:N]
    res = simulate(sl, rs, uf, u_max_v=u_max_v, outputs=("y",))
    Y = res["y"][k0:]
    t = np.arange(Y.shape[0]) * dt
    ts = spread(settling_times(t, Y, 1e-3))
    po = spread(np.maximum(0.0, 100.0 * (np.max(Y, axis=0) - 1e-3) / 1e-3))
    wts, pts = worst(np.where(np.isfinite(ts), ts, np.inf) if np.all(stable) else ts)
    wpo, ppo = worst(po)
    return TrackingReport(sines, float(ts[0]), wts, pts, wpo, ppo, float(d.delay_s), len(perts))


def tracking_lines(rep: TrackingReport, u_max_v: float) -> list[str]:
    """The robustness section's tracking lines (text)."""
    lines = [(f"  tracking      1 mm sines, RMS error over the last period, nominal / worst over the {rep.n_plants} "
              f"plants (with the nominal model), |u| <= {u_max_v:g} V:")]
    for s in rep.sines:
        n_sat = s.ff_saturating_plants
        sat = f"; saturates on {n_sat} plant{'s' if n_sat != 1 else ''}" if n_sat else ""
        lines.append(
            f"    {s.frequency_hz:.3g} Hz  feedback only {s.nominal_fb_pct:.2f} / {s.worst_fb_pct:.2f} % "
            f"({s.worst_fb_plant.describe()}); with feedforward {s.nominal_ff_pct:.2f} / {s.worst_ff_pct:.2f} % "
            f"({s.worst_ff_plant.describe()}; needs {s.ff_need_v:.2f} V{sat})")
    lines.append(f"  step + ff     t_s nominal {rep.step_nominal_ts_s:.3f} s, worst {rep.step_worst_ts_s:.3f} s "
                 f"({rep.step_worst_ts_plant.describe()}); PO worst {rep.step_worst_po_pct:.1f} % "
                 f"({rep.step_worst_po_plant.describe()}); shaping delay {rep.step_delay_s * 1e3:.1f} ms")
    return lines


def tracking_summary(rep: TrackingReport) -> dict:
    """The ``robust.tracking`` object of ``ieap-rt design --json`` (NaN as null)."""

    def num(x: float) -> float | None:
        return float(x) if math.isfinite(x) else None

    return {
        "sines": [{"frequency_hz": s.frequency_hz, "nominal_feedback_pct": num(s.nominal_fb_pct),
                   "nominal_feedforward_pct": num(s.nominal_ff_pct), "worst_feedback_pct": num(s.worst_fb_pct),
                   "worst_feedforward_pct": num(s.worst_ff_pct), "feedforward_need_v": s.ff_need_v,
                   "feedforward_saturating_plants": s.ff_saturating_plants} for s in rep.sines],
        "step_feedforward": {"nominal_ts_s": num(rep.step_nominal_ts_s), "worst_ts_s": num(rep.step_worst_ts_s),
                             "worst_po_pct": num(rep.step_worst_po_pct), "delay_s": rep.step_delay_s},
        "n_plants": rep.n_plants,
    }
