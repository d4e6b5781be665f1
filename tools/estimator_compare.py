#!/usr/bin/env python3
"""Kalman observer vs complementary filters vs the inverse, offline: the evidence for the estimator kinds.

Every estimator sees the same discrete plant (``sensor_actuation_ss``, ZOH at 10 kHz) driven open
loop by the same voltage (a 1 Hz, 1 V sine on a 0.5 V step: motion at DC and in the band), with the
simulated sensor's white noise (5e-14 A rms) and a random-walk bias (the material's sim default),
and, separately, a constant bias of 1 pA. Printed per material and estimator:

- ``rms_um``: RMS of estimate - tip over 300 s with noise and drift (seed 1), after 20 s;
- ``bias_um``: the steady estimate error a constant 1 pA bias leaves (final value, exact, by DC gain);
- ``band_err_pct``: worst |x_hat/x - 1| over 0.1-10 Hz with a perfect model (no noise): what the
  estimator's structure itself costs in the working band.

Estimators: ``observer`` (this project's steady-state Kalman filter, defaults of ObserverConfig);
``cf1`` the first-order complementary filter of docs/domain.md §9, x_hat = 1/(s+wc) i/k_v +
wc/(s+wc) G u, with wc at 0.1 Hz; ``cf2`` its second-order version (sensor path (s/(s+wc))^2 i/(k_v s),
model path its complement); ``inverse`` the leaky inverse of the sensing model.

    python3 tools/estimator_compare.py              # the table above
    python3 tools/estimator_compare.py --mismatch   # the observer under a +-10 % actuation gain error
"""

from __future__ import annotations

import math
import sys

import control as ct
import numpy as np
from scipy.signal import dlsim

from ieap_rt import materials, models
from ieap_rt.design.discretize import discretize
from ieap_rt.design.estimators.inverse import InverseConfig, inverse_estimator
from ieap_rt.design.estimators.observer import ObserverConfig, observer_estimator
from ieap_rt.design.interconnect import full_plant

DT = 1e-4
DRIFT = {"cpc1": 2e-14, "ipmc2": 2e-14, "ipmc3": 2e-13}  # drivers/sim.py DEFAULT_DRIFT
NOISE_A = 5e-14


def complementary(m, order: int, wc: float) -> tuple:
    """A discrete (ZOH) complementary filter with inputs [i, u] -> x_hat."""
    s = ct.tf("s")
    H = models.sensing_tf(m)
    k_v = abs(complex(H(1j * 1e-3))) / 1e-3  # |H| / w at low frequency [A / (m/s)]
    G = models.actuation_tf(m, reduced=True)
    if order == 1:
        sens, model = 1 / (s + wc) / k_v, wc / (s + wc)
    else:
        sens, model = s / (s + wc) ** 2 / k_v, (2 * wc * s + wc**2) / (s + wc) ** 2
    sys = ct.append(ct.ss(sens), ct.ss(ct.minreal(model * G, verbose=False)))
    sys = ct.ss(sys.A, sys.B, np.asarray(sys.C).sum(axis=0, keepdims=True), np.asarray(sys.D).sum(axis=0, keepdims=True))
    d = discretize(sys, DT, "zoh")
    return d.A, d.B, d.C, d.D


