"""Time a whole ``ieap-rt design`` (synthesis or tuning, reduction, discretization, the model step
and the robustness check over the uncertainty set) for the shipped configs, in this process::

    python tools/bench_design.py                 # every shipped config, 3 repeats each
    python tools/bench_design.py hinf_ipmc2 --repeat 5

Prints per config the wall time and the process CPU time of ``design(exp)`` (best and median of the
repeats; the first call also pays numpy/scipy warm-up) and how much of it the robustness check took.
One BLAS thread, as the ``ieap-rt`` command sets it.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import statistics
import time
from importlib import resources

from ieap_rt.design import build, robust
from ieap_rt.experiment_config import load_experiment

CONFIGS = ("hinf_cpc1", "hinf_ipmc2", "hinf_ipmc3", "pi_cpc1", "pi_ipmc2", "pi_ipmc3")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("configs", nargs="*", default=list(CONFIGS))
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    real = robust.evaluate_robust  # design() imports it from .robust when it runs
    spent = [0.0]

    def timed(*args, **kw):
        t0 = time.perf_counter()
        try:
            return real(*args, **kw)
        finally:
            spent[0] += time.perf_counter() - t0

    robust.evaluate_robust = timed
    for name in a.configs:
        exp = load_experiment(str(resources.files("ieap_rt.configs") / f"{name}.yaml"))
        walls, cpus, robs = [], [], []
        for _ in range(a.repeat):
            spent[0] = 0.0
            w0, c0 = time.perf_counter(), time.process_time()
            build.design(exp)
            walls.append(time.perf_counter() - w0)
            cpus.append(time.process_time() - c0)
            robs.append(spent[0])
        print(f"{name}: design wall best {min(walls):.2f} s, median {statistics.median(walls):.2f} s; "
              f"CPU best {min(cpus):.2f} s; robustness check {min(robs):.2f} s of it")


if __name__ == "__main__":
    main()
