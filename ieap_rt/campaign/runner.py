"""Running a campaign's runs: in parallel processes in simulation, one after another on the rig.

Each run is set up in this process (:func:`ieap_rt.runner.prepare_run`; a controller is designed once
per material and controller section, then loaded from the artifact cache) and run in a child process
forked from it (which forks the run's loop and writer, as ``ieap-rt run`` does), into its own
directory ``OUT/runs/LABEL/``. A setup failure or a failed run is an outcome, never fatal to the
campaign. Free-running simulated runs go ``jobs`` at a time; rig runs go one at a time, paced by the
hardware, with ``pause_s`` between them. A run file in a run's directory that completed or was
stopped by a watchdog, and that was made from the run's config as planned now (its ``config_yaml``,
and in simulation its seed: :func:`fingerprint`), is that run's result: ``--resume`` skips such runs
(and runs again those that were interrupted, failed or killed, or whose config has changed).

SIGINT (Ctrl-C), SIGTERM or SIGHUP stops the campaign safely (:class:`Stopper`): the runs in
progress get the same signal and ramp to 0 V (their files end ``interrupted`` or
``interrupted:SIGTERM``, ...); no further run starts; the report covers what ran and the campaign
exits with 128 + the signal's number.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import signal
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from ..config import dump_yaml
from ..errors import IeapError, OutputError
from .config import PlannedRun

__all__ = ["Outcome", "execute", "finished_file", "Progress", "Stopper", "fingerprint", "STOP_SIGNALS"]

#: the signals that stop a campaign safely (and are passed on to the runs in progress)
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


@dataclass
class Outcome:
    """What became of one planned run."""

    run: PlannedRun
    status: str  # "done" (it ran; see reason) | "setup-failed" | "not-run" | "error"
    reason: str = ""  # the run file's end reason, or the setup error
    path: Path | None = None
    wall_s: float = 0.0
    started_unix: float | None = None  # when its setup began and its processes ended (time.time())
    ended_unix: float | None = None
    resumed: bool = False
    notes: list[str] = field(default_factory=list)


def run_dir(out: Path, label: str) -> Path:
    return out / "runs" / label


def is_result(end_reason: str | None) -> bool:
    """Whether a run file's end is the experiment's result: it completed, or a watchdog stopped it (the
    material's behaviour, as in the paper's aborted runs). An interrupted, failed or killed run is not:
    ``--resume`` runs it again."""
    return end_reason is not None and (end_reason == "completed" or end_reason.startswith("watchdog:"))


def fingerprint(config_yaml: str, seed: int | None) -> str:
    """What makes two runs the same experiment: the fully resolved config a run file records
    (``config_yaml``) and, simulated, its noise seed (``None``: the rig). A hash, so it is shown short."""
    return hashlib.sha256(f"{config_yaml}\0{seed}".encode()).hexdigest()[:16]


def planned_fingerprint(run: PlannedRun, *, sim: bool, seed: int, profile: str | None) -> str:
    """The fingerprint a run file of ``run`` made now would have (as :func:`_prepare` sets it up)."""
    return fingerprint(dump_yaml(_run_exp(run, sim=sim, profile=profile).cfg), run.seed(seed) if sim else None)


def _file_fingerprint(meta: dict[str, Any]) -> str:
    seed = meta.get("seed")
    sim = str(meta.get("backend", "")).startswith("sim")
    return fingerprint(str(meta.get("config_yaml", "")), int(seed) if sim and seed is not None else None)


def finished_file(out: Path, label: str, expect: str | None = None, skipped: list[str] | None = None) -> Path | None:
    """The newest run file of ``label`` whose end is a result (:func:`is_result`) and, if ``expect``
    is given, whose :func:`fingerprint` is ``expect``; else None. The names of result files made
    from another config are appended to ``skipped``."""
    from ..datalog.reader import open_run

    d = run_dir(out, label)
    if not d.is_dir():
        return None
    for p in sorted(d.glob("*.h5"), reverse=True):
        try:
            with open_run(p) as r:
                if not is_result(r.end_reason):
                    continue
                if expect is not None and _file_fingerprint(r.meta) != expect:
                    if skipped is not None:
                        skipped.append(p.name)
                    continue
                return p
        except IeapError:
            continue
    return None


class Stopper:
    """The campaign's handler of :data:`STOP_SIGNALS`: remembers the first signal, passes every one
    on to the runs in progress (so that a SIGTERM is recorded as ``interrupted:SIGTERM``, not as a
    Ctrl-C), and starts no further run. Installed for the whole command, so that the report of what
    ran is still written when a second signal comes while it is being made."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self.remote = False  # a stop asked for through the campaign's control socket (ieap-rt stop)
        self.pids: set[int] = set()
        self._old: dict[int, Any] = {}

    @property
    def stopping(self) -> bool:
        return self.signum is not None or self.remote

    def __call__(self, signum: int, frame: object) -> None:
        if self.signum is None:
            self.signum = signum
        for pid in list(self.pids):  # a terminal's Ctrl-C reaches them anyway; SIGTERM may not
            try:
                os.kill(pid, signum)
            except ProcessLookupError:
                pass

    def install(self) -> Stopper:
        for s in STOP_SIGNALS:
            self._old[s] = signal.signal(s, self)
        return self

    def restore(self) -> None:
        for s, h in self._old.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)
        self._old = {}

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name if self.signum is not None else ""


