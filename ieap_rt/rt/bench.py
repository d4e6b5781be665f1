"""``ieap-rt bench``: the full closed loop free-running against the simulated plant.

Measures what the loop costs per sample on this machine — simulated plant, scaling, estimator,
reference, controller, limiter, watchdogs and the ring-buffer record — with the same generated loop
``ieap-rt run`` uses. The per-sample percentiles come from the loop's own ``compute_ns`` channel,
which times read -> estimate -> control -> limit -> watchdogs -> write -> state updates (the ring
push itself, one ``struct.pack_into``, is after that clock read); samples/s is the wall time of the
whole run, every part of every step included.
"""

from __future__ import annotations

import json
import time
from importlib import resources
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..experiment_config import load_experiment
from ..shm.ring import CH, Ring
from .loop import build_loop, run_plan
from .realtime import enter_realtime, leave_realtime
from .setup import prepare, replace_plan

__all__ = ["bench", "bench_command", "default_config", "MAX_STEPS"]

MAX_STEPS = 5_000_000  # 440 MB of ring: every sample is kept to compute the percentiles


def default_config() -> Path:
    """The shipped ``hinf_ipmc2.yaml``."""
    return Path(str(resources.files("ieap_rt.configs"))) / "hinf_ipmc2.yaml"


def bench(config: str | Path | None = None, steps: int = 200_000, seed: int = 0) -> dict:
    """Run ``steps`` free-running samples and return the timing figures.

    Returns
    -------
    dict
        ``{"step_us": {"p50", "p99", "p999", "max"}, "steps_per_s": X, "steps": N, ...}``
    """
    if not 1000 <= steps <= MAX_STEPS:
        raise ConfigError(f"--steps: must be between 1000 and {MAX_STEPS} (the ring keeps every sample), got {steps}")
    exp = load_experiment(config or default_config())
    exp = exp.with_changes(duration_s=steps / exp.cfg.rate_hz, why=f"--steps {steps}")
    prep = prepare(exp, sim=True, pacing="free", seed=seed)
    # no watchdog may end the benchmark early: a 1 s saturation is part of the work measured
    prep = replace_plan(prep, sat_window=steps + 1)
    fn, _src = build_loop(prep.plan)
    backend = prep.backend_cls(prep.backend_setup, prep.backend_options)
    backend.configure()
    backend.arm()
    ring = Ring(steps + prep.plan.ramp_n + 16)  # every sample kept, and room for a stop ramp
    enter_realtime(None, None, False, False)
    try:
        t0 = time.perf_counter()
        end_code, samples, *_ = run_plan(fn, prep.plan, backend, ring)
        wall = time.perf_counter() - t0
    finally:
        backend.safe_stop()
        backend.close()
        leave_realtime()
    ns = ring.data[:samples, CH["compute_ns"]]
    p50, p99, p999 = np.percentile(ns, [50, 99, 99.9]) / 1e3
    return {
        "step_us": {"p50": round(float(p50), 3), "p99": round(float(p99), 3), "p999": round(float(p999), 3),
                    "max": round(float(ns.max()) / 1e3, 3)},
        "steps_per_s": round(samples / wall, 1),
        "steps": int(samples),
        "config": str(exp.cfg.source),
        "backend": backend.describe(),
    }


def bench_command(config: str | None, steps: int, as_json: bool) -> int:
    """The ``bench`` sub-command."""
    res = bench(config, steps)
    if as_json:
        print(json.dumps({k: res[k] for k in ("step_us", "steps_per_s", "steps")}))
        return 0
    s = res["step_us"]
    print(f"ieap-rt bench: {res['steps']} samples, {res['config']}, {res['backend']}")
    print(f"  per-sample compute [us]: p50 {s['p50']:.2f}  p99 {s['p99']:.2f}  p99.9 {s['p999']:.2f}  max {s['max']:.1f}")
    print(f"  throughput: {res['steps_per_s']:,.0f} samples/s ({res['steps_per_s'] / 1e4:.1f}x the 10 kHz loop)")
    return 0
