"""The guardian brings the output to 0 V when the loop stops beating without a clean end.

Real processes (supervisor, writer, guardian, loop) through the runner, on the simulated plant with a
backend whose AO value and ``emergency_stop`` calls are visible from outside (``_guarded_run.py``):
after ``kill -9`` of the whole group, of the loop alone, or a SIGSTOPped loop, the guardian — in its
own session — has called ``emergency_stop``, the AO holds 0 V, the run file says what it did, and
the guardian has exited. After a clean end it does nothing. (The time it takes is measured by
``tools/guardian_latency.py``, not asserted here.)
"""

from __future__ import annotations

import os
import signal
import struct
import subprocess
import sys
import time
import uuid
from pathlib import Path
from typing import Callable

import pytest

from ieap_rt.datalog import open_run
from ieap_rt.errors import RecorderError

HELPER = Path(__file__).with_name("_guarded_run.py")


def wait_for(pred, timeout_s: float = 30.0, what: str = "condition"):
    """Poll until pred() is truthy (a hang guard, not a timing test); returns its value."""
    t_end = time.monotonic() + timeout_s
    while True:
        v = pred()
        if v:
            return v
        if time.monotonic() > t_end:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what() if callable(what) else what}")
        time.sleep(0.01)


def _stat(pid: int) -> list[str] | None:
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            return fh.read().rsplit(b")", 1)[1].decode().split()
    except (FileNotFoundError, ProcessLookupError):
        return None


class Guarded:
    """One run in its own session, its processes found by a mark in their environment.

    By default the run is the helper's (the evidence backend); ``argv``/``env``/``cwd`` run another
    command that records into ``tmp/runs`` (the rig on the stub, tests/drivers/test_rig_e2e.py), and
    ``ao_v`` then says where its AO value is read.
    """

    def __init__(self, tmp: Path, argv: list[str] | None = None, env: dict | None = None, cwd: Path | None = None,
                 ao_v: Callable[[], float] | None = None) -> None:
        self.out, self.ao, self.ev = tmp / "runs", tmp / "ao", tmp / "evidence"
        self.mark = f"IEAP_TEST_MARK={uuid.uuid4().hex}".encode()
        env = dict(os.environ if env is None else env, IEAP_TEST_MARK=self.mark.split(b"=")[1].decode())
        self.err = tmp / "stderr"  # a file, not a pipe: the guardian may outlive the others and say why
        tmp.mkdir(parents=True, exist_ok=True)
        if argv is None:
            argv = [sys.executable, str(HELPER), str(self.out), str(self.ao), str(self.ev)]
        if ao_v is not None:
            self.ao_v = ao_v  # type: ignore[method-assign]
        with open(self.err, "w") as err:
            self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=err, text=True, cwd=cwd,
                                         start_new_session=True, env=env)
        self.path: Path | None = None

    def ao_v(self) -> float:
        return struct.unpack("d", self.ao.read_bytes()[:8])[0] if self.ao.exists() else 0.0

    def processes(self) -> dict[int, int]:
        """pid -> session id of every live process of this run."""
        found = {}
        for d in Path("/proc").iterdir():
            if not d.name.isdigit():
                continue
            try:
                if self.mark not in (d / "environ").read_bytes().split(b"\0"):
                    continue
            except OSError:
                continue
            st = _stat(int(d.name))
            if st is not None and st[0] not in ("Z", "X"):
                found[int(d.name)] = int(st[3])
        return found

    def roles(self) -> dict[str, int]:
        procs = self.processes()
        sid = self.proc.pid  # start_new_session: the supervisor leads its session and group
        guardian = [p for p, s in procs.items() if s != sid]
        writer = [p for p in procs if p != sid and p not in guardian and self._has_file_open(p)]
        loop = [p for p, s in procs.items() if s == sid and p != self.proc.pid and p not in writer]
        assert len(guardian) == 1 and len(writer) == 1 and len(loop) == 1, procs
        return {"guardian": guardian[0], "writer": writer[0], "loop": loop[0]}

    def _has_file_open(self, pid: int) -> bool:
        try:
            return any(os.readlink(f) == str(self.path) for f in Path(f"/proc/{pid}/fd").iterdir())
        except OSError:
            return False

    def wait_driving(self) -> None:
        """Until the run records and the actuator is driven (|AO| > 50 mV)."""
        def ready() -> bool:
            assert self.proc.poll() is None, self.err.read_text()
            files = list(self.out.glob("*.h5"))
            if not files:
                return False
            self.path = files[0]
            try:
                with open_run(self.path) as run:
                    n = run.n_samples
            except RecorderError:
                return False
            return n > 2000 and abs(self.ao_v()) > 0.05

        wait_for(ready, timeout_s=120, what="the run to drive the actuator")

    def evidence(self) -> list[tuple[int, int, int]]:
        if not self.ev.exists():
            return []
        return [tuple(int(x) for x in line.split()) for line in self.ev.read_text().splitlines() if line.strip()]

    def guardian_stops(self, guardian_sid: int) -> list[tuple[int, int, int]]:
        return [e for e in self.evidence() if e[1] == guardian_sid]

    def file_attrs(self) -> dict:
        with open_run(self.path) as run:
            return dict(run.meta)

    def cleanup(self) -> None:
        for pid in self.processes():
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(10)


