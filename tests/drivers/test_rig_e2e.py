"""`ieap-rt run` on the rig backend, end to end, without the rig.

Real processes (supervisor, writer, loop), the real nidaqmx-python on the stub NI-DAQmx library
(built with gcc), the real pyserial on a pseudo-terminal to an emulated Kepco BOP. Each fault of
the DAQ ends the run with ``error:driver: ...`` and NI's code in the run file, the device's AO at
0 V and the Kepco's output off.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from ieap_rt.datalog.reader import open_run

from ._bop import BopEmulator

REPO = Path(__file__).resolve().parents[2]
SHIPPED_RIG = REPO / "configs" / "rig" / "lab.yaml"


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    """One working directory for the module, so the controller is designed once and reused."""
    return tmp_path_factory.mktemp("rig_e2e")


def _experiment(tmp_path: Path, *, kepco_port: str | None, options: dict | None = None, duration_s: float = 0.3,
                late_max: int = 1_000_000) -> Path:
    """The shipped rig file with the emulated BOP's port, and a short H-infinity step experiment on it
    (also used by tools/guardian_latency.py)."""
    rig = yaml.safe_load(SHIPPED_RIG.read_text())
    rig["kepco_port"] = kepco_port
    # the emulated BOP is a thread on a pty: on a loaded machine it can leave a query unread for over the
    # shipped 1 s (a "Write timeout" seen once in five full runs under a CPU hog); a silent BOP then takes 5 s, not 1 s
    rig["kepco_timeout_s"] = 5.0
    (tmp_path / "rig.yaml").write_text(yaml.safe_dump(rig))
    cfg = {
        "name": "rig_e2e",
        "material": "ipmc2",
        "feedback": "laser",
        "controller": {"type": "hinf"},
        "reference": {"kind": "step", "amplitude_mm": 1.0, "start_s": 0.02},
        "duration_s": duration_s,
        "rig": "rig.yaml",
        "backend": {"driver": "nidaq", "options": options or {}},
        # the faults are the driver's: a loaded CI machine must not trip the late watchdog first
        "watchdog": {"late_max": late_max},
    }
    path = tmp_path / "rig_e2e.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def _run(cfg: Path, stub, workdir: Path, out: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ieap_rt.cli", "run", str(cfg), "--out", str(out)],
                          env=stub.env(), cwd=workdir, capture_output=True, text=True, timeout=180)


def _run_file(out: Path):
    files = sorted(out.glob("*.h5"))
    assert len(files) == 1, files
    return open_run(files[0])


def test_short_experiment_completes_on_the_stub_with_the_kepco_switched(stub_rig, tmp_path, workdir):
    stub_rig.ai = "ai0=-0.1"  # the laser reads -0.25 mm: the controller drives the output
    with BopEmulator() as bop:
        cfg = _experiment(tmp_path, kepco_port=bop.port)
        p = _run(cfg, stub_rig, workdir, tmp_path / "runs")
        assert p.returncode == 0, p.stderr
        assert "completed after 0.300 s (3000 samples)" in p.stdout
        assert bop.output_history == [False, True, False], "output OFF at setup, ON while armed, OFF at the end"
        on = bop.received.index("OUTP ON")
        assert bop.received[on:] == ["OUTP ON", "OUTP?", "OUTP OFF", "OUTP?"], "no SCPI while the loop runs"
        assert bop.dialect == "BIT" and bop.state["func"] == "VOLT" and bop.state["remote"] and bop.state["volt"] == 0
        assert bop.clamp_a == pytest.approx(2.0), "the BIT card's limit channel programmed: the voltage-mode clamp"
        assert bop.escapes == 1 and bop.errors == []
        assert {"CURR?", "VOLT?"} <= set(bop.received[:on]), "each read back before arm"
    with _run_file(tmp_path / "runs") as run:
        assert run.end_reason == "completed" and run.n_samples == 3000
        assert "nidaq: NI-DAQmx Dev1" in run.meta["backend"] and "Kepco" in run.meta["backend"]
        assert abs(run.array("u_v")).max() > 0.1, "the loop drove the output"
    assert stub_rig.state().ao_v(0) == 0.0, "the AO holds 0 V after the run"
    calls = stub_rig.calls()
    hot = [c.split()[1] for c in calls if c.split()[1].startswith(("DAQmxWaitFor", "DAQmxRead", "DAQmxWriteAnalogScalar"))]
    waits = hot.count("DAQmxWaitForNextSampleClock")
    assert hot.count("DAQmxReadAnalogF64") == 3000 and waits >= 3000


@pytest.mark.parametrize("fault,code,options", [
    # the machine's own lateness stays in the warm-up: with late errors as errors it would end the run first
    ("missed_clock@1500", -209802, {"late_errors_to_warnings": False, "warmup_iters": 100_000}),
    ("read_timeout@1500", -200474, {}),
    ("ao_error@1500", -200018, {}),
])
def test_each_daq_fault_ends_the_run_at_0_v_with_the_kepco_off(stub_rig, tmp_path, workdir, fault, code, options):
    stub_rig.ai = "ai0=-0.1"
    stub_rig.faults = fault
    with BopEmulator() as bop:
        cfg = _experiment(tmp_path, kepco_port=bop.port, options=options)
        p = _run(cfg, stub_rig, workdir, tmp_path / "runs")
        assert p.returncode == 1, p.stderr
        assert f"error:driver: NI-DAQmx error {code}" in p.stderr and "Traceback" not in p.stderr
        assert bop.output_history == [False, True, False]
        assert bop.state["output"] is False
    with _run_file(tmp_path / "runs") as run:
        assert run.end_reason.startswith(f"error:driver: NI-DAQmx error {code} in DAQmx"), run.end_reason
        assert run.n_samples == 1500
        assert abs(run.array("u_v")[-1]) > 0.1, "the output was driven when the fault came"
    state = stub_rig.state()
    assert state.ao_v(0) == 0.0 and state.tasks_running == 0
    writes = [float(c.split("value=")[1].split()[0]) for c in stub_rig.calls() if "DAQmxWriteAnalogScalarF64" in c]
    assert writes[-1] == 0.0
    if fault.startswith("read_timeout"):
        # the output still worked: the command ramps from its last value to 0 over ramp_s (100 samples)
        last_u = float(run_last_u(tmp_path / "runs"))
        ramp = writes[1 + 1500:1 + 1500 + 100]
        assert ramp[0] == pytest.approx(last_u / 2.0 * 99 / 100, rel=1e-9) and ramp[-1] == 0.0
        assert all(abs(b) <= abs(a) for a, b in zip(ramp, ramp[1:]))


def run_last_u(out: Path) -> float:
    with _run_file(out) as run:
        return float(run.array("u_v")[-1])


def test_missed_clock_as_a_warning_is_counted_and_the_run_completes(stub_rig, tmp_path, workdir):
    stub_rig.faults = "missed_clock@1500"
    # default: late errors become warnings; the machine's own late samples stay in the warm-up (uncounted)
    cfg = _experiment(tmp_path, kepco_port=None, options={"warmup_iters": 100_000})
    p = _run(cfg, stub_rig, workdir, tmp_path / "runs")
    assert p.returncode == 0, p.stderr
    assert "NI-DAQmx gave 1 warnings (last: 209802)" in p.stderr
    assert "amplifier_current_limit_a (2 A) is not programmed" in p.stdout, "said on the summary line too"
    with _run_file(tmp_path / "runs") as run:
        assert run.end_reason == "completed"
        assert ("Kepco BOP without SCPI (kepco_port is null)" in run.meta["backend"]
                and "amplifier_current_limit_a (2 A) is not programmed" in run.meta["backend"]), "an unclamped run says so"
        flags = run.array("flags").astype(int)
        assert flags[1500] & 2, "the sample is flagged late"


def test_a_missing_device_is_one_line_before_the_run(stub_rig, tmp_path, workdir):
    stub_rig.devices = "Dev7:PCIe-6343"
    cfg = _experiment(tmp_path, kepco_port=None)
    p = _run(cfg, stub_rig, workdir, tmp_path / "runs")
    assert p.returncode == 2
    assert p.stderr.strip() == ("ieap-rt: error: backend nidaq: NI-DAQmx has no device 'Dev1' (devices: Dev7); "
                                "set `device` in the rig file (nilsdev lists them), or run with --sim")
    assert not (tmp_path / "runs").exists() or not list((tmp_path / "runs").glob("*.h5"))


def test_a_silent_kepco_stops_the_start_with_the_daq_undone(stub_rig, tmp_path, workdir):
    with BopEmulator(mode="silent") as bop:
        cfg = _experiment(tmp_path, kepco_port=bop.port)
        p = _run(cfg, stub_rig, workdir, tmp_path / "runs")
    assert p.returncode == 1
    assert "error:driver: Kepco BOP on" in p.stderr and "no reply to 'ESC'" in p.stderr
    state = stub_rig.state()
    assert state.tasks_running == 0 and state.tasks_created == state.tasks_cleared, "no task left behind"


@pytest.mark.parametrize("kill", ["loop", "group"])
def test_a_killed_loop_process_is_zeroed_by_an_emergency_stop(stub_rig, tmp_path, workdir, kill):
    """SIGKILL mid-run of the loop process, or of the whole run's group (supervisor, writer, loop: no
    handler runs): the loop's tasks die with it but the AO keeps its last value; an emergency stop
    (the supervisor's or the guardian's for the loop alone; only the guardian, in its own session, for
    the group) opens a fresh AO task, writes 0 V, and switches the Kepco off, and the run file says so."""
    import os
    import signal
    import time

    stub_rig.ai = "ai0=-0.1"
    with BopEmulator() as bop:
        # a loaded machine misses the stub's timer clock in runs of 100 and more: the late watchdog would
        # end the run at 0 V before the kill this test is about (seen once in five full runs under load)
        cfg = _experiment(tmp_path, kepco_port=bop.port, duration_s=60, late_max=10**9)
        proc = subprocess.Popen([sys.executable, "-m", "ieap_rt.cli", "run", str(cfg), "--out", str(tmp_path / "runs")],
                                env=stub_rig.env(), cwd=workdir, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                start_new_session=True)
        try:
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                if stub_rig.state_path.exists():
                    st = stub_rig.state()
                    if st.ao_writes > 2000 and abs(st.ao_v(0)) > 0.05:
                        break
                time.sleep(0.05)
                if proc.poll() is not None:
                    pytest.fail(f"the run ended before the kill: {proc.communicate()[1].strip()[-300:]}")
            else:
                pytest.fail("the loop never drove the output")
            loop_pid = stub_rig.state().ao_last_pid
            assert loop_pid != proc.pid
            if kill == "group":
                os.killpg(proc.pid, signal.SIGKILL)
            else:
                os.kill(loop_pid, signal.SIGKILL)
            # the guardian keeps the stderr pipe open until it has acted and recorded: this waits for it too
            out, err = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
        if kill == "group":
            assert proc.returncode == -signal.SIGKILL
        else:
            assert proc.returncode == 1, err
            # the supervisor or the guardian (its own session), whichever sees the death first
            assert "error:loop-died (killed by SIGKILL)" in err or "error:guardian: loop process died" in err, err
        assert bop.state["output"] is False and bop.output_history[-1] is False
    st = stub_rig.state()
    assert st.ao_v(0) == 0.0
    assert st.ao_zeroed_pid not in (0, loop_pid, proc.pid if kill == "group" else 0), \
        "the 0 V came from a fresh task, not the dead loop's (for the group: the guardian's)"
    with _run_file(tmp_path / "runs") as run:
        if kill == "group":
            assert run.end_reason == "error:guardian: loop process died", run.end_reason
            assert "AO 0 V at" in run.meta["guardian"] and "OUTP? 0 at" in run.meta["guardian"], run.meta["guardian"]
        else:
            assert run.end_reason in ("error:loop-died (killed by SIGKILL)", "error:guardian: loop process died")


def test_the_laser_outside_its_range_trips_the_range_watchdog_on_the_rig(stub_rig, tmp_path, workdir):
    stub_rig.ai = "ai0=4.5"  # Omron preset: +-4 V is +-10 mm; 4.5 V is beyond the measuring range
    with BopEmulator() as bop:
        cfg = _experiment(tmp_path, kepco_port=bop.port)
        p = _run(cfg, stub_rig, workdir, tmp_path / "runs")
        assert bop.output_history == [False, True, False]
    assert p.returncode == 4, p.stderr
    with _run_file(tmp_path / "runs") as run:
        assert run.end_reason == "watchdog:range"
        assert run.array("laser_m")[0] == pytest.approx(4.5 / 400.0)
    assert stub_rig.state().ao_v(0) == 0.0
