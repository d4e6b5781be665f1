#!/usr/bin/env python3
"""Offline search of the robust default controllers (the ``robust_structured:`` sections of the configs).

    nice -n 10 python3 tools/robust_search.py ipmc2 [--noise-v 0.05] [--random 3000] [--starts 3]
    python3 tools/robust_search.py ipmc2 --check configs/hinf_ipmc2.yaml    # re-measure any config

Minimizes, over the parameters of :mod:`ieap_rt.design.controllers.robust_structured` (8 numbers, searched in logs),

    J = max_i t_s,i + 0.2 t_s,nominal + 0.005 max_i PO_i + max(0, max_i PO_i - 15 %)/10
        + 2 max(0, |u|_peak,nominal - u_peak_max)

where i runs over the search set (the default uncertainty set's 16 vertices plus 30 seeded random
plants, ``UncertaintySet(n_random=30, seed=5)``, with the nominal model) and each t_s is the 5 % settling time of the 1 mm
step of the loop as it runs: the controller and prefilter discretized by Tustin, the ZOH plant,
|u| <= 3.5 V with the Riccati anti-windup of ``design/antiwindup.py`` (search at 2 kHz, horizon
0.8 s, band ``--band-search``; t_s capped at 1 s). ``u_peak_max`` is 3.4 V for ipmc2 and ipmc3 (within 3.5 V on the
nominal step) and off for cpc1, whose 1 mm in 0.3 s needs the limit (at a constant 3.5 V the model
takes 0.16 s). Constraints, checked first on a frequency grid (cheap, so most candidates never
reach the time domain) and added as penalties:

- nominal ||S||inf <= ``--s-nom`` (default 2: GM >= 6 dB, PM >= 29 deg) and ||S||inf <= ``--s-set``
  (default 4) on every plant of the set;
- the rms voltage from the laser's noise (10 um rms) and 40 um resolution (11.5 um rms), white at
  10 kHz, through the nominal KS: <= ``--noise-v`` (default 0.05 V);
- with ``--track-pct P`` (off by default): the steady-state RMS error, in % of the amplitude, that a
  sine at ``--track-hz`` (default 0.5 Hz) leaves with the model's feedforward on every plant of the
  search set, |S_i (1 - G_i/G)| / sqrt(2), <= P. It is what the 2-DOF loop leaves of a plant's
  error at that frequency (issue 19: e = S (1 - G/G_model) r); the bound trades the feedback's step
  for the low-frequency gain that takes the model's error out of slow references.

Search: ``--random`` uniform draws in a box scaled by the material's slow pole and resonance,
those feasible in the frequency domain scored in the time domain, Nelder-Mead from the ``--starts``
best. The result is verified at the loop rate (10 kHz, horizon 1.5 s) on the default set and on
the wider one (resonance +-15 %, gain +-25 %) and printed as the config section to paste.
Minutes of CPU: run it niced, one at a time.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import asdict, replace

import control as ct
import numpy as np
from scipy import optimize

from ieap_rt.design.antiwindup import antiwindup_gain
from ieap_rt.design.build import DesignResult, design
from ieap_rt.design.controllers.robust_structured import RobustStructuredConfig
from ieap_rt.design.discretize import DiscreteSS, dfreqresp, discretize, freqresp
from ieap_rt.design.interconnect import Plants as DiscretePlants
from ieap_rt.design.interconnect import interconnect, step
from ieap_rt.design.simulate import margins_batch
from ieap_rt.design.controllers.robust_structured import KIND as STRUCTURED
from ieap_rt.design.controllers.robust_structured import feedback_tf, prefilter_tf
from ieap_rt.errors import ConfigError, DesignError
from ieap_rt.metrics import settling_times
from ieap_rt.experiment_config import load_experiment
from ieap_rt.models import load_material
from ieap_rt.models import NOMINAL, actuation_constants, perturbed_actuation_tf
from ieap_rt.uncertainty import DEFAULT_SET, UncertaintySet

WIDE_SET = replace(DEFAULT_SET, freq=(0.85, 1.15), gain=(0.75, 1.25))
SEARCH_SET = UncertaintySet(n_random=30, seed=5)
SIGMA_M = math.hypot(10e-6, 40e-6 / math.sqrt(12))  # laser noise and resolution, rms
STEP_M = 1e-3
NAMES = ("k_v_per_m", "integral_zero_rad_s", "zero_w_rad_s", "zero_damping", "pole_rad_s", "pole_w_rad_s",
         "pole_damping", "prefilter_rad_s")


class Plants:
    """The nominal model (index 0) and the plants of a set, discretized once per sample period, and
    their frequency responses."""

    def __init__(self, material: str, uset: UncertaintySet, w: np.ndarray, track_hz: float = 0.5):
        m = load_material(material)
        self.sys = [ct.ss(perturbed_actuation_tf(m, p, reduced=True)) for p in [NOMINAL, *uset.plants()]]
        self.w = w
        self.G = np.array([freqresp(g, w) for g in self.sys])
        self.w_track = 2 * math.pi * track_hz
        self.G_track = np.array([complex(freqresp(g, np.array([self.w_track]))[0]) for g in self.sys])
        self._d: dict[float, DiscretePlants] = {}

    def discrete(self, dt_s: float) -> DiscretePlants:
        if dt_s not in self._d:
            ds = [discretize(g, dt_s, "zoh") for g in self.sys]
            self._d[dt_s] = DiscretePlants(np.array([d.A for d in ds]), np.array([d.B for d in ds]),
                                           np.array([d.C for d in ds]), dt_s)
        return self._d[dt_s]


def step_batch(K: ct.StateSpace | DiscreteSS, F: ct.StateSpace | DiscreteSS | None, plants: Plants, dt_s: float,
               T_s: float, u_max_v: float = 3.5, L_aw: np.ndarray | None = None, band: float = 0.05
               ) -> dict[str, np.ndarray]:
    """The limited 1 mm step of the 2-DOF loop on every plant at once (``design/interconnect.py``).

    K and F continuous (discretized here by Tustin, L from the Riccati anti-windup) or already
    discrete with ``L_aw``. t_s is the 5 % settling time (``metrics.settling_times``), inf where
    unstable or not settled; ``upk`` the peak |u| before the limit.
    """
    Kd = K if isinstance(K, DiscreteSS) else discretize(K, dt_s, "tustin")
    Fd = F if F is None or isinstance(F, DiscreteSS) else discretize(F, dt_s, "tustin")
    L = antiwindup_gain(Kd.A, Kd.B, Kd.C, Kd.D) if L_aw is None else L_aw
    loop = interconnect(plants.discrete(dt_s), Kd, L=L, pre=Fd)
    stable = loop.radius() < 1.0
    n = int(round(T_s / dt_s)) + 1
    res = step(loop, STEP_M, n, u_max_v=u_max_v, outputs=("y", "u"))
    Y = res["y"]
    ts = settling_times(res.t_s, Y, STEP_M, band)
    ts = np.where(np.isnan(ts) | ~stable | ~np.isfinite(Y[-1]), np.inf, ts)
    po = np.where(stable, np.maximum(0.0, 100 * (np.max(Y, axis=0) - STEP_M) / STEP_M), np.inf)
    return {"stable": stable, "ts": ts, "po": po, "upk": np.max(np.abs(res["u"]), axis=0)}


def freq_figures(K: ct.StateSpace, plants: Plants) -> dict[str, float]:
    """Nominal and worst ||S||inf over the set, and the rms noise voltage through the nominal KS."""
    Kw = freqresp(K, plants.w)
    S = 1.0 / (1.0 + plants.G * Kw[None, :])
    ks2 = np.abs(Kw * S[0]) ** 2
    noise = SIGMA_M * math.sqrt(float(np.trapezoid(ks2, plants.w)) / plants.w[-1])
    return {"S_nom": float(np.abs(S[0]).max()), "S_set": float(np.abs(S).max()), "noise_v": noise,
            "track_pct": track_pct(K, plants)}


def track_pct(K: ct.StateSpace | DiscreteSS, plants: Plants) -> float:
    """Worst over the plants of |S_i (1 - G_i/G)| / sqrt(2) [% of the amplitude] at ``plants.w_track``:
    the steady-state RMS error of a sine that the model's feedforward and K leave (G: the nominal)."""
    w = np.array([plants.w_track])
    Kt = complex((dfreqresp(K, w) if isinstance(K, DiscreteSS) else freqresp(K, w))[0])
    Gt = plants.G_track
    return float(np.max(100 * np.abs((1 - Gt / Gt[0]) / (1 + Gt * Kt)) / math.sqrt(2)))