@pytest.fixture
def guarded(tmp_path):
    runs: list[Guarded] = []

    def start() -> Guarded:
        runs.append(Guarded(tmp_path / f"r{len(runs)}"))
        runs[-1].out.parent.mkdir(parents=True, exist_ok=True)
        return runs[-1]

    yield start
    for r in runs:
        r.cleanup()


def _after_the_guardian_acted(r: Guarded, guardian: int, what: str) -> dict:
    """Common checks: the guardian called emergency_stop, the AO is at 0 V, the file says so, it exited."""
    gsid = guardian  # the guardian leads its own session
    stops = wait_for(lambda: r.guardian_stops(gsid), timeout_s=30, what="the guardian's emergency_stop")
    assert stops[0][0] == guardian
    assert r.ao_v() == 0.0, "the AO holds 0 V"
    attrs = wait_for(lambda: (a := _attrs_or_none(r)) and "guardian" in a and a, timeout_s=60,
                     what=lambda: f"the guardian's record in the run file (stderr: {r.err.read_text()[-500:]!r})")
    assert what in attrs["guardian"] and "emergency_stop" in attrs["guardian"], attrs["guardian"]
    assert attrs["end_reason"].startswith("error:"), attrs["end_reason"]
    wait_for(lambda: not r.processes(), timeout_s=30, what="every process of the run, the guardian too, to exit")
    return attrs


def _attrs_or_none(r: Guarded) -> dict | None:
    try:
        return r.file_attrs()
    except RecorderError:
        return None


def test_kill_9_of_the_whole_group(guarded):
    r = guarded()
    r.wait_driving()
    roles = r.roles()
    assert os.getsid(roles["guardian"]) != os.getpgid(r.proc.pid), "outside the run's group and session"
    os.killpg(r.proc.pid, signal.SIGKILL)  # supervisor, writer, loop: all at once, no handler runs
    r.proc.wait(10)
    attrs = _after_the_guardian_acted(r, roles["guardian"], "loop process died")
    assert attrs["end_reason"] == "error:guardian: loop process died"


def test_kill_9_of_the_loop_alone(guarded):
    r = guarded()
    r.wait_driving()
    roles = r.roles()
    os.kill(roles["loop"], signal.SIGKILL)
    r.proc.communicate(timeout=60)
    assert r.proc.returncode == 1, r.err.read_text()
    _after_the_guardian_acted(r, roles["guardian"], "loop process died")


def test_a_stopped_loop(guarded):
    r = guarded()
    r.wait_driving()
    roles = r.roles()
    os.kill(roles["loop"], signal.SIGSTOP)  # not catchable: only the guardian can act
    r.proc.communicate(timeout=60)
    assert r.proc.returncode == 1, r.err.read_text()
    attrs = _after_the_guardian_acted(r, roles["guardian"], "loop stopped")
    assert attrs["end_reason"] == "error:guardian: loop stopped (SIGSTOP or a debugger)"
    assert _stat(roles["loop"]) is None, "the stopped loop was killed: it can never write again"