def main() -> int:
    cfg = ObserverConfig()
    for name in ("cpc1", "ipmc2", "ipmc3"):
        m = materials.load(name)
        P = full_plant(m, DT)
        Ap, Bp, Cp = P.A, P.B, P.C
        n = int(300 / DT)
        t = np.arange(n) * DT
        u = 0.5 + np.sin(2 * math.pi * 1.0 * t)
        _, y, _ = dlsim((Ap, Bp, Cp, np.zeros((2, 1)), DT), u.reshape(-1, 1))
        x, i_true = y[:, 0], y[:, 1]
        rng = np.random.default_rng(1)
        bias = np.cumsum(rng.standard_normal(n)) * DRIFT[name] * math.sqrt(DT)
        i_meas = i_true + bias + NOISE_A * rng.standard_normal(n)
        ests = {
            "observer": (observer_estimator(m, DT, cfg).abcd, True),
            "cf1": (complementary(m, 1, 2 * math.pi * 0.1), True),
            "cf2": (complementary(m, 2, 2 * math.pi * 0.1), True),
            "inverse": (inverse_estimator(m, DT, InverseConfig()).abcd, False),
        }
        f = np.logspace(-1, 1, 60)
        G = np.array([complex(models.actuation_tf(m)(1j * 2 * math.pi * ff)) for ff in f])
        HG = G * np.array([complex(models.sensing_tf(m)(1j * 2 * math.pi * ff)) for ff in f])
        for est, ((A, B, C, D), uses_u) in ests.items():
            inp = np.column_stack([i_meas, u]) if uses_u else i_meas.reshape(-1, 1)
            _, xh, _ = dlsim((A, B, C, D, DT), inp)
            keep = t >= 20.0
            rms = float(np.sqrt(np.mean((xh[keep, 0] - x[keep]) ** 2)))
            # a constant 1 pA: final value of the i -> x_hat path at z = 1
            ne = A.shape[0]
            dc_i = float((C @ np.linalg.solve(np.eye(ne) - A, B[:, :1]) + D[:, :1]).item())
            # structure error in the band: x_hat / x with the model exact, no noise
            z = np.exp(2j * math.pi * f * DT)
            errs = []
            for k, zz in enumerate(z):
                Fi = complex((C @ np.linalg.solve(zz * np.eye(ne) - A, B[:, :1]) + D[:, :1]).item())
                Fu = complex((C @ np.linalg.solve(zz * np.eye(ne) - A, B[:, 1:2]) + D[:, 1:2]).item()) if uses_u else 0
                errs.append(abs((Fi * HG[k] + Fu) / G[k] - 1))
            print(f"{name:6s} {est:9s} rms_um {rms * 1e6:10.3f}   bias_um {dc_i * 1e-12 * 1e6:10.4f}   "
                  f"band_err_pct {max(errs) * 100:7.2f}", flush=True)
    return 0


def mismatch(gains=(0.9, 1.1), materials_=("cpc1", "ipmc2", "ipmc3")) -> None:
    """What the observer's reliance on the model costs: the plant's actuation gain off by -10 %/+10 %
    (coupling_actuator_j_c scaled; the sensing model unchanged), the observer's model nominal. H-inf,
    IEAP feedback, the shipped hinf_*_observer configs, 15 s with the 1 mm step, sim noise and drift on
    (seed 1): the tip's offset at the end (mean of the last second) and RMS(estimate - laser)."""
    import dataclasses

    from ieap_rt.experiment_config import load_experiment
    from ieap_rt.rt.loop import END_REASONS, build_loop, run_plan
    from ieap_rt.rt.setup import prepare
    from ieap_rt.shm.ring import CH, Ring

    root = __import__("pathlib").Path(__file__).resolve().parents[1]
    for name in materials_:
        prep = prepare(load_experiment(root / "configs" / f"hinf_{name}_observer.yaml"), sim=True, pacing="free",
                       seed=1)
        for g in gains:
            m = prep.material
            plant = m.replace(coupling_actuator_j_c=m.coupling_actuator_j_c * g)
            setup = dataclasses.replace(prep.backend_setup, material=plant)
            be = prep.backend_cls(setup, prep.backend_options)
            be.configure()
            be.arm()
            n = prep.plan.n_samples
            ring = Ring(n + 4096)
            fn, _ = build_loop(prep.plan)
            end, k, *_ = run_plan(fn, prep.plan, be, ring)
            be.safe_stop()
            rec = ring.data[:k]
            last = slice(max(0, k - 10_000), k)
            x_end = float(np.mean(rec[last, CH["laser_m"]]))
            d = rec[:, CH["est_m"]] - rec[:, CH["laser_m"]]
            print(f"{name:6s} plant gain x{g:.2f}: {END_REASONS[end]}, tip at the end {x_end * 1e3:.4f} mm "
                  f"(reference 1 mm: offset {(x_end - 1e-3) / 1e-3 * 100:+.1f} %), RMS(est - laser) "
                  f"{float(np.sqrt(np.mean(d**2))) * 1e3:.4f} mm", flush=True)


if __name__ == "__main__" and "--mismatch" in sys.argv:
    mismatch()
    sys.exit(0)


if __name__ == "__main__":
    sys.exit(main())
