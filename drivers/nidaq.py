"""The rig backend (plugin ``nidaq``): NI PCIe-6343, Kepco BOP amplifier and laser meter.

:class:`RigBackend` composes three parts, set up in this order and undone in the reverse order
when a later one fails (as ros2_control's lifecycle and ophyd's ``stage()`` do)::

    NiDaq        AI task (laser, sensor, i_mon[, v_mon]) + AO task (amplifier program voltage)
    LaserMeter   the analog meter's preset (scale, range; outside it -> the loop's range watchdog)
    KepcoPart    SCPI over RS-232 (only if the rig file names kepco_port): remote, voltage mode,
                 external reference, current limit; output ON at arm, OFF on every stop path

The DAQ (docs/domain.md §5 and 8): both tasks hardware-timed single point at the loop rate, the AO task
clocked from ``/Dev/ai/SampleClock``, started AO first, then AI. Setup goes through nidaqmx-python.
The per-sample path is three C calls through ctypes on the tasks' handles -- nidaqmx-python has no
wait-for-next-sample-clock, and its one-sample calls cost tens of microseconds::

    DAQmxWaitForNextSampleClock(ai, timeout, &isLate)          wait()
    DAQmxReadAnalogF64(ai, 1, timeout, GroupByChannel, buf...)   read()
    DAQmxWriteAnalogScalarF64(ao, 0, timeout, value, NULL)     write()

Their prototypes (argtypes) are fixed once and every argument is built at setup, so a call
allocates nothing. A negative status raises :class:`~ieap_rt.errors.DriverError` with NI's code and
message; a positive one (a warning) is counted and reported once at the end.

The function pointers are made from the library nidaqmx-python loaded (``nidaqmx._lib.lib_importer``,
a private name: nidaqmx is pinned to 1.7.0 and the binding is tested against a stub library with
the same exports, :mod:`ieap_rt.drivers.nidaqstub`). They are new ctypes objects: nidaqmx's own
function objects (and their argtypes) are left alone.
"""

from __future__ import annotations

import ctypes
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

from ieap_rt.config import param, parse
from ieap_rt.errors import DriverError
from ieap_rt.rt.backend import Backend, BackendSetup, EmergencyStop
from ieap_rt.rt.process import fork_child

from .kepco import KepcoPart
from .laser import LaserMeter

__all__ = ["RigBackend", "NidaqOptions", "NiDaq", "probe", "NI_MISSING"]

HW_TIMED_SINGLE_POINT = 12522
GROUP_BY_CHANNEL = 0
_WAIT_MODES = {"interrupt": 12523, "poll": 12524, "yield": 12525, "sleep": 12526}
_TERMINALS = {"rse": 10083, "nrse": 10078, "differential": 10106, "pseudodifferential": 12529}
NI_MISSING = ("NI-DAQmx is not installed on this machine (no libnidaqmx found); install NI-DAQmx "
              "(README: setting up the lab PC), or run with --sim")


@dataclass(frozen=True, kw_only=True)
class NidaqOptions:
    """Options of the rig backend (the experiment's ``backend.options``); the wiring is in the rig file."""

    late_errors_to_warnings: bool = param(
        True, doc="a missed sample clock is a warning and the loop's late watchdog decides (100 in a row); "
                  "false: NI's default, any missed clock ends the run (a non-real-time kernel misses a few "
                  "per 10^4 samples, docs/domain.md §6)",
    )
    wait_mode: Literal["interrupt", "poll", "yield", "sleep"] = param(
        "interrupt", doc="how DAQmx waits for the clock: poll spins, which SCHED_FIFO throttling punishes (docs/domain.md §6)"
    )
    warmup_iters: int = param(100, ge=0, le=100_000, doc="samples before NI-DAQmx reports lateness (NI's default)")
    timeout_s: float = param(0.1, gt=0, le=10.0, unit="s", doc="timeout of one wait, read or write (1000 periods)")
    kepco: bool = param(True, doc="talk SCPI to the Kepco when the rig file names its port")


def _lib():
    """The C library nidaqmx-python loaded (raises DriverError if NI-DAQmx is missing)."""
    try:
        from nidaqmx._lib import lib_importer
        from nidaqmx.errors import DaqNotFoundError, DaqNotSupportedError
    except ImportError as exc:  # nidaqmx is a dependency: a broken install
        raise DriverError(f"nidaqmx-python cannot be imported: {exc}") from exc
    try:
        return lib_importer.cdll._library, lib_importer.windll._library
    except (DaqNotFoundError, DaqNotSupportedError) as exc:
        raise DriverError(NI_MISSING) from exc


