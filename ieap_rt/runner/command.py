"""``ieap-rt run``: load a config, set it up, run it (:mod:`.run`), print the summary."""

from __future__ import annotations

import math
import os
import select
import sys
from pathlib import Path
from typing import TextIO

from ..errors import ConfigError, UsageError
from ..experiment_config import load_experiment
from ..view.attach import ViewOptions, check_view_options
from .run import check_seed, prepare_run, run_experiment

__all__ = ["run_command"]


def run_command(
    config: str,
    *,
    sim: bool,
    duration_s: float | None,
    realtime: bool | None,
    out_dir: str | None,
    seed: int | None,
    record: bool,
    debug: bool = False,
    view: ViewOptions | None = None,
) -> int:
    """The ``run`` sub-command: load, set up, run, summarize; returns the exit code.

    ``view``: serve the live page (``--view``, docs/view.md)."""
    check_stdout()
    if view is not None:
        check_view_options(view)
    if seed is not None:
        check_seed(seed, "--seed")
    if out_dir is not None and not out_dir.strip():
        raise UsageError("--out: an empty path; give the directory of the run file")
    if out_dir is not None and "\0" in out_dir:
        raise UsageError("--out: the path contains a NUL byte")
    if out_dir is not None and not record:
        raise UsageError("--out with --no-record: no run file is written, so --out has no effect (drop one of them)")
    exp = load_experiment(config)
    cfg = exp.cfg
    if out_dir is not None and not cfg.record.enabled:
        raise ConfigError(f"{cfg.source}: record.enabled is false: no run file is written, so --out has no effect "
                          "(drop --out, or enable the record)")
    if duration_s is not None:
        if not (math.isfinite(duration_s) and duration_s > 0):
            raise ConfigError(f"--duration: must be a finite number > 0 s, got {duration_s:g}")
        exp = exp.with_changes(duration_s=float(duration_s), why=f"--duration {duration_s:g}")
        cfg = exp.cfg
    prep = prepare_run(exp, sim=sim, seed=seed, realtime=realtime)
    seed = prep.backend_setup.seed
    if realtime is None:
        realtime = not sim
    out = None
    if record and cfg.record.enabled:
        out = Path(out_dir) if out_dir else Path(cfg.record.out_dir)
    banner = (
        f"ieap-rt run {cfg.name}: {prep.material.name}, {prep.controller.kind} controller, {cfg.feedback} feedback, "
        f"{cfg.duration_s:g} s at {cfg.rate_hz:g} Hz, {'paced' if realtime else 'free-running'}, backend "
        f"{'sim' if sim else cfg.backend.driver}" + (f" (seed {seed})" if sim else "")
        + f"\n  controller {prep.controller_source}"
    )
    try:  # flushed now: a closed stdout is found before the run, not after it
        print(banner, flush=True)
    except BrokenPipeError:
        raise UsageError("stdout: closed (broken pipe): nothing was run") from None
    for note in prep.notes:
        _say(f"ieap-rt: warning: {note}", sys.stderr)
    if debug and out is None:
        _say("ieap-rt: warning: --debug: no run file, so the loop's source is not written", sys.stderr)
    res = run_experiment(prep, out_dir=out, live=True, debug=debug, view=view)
    where = (f"; {res.plant}" if res.plant else "") + (f"; run file {res.path}" if res.path else "")
    line = (
        f"{res.reason} after {res.samples / cfg.rate_hz:.3f} s ({res.samples} samples): "
        + (f"rms error {res.rms_err_m * 1e3:.4f} mm" if math.isfinite(res.rms_err_m) else "open loop")
        + (f", estimate - laser rms {res.rms_est_err_m * 1e3:.4f} mm"
           if cfg.feedback == "ieap" and math.isfinite(res.rms_est_err_m) else "")
        + f", peak |u| {res.peak_u_v:.3f} V, late samples {res.late_samples}{where}"
    )
    if res.learning:
        _say(res.learning, sys.stdout)
    if res.exit_code == 0:
        _say(line, sys.stdout)
    else:
        _say(f"ieap-rt: run stopped: {line}", sys.stderr)
    return res.exit_code  # the run's code even when the summary could not be shown (the file has it)


def check_stdout() -> None:
    """Refuse to start with a standard output that is closed or a pipe nobody reads (``| true``)."""
    if sys.stdout is None:
        raise UsageError("stdout: closed: nothing was run")
    try:
        fd = sys.stdout.fileno()
    except (OSError, ValueError):
        return  # not a real file (a test's capture): nothing to check
    p = select.poll()
    p.register(fd, select.POLLOUT)
    for _fd, ev in p.poll(0):
        if ev & (select.POLLERR | select.POLLNVAL):
            raise UsageError("stdout: closed (broken pipe): nothing was run")


def _say(text: str, stream: TextIO) -> None:
    """Print a line; if the stream is gone (terminal closed, reader exited) drop it and all later
    output to it, so that neither the exit code nor the interpreter's exit flush suffers."""
    try:
        print(text, file=stream, flush=True)
    except (OSError, ValueError):
        try:
            fd = stream.fileno()
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, fd)
            os.close(null)
        except (OSError, ValueError, AttributeError):
            pass

