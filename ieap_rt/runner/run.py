"""One run, start to end: the supervisor process that forks the loop and the writer.

This is the one place that starts runs: ``ieap-rt run``, the campaign and the identification sweep
call :func:`run_experiment` (a prepared experiment) or :func:`run_config` (a loaded config) and get
a :class:`RunResult` back.

Processes of a run (all forked from this one after setup, so nothing is pickled)::

    supervisor (this)   setup, live view, signals, watches the others; never touches the rig
     ├── writer         drains the ring into the run file (ieap_rt.datalog.writer)
     └── loop           the 10 kHz loop (ieap_rt.rt.process); owns the backend

They share one :class:`~ieap_rt.shm.ring.Ring`. Every catchable signal, here or in the loop or the
writer (:mod:`ieap_rt.shm.signals`), sets the ring's stop word; the loop ramps to 0 V and ends with
``interrupted`` (SIGINT) or ``interrupted:SIGNAME``; the writer then closes the file. If the supervisor
dies, both children notice within 1 s (parent pid check). The supervisor watches the others:

- the loop dies: it records ``error:loop-died`` so the writer can finish, and calls the backend's
  emergency stop;
- the writer dies (``kill -9``, a crash): the loop is told to stop (``error:recorder: writer process
  killed by SIGKILL``), and once it has, the supervisor writes that end reason into the file the writer
  left (:func:`ieap_rt.datalog.amend.amend_run_file`: the samples up to its last flush stay);
- the writer stops making progress after the loop ended (SIGSTOPped: :data:`WRITER_STOPPED_S`; hung
  in the kernel: :data:`WRITER_HUNG_S`): it is killed and the file amended likewise, so the supervisor
  never waits for ever;
- the guardian dies before the loop's clean end (``kill -9`` of it): the run is stopped safely at once,
  ``error:guardian-died`` (a run never goes on unguarded).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import secrets
import signal
import socket
import sys
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..config import dump_yaml
from ..datalog.amend import amend_run_file
from ..datalog.learned import write_learning
from ..datalog.runfile import drop_spare, run_file_path
from ..datalog.writer import writer_main
from ..errors import IeapError, RecorderError, RunAborted, UsageError
from ..experiment_config import Experiment
from ..outputs import write_file
from ..rt.loop import build_loop, generate
from ..rt.process import fork_child, loop_main
from ..rt.realtime import keep_off_cpu
from ..rt.setup import Prepared, prepare
from ..shm.ring import (
    H_GUARDIAN, H_LATE, H_LOOP_STATE, H_READ, H_SAFE, H_STOP, H_WRITE, H_WRITER_ERROR, H_WRITER_STATE, Ring,
    STATE_DONE, STATE_INIT, STATE_RUNNING, STOP_GUARDIAN, STOP_WRITER, S_PEAK_U_V, S_RMS_ERR_M, S_RMS_EST_ERR_M, S_T_S,
)
from ..shm.signals import restore, stop_on_signals
from ..shm.stats import RunStats
from ..view.attach import RunAttachments, ViewOptions
from ..view.control import Control
from .exitcodes import exit_code_for
from .guardian import proc_state, start_guardian, wait_ready
from .learner import Learner, prepare_learning, record_learning

__all__ = ["run_experiment", "run_config", "RunResult", "WRITER_STOPPED_S", "WRITER_HUNG_S"]

#: the supervisor's poll while its learner holds a free-running loop in step (the loop may wait for it at
#: each period boundary; a poll of the supervisor costs ~0.1 ms)
HOLD_POLL_S = 0.005
#: how long a writer may stay stopped (SIGSTOP, state T) once the loop has ended before it is killed
WRITER_STOPPED_S = 2.0
#: how long a running writer may make no progress once the loop has ended (it drains the ring, then
#: finishes the file; finishing waits up to 10 s for readers to let go of the file: datalog.runfile)
WRITER_HUNG_S = 60.0


@dataclasses.dataclass(frozen=True)
class RunResult:
    """What a run ended with.

    ``reason`` is the end reason recorded in the run file (``completed``, ``interrupted``,
    ``watchdog:...``, ``error:...``), ``exit_code`` the code ``ieap-rt run`` exits with for it
    (:mod:`.exitcodes`), ``path`` the run file (None without one).
    """

    reason: str
    exit_code: int
    samples: int
    late_samples: int
    rms_err_m: float
    peak_u_v: float
    path: Path | None
    rate_hz: float = 0.0
    seed: int | None = None
    plant: str = ""  # the backend's summary (the simulated plant's profile and mismatch), or ""
    rms_est_err_m: float = math.nan  # RMS of estimate - laser
    learning: str = ""  # what the learner did (one line), or ""

    @property
    def completed(self) -> bool:
        """The run ended as planned (not stopped by a signal, a watchdog or an error)."""
        return self.reason == "completed"

    @property
    def duration_s(self) -> float:
        """Time covered by the recorded samples."""
        return self.samples / self.rate_hz if self.rate_hz > 0 else 0.0


def _show(text: str) -> bool:
    """Write the live view; False (and no more live view) once the terminal is gone (SIGHUP, EIO)."""
    try:
        sys.stdout.write(text)
        sys.stdout.flush()
        return True
    except (OSError, ValueError):
        return False


def _wait_guardian(pid: int, timeout_s: float = 15.0) -> None:
    """The guardian exits once the loop ended cleanly, or after it acted and recorded; reap it."""
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if _reap(pid)[0]:
            return
        time.sleep(0.005)


def _reap(pid: int | None) -> tuple[bool, int]:
    """(exited, status) of a child without blocking."""
    if pid is None:
        return True, 0
    try:
        got, status = os.waitpid(pid, os.WNOHANG)
    except ChildProcessError:
        return True, 0
    if got == 0:
        return False, 0
    return True, status


def _status_text(status: int) -> str:
    if os.WIFSIGNALED(status):
        return f"killed by {signal.Signals(os.WTERMSIG(status)).name}"
    return f"exit {os.WEXITSTATUS(status)}"


def _live_line(ring: Ring, total_s: float, stats: RunStats | None) -> str:
    if stats is not None:
        rms, peak, t = stats.rms_err_m, stats.peak_u_v, stats.last_t_s
    else:
        rms, peak, t = (float(ring.stats[i]) for i in (S_RMS_ERR_M, S_PEAK_U_V, S_T_S))
    if not math.isfinite(t):  # nothing recorded yet
        t, peak = 0.0, 0.0
    stop = int(ring.header[H_STOP])
    wd = "stopping" if stop else "ok"
    return (
        f"\r  t {t:7.2f} / {total_s:.2f} s | rms error "
        + (f"{rms * 1e3:7.4f} mm" if math.isfinite(rms) else "      - mm")
        + f" | peak |u| {peak:5.2f} V | "
        f"late {int(ring.header[H_LATE])} | watchdog {wd}   "
    )


def _meta(prep: Prepared, backend_desc: str, start: datetime, backend_attrs: dict | None = None) -> dict:
    cfg = prep.cfg
    return (backend_attrs or {}) | {
        "config_name": cfg.name,
        "config_yaml": dump_yaml(cfg),
        "material": prep.material.name,
        "controller": str(prep.controller.kind),
        "feedback": cfg.feedback,
        "rate_hz": float(cfg.rate_hz),
        "backend": backend_desc,
        "ieap_rt_version": __version__,
        "host": socket.gethostname(),
        "start_utc": start.strftime("%Y-%m-%dT%H:%M:%S.%fZ"),
        "seed": -1 if prep.backend_setup.seed is None else int(prep.backend_setup.seed),
        "reference": json.dumps(prep.reference.definition),  # kind, parameters, seed: a report rebuilds it
        # how the u_ff table was built ({"enabled": false} without one); u_ff itself is the u_ff_v channel
        "feedforward": json.dumps(prep.feedforward or {"enabled": False}),
    }


def run_experiment(
    prep: Prepared,
    *,
    out_dir: Path | None,
    live: bool,
    poll_s: float = 0.05,
    debug: bool = False,
    view: ViewOptions | None = None,
    control: Control | None = None,
) -> RunResult:
    """Run a prepared experiment in its processes; returns when all of them are done.

    ``out_dir`` None: no run file (the supervisor drains the ring itself). ``debug``: write the
    generated loop's source beside the run file (``NAME.loop.py``). ``view``: serve the live page
    (:mod:`ieap_rt.view`). ``control``: the caller's registration for ``ieap-rt stop`` (a campaign's,
    a sweep's); None: the run registers itself.
    """
    cfg = prep.cfg
    capacity = max(1024, int(cfg.record.ring_s * cfg.rate_hz))
    ring = Ring(capacity)
    start = datetime.now(timezone.utc)
    me = os.getpid()
    writer_pid = None
    path = None
    described = prep.backend_cls(prep.backend_setup, prep.backend_options)
    backend_desc, backend_summary, backend_attrs = described.describe(), described.summary(), described.run_attrs()
    stats = None
    built = None
    learner = _start_learning(prep, ring)
    attached = None
    # the loop's CPU (realtime.cpu) is the loop's alone: the supervisor and what it forks run on the others
    restore_cpus = keep_off_cpu(prep.loop_cpu)
    # signals first: a Ctrl-C while the writer starts is a safe stop too (the loop sees the stop word)
    old_handlers = stop_on_signals(ring)
    try:
        if out_dir is not None:
            try:
                out_dir.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise RecorderError(f"{out_dir}: cannot create the output directory: {exc.strerror or exc}") from None
            path = run_file_path(out_dir, cfg.name, start)  # an empty placeholder takes the name
            if debug:
                try:
                    write_loop_source(prep, path)
                except IeapError:
                    _drop_placeholder(path)
                    raise
            ctrl = {"A": prep.controller.A, "B": prep.controller.B, "C": prep.controller.C, "D": prep.controller.D,
                    "L": prep.controller.L, "dt_s": float(prep.controller.dt_s)}
            est: dict[str, Any] = dict(zip("ABCD", prep.estimator.abcd))
            est["dt_s"] = cfg.dt_s
            writer_pid = fork_child(writer_main, ring, path, _meta(prep, backend_desc, start, backend_attrs), ctrl, est,
                                    cfg.record.flush_s, me, True)
            built = _prebuild(prep)  # while the writer opens its file (the other core)
            t0 = time.monotonic()
            while ring.header[H_WRITER_STATE] == STATE_INIT:
                exited, status = _reap(writer_pid)
                if exited or time.monotonic() - t0 > 30:
                    break
                time.sleep(0.005)
            if ring.header[H_WRITER_STATE] != STATE_RUNNING:
                _reap(writer_pid)
                _drop_placeholder(path)
                msg = ring.writer_error() or f"{path}: the writer process did not start"
                raise RecorderError(msg if str(path) in msg else f"{path}: {msg}")
        else:
            stats = RunStats()
        # the live page's process before the guardian and the loop: it has started up before the loop runs
        attached = RunAttachments(ring, prep, path, backend_summary, writer_pid is not None, view, control)
        # the guardian before the loop: it has prepared its emergency stop and is watching before the backend arms
        try:
            guardian_pid = start_guardian(prep, ring, path, writer_pid)
            if not wait_ready(ring, guardian_pid):
                raise OSError(0, "the guardian process did not get ready (it prepares the emergency stop)")
            loop_pid = fork_child(loop_main, prep, ring, me, built)
        except OSError as exc:  # the writer waits for the loop's end: give it one, then fail in one line
            ring.set_reason(f"error:cannot start the run's processes: {exc.strerror or exc}")
            ring.header[H_SAFE] = 1  # nothing was armed: the guardian (if it started) may go
            ring.header[H_LOOP_STATE] = STATE_DONE
            if writer_pid is not None:
                os.waitpid(writer_pid, 0)
            raise RunAborted("error:fork", f"cannot start the loop process: {exc.strerror or exc}") from None
        attached.started()  # ieap-rt stop reaches this process from now on (the loop's never sees it)
        loop_done = writer_done = guardian_done = False
        writer_left_file = False  # the writer ended without finishing the file (killed, stalled, failed)
        writer_status = 0
        stall = _Stall(ring)
        tty = live and sys.stdout.isatty()
        if learner.holds:  # the loop may wait at each period boundary for the learner: look more often
            poll_s = min(poll_s, HOLD_POLL_S)
        while True:
            time.sleep(poll_s)
            attached.poll()
            if stats is not None:
                stats.update(ring.consume())
            learner.poll()
            if not loop_done:
                exited, status = _reap(loop_pid)
                if exited:
                    loop_done = True
                    if ring.header[H_LOOP_STATE] != STATE_DONE:
                        ring.set_reason(f"error:loop-died ({_status_text(status)})")
                        ring.header[H_LOOP_STATE] = STATE_DONE
                        prep.backend_cls.emergency_stop(prep.backend_setup, prep.backend_options)
            if not guardian_done and not loop_done:
                guardian_done = _reap(guardian_pid)[0]
                if guardian_done and not ring.header[H_SAFE] and not ring.header[H_GUARDIAN]:
                    if not ring.header[H_STOP]:  # no longer guarded: stop the run safely now
                        ring.header[H_STOP] = STOP_GUARDIAN
            if writer_pid is not None and not writer_done:
                exited, writer_status = _reap(writer_pid)
                if not exited and loop_done:
                    why = stall.look(writer_pid)
                    if why:  # it will never finish the file: end it; the file is amended below
                        ring.set_writer_error(why)
                        try:
                            os.kill(writer_pid, signal.SIGKILL)
                        except ProcessLookupError:
                            pass
                        os.waitpid(writer_pid, 0)
                        exited, writer_status = True, 0
                        writer_left_file = True
                if exited:
                    writer_done = True
                    if ring.header[H_WRITER_STATE] != STATE_DONE or ring.header[H_WRITER_ERROR]:
                        writer_left_file = True
                        if not ring.writer_error():
                            ring.set_writer_error(f"writer process {_status_text(writer_status)}")
                        if not ring.header[H_STOP]:
                            ring.header[H_STOP] = STOP_WRITER
            if tty:
                tty = _show(_live_line(ring, cfg.duration_s, stats))
            if loop_done and (writer_pid is None or writer_done):
                break
        if tty:
            _show(_live_line(ring, cfg.duration_s, stats) + "\n")
        if not guardian_done:
            _wait_guardian(guardian_pid)
        learner.poll(final=True)  # the periods completed since the last poll (recorded; the loop is gone)
        learning = learner.finish(path)
    finally:
        if attached is not None:
            attached.close()
        restore(old_handlers)
        if restore_cpus is not None:
            os.sched_setaffinity(0, restore_cpus)
    if stats is not None:
        stats.update(ring.consume())
        rms, peak, rms_est = stats.rms_err_m, stats.peak_u_v, stats.rms_est_err_m
    else:
        rms, peak, rms_est = (float(ring.stats[i]) for i in (S_RMS_ERR_M, S_PEAK_U_V, S_RMS_EST_ERR_M))
    reason = ring.reason() or "error:unknown"
    if writer_pid is not None and ring.header[H_WRITER_ERROR] and not reason.startswith(("error:recorder",
                                                                                           "error:disk-full")):
        reason = ring.writer_end_reason()
    if path is not None and writer_left_file:
        reason = _amend_end(path, reason)
    result = RunResult(
        reason=reason,
        exit_code=exit_code_for(reason),
        samples=int(ring.header[H_WRITE]),
        late_samples=int(ring.header[H_LATE]),
        rms_err_m=rms,
        peak_u_v=peak,
        path=path,
        rate_hz=float(cfg.rate_hz),
        seed=prep.backend_setup.seed,
        plant=backend_summary,
        rms_est_err_m=rms_est,
        learning=learning,
    )
    return result


class _Learning:
    """The learner as the supervisor steps it: a failure of its own stops learning (the loop plays on
    with the table it has), it never stops the run."""

    def __init__(self, prep: Prepared, learner: Learner | None) -> None:
        self.prep = prep
        self.learner = learner
        self.error = ""

    @property
    def holds(self) -> bool:
        """The learner holds a free-running loop in step (it waits for the learner's answers)."""
        return self.learner is not None and self.learner.lockstep and not self.learner.done

    def poll(self, final: bool = False) -> None:
        if self.learner is None:
            return
        try:
            self.learner.poll(final)
        except Exception as exc:  # a bug in the learner: stop learning, say so at the end; the loop waits no more
            self.error = f"learning stopped: {type(exc).__name__}: {exc}"
            self.learner.release()
            self.learner = None

    def finish(self, path: Path | None) -> str:
        """Record what was learned in the run file (its writer is gone); the summary line."""
        setup = self.prep.learning
        if setup is None or not setup.learn:
            return f"feedforward: started from the table learned in {setup.seeded_from}" if setup else ""
        log = self.learner.log if self.learner is not None else None
        if log is None:
            return self.error
        text = _learning_line(log, self.prep) + (f"; {self.error}" if self.error else "")
        if path is not None and path.exists():
            try:
                write_learning(path, *record_learning(log, setup))
            except RecorderError as exc:
                text += f"; not recorded: {exc}"
        return text


def _learning_line(log: Any, prep: Prepared) -> str:
    if not log.verdict:  # stopped before the first period after the head ended
        return "learning: no period completed (nothing learned)"
    counts = ", ".join(f"{n} {name}" for name, n in log.counts().items())
    rms = np.asarray(log.rms_laser_m, float)
    tail = rms[9:][np.isfinite(rms[9:])]
    amp = abs(float(prep.reference.definition.get("amplitude_mm") or 0.0)) * 1e-3
    level = ""
    if tail.size:
        level = f"; RMS error (ref - laser) from the 10th period: mean {tail.mean() * 1e3:.4f} mm, max {tail.max() * 1e3:.4f} mm"
        if amp > 0:
            level += f" ({100 * tail.mean() / amp:.2f} / {100 * tail.max() / amp:.2f} % of the amplitude)"
    gain = log.gain[-1] if log.gain else math.nan
    setup = prep.learning
    curve = ""
    if setup is not None and setup.curve is not None:
        curve = f", curve c {log.good_curve_c:.4g}/V^2"
    elif setup is not None and setup.curve_note:
        curve = f"; the curve {setup.curve_note.removeprefix('curve: ')}"
    return f"learning: {len(log.verdict)} periods ({counts}), gain now {gain:g}{curve}{level}"


def _start_learning(prep: Prepared, ring: Ring) -> _Learning:
    """The run's learner (setup, before the fork); an initial table is handed to the loop now: it plays
    it from its first cycle on."""
    setup = prep.learning
    if setup is None:
        return _Learning(prep, None)
    table = prep.plan.ff
    assert table is not None  # a learning setup exists only with a feedforward table
    if setup.seeded_from is not None and not np.array_equal(table.active_cycle(), setup.first_cycle):
        table.publish(setup.first_cycle, timeout_s=0.0)
    if not setup.learn:
        return _Learning(prep, None)
    return _Learning(prep, Learner(ring, table, setup.first_cycle, setup.model_cycle, setup.filt, setup.head_n,
                                   prep.cfg.feedforward.learning_gain, skip_first=setup.seeded_from is not None,
                                   position="laser_m" if prep.cfg.feedforward.learn_from == "laser" else "fb_m",
                                   lockstep=prep.plan.pacing == "free", curve=setup.curve, first_c=setup.first_c,
                                   first_v=setup.first_v))


class _Stall:
    """Whether a writer that is still there after the loop ended will ever finish: '' while it makes
    progress (drains the ring, changes state, burns CPU finishing the file), else why not."""

    def __init__(self, ring: Ring) -> None:
        self.ring = ring
        self.mark: tuple[int, int, int] | None = None
        self.since = time.monotonic()

    def look(self, pid: int) -> str:
        state, cpu, _exiting = proc_state(pid)
        h = self.ring.header
        mark = (int(h[H_READ]), int(h[H_WRITER_STATE]), cpu)
        now = time.monotonic()
        if mark != self.mark:
            self.mark, self.since = mark, now
            return ""
        idle = now - self.since
        if state in ("T", "t") and idle >= WRITER_STOPPED_S:
            return (f"writer process stopped (SIGSTOP) for {idle:.0f} s after the loop ended: killed; "
                    "the file holds the samples up to its last flush")
        if idle >= WRITER_HUNG_S:
            return (f"writer process made no progress for {idle:.0f} s after the loop ended (state {state}): "
                    "killed; the file holds the samples up to its last flush")
        return ""


def _prebuild(prep: Prepared) -> tuple[Any, str] | None:
    """The loop's code compiled in the supervisor, which would otherwise wait idle for the writer;
    None when that fails: the loop process then builds it and ends the run with the reason, as
    without this."""
    try:
        return build_loop(prep.plan)
    except Exception:
        return None


def _amend_end(path: Path, reason: str) -> str:
    """Write ``reason`` into a run file its writer left without one; the reason, with what failed
    appended if the file could not be amended (a full disk, a file that was never created)."""
    drop_spare(path)  # a killed writer left it: its room is for this
    try:
        amend_run_file(path, {"end_reason": reason}, only_missing=True)
    except RecorderError as exc:
        return f"{reason}; the run file has no end reason: {exc}"
    return reason


def _drop_placeholder(path: Path) -> None:
    """Remove the empty file that took a run file's name, when the run does not start."""
    try:
        if path.stat().st_size == 0:
            path.unlink()
    except OSError:
        pass


def loop_source_path(run_path: Path) -> Path:
    """Where ``--debug`` writes the generated loop's source: beside the run file."""
    return run_path.with_name(run_path.stem + ".loop.py")


def write_loop_source(prep: Prepared, run_path: Path) -> Path:
    """Write the generated loop's source beside the run file (setup; ``--debug``)."""
    return write_file(loop_source_path(run_path), generate(prep.plan), "loop's source")


#: Seeds are stored in the run file as a signed 64-bit integer.
SEED_MAX = 2**63 - 1


def check_seed(seed: object, what: str = "seed") -> int:
    """The seed, or a one-line :class:`~ieap_rt.errors.UsageError` naming ``what``."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= SEED_MAX:
        raise UsageError(f"{what}: must be an integer from 0 to 2**63-1 (it is recorded in the run file), got {seed!r}")
    return seed


def prepare_run(exp: Experiment, *, sim: bool, seed: int | None = None, realtime: bool | None = None) -> Prepared:
    """Set up one run of the resolved experiment ``exp`` (setup only, nothing starts).

    ``sim``: the simulated plant instead of ``backend.driver``; ``seed`` of its noise and drift
    (None: a fresh one, recorded in the run file); ``realtime`` paces at the loop rate (None: paced
    on the rig, free-running in simulation).
    """
    if seed is not None:
        check_seed(seed)
    if seed is None and sim:
        seed = secrets.randbits(31)  # recorded in the run file and printed, so any run can be repeated
    if realtime is None:
        realtime = not sim
    pacing = ("hardware" if not sim else "clock") if realtime else "free"
    prep = prepare(exp, sim=sim, pacing=pacing, seed=seed)
    prep.learning = prepare_learning(prep)
    return prep


def run_config(
    exp: Experiment,
    *,
    sim: bool,
    out_dir: Path | None,
    seed: int | None = None,
    realtime: bool | None = None,
    live: bool = False,
    control: Control | None = None,
) -> RunResult:
    """Set up and run one experiment; the entry point of the campaign and the identification sweep.

    Raises an :class:`~ieap_rt.errors.IeapError` for a problem found at setup (nothing ran); a
    problem during the run is the result's ``reason``/``exit_code``. Safe to call from a process of
    a process pool (the run's processes are forked from the calling one, its main thread).
    """
    return run_experiment(prepare_run(exp, sim=sim, seed=seed, realtime=realtime), out_dir=out_dir, live=live,
                          control=control)