def _daq_error(exc: Exception, what: str) -> DriverError:
    """A nidaqmx error as the driver's error (one line, NI's code kept)."""
    code = getattr(exc, "error_code", None)
    text = " ".join(str(exc).split())
    return DriverError(f"NI-DAQmx {what}: {text}" if code is None or str(code) in text
                       else f"NI-DAQmx {what}: error {code}: {text}", error_code=code)


def probe(lab) -> list[str]:
    """Setup: the library loads and the rig file's device and channels exist; returns the problems.

    The first problem is NI-DAQmx or the device missing; the rest name channels the device lacks.
    """
    try:
        _lib()
        import nidaqmx.system

        system = nidaqmx.system.System.local()
        names = [d.name for d in system.devices]
    except DriverError as exc:
        return [str(exc)]
    except Exception as exc:  # a DaqError from the driver: say it in one line
        return [str(_daq_error(exc, "cannot list devices"))]
    if lab.device not in names:
        return [(f"NI-DAQmx has no device {lab.device!r} (devices: {', '.join(names) or 'none'}); set `device` in "
                 "the rig file (nilsdev lists them), or run with --sim")]
    dev = nidaqmx.system.Device(lab.device)
    problems = []
    try:
        ai = set(dev.ai_physical_chans.channel_names)
        ao = set(dev.ao_physical_chans.channel_names)
    except Exception as exc:
        return [str(_daq_error(exc, f"cannot read {lab.device}'s channels"))]
    for name, ch in lab.ai_channels():
        if f"{lab.device}/{ch.channel}" not in ai:
            problems.append(f"{lab.device} has no analog input {ch.channel} (ai_{name})")
    if f"{lab.device}/{lab.ao.channel}" not in ao:
        problems.append(f"{lab.device} has no analog output {lab.ao.channel} (ao)")
    return problems


def _in_child(fn, *args) -> list[str]:
    """Run ``fn(*args) -> list[str]`` in a forked child (setup), so this process never loads NI-DAQmx
    before it forks the loop (the vendor library's threads and handles do not survive a fork)."""
    r, w = os.pipe()

    def child() -> int:
        os.close(r)
        try:
            lines = fn(*args)
        except BaseException as exc:
            lines = [f"NI-DAQmx check failed: {type(exc).__name__}: {exc}"]
        os.write(w, "\n".join(line.replace("\n", " ") for line in lines).encode("utf-8", "replace"))
        return 0

    pid = fork_child(child)
    os.close(w)
    chunks = []
    while True:
        chunk = os.read(r, 65536)
        if not chunk:
            break
        chunks.append(chunk)
    os.close(r)
    os.waitpid(pid, 0)
    text = b"".join(chunks).decode("utf-8", "replace")
    return [line for line in text.splitlines() if line]


def _zero_output(lab, timeout_s: float = 1.0) -> int:
    """Setup/teardown: 0 V on the AO channel through a fresh on-demand task (raises DriverError);
    returns when the write was done (CLOCK_MONOTONIC ns, before the task is cleared)."""
    _lib()
    import nidaqmx
    from nidaqmx.stream_writers import AnalogSingleChannelWriter

    try:
        with nidaqmx.Task() as task:
            r = lab.ao_range_v
            task.ao_channels.add_ao_voltage_chan(f"{lab.device}/{lab.ao.channel}", min_val=-r, max_val=r)
            AnalogSingleChannelWriter(task.out_stream, auto_start=True).write_one_sample(0.0, timeout=timeout_s)
            return time.perf_counter_ns()
    except DriverError:
        raise
    except Exception as exc:
        raise _daq_error(exc, "cannot write 0 V through a fresh AO task") from exc


def _warm_zero_output() -> None:
    """Setup, in the guardian: load NI-DAQmx and everything :func:`_zero_output` imports, and create and
    clear one empty task (nidaqmx imports its library interpreter at the first Task: ~15 ms). Without
    this the first emergency stop spent ~200 ms loading before it wrote 0 V. An empty task reserves
    nothing on the device (raises DriverError)."""
    _lib()
    import nidaqmx
    from nidaqmx.stream_writers import AnalogSingleChannelWriter  # noqa: F401

    try:
        nidaqmx.Task().close()
    except Exception as exc:
        raise _daq_error(exc, "cannot create a task") from exc


