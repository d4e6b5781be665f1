"""The one entry point that starts a run (`ieap-rt run`, the campaign and the sweep call it)."""

from __future__ import annotations

import dataclasses

from importlib import resources

from ieap_rt.datalog import open_run
from ieap_rt.experiment_config import load_experiment
from ieap_rt.runner import RunResult, run_config


def test_run_config_runs_one_experiment_and_says_how_it_ended(tmp_path):
    exp = load_experiment(str(resources.files("ieap_rt.configs") / "hinf_ipmc2.yaml"))
    exp = exp.with_changes(duration_s=0.05, reference=dataclasses.replace(exp.cfg.reference, start_s=0.01))
    cfg = exp.cfg
    res = run_config(exp, sim=True, out_dir=tmp_path, seed=7, realtime=False)
    assert isinstance(res, RunResult)
    assert res.completed and res.reason == "completed" and res.exit_code == 0
    assert res.seed == 7 and res.rate_hz == cfg.rate_hz
    assert res.path is not None and res.path.parent == tmp_path
    with open_run(res.path) as run:
        assert run.meta["end_reason"] == "completed"
        assert run.meta["seed"] == 7
        assert run.n_samples == res.samples
    assert abs(res.duration_s - res.samples / cfg.rate_hz) < 1e-12