def _run_exp(run: PlannedRun, *, sim: bool, profile: str | None):
    """The experiment the run is made from (the campaign's plant profile applied)."""
    exp = run.exp
    if sim and profile is not None:
        exp = exp.replace(sim={**exp.cfg.sim, "profile": profile})
    return exp


def _prepare(run: PlannedRun, *, sim: bool, seed: int | None, profile: str | None):
    """Set up one run (in this process). The controller comes from the cache under the run's
    design name, then the config is given back its label (the run file's name)."""
    from ..runner import prepare_run

    exp = _run_exp(run, sim=sim, profile=profile)
    # simulated: free-running (as fast as the machine goes); on the rig: paced by the hardware
    prep = prepare_run(exp.replace(name=run.design_name), sim=sim, seed=seed, realtime=None if not sim else False)
    return dataclasses.replace(prep, cfg=exp.cfg)


def _child(prep, out_dir: Path, wfd: int, control=None) -> None:
    """In the forked child: run, report the result on the pipe, exit without cleanup handlers."""
    code = 1
    if control is not None:
        control.forget()  # the campaign's socket: the run registers its own
    try:
        from ..runner import run_experiment

        for s in STOP_SIGNALS:  # until the run's own handlers are in: nothing is armed yet
            signal.signal(s, signal.SIG_DFL)
        res = run_experiment(prep, out_dir=out_dir, live=False)
        msg = {"reason": res.reason, "path": str(res.path) if res.path else None}
        code = 0
    except IeapError as exc:
        msg = {"error": " ".join(str(exc).split())}
    except BaseException as exc:  # a bug: said on the pipe, the campaign goes on
        msg = {"error": f"internal error: {type(exc).__name__}: {exc}"}
    try:
        os.write(wfd, json.dumps(msg).encode())
    finally:
        os._exit(code)


@dataclass
class _Active:
    run: PlannedRun
    pid: int
    rfd: int
    t0: float
    buf: bytes = b""


