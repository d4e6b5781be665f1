"""An independent check of the tracking figures: scipy.signal.dlsim of the same linear loop.

For a config (laser feedback), takes the tables and the controller setup builds for the run
(``prepare``: the reference, the shaped reference r_s, u_ff and the discrete controller) and
simulates the loop on the reduced actuation model with a perturbation (the ``rig`` profile's model
mismatch by default), assembled by python-control (ZOH, ``interconnect``) and run by
``scipy.signal.dlsim`` (no noise, no back-relaxation, no rod mode, no limit: what the rig profile
adds on top is the gap to the run's figure). Prints the RMS error as the report computes it::

    python3 tools/tracking_check.py /tmp/track/ipmc2_sine_1hz_ff.yaml [--freq 0.9 --gain 1.2 ...]
"""

from __future__ import annotations

import argparse
import json

import control as ct
import numpy as np
from scipy.signal import dlsim

from ieap_rt.experiment_config import load_experiment
from ieap_rt.models import Perturbation, perturbed_actuation_tf
from ieap_rt.rt.setup import prepare


def _table(head, cyc, n):
    head = np.asarray(head, float)
    cyc = np.asarray(cyc, float)
    reps = max(0, -(-(n - head.size) // cyc.size))
    return np.concatenate([head, np.tile(cyc, reps)])[:n]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("config")
    ap.add_argument("--freq", type=float, default=None)
    ap.add_argument("--gain", type=float, default=None)
    ap.add_argument("--damping", type=float, default=None)
    ap.add_argument("--slow-pole", type=float, default=None)
    a = ap.parse_args(argv)
    exp = load_experiment(a.config)
    cfg = exp.cfg
    prep = prepare(exp, sim=True, pacing="free", seed=1)
    attrs = prep.backend_cls(prep.backend_setup, prep.backend_options).run_attrs()  # the sim's own mismatch

    def factor(name: str, given: float | None) -> float:
        return float(given if given is not None else attrs.get(f"sim_mismatch_{name}", 1.0))

    pert = Perturbation(freq=factor("freq", a.freq), gain=factor("gain", a.gain), damping=factor("damping", a.damping),
                        slow_pole=factor("slow_pole", a.slow_pole))
    plan = prep.plan
    n = plan.n_samples
    r = _table(plan.ref_head, plan.ref_cycle, n)
    if plan.ff is not None:
        rs = _table(plan.shaped_head, plan.shaped_cycle, n)
        uff = _table(plan.ff.head, plan.ff.active_cycle(), n)
    else:
        rs, uff = r, np.zeros(n)
    dt = plan.dt_s
    G = ct.sample_system(ct.ss(perturbed_actuation_tf(exp.material, pert)), dt, method="zoh")
    plant = ct.ss(G.A, G.B, G.C, G.D, dt, inputs=["u"], outputs=["y"])
    K = ct.ss(*plan.ctrl, dt, inputs=["e"], outputs=["uc"])
    err = ct.summing_junction(["rs", "-y"], "e", dt=dt)
    add = ct.summing_junction(["uc", "uff"], "u", dt=dt)
    sys_ = ct.interconnect([plant, K, err, add], inputs=["rs", "uff"], outputs=["y", "u"])
    _, y, _ = dlsim((np.asarray(sys_.A), np.asarray(sys_.B), np.asarray(sys_.C), np.asarray(sys_.D), dt),
                    np.column_stack([rs, uff]))
    e = r - y[:, 0]
    d = prep.reference.definition
    out = {"config": a.config, "perturbation": pert.describe(), "peak_u_v": float(np.max(np.abs(y[:, 1])))}
    if cfg.reference.of_kind.periodic_sine:
        k0, p = int(d["start_sample"]), int(d["period_samples"])
        m = (n - k0) // p
        out["rms_error_pct"] = float(100 * np.sqrt(np.mean(e[k0:k0 + m * p] ** 2)) / (d["amplitude_mm"] * 1e-3))
    else:
        out["rms_error_mm"] = float(1e3 * np.sqrt(np.mean(e * e)))
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