def _ss_or_none(F: ct.TransferFunction | None) -> ct.StateSpace | None:
    return None if F is None else ct.ss(F)


def margins_over(K: ct.StateSpace | DiscreteSS, plants: Plants, dt_s: float = 1e-4) -> tuple[float, float]:
    """Worst gain [dB] and phase [deg] margins of the discrete loops (ZOH plants, Tustin K) over the plants."""
    f = np.logspace(-3, math.log10(0.49 / dt_s), 2000)
    w = 2 * np.pi * f
    Kw = dfreqresp(K if isinstance(K, DiscreteSS) else discretize(K, dt_s, "tustin"), w)
    G = plants.discrete(dt_s)
    Lw = np.array([dfreqresp(DiscreteSS(A, B, C, np.zeros((1, 1)), dt_s), w)
                   for A, B, C in zip(G.A, G.B, G.C)]) * Kw[None, :]
    gm, _, pm, _ = margins_batch(Lw, f)
    return float(np.min(gm)), float(np.min(pm))


def _positive(text: str) -> float:
    """argparse type: a positive finite number."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return v


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("material", choices=["cpc1", "ipmc2", "ipmc3"])
    ap.add_argument("--noise-v", type=float, default=0.05)
    ap.add_argument("--s-nom", type=float, default=2.0, help="bound on the nominal ||S||inf")
    ap.add_argument("--s-set", type=float, default=4.0, help="bound on ||S||inf over the search set")
    ap.add_argument("--random", type=int, default=3000)
    ap.add_argument("--starts", type=int, default=3)
    ap.add_argument("--maxfev", type=int, default=500)
    ap.add_argument("--order", type=int, default=3, help="prefilter order")
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--check", metavar="CONFIG", help="only measure this config over both sets")
    ap.add_argument("--search-random", type=int, default=30, help="random plants of the search set")
    ap.add_argument("--band-search", type=float, default=0.05, help="settling band of the search (the figures: 0.05)")
    ap.add_argument("--start", metavar="CONFIG", help="refine this config's robust_structured section (no random draws)")
    ap.add_argument("--track-hz", type=_positive, default=0.5, help="frequency of the tracking bound [Hz], below 5000")
    ap.add_argument("--track-pct", type=_positive, default=None,
                    help="bound on the worst steady-state RMS error [%% of amplitude] of a --track-hz sine with the "
                         "model's feedforward over the search set (default: no bound)")
    a = ap.parse_args()
    if not a.track_hz < 0.5e4:  # the loop's Nyquist frequency: above it the responses alias (or are 0/0 far above)
        ap.error(f"argument --track-hz: must be below the 10 kHz loop's Nyquist frequency, 5000 Hz; got {a.track_hz:g}")
    mat = a.material
    c = actuation_constants(load_material(mat))
    ws, wn = -c.slow_pole_rad_s, 2 * math.pi * load_material(mat).natural_frequency_hz
    w = np.logspace(-1, math.log10(math.pi * 1e4 * 0.999), 600)
    search = Plants(mat, replace(SEARCH_SET, n_random=a.search_random), w, a.track_hz)
    u_peak_max = math.inf if mat == "cpc1" else 3.4

    def verify(cfg: RobustStructuredConfig | None, art: DesignResult | None = None, T_s: float = 1.5) -> None:
        if art is None:
            assert cfg is not None
            K, F, L_aw = ct.ss(feedback_tf(cfg)), _ss_or_none(prefilter_tf(cfg)), None
            print("frequency domain:", {k: float(f"{v:.3g}") for k, v in freq_figures(K, search).items()})
        else:  # any designed config: its artifact as the loop runs it
            a_ = art.artifact
            K, F, L_aw = DiscreteSS(a_.A, a_.B, a_.C, a_.D, a_.dt_s), a_.prefilter_ss(), a_.L
        for name, uset in (("default", DEFAULT_SET), ("wide", WIDE_SET)):
            pl = Plants(mat, uset, w, a.track_hz)
            r = step_batch(K, F, pl, 1e-4, T_s, L_aw=L_aw)
            gm, pm = margins_over(K, pl)
            track = f", worst {a.track_hz:g} Hz error with feedforward {track_pct(K, pl):.2f} %"
            print(f"{name:8s} set at 10 kHz ({r['ts'].size} plants with the nominal): stable {r['stable'].mean():.3f}, "
                  f"t_s nominal {r['ts'][0]:.3f} worst {r['ts'].max():.3f} s, PO nominal {r['po'][0]:.2f} "
                  f"worst {r['po'].max():.2f} %, nominal peak |u| {r['upk'][0]:.2f} V, worst GM {gm:.2f} dB, "
                  f"worst PM {pm:.1f} deg{track}", flush=True)

    if a.check:
        exp = load_experiment(a.check)
        if exp.controller_kind is STRUCTURED:
            verify(exp.cfg.controller.section)
        else:
            verify(None, design(exp), T_s=4.0)
        return 0

    gain_ref = abs(search.G[0][np.argmin(abs(w - 30.0))])

    def build(x: np.ndarray) -> tuple[ct.StateSpace, ct.StateSpace]:
        v = np.exp(x)
        cfg = RobustStructuredConfig(prefilter_order=a.order, **dict(zip(NAMES, v)))
        K = feedback_tf(cfg)
        # the search's gain parameter is |G K| at 30 rad/s (well scaled); k_v_per_m follows from it
        k = v[0] / (abs(complex(K(30j))) / cfg.k_v_per_m * gain_ref)
        return ct.ss(feedback_tf(replace(cfg, k_v_per_m=k))), _ss_or_none(prefilter_tf(cfg))

    def penalty(f: dict[str, float]) -> float:
        track = 0.0 if a.track_pct is None else 20 * max(0.0, f["track_pct"] / a.track_pct - 1)
        return (20 * max(0.0, f["S_nom"] - a.s_nom) + 5 * max(0.0, f["S_set"] - a.s_set)
                + 10 * max(0.0, f["noise_v"] / a.noise_v - 1) + track)

    def cost(x: np.ndarray) -> float:
        try:
            K, F = build(x)
            pen = penalty(freq_figures(K, search))
            if pen > 1:
                return 10 + pen
            # a tighter band than the 5 % the figures use: a response that creeps along the band's edge
            # at the coarse search step must not look settled (as in the PI tuner)
            r = step_batch(K, F, search, 5e-4, 0.8, band=a.band_search)
        except (DesignError, ValueError, np.linalg.LinAlgError):
            return 1e3  # a failing candidate (anti-windup Riccati, discretization, ...) is just bad
        if not np.all(r["stable"]):
            return 100 + 100 * (1 - r["stable"].mean())
        ts, po = np.minimum(r["ts"], 1.0), r["po"]
        return float(ts.max() + 0.2 * ts[0] + 0.005 * po.max() + max(0.0, po.max() - 15) / 10
                     + 2 * max(0.0, r["upk"][0] - u_peak_max) + pen)

    if a.start:
        start = load_experiment(a.start).cfg.controller
        c0 = start.section if start.kind is STRUCTURED else None
        if c0 is None:
            print(f"{a.start}: no robust_structured section", file=sys.stderr)
            return 2
        kc = abs(complex(feedback_tf(c0)(30j))) * gain_ref  # the search's gain parameter, |G K| at 30 rad/s
        x0 = np.log([kc, *(getattr(c0, n) for n in NAMES[1:-1]), c0.prefilter_rad_s or 30.0])
        res = optimize.minimize(cost, x0, method="Nelder-Mead", options={"maxfev": a.maxfev, "xatol": 1e-3, "fatol": 1e-4})
        print(f"start {cost(x0):.4f} -> {res.fun:.4f}", flush=True)
        return _finish(a, res.fun, res.x, gain_ref, verify)
    lo = np.log([0.2, ws / 3, wn * 0.6, 0.05, 30, 60, 0.2, 8])
    hi = np.log([3.0, ws * 3, wn * 1.6, 1.0, 3000, 3000, 1.5, 60])
    rng = np.random.default_rng(a.seed)
    t0 = time.time()
    X = lo + (hi - lo) * rng.random((a.random, lo.size))
    feas = []
    for x in X:
        try:
            if penalty(freq_figures(build(x)[0], search)) <= 0.5:
                feas.append(x)
        except (DesignError, ValueError, np.linalg.LinAlgError):
            pass  # a draw whose structure cannot be built or solved is just not feasible
    print(f"{len(feas)} of {a.random} draws meet the frequency-domain bounds ({time.time() - t0:.0f} s)", flush=True)
    J = np.array([cost(x) for x in feas[:150]])
    best = (math.inf, None)
    for i in np.argsort(J)[: a.starts]:
        res = optimize.minimize(cost, feas[i], method="Nelder-Mead",
                                options={"maxfev": a.maxfev, "xatol": 1e-3, "fatol": 1e-4})
        print(f"start {J[i]:.4f} -> {res.fun:.4f} ({time.time() - t0:.0f} s)", flush=True)
        if res.fun < best[0]:
            best = (res.fun, res.x)
    return _finish(a, best[0], best[1], gain_ref, verify)


def _finish(a: argparse.Namespace, cost_value: float, x: np.ndarray, gain_ref: float, verify) -> int:
    """Print the config section of the search's point ``x`` and verify it over both sets."""
    v = np.exp(x)
    cfg0 = RobustStructuredConfig(prefilter_order=a.order, **dict(zip(NAMES, v)))
    k = v[0] / (abs(complex(feedback_tf(cfg0)(30j))) / cfg0.k_v_per_m * gain_ref)
    vals = {n: float(f"{getattr(cfg0, n):.5g}") for n in NAMES}
    vals["k_v_per_m"] = float(f"{k:.5g}")
    if a.order == 0:
        vals.pop("prefilter_rad_s")  # searched, but no prefilter uses it
    cfg = RobustStructuredConfig(prefilter_order=a.order, **vals)
    print(f"cost {cost_value:.4f}; config section:")
    print("robust_structured: {" + ", ".join(f"{k}: {v:g}" for k, v in asdict(cfg).items() if v is not None) + "}")
    verify(cfg)
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except (ConfigError, DesignError) as exc:  # a config that does not load or design: one line, as the CLI says it
        print(f"robust_search.py: {exc}", file=sys.stderr)
        sys.exit(2)