def test_a_clean_end_leaves_the_guardian_nothing_to_do(guarded):
    r = guarded()
    r.wait_driving()
    roles = r.roles()
    os.killpg(r.proc.pid, signal.SIGTERM)
    r.proc.communicate(timeout=60)
    assert r.proc.returncode == 143, r.err.read_text()
    wait_for(lambda: not r.processes(), timeout_s=30, what="the guardian to exit")
    assert _stat(roles["guardian"]) is None
    assert r.evidence() == [] and r.ao_v() == 0.0
    attrs = r.file_attrs()
    assert attrs["end_reason"] == "interrupted:SIGTERM" and "guardian" not in attrs


# ---- the pieces, in this process (times are made-up CLOCK_MONOTONIC values, not measured) ----------

def test_the_record_times_the_stops_events_from_the_last_heartbeat():
    from ieap_rt.runner.guardian import report_text

    ms = 1_000_000
    beat = 10_000 * ms
    text = report_text("loop process died", "nidaq", beat, beat + 5 * ms, beat + 7 * ms,
                       [("AO 0 V", beat + 6 * ms), ("OUTP OFF written", beat + 6 * ms + ms // 2)])
    assert text == ("loop process died: killed the loop and called emergency_stop of backend 'nidaq' 7.0 ms after "
                    "the last heartbeat (2.0 ms for the stop; AO 0 V at 6.0 ms, OUTP OFF written at 6.5 ms)")
    # the loop had stopped sampling: no heartbeat to time from, so the events are timed into the stop
    text = report_text("loop hung (blocked in a call)", "nidaq", -1, beat, beat + 3 * ms, [("AO 0 V", beat + ms)],
                       "; emergency_stop raised OSError: x")
    assert text.endswith("after the loop's end (3.0 ms for the stop; AO 0 V at 1.0 ms into the stop); "
                         "emergency_stop raised OSError: x")
    assert report_text("x", "sim", beat, beat, beat, None).endswith("(0.0 ms for the stop)")
    assert len(report_text("x", "sim", beat, beat, beat, [("e" * 40, beat)] * 20)) == 250


def test_a_stop_that_cannot_be_prepared_falls_back_to_the_unprepared_one(capsys):
    from types import SimpleNamespace

    from ieap_rt.errors import DriverError
    from ieap_rt.rt.backend import Backend
    from ieap_rt.runner.guardian import prepare_stop

    calls = []

    class Broken(Backend):
        name = "broken"

        @classmethod
        def prepare_emergency_stop(cls, setup, options):
            raise DriverError("no vendor library")

        @classmethod
        def emergency_stop(cls, setup, options):
            calls.append((setup, options))

    stop = prepare_stop(SimpleNamespace(backend_cls=Broken, backend_setup="S", backend_options="O"))
    assert "preparing the emergency stop of backend 'broken' failed (no vendor library)" in capsys.readouterr().err
    assert calls == [] and stop() == [] and calls == [("S", "O")]


def test_the_default_prepared_stop_is_emergency_stop():
    from ieap_rt.rt.backend import Backend

    calls = []

    class Plain(Backend):
        @classmethod
        def emergency_stop(cls, setup, options):
            calls.append(options)

    stop = Plain.prepare_emergency_stop(None, {"a": 1})
    assert calls == [] and stop() == [] and calls == [{"a": 1}]


def test_no_loop_starts_when_the_guardian_exits_before_it_is_ready():
    from ieap_rt.rt.process import fork_child
    from ieap_rt.runner.guardian import wait_ready
    from ieap_rt.shm import ring as shm_ring

    ring = shm_ring.Ring(1024)
    assert not wait_ready(ring, fork_child(lambda: 0), timeout_s=30)

    def ready() -> int:
        ring.header[shm_ring.H_GUARDIAN_READY] = 1
        return 0

    pid = fork_child(ready)
    assert wait_ready(ring, pid, timeout_s=30)
    os.waitpid(pid, 0)


def test_proc_state_says_a_process_is_exiting_once_it_can_run_no_more_code():
    from ieap_rt.runner.guardian import proc_state

    assert proc_state(os.getpid())[0] in ("R", "S") and proc_state(os.getpid())[2] is False
    pid = os.fork()
    if pid == 0:
        os._exit(0)
    wait_for(lambda: proc_state(pid)[0] == "Z", timeout_s=30, what="the child to be a zombie")
    assert proc_state(pid)[2] is True  # unreaped: still in /proc, but exited
    os.waitpid(pid, 0)
    assert proc_state(pid) == ("", 0, True)


def test_the_watch_tells_dead_stopped_blocked_busy_and_starved_loops_apart():
    """Looks every 5 ms at made-up times; a 40 ms timeout and 10 ms CPU ticks, as in a run."""
    from ieap_rt.runner.guardian import Watch

    ms = 1_000_000
    beat = 1_000 * ms

    def run(state, cpu_per_look, exiting=False, looks=400, patient=False):
        w = Watch(40 * ms, 10 * ms, starved_ns=1_000 * ms, patient=patient)
        cpu = 0
        for i in range(looks):
            now = beat + i * 5 * ms
            cpu += cpu_per_look(i)
            what = w.look(state, cpu, exiting, beat, now)
            if what is not None:
                return what, (now - beat) // ms
        return None, None

    assert run("R", lambda i: 0, exiting=True) == ("loop process died", 0)
    assert run("T", lambda i: 0) == ("loop stopped (SIGSTOP or a debugger)", 45)
    assert run("S", lambda i: 0) == ("loop hung (blocked in a call)", 45)
    # busy: a tick of CPU every other look (the loop has a whole CPU): 2 ticks by 20 ms, hung once past 40 ms
    assert run("R", lambda i: i % 2) == ("loop hung (running without beating)", 45)
    # runnable without CPU (a loaded machine): not hung, waited for up to starved_ns
    assert run("R", lambda i: 0) == ("loop starved of CPU for 1.0 s", 1000)
    # /proc's ticks are truncated: one or two ticks read may be ~0 or ~10 ms spent, not a busy loop;
    # three are more than 20 ms (timeout/2) without a sample
    assert run("R", lambda i: int(i == 3))[0] == "loop starved of CPU for 1.0 s"
    assert run("R", lambda i: int(i in (3, 30)))[0] == "loop starved of CPU for 1.0 s"
    assert run("R", lambda i: int(i in (3, 30, 60))) == ("loop hung (running without beating)", 300)
    # behind a simulated plant (patient): a runnable loop is given starved_ns, busy or not; the rest as before
    assert run("R", lambda i: i % 2, patient=True) == ("loop hung (running without beating)", 1000)
    assert run("R", lambda i: 0, patient=True) == ("loop starved of CPU for 1.0 s", 1000)
    assert run("T", lambda i: 0, patient=True) == ("loop stopped (SIGSTOP or a debugger)", 45)
    assert run("S", lambda i: 0, patient=True) == ("loop hung (blocked in a call)", 45)
    assert run("R", lambda i: 0, exiting=True, patient=True) == ("loop process died", 0)
    # a beating loop, the sampling not started (0) or done (-1): nothing, whatever the state
    w = Watch(40 * ms, 10 * ms)
    assert all(w.look("R", i, False, beat + i * 5 * ms, beat + i * 5 * ms + ms) is None for i in range(100))
    assert w.look("S", 0, False, 0, beat * 9) is None and w.look("T", 0, False, -1, beat * 9) is None


def test_only_the_simulated_plant_makes_the_guardian_patient():
    """Every registered driver but the simulated plant drives hardware: the guardian acts at its timeout."""
    from importlib.metadata import entry_points

    from ieap_rt.rt.backend import ENTRY_POINT_GROUP, load_backend

    names = sorted({ep.name for ep in entry_points(group=ENTRY_POINT_GROUP)})
    assert "sim" in names and len(names) >= 2
    assert {n: load_backend(n).simulated for n in names} == {n: n == "sim" for n in names}