class NiDaq:
    """The DAQ part: the AI and AO tasks and the ctypes per-sample path (see the module doc)."""

    def __init__(self, setup: BackendSetup, options: NidaqOptions) -> None:
        """Setup: nothing opened."""
        self.setup = setup
        self.options = options
        self.lab = setup.lab
        self.ai: Any = None  # nidaqmx.Task once configured
        self.ao: Any = None
        self.running = False
        self.warnings = 0
        self.last_warning = 0
        self.wait = self.read = self.write = self._not_armed

    def _not_armed(self, *args: Any) -> Any:
        raise DriverError("nidaq backend: wait/read/write before arm()")

    # ------------------------------------------------------------------ setup
    def configure(self) -> None:
        """Setup: create both tasks, their channels and timing, the real-time properties and the ctypes calls."""
        cdll, windll = _lib()
        import nidaqmx
        from nidaqmx.constants import AcquisitionType, TerminalConfiguration

        lab, o, rate = self.lab, self.options, float(self.setup.rate_hz)
        what = "creating the tasks"
        try:
            self.ai = nidaqmx.Task()
            what = "creating the AI channels"
            for name, ch in lab.ai_channels():
                r = lab.ai_range_v(ch)
                self.ai.ai_channels.add_ai_voltage_chan(
                    f"{lab.device}/{ch.channel}", name_to_assign_to_channel=name,
                    terminal_config=TerminalConfiguration(_TERMINALS[ch.terminal]), min_val=-r, max_val=r)
            what = "configuring the AI sample clock"
            self.ai.timing.cfg_samp_clk_timing(rate, sample_mode=AcquisitionType.HW_TIMED_SINGLE_POINT)
            got = self.ai.timing.samp_clk_rate
            if abs(got - rate) > 1e-9 * rate:
                raise DriverError(f"NI-DAQmx: {lab.device} runs its sample clock at {got:g} Hz, not the loop's {rate:g} Hz")
            what = "creating the AO task"
            self.ao = nidaqmx.Task()
            r = lab.ao_range_v
            self.ao.ao_channels.add_ao_voltage_chan(f"{lab.device}/{lab.ao.channel}", name_to_assign_to_channel="u",
                                                    min_val=-r, max_val=r)
            self.ao.timing.cfg_samp_clk_timing(rate, source=f"/{lab.device}/ai/SampleClock",
                                               sample_mode=AcquisitionType.HW_TIMED_SINGLE_POINT)
        except DriverError:
            self.close()
            raise
        except Exception as exc:
            self.close()
            raise _daq_error(exc, what) from exc
        proto = ctypes.WINFUNCTYPE if sys.platform.startswith("win") else ctypes.CFUNCTYPE  # type: ignore[attr-defined]
        lib = windll if sys.platform.startswith("win") else cdll
        i32, u32, f64, vp = ctypes.c_int32, ctypes.c_uint32, ctypes.c_double, ctypes.c_void_p
        try:
            set_late = proto(i32, vp, u32)(("DAQmxSetRealTimeConvLateErrorsToWarnings", lib))
            set_mode = proto(i32, vp, i32)(("DAQmxSetRealTimeWaitForNextSampClkWaitMode", lib))
            set_warm = proto(i32, vp, u32)(("DAQmxSetRealTimeNumOfWarmupIters", lib))
            # pointer arguments are declared void* and passed as prebuilt addresses of buffers this
            # object keeps alive: ctypes then checks no array or pointer type per call (~1 us less a read)
            c_wait = proto(i32, vp, f64, vp)(("DAQmxWaitForNextSampleClock", lib))
            c_read = proto(i32, vp, i32, f64, u32, vp, u32, vp, vp)(("DAQmxReadAnalogF64", lib))
            c_write = proto(i32, vp, u32, f64, f64, vp)(("DAQmxWriteAnalogScalarF64", lib))
        except AttributeError as exc:
            self.close()
            raise DriverError(f"NI-DAQmx lacks a function the loop needs: {exc}") from exc
        hai, hao = self.ai._handle, self.ao._handle
        for fn, value, name in ((set_late, int(o.late_errors_to_warnings), "ConvLateErrorsToWarnings"),
                                (set_mode, _WAIT_MODES[o.wait_mode], "WaitForNextSampClkWaitMode"),
                                (set_warm, o.warmup_iters, "NumOfWarmupIters")):
            code = fn(hai, value)
            if code < 0:  # a driver or device without this real-time property: say so and go on
                err = self._error(code, f"DAQmxSetRealTime{name}")
                print(f"ieap-rt: warning: {err}; going on with NI-DAQmx's default", file=sys.stderr)
        self._bind(c_wait, c_read, c_write, hai, hao)

    def _bind(self, c_wait, c_read, c_write, hai, hao) -> None:
        """Setup: the three realtime closures over preallocated arguments.

        Each is one ctypes call and a test of its status, nothing more: wait returns the isLate flag
        itself (a ``c_uint32``, truthy when late) and read the first three channels of the read buffer,
        a ctypes array of floats sharing its memory; both are overwritten by the next call, as the
        contract says. Reading ``late.value`` and copying the array into a list cost ~0.1 and
        ~0.2-0.3 us a sample more on the 2-core VM (tools/bench_daq_hotpath.py).
        """
        nchan = len(self.lab.ai_channels())
        arr = (ctypes.c_double * nchan)()
        raw = (ctypes.c_double * 3).from_buffer(arr)  # [laser, sensor, i_mon]: v_mon (4th), if read, left out
        late = ctypes.c_uint32(0)
        nread = ctypes.c_int32(0)
        late_p = ctypes.c_void_p(ctypes.addressof(late))
        nread_p = ctypes.c_void_p(ctypes.addressof(nread))
        arr_p = ctypes.c_void_p(ctypes.addressof(arr))
        # every constant argument as its ctypes object: the prototypes then convert nothing per call
        timeout = ctypes.c_double(float(self.options.timeout_s))
        one, fill, size, no = ctypes.c_int32(1), ctypes.c_uint32(GROUP_BY_CHANNEL), ctypes.c_uint32(nchan), ctypes.c_uint32(0)
        fail = self._fail
        warn = self._warn

        def wait() -> ctypes.c_uint32:
            """Realtime: block until the next sample clock; the isLate flag, truthy if this sample is late."""
            code = c_wait(hai, timeout, late_p)
            if code:
                if code < 0:
                    fail(code, "DAQmxWaitForNextSampleClock", True)
                warn(code)
            return late

        def read() -> ctypes.Array[ctypes.c_double]:
            """Realtime: all AI channels of this sample into the preallocated buffer; its [laser, sensor, i_mon]."""
            code = c_read(hai, one, timeout, fill, arr_p, size, nread_p, None)
            if code:
                if code < 0:
                    fail(code, "DAQmxReadAnalogF64", True)
                warn(code)
            return raw

        def write(ao_v: float) -> None:
            """Realtime: the amplifier's program voltage [V at the AO], latched at the next sample clock."""
            code = c_write(hao, no, timeout, ao_v, None)
            if code:
                if code < 0:
                    fail(code, "DAQmxWriteAnalogScalarF64", False)
                warn(code)

        self._hot = (wait, read, write)
        self._buffers = (arr, raw, late, nread)  # the addresses above point into these: keep them alive

    def _warn(self, code: int) -> None:
        self.warnings += 1
        self.last_warning = code

    def _error(self, code: int, fn: str, output_ok: bool = False) -> DriverError:
        """The driver's error for a negative status: NI's code and message, one line (setup; after a fault)."""
        msg = ""
        task = self.ai if self.ai is not None else self.ao
        try:
            msg = task._interpreter.get_extended_error_info() if task is not None else ""
        except Exception:
            pass
        if not msg:
            try:
                msg = task._interpreter.get_error_string(code) if task is not None else ""
            except Exception:
                msg = ""
        text = " ".join(msg.split()) or "no message"
        return DriverError(f"NI-DAQmx error {code} in {fn}: {text}", error_code=code, output_ok=output_ok)

    def _fail(self, code: int, fn: str, output_ok: bool) -> None:
        raise self._error(code, fn, output_ok)

    def arm(self) -> None:
        """Setup: 0 V out through a fresh task, then start AO, then AI (the AI clock starts both)."""
        _zero_output(self.lab, self.options.timeout_s * 10)
        try:
            self.ao.start()
            self.running = True
            self.ai.start()
        except Exception as exc:
            self.safe_stop()
            raise _daq_error(exc, "starting the tasks") from exc
        self.wait, self.read, self.write = self._hot

    # ------------------------------------------------------------------ teardown
    def safe_stop(self) -> None:
        """Teardown, idempotent, never raises: 0 V latched, tasks stopped, then 0 V through a fresh task."""
        if self.running:
            self.running = False
            wait, read, write = self._hot
            try:
                write(0.0)
                wait()  # the value is output at the next sample clock
            except Exception:
                pass
            for task in (self.ai, self.ao):
                try:
                    task.stop()
                except Exception:
                    pass
        self.wait = self.read = self.write = self._not_armed
        if self.ao is not None:
            try:
                _zero_output(self.lab, self.options.timeout_s * 10)
            except Exception as exc:
                print(f"ieap-rt: warning: nidaq: could not force 0 V after stopping: {exc}", file=sys.stderr)

    def close(self) -> None:
        """Teardown, idempotent: clear both tasks; report the warnings NI-DAQmx gave."""
        for name in ("ai", "ao"):
            task = getattr(self, name)
            if task is not None:
                try:
                    task.close()
                except Exception:
                    pass
                setattr(self, name, None)
        if self.warnings:
            print(f"ieap-rt: warning: NI-DAQmx gave {self.warnings} warnings (last: {self.last_warning})",
                  file=sys.stderr)
            self.warnings = 0

    def describe(self) -> str:
        """Setup: one line."""
        lab = self.lab
        ai = ",".join(ch.channel for _, ch in lab.ai_channels())
        return f"NI-DAQmx {lab.device} (AI {ai}, AO {lab.ao.channel}, HWTSP {self.setup.rate_hz:g} Hz)"

    @staticmethod
    def emergency(lab, options: NidaqOptions) -> int:
        """Teardown from another process: 0 V through a fresh AO task (raises DriverError); returns when
        the 0 V was written (CLOCK_MONOTONIC ns)."""
        return _zero_output(lab, options.timeout_s * 10)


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
        problems = _in_child(probe, setup.lab)
        if problems:
            raise DriverError(f"backend nidaq: {problems[0]}" + (f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""))

    # ------------------------------------------------------------------ setup
    def configure(self) -> None:
        """Setup: configure DAQ, laser, amplifier in order; if one fails, close the others in reverse."""
        for part in self.parts:
            try:
                part.configure()
            except BaseException:
                self._rollback(self._configured, arming=False)
                raise
            self._configured.append(part)

    def arm(self) -> None:
        """Setup: start the DAQ at 0 V, then enable the amplifier's output; on failure, undo in reverse."""
        for part in self.parts:
            try:
                part.arm()
            except BaseException:
                part.safe_stop()
                self._rollback(self._armed, arming=True)
                raise
            self._armed.append(part)
        # realtime calls go straight to the DAQ's closures (no delegation per sample)
        self.wait, self.read, self.write = self.daq.wait, self.daq.read, self.daq.write  # type: ignore[method-assign, assignment]

    def _rollback(self, parts: list, arming: bool) -> None:
        for part in reversed(parts):
            try:
                part.safe_stop()
                if not arming:
                    part.close()
            except Exception:
                pass
        parts.clear()

    # ------------------------------------------------------------------ realtime (bound to the DAQ's at arm)
    def wait(self) -> object:
        """Realtime: the DAQ's DAQmxWaitForNextSampleClock (bound at arm); the isLate flag (a c_uint32)."""
        return self.daq.wait()

    def read(self) -> Sequence[float]:
        """Realtime: the DAQ's DAQmxReadAnalogF64 (bound at arm); a ctypes array of 3 doubles."""
        return self.daq.read()

    def write(self, ao_v: float) -> None:
        """Realtime: the DAQ's DAQmxWriteAnalogScalarF64 (bound at arm)."""
        self.daq.write(ao_v)

    # ------------------------------------------------------------------ teardown
    def safe_stop(self) -> None:
        """Teardown, idempotent, never raises: 0 V at the DAQ first, then the amplifier's output off."""
        for part in self.parts:  # DAQ first: the program voltage is 0 before the output switches
            try:
                part.safe_stop()
            except Exception as exc:
                print(f"ieap-rt: warning: {type(part).__name__}.safe_stop: {exc}", file=sys.stderr)
        self._armed.clear()
        for name in ("wait", "read", "write"):  # back to the methods (the DAQ's refuse until armed again)
            self.__dict__.pop(name, None)

    def close(self) -> None:
        """Teardown, idempotent: release the parts in reverse order."""
        for part in reversed(self.parts):
            try:
                part.close()
            except Exception:
                pass
        self._configured.clear()

    def describe(self) -> str:
        """Setup: one line naming every part."""
        return "nidaq: " + "; ".join(part.describe() for part in self.parts)

    @classmethod
    def check_rig(cls, setup: BackendSetup, options: Any, *, loopback: str | None, seconds: float) -> int:
        """Setup (``ieap-rt rig check``): devices and channels against the rig file, the Kepco, an
        optional loopback, the paced loop with 0 V out; returns the exit code (see drivers/rigcheck.py)."""
        from .rigcheck import run_check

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
        _warm_zero_output()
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