class Progress:
    """One status line: runs done, the ones running, the time left (estimated from the simulated
    seconds left and the wall time per simulated second so far)."""

    def __init__(self, total: int, planned_s: float, jobs: int, stream: TextIO | None = None) -> None:
        self.total, self.left_s, self.jobs = total, planned_s, max(1, jobs)
        self.done = 0
        self.sim_done_s = 0.0
        self.wall_done_s = 0.0
        self.t0 = time.monotonic()
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self._last = ""
        self._shown = 0.0

    def finish_one(self, o: Outcome) -> None:
        self.done += 1
        self.left_s -= o.run.duration_s
        if o.status == "done" and not o.resumed:
            self.sim_done_s += o.run.duration_s
            self.wall_done_s += o.wall_s
        what = o.reason if o.status == "done" else f"{o.status}: {o.reason}"
        text = f"[{self.done}/{self.total}] {o.run.label}: {what}" + (" (resumed)" if o.resumed else "")
        if self.tty:  # above the status line, which is drawn again below it
            self.stream.write("\r" + text + " " * max(0, len(self._last) - len(text)) + "\n")
            self._last = ""
            self._shown = 0.0
        else:
            print(text, file=self.stream, flush=True)

    def eta_s(self, running: Sequence[_Active]) -> float:
        if self.sim_done_s <= 0:
            return math.nan
        per = self.wall_done_s / self.sim_done_s
        return max(0.0, self.left_s * per / self.jobs)

    def show(self, running: Sequence[_Active], note: str = "") -> None:
        now = time.monotonic()
        if not self.tty or now - self._shown < 0.5:  # redrawn twice a second at most
            return
        self._shown = now
        width = 24
        filled = int(width * self.done / max(1, self.total))
        names = ", ".join(a.run.label for a in running[:1]) + (f" (+{len(running) - 1})" if len(running) > 1 else "")
        eta = self.eta_s(running)
        left = "?" if not math.isfinite(eta) else f"{int(eta // 60)}m{int(eta % 60):02d}s"
        line = (f"\r[{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} runs | "
                f"{note or ('running ' + names if names else '')} | ~{left} left")
        line = line[:160]
        self.stream.write(line + " " * max(0, len(self._last) - len(line)))
        self.stream.flush()
        self._last = line

    def close(self) -> None:
        if self.tty and self._last:
            self.stream.write("\n")
            self.stream.flush()


