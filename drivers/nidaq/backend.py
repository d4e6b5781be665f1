"""The composite rig backend: DAQ, laser meter and amplifier (see the package doc), and its emergency stop."""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from typing import Any

from ieap_rt.config import parse
from ieap_rt.errors import DriverError
from ieap_rt.rt.backend import Backend, BackendSetup, EmergencyStop, Teardown

from ..kepco import KepcoPart
from ..laser import LaserMeter
from .daq import NiDaq
from .library import in_child, probe, warm_zero_output
from .options import NidaqOptions
from .rigcheck import run_check

__all__ = ["RigBackend"]


class RigBackend(Backend):
    """The rig: DAQ, laser meter and amplifier, set up in order and rolled back in reverse."""

    name = "nidaq"
    hardware_clock = True
    options_schema = NidaqOptions

    def __init__(self, setup: BackendSetup, options: NidaqOptions | dict | None) -> None:
        """Setup: parse the options and build the parts; nothing opened yet."""
        if not isinstance(options, NidaqOptions):
            options = parse(NidaqOptions, options or {}, source=setup.source, path="backend.options")
        super().__init__(setup, options)
        self.daq = NiDaq(setup, options)
        self.laser = LaserMeter(setup.lab)
        self.parts: list[Any] = [self.daq, self.laser]
        if options.kepco and setup.lab.kepco_port:
            self.parts.append(KepcoPart(setup.lab))
        self._configured: list[Any] = []
        self._armed: list[Any] = []

    @classmethod
    def preflight(cls, setup: BackendSetup, options: Any) -> None:
        """Setup, before any process starts: NI-DAQmx, the device and its channels are there.

        Runs in a forked child so this (supervisor) process does not load NI-DAQmx before it forks.
        """
        problems = in_child(probe, setup.lab)
        if problems:  # a run can go on simulated (the rig check cannot: it says only what to fix)
            more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
            raise DriverError(f"backend nidaq: {problems[0]}{more}, or run with --sim")

    # ------------------------------------------------------------------ setup
    def on_configure(self) -> None:
        """Setup: configure DAQ, laser, amplifier in order; if one fails, close the others in reverse."""
        for part in self.parts:
            try:
                part.configure()
            except BaseException:
                self._rollback("configure", self._configured, close=True)
                raise
            self._configured.append(part)

    def on_arm(self) -> None:
        """Setup: start the DAQ at 0 V, then enable the amplifier's output; on failure, undo in reverse.
        The realtime calls are then the DAQ's closures themselves (no delegation per sample)."""
        for part in self.parts:
            try:
                part.arm()
            except BaseException:
                self._rollback("arm", [*self._armed, part], close=False)
                raise
            self._armed.append(part)
        assert self.daq.hot is not None  # built by the DAQ's configure
        self.wait, self.read, self.write = self.daq.hot  # type: ignore[method-assign]

    def _rollback(self, call: str, parts: list, close: bool) -> None:
        """Setup, after a part failed: stop (and close) the parts done so far in reverse; a failure of
        that is said once, the original error then raised by the caller."""
        td = Teardown()
        for part in reversed(parts):
            td.step(f"{type(part).__name__}.safe_stop", part.safe_stop)
            if close:
                td.step(f"{type(part).__name__}.close", part.close)
        parts.clear()
        try:
            td.done()
        except DriverError as exc:
            self._teardown_failed(f"undoing a failed {call}", exc)

    # ------------------------------------------------------------------ realtime (the DAQ's, bound at arm)
    def wait(self) -> object:
        """Realtime: DAQmxWaitForNextSampleClock (the DAQ's closure, bound at arm); the isLate flag (a c_uint32)."""
        assert self.daq.hot is not None
        return self.daq.hot[0]()

    def read(self) -> Sequence[float]:
        """Realtime: DAQmxReadAnalogF64 (the DAQ's closure, bound at arm); a ctypes array of 3 doubles."""
        assert self.daq.hot is not None
        return self.daq.hot[1]()

    def write(self, ao_v: float) -> None:
        """Realtime: DAQmxWriteAnalogScalarF64 (the DAQ's closure, bound at arm)."""
        assert self.daq.hot is not None
        self.daq.hot[2](ao_v)

    # ------------------------------------------------------------------ teardown
    def on_stop(self) -> None:
        """Teardown: 0 V at the DAQ first, then the amplifier's output off; every part even if one fails."""
        td = Teardown()
        for part in self.parts:  # DAQ first: the program voltage is 0 before the output switches
            td.step(type(part).__name__, part.safe_stop)
        self._armed.clear()
        td.done()

    def on_close(self) -> None:
        """Teardown: release the parts in reverse order, every part even if one fails."""
        td = Teardown()
        for part in reversed(self.parts):
            td.step(type(part).__name__, part.close)
        self._configured.clear()
        td.done()

    def describe(self) -> str:
        """Setup: one line naming every part."""
        parts = [part.describe() for part in self.parts]
        if self.summary():
            parts.append(self.summary())
        return "nidaq: " + "; ".join(parts)

    def summary(self) -> str:
        """Setup: for the run's summary line, an amplifier whose current clamp this run did not program
        (never unsaid); "" when the Kepco is set up over SCPI."""
        if any(isinstance(part, KepcoPart) for part in self.parts):
            return ""
        why = "kepco_port is null" if not self.setup.lab.kepco_port else "backend option kepco is false"
        return (f"Kepco BOP without SCPI ({why}): its output and current limit are set by hand on the unit; "
                f"amplifier_current_limit_a ({self.setup.lab.amplifier_current_limit_a:g} A) is not programmed")

    @classmethod
    def check_rig(cls, setup: BackendSetup, options: Any, *, loopback: str | None, seconds: float) -> int:
        """Setup (``ieap-rt rig check``): devices and channels against the rig file, the Kepco, an
        optional loopback, the paced loop with 0 V out; returns the exit code (see :mod:`.rigcheck`)."""
        if not isinstance(options, NidaqOptions):
            options = parse(NidaqOptions, options or {}, source=setup.source, path="backend.options")
        return run_check(setup, options, loopback=loopback, seconds=seconds)

    @staticmethod
    def _emergency_options(setup: BackendSetup, options: Any) -> NidaqOptions:
        if isinstance(options, NidaqOptions):
            return options
        try:
            return parse(NidaqOptions, options or {}, source=setup.source, path="backend.options")
        except Exception:
            return NidaqOptions()

    @classmethod
    def emergency_stop(cls, setup: BackendSetup, options: Any) -> None:
        """Teardown, from the supervisor after the loop process died, never raises: 0 V through a fresh
        AO task (an AO keeps its last value when its process dies), then the amplifier's output off."""
        _emergency(setup.lab, cls._emergency_options(setup, options))

    @classmethod
    def prepare_emergency_stop(cls, setup: BackendSetup, options: Any) -> EmergencyStop:
        """Setup, in the guardian before the loop is forked: parse the options, load NI-DAQmx and import
        what the stop needs (nidaqmx, its task interpreter, pyserial). The stop is then a fresh AO task
        and one write of 0 V, then OUTP OFF through a fresh connection to the Kepco (measured on the
        stub: ~1 ms, against ~200 ms unprepared; tools/guardian_latency.py).

        The Kepco's port is not held open by the guardian: the loop's process talks to the Kepco while
        it configures and arms, and pyserial's open flushes the port's input (a reply the loop waits for
        could be lost); opening it at the emergency costs under 1 ms.
        """
        opts = cls._emergency_options(setup, options)
        warm_zero_output()
        if opts.kepco and setup.lab.kepco_port:
            KepcoPart.warm()
        lab = setup.lab

        def stop() -> list[tuple[str, int]]:
            return _emergency(lab, opts)

        return stop


def _emergency(lab, options: NidaqOptions) -> list[tuple[str, int]]:
    """Teardown from another process, never raises: 0 V at the AO first, then the Kepco's output off;
    returns what was done when (CLOCK_MONOTONIC ns)."""
    events: list[tuple[str, int]] = []
    try:
        events.append(("AO 0 V", NiDaq.emergency(lab, options)))
    except Exception as exc:
        print(f"ieap-rt: error: emergency stop: {exc}", file=sys.stderr)
        events.append(("AO 0 V failed", time.perf_counter_ns()))
    if options.kepco and lab.kepco_port:
        try:
            events += KepcoPart.emergency(lab)
        except Exception as exc:
            print(f"ieap-rt: error: emergency stop: {exc}", file=sys.stderr)
            events.append(("Kepco off failed", time.perf_counter_ns()))
    return events
