"""The run's orchestration, above the loop (:mod:`ieap_rt.rt`) and the recorder (:mod:`ieap_rt.datalog`).

Everything that starts runs (``ieap-rt run``, the campaign, the identification sweep) starts them
here::

    from ieap_rt.experiment_config import load_experiment
    from ieap_rt.runner import run_config
    res = run_config(load_experiment("configs/hinf_ipmc2.yaml"), sim=True, out_dir=Path("runs"), seed=1)
    res.reason, res.exit_code, res.path, res.rms_err_m

Layers (each imports only downwards; ``tests/test_layers.py`` enforces it)::

    cli, runner          orchestration: fork the loop and the writer, supervise, live view
    rt      datalog      the loop and its backends | the recorder (neither imports the other)
    config, errors, ...  the base (config schema, models, design)
    shm                  the shared ring and the statistics read from it (imports nothing of ieap_rt)
"""

from .exitcodes import exit_code_for
from .run import RunResult, prepare_run, run_config, run_experiment

__all__ = ["RunResult", "run_config", "run_experiment", "prepare_run", "exit_code_for"]