def execute(
    runs: Sequence[PlannedRun],
    out: Path,
    *,
    sim: bool,
    jobs: int,
    pause_s: float,
    seed: int,
    profile: str | None,
    resume: bool,
    progress: Progress | None = None,
    on_done: Callable[[Outcome], None] | None = None,
    control=None,
    stopper: Stopper | None = None,
) -> list[Outcome]:
    """Run every planned run (or find its finished file with ``resume``); one outcome per run, in order.

    ``stopper``: the campaign's signal handler (default: one installed for the time of this call).
    ``control``: the campaign's registration (:class:`ieap_rt.view.control.Control`); a stop through it
    (``ieap-rt stop``, the page's Stop button) stops the running runs the same way (``stopped:remote``)
    and starts no further one.
    """
    jobs = max(1, jobs) if sim else 1
    outcomes: dict[str, Outcome] = {}
    pending: list[PlannedRun] = []
    prog = progress or Progress(len(runs), sum(r.duration_s for r in runs), jobs)

    def record(o: Outcome) -> None:
        if not o.resumed and o.status != "not-run":
            o.ended_unix = time.time()
            o.started_unix = o.ended_unix - o.wall_s
        outcomes[o.run.label] = o
        prog.finish_one(o)
        if on_done:
            on_done(o)

    redo: dict[str, list[str]] = {}
    for r in runs:
        skipped: list[str] = []
        found = (finished_file(out, r.label, planned_fingerprint(r, sim=sim, seed=seed, profile=profile), skipped)
                 if resume else None)
        if found is not None:
            record(Outcome(r, "done", _end_reason(found), found, resumed=True))
        else:
            pending.append(r)
            if skipped:
                redo[r.label] = skipped
    active: list[_Active] = []
    own = stopper is None
    stop = Stopper().install() if stopper is None else stopper
    told: set[int] = set()  # children a remote stop was passed on to
    remote_t0 = math.inf

    def remote() -> None:
        """A remote stop of the campaign: passed on to each running run's own control socket (or, if
        a run has not registered within 2 s, to its process as SIGINT)."""
        nonlocal remote_t0
        if control is None or not control.poll():
            return
        if not stop.stopping:
            stop.remote, remote_t0 = True, time.monotonic()
        from ..view.control import entries, request_stop

        registered = {e.pid: e for e in entries(prune=False)}
        for a in active:
            if a.pid in told:
                continue
            e = registered.get(a.pid)
            if e is not None and request_stop(e).ok:
                told.add(a.pid)
            elif time.monotonic() - remote_t0 > 2.0:
                try:
                    os.kill(a.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
                told.add(a.pid)

    last_end = None
    try:
        while pending or active:
            while pending and not stop.stopping and len(active) < jobs:
                if not sim and last_end is not None and pause_s > 0:
                    t_end = last_end + pause_s
                    while time.monotonic() < t_end and not stop.stopping:
                        prog.show(active, f"pause {t_end - time.monotonic():.0f} s before {pending[0].label}")
                        time.sleep(0.2)
                        remote()
                    if stop.stopping:
                        break
                run = pending.pop(0)
                t0 = time.monotonic()
                try:
                    prep = _prepare(run, sim=sim, seed=run.seed(seed) if sim else None, profile=profile)
                except IeapError as exc:
                    record(Outcome(run, "setup-failed", " ".join(str(exc).split()), wall_s=time.monotonic() - t0))
                    continue
                if stop.stopping:  # the signal came while it was set up: it does not start
                    pending.insert(0, run)
                    break
                notes = list(prep.notes)
                if run.label in redo:
                    notes.append(f"run again: {', '.join(redo[run.label])} in its directory was made from "
                                 "another config or seed")
                d = run_dir(out, run.label)
                try:
                    d.mkdir(parents=True, exist_ok=True)
                except OSError as exc:
                    raise OutputError(f"{d}: cannot create the run's directory: {exc.strerror or exc}") from None
                rfd, wfd = os.pipe()
                sys.stdout.flush()
                sys.stderr.flush()
                pid = os.fork()
                if pid == 0:  # pragma: no cover - the child
                    os.close(rfd)
                    _child(prep, d, wfd, control)
                os.close(wfd)
                del prep
                a = _Active(run, pid, rfd, t0)
                a.notes = notes  # type: ignore[attr-defined]
                active.append(a)
                stop.pids.add(pid)
                if stop.signum is not None:  # the signal came while the run was being forked
                    stop(stop.signum, None)
            for a in list(active):
                got, status = os.waitpid(a.pid, os.WNOHANG)
                if got == 0:
                    continue
                active.remove(a)
                stop.pids.discard(a.pid)
                last_end = time.monotonic()
                a.buf += _read_all(a.rfd)
                os.close(a.rfd)
                record(_outcome(a, status))
            remote()
            if stop.stopping and not active:
                break
            prog.show(active)
            time.sleep(0.05)
    finally:
        if own:
            stop.restore()
        for a in active:  # only when this function itself failed: do not leave children behind
            os.waitpid(a.pid, 0)
        prog.close()
    for r in pending:
        record(Outcome(r, "not-run", "the campaign was stopped before it"
                       + (f" ({stop.name})" if stop.stopping else "")))
    return [outcomes[r.label] for r in runs]


def _read_all(fd: int) -> bytes:
    chunks: list[bytes] = []
    while True:
        b = os.read(fd, 65536)
        if not b:
            return b"".join(chunks)
        chunks.append(b)


def _outcome(a: _Active, status: int) -> Outcome:
    wall = time.monotonic() - a.t0
    notes = getattr(a, "notes", [])
    try:
        msg: dict[str, Any] = json.loads(a.buf.decode() or "{}")
    except ValueError:
        msg = {}
    if "reason" in msg:
        return Outcome(a.run, "done", msg["reason"], Path(msg["path"]) if msg.get("path") else None, wall, notes=notes)
    if "error" in msg:
        return Outcome(a.run, "error", msg["error"], wall_s=wall, notes=notes)
    how = f"killed by signal {os.WTERMSIG(status)}" if os.WIFSIGNALED(status) else f"exit {os.WEXITSTATUS(status)}"
    return Outcome(a.run, "error", f"the run's process ended without a result ({how})", wall_s=wall, notes=notes)


def _end_reason(path: Path) -> str:
    from ..datalog.reader import open_run

    with open_run(path) as r:
        return str(r.end_reason)
