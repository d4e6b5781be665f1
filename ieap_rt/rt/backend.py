"""The backend interface: what the loop needs from the rig (or from the simulated plant).

A backend is the DAQ's terminals seen from the loop: it reads raw volts and writes the amplifier's
program voltage. The core scales volts to SI with the experiment's :class:`~ieap_rt.experiment_config.LabConfig`,
so the simulated plant and the rig go through the same scaling code.

Lifecycle (every method says whether it is *setup* or *realtime*)::

    cls.preflight(setup, options)                setup, supervisor: is the hardware there? (exit 2 if not)
    backend = cls(BackendSetup(...), options)   setup: parse options, nothing opened yet      -> new
    backend.configure()                          setup: open devices, create tasks, check channels -> configured
    (the loop process enters real-time mode here: GC frozen, priority, affinity, mlockall)
    backend.arm()                                setup: start tasks (the clock runs from here); output 0 V -> armed
    loop:  [backend.wait()]  backend.read()  ...  backend.write(ao_v)     realtime, only while armed
    backend.safe_stop()                          any time, never raises: output to 0 V, amplifier off -> stopped
    backend.close()                              release everything (idempotent)                -> closed
    cls.emergency_stop(setup, options)           supervisor, after the loop process died: 0 V anew
    stop = cls.prepare_emergency_stop(setup, options)   guardian, at its start (before the loop is forked)
    stop()                                       guardian, when the loop stopped beating: 0 V anew, fast

The states are enforced here, once for every driver (ros2_control's lifecycle, ophyd's refusal of a
redundant ``stage``): a driver implements the hooks ``on_configure``, ``on_arm``, ``on_stop`` and
``on_close`` and the realtime ``wait``/``read``/``write``; this class calls the hooks in order and
refuses an out-of-order call with :class:`~ieap_rt.errors.LifecycleError` (a second ``configure``,
``write`` before ``arm`` or after ``safe_stop``, ``arm`` after a stop: a stopped backend is closed,
not re-armed). A failed ``configure`` or ``arm`` leaves the backend in the ``error`` state, from
which only ``safe_stop`` and ``close`` are allowed. The realtime methods cost nothing for this: before
``arm`` and after ``safe_stop`` the instance's ``wait``/``read``/``write`` are refusing functions
that shadow the driver's, and ``arm`` removes them (a driver's ``on_arm`` may instead bind its own
per-instance callables, which are kept).

Teardown never hides a failure and never stops early: a hook's steps run through :class:`Teardown`,
which goes on past a failing step (so the steps that bring the output to 0 V still run) and raises
one DriverError naming every failure; ``safe_stop`` and ``close`` print it once (``ieap-rt: warning:
...``; the same failure is not repeated by a second call), keep it in :attr:`Backend.teardown_failures`
and leave the backend in the ``error`` state.

A backend that fails in ``configure`` or ``arm`` undoes what it did (a composite undoes its parts
in reverse order); the loop process then calls ``safe_stop`` and ``close`` anyway.

What the realtime methods may raise, and what the loop then does (:mod:`ieap_rt.rt.process`):

- nothing but :class:`~ieap_rt.errors.DriverError` (with the vendor's ``error_code``);
- from ``wait`` or ``read`` with ``output_ok=True`` (a missed clock, a read timeout: the output
  still works): the loop ramps the command from its last recorded value to 0 V over
  ``watchdog.ramp_s`` through ``write`` (paced by ``wait`` while that works), then ``safe_stop``;
- from ``write`` (``output_ok=False``): straight to ``safe_stop``, which forces 0 V its own way;
- either way the run ends with ``end_reason`` ``error:driver: <message>`` (exit code 1).

Plugins register in the entry-point group ``ieap_rt.drivers``; :func:`load_backend` finds them by
name. The core never imports a particular driver.
"""

from __future__ import annotations

import abc
import enum
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import TYPE_CHECKING, Any, Callable, ClassVar

from ..errors import DriverError, DriverNotFound, LifecycleError

if TYPE_CHECKING:
    from ..experiment_config import LabConfig
    from ..materials import Material

__all__ = ["Backend", "BackendSetup", "BackendState", "Teardown", "EmergencyStop", "unprepared_emergency_stop", "load_backend", "available_backends", "ENTRY_POINT_GROUP"]

ENTRY_POINT_GROUP = "ieap_rt.drivers"

#: A prepared emergency stop (:meth:`Backend.prepare_emergency_stop`): never raises; returns what it did
#: when, as (event, CLOCK_MONOTONIC ns) pairs, e.g. ``[("AO 0 V", t)]``, for the guardian's record.
EmergencyStop = Callable[[], list[tuple[str, int]]]


class BackendState(enum.Enum):
    """Where a backend is in its lifecycle (see the module doc)."""

    NEW = "new"
    CONFIGURED = "configured"
    ARMED = "armed"
    STOPPED = "stopped"
    CLOSED = "closed"
    ERROR = "error"


_REALTIME = ("wait", "read", "write")


def one_line(exc: BaseException) -> str:
    """An exception as one line of text (setup/teardown)."""
    return " ".join(str(exc).split()) or type(exc).__name__


class Teardown:
    """Setup/teardown: run every step of a teardown even when one fails, then raise one DriverError
    naming each failure (:meth:`done`). A failure is never swallowed, and never skips the steps after
    it (the steps that bring the output to 0 V)::

        td = Teardown()
        td.step("latched 0 V", write, 0.0)
        td.step("stopping the AI task", ai.stop)
        td.done()                      # raises DriverError("latched 0 V: ...; ...") if any failed
    """

    def __init__(self) -> None:
        self.failures: list[str] = []

    def step(self, name: str, fn: Callable[..., object], *args: Any) -> bool:
        """Run ``fn(*args)``; on an exception record ``name: message`` and return False."""
        try:
            fn(*args)
        except Exception as exc:
            self.failures.append(f"{name}: {one_line(exc)}")
            return False
        return True

    def done(self) -> None:
        """Raise one DriverError naming every failed step (nothing if none failed)."""
        if self.failures:
            raise DriverError("; ".join(self.failures))


@dataclass(frozen=True)
class BackendSetup:
    """What every backend is told at construction (setup).

    Attributes
    ----------
    rate_hz
        Loop rate [Hz]; hardware backends clock their tasks at this rate.
    lab
        The experiment's LabConfig (channel scaling, ranges, resolution).
    material
        The Material (only the simulated plant uses it; None where no plant is simulated, as in
        ``ieap-rt rig check``).
    seed
        Seed of any randomness (simulated noise and drift).
    source
        The config file, for error messages.
    """

    rate_hz: float
    lab: LabConfig
    material: Material | None = None
    seed: int | None = None
    source: str = "<config>"


class Backend(abc.ABC):
    """Base class of every backend plugin.

    Class attributes
    ----------------
    name
        The plugin's name (its entry-point name).
    hardware_clock
        True if :meth:`wait` blocks on a hardware sample clock; the loop then paces on it. False: the
        loop paces on a monotonic clock (``--realtime``) or runs free (``--no-realtime``).
    options_schema
        A config dataclass (see :mod:`ieap_rt.config`) for the backend's options, or None.
    simulated
        True if nothing physical is behind the backend (the simulated plant): a stalled loop harms
        nothing, so the guardian gives a runnable loop that does not beat :data:`ieap_rt.runner.guardian.STARVED_S`
        before it acts, busy or not (a loaded machine or a VM that takes the CPU stalls a free-running
        loop for tens of ms). False (every driver of a rig): it acts at ``watchdog.guardian_timeout_s``.
    """

    name: ClassVar[str] = "?"
    hardware_clock: ClassVar[bool] = False
    options_schema: ClassVar[type | None] = None
    simulated: ClassVar[bool] = False

    def __init__(self, setup: BackendSetup, options: Any) -> None:
        """Setup: keep the setup and the parsed options; open nothing yet (state ``new``)."""
        self.setup = setup
        self.options = options
        self.state = BackendState.NEW
        #: each teardown failure said so far (``safe_stop``/``close``), in order; empty when none failed
        self.teardown_failures: list[str] = []
        self._failed_in = ""
        self._refusals = {name: self._refusal(name) for name in _REALTIME}
        self._refuse_realtime()

    # ------------------------------------------------------------------ the lifecycle (enforced here)
    def configure(self) -> None:
        """Setup: open devices, create and configure tasks, preallocate every buffer (``new`` -> ``configured``).

        Calls the driver's :meth:`on_configure`; if it raises, the backend is in the ``error`` state.
        """
        self._start("configure", BackendState.NEW, self.on_configure)
        self.state = BackendState.CONFIGURED

    def arm(self) -> None:
        """Setup: start acquisition with the output at 0 V (``configured`` -> ``armed``); the realtime
        methods work from here until :meth:`safe_stop`.

        Calls the driver's :meth:`on_arm`; if it raises, the backend is in the ``error`` state.
        """
        self._start("arm", BackendState.CONFIGURED, self.on_arm)
        for name in _REALTIME:  # the driver's own methods, unless on_arm bound callables of its own
            if self.__dict__.get(name) is self._refusals[name]:
                del self.__dict__[name]
        self.state = BackendState.ARMED

    def safe_stop(self) -> None:
        """Setup/teardown, idempotent, never raises: output to 0 V and the amplifier disabled (-> ``stopped``).

        Calls the driver's :meth:`on_stop` unless nothing was opened yet or the last stop succeeded;
        a failure is printed once, kept in :attr:`teardown_failures`, and leaves the ``error`` state.
        """
        self._refuse_realtime()
        if self.state in (BackendState.NEW, BackendState.STOPPED, BackendState.CLOSED):
            return
        try:
            self.on_stop()
        except Exception as exc:
            self._teardown_failed("safe_stop", exc)
            return
        if self.state is not BackendState.ERROR:
            self.state = BackendState.STOPPED

    def close(self) -> None:
        """Teardown, idempotent, never raises: :meth:`safe_stop` if still armed, then release devices and
        tasks (-> ``closed``). A failure is printed once and kept in :attr:`teardown_failures`."""
        if self.state is BackendState.CLOSED:
            return
        if self.state is BackendState.ARMED:
            self.safe_stop()
        opened = self.state is not BackendState.NEW
        self.state = BackendState.CLOSED
        self._refuse_realtime()
        if opened:
            try:
                self.on_close()
            except Exception as exc:
                self._teardown_failed("close", exc)
                self.state = BackendState.CLOSED

    # ------------------------------------------------------------------ the driver's hooks
    @abc.abstractmethod
    def on_configure(self) -> None:
        """Setup, called by :meth:`configure` once: open, create, preallocate; undo what it did if it fails."""

    @abc.abstractmethod
    def on_arm(self) -> None:
        """Setup, called by :meth:`arm` once: start with the output at 0 V; undo what it did if it fails.
        May bind per-instance realtime callables (``self.write = ...``), which :meth:`arm` keeps."""

    @abc.abstractmethod
    def on_stop(self) -> None:
        """Teardown, called by :meth:`safe_stop`: output to 0 V, amplifier off, every step even if one
        fails (use :class:`Teardown`); raise a DriverError naming what failed."""

    def on_close(self) -> None:
        """Teardown, called by :meth:`close` after the stop: release devices and tasks, every step even if
        one fails; raise a DriverError naming what failed. Default: nothing to release."""

    # ------------------------------------------------------------------ realtime
    def wait(self) -> object:
        """Realtime, allocation-free: block until the next sample clock; return a truthy value if late.

        The value may be the backend's own flag object (the rig's is NI's isLate, a ``c_uint32``),
        valid until the next :meth:`wait`: test it (``if wait():``, ``bool(wait())``), do not keep it.
        Only called when ``hardware_clock`` is True; raises only DriverError.
        """
        return False

    @abc.abstractmethod
    def read(self) -> Sequence[float]:
        """Realtime, allocation-free: sample the inputs (raises only DriverError, see the module doc).

        Returns the backend's own preallocated sequence ``[laser_v, sensor_v, i_mon_v]`` (volts at the
        DAQ's terminals; indexing it gives Python floats), valid until the next :meth:`write`: a list
        (sim) or a ctypes array sharing the DAQ's read buffer (nidaq). Copy it (``list(raw)``) to keep it.
        """

    @abc.abstractmethod
    def write(self, ao_v: float) -> None:
        """Realtime, allocation-free: set the amplifier's program voltage [V at the DAQ's AO] (raises only
        DriverError)."""

    # ------------------------------------------------------------------ the machinery
    def _why(self, call: str) -> str:
        state = self.state
        if state is BackendState.ERROR:
            return f"after the failed {self._failed_in or 'teardown'}() (only safe_stop() and close() are left)"
        if state is BackendState.CLOSED:
            return "after close()"
        if state is BackendState.STOPPED:
            return "after safe_stop() (a stopped backend is closed, not armed again)"
        if state is BackendState.NEW:
            return "before configure()"
        if call in _REALTIME:
            return "before arm()"
        if call == "configure" or state is BackendState.ARMED:
            return f"a second time (the backend is {state.value})"
        return f"while {state.value}"

    def _refusal(self, call: str) -> Callable[..., Any]:
        def refuse(*args: Any) -> Any:
            raise LifecycleError(f"{self.name} backend: {call}() {self._why(call)}")

        refuse.__doc__ = f"Realtime: refuses ({call}() is allowed only while armed)."
        return refuse

    def _refuse_realtime(self) -> None:
        self.__dict__.update(self._refusals)

    def _require(self, call: str, state: BackendState) -> None:
        if self.state is not state:
            raise LifecycleError(f"{self.name} backend: {call}() {self._why(call)}")

    def _start(self, call: str, state: BackendState, hook: Callable[[], None]) -> None:
        """Run a start hook from ``state``; if it raises, the ``error`` state (and the error goes on)."""
        self._require(call, state)
        try:
            hook()
        except BaseException:
            self._enter_error(call)
            self._refuse_realtime()
            raise

    def _enter_error(self, call: str) -> None:
        self.state = BackendState.ERROR
        self._failed_in = call

    def _teardown_failed(self, call: str, exc: BaseException) -> None:
        """Say a teardown failure once (the same one again is not repeated) and keep it."""
        text = f"{self.name} backend: {call}: {one_line(exc)}"
        if self.state is not BackendState.CLOSED:
            self._enter_error(call)
        if text not in self.teardown_failures:
            self.teardown_failures.append(text)
            print(f"ieap-rt: warning: {text}", file=sys.stderr)

    def describe(self) -> str:
        """One line for the run file and the terminal (setup)."""
        return self.name

    def summary(self) -> str:
        """A few words for the run's summary line, or "" (setup); the sim says its plant profile."""
        return ""

    def run_attrs(self) -> dict[str, str | float | int]:
        """Extra attributes of the run file (setup), e.g. the simulated plant's profile and mismatch."""
        return {}

    @classmethod
    def preflight(cls, setup: BackendSetup, options: Any) -> None:
        """Setup, in the supervisor before any process starts: raise DriverError (one line) if the
        backend's hardware or vendor library is missing, so the run stops with exit 2 before it begins.
        The default (simulated backends) has nothing to check."""

    @classmethod
    def emergency_stop(cls, setup: BackendSetup, options: Any) -> None:
        """Teardown, from the supervisor process, never raises: force 0 V after the loop process died.

        A hardware driver opens its output anew here and writes 0 V (the dead process's tasks are
        gone but an AO keeps its last value). The simulated plant has nothing to do.
        """

    @classmethod
    def check_rig(cls, setup: BackendSetup, options: Any, *, loopback: str | None, seconds: float) -> int:
        """Setup (``ieap-rt rig check``): check the hardware against the rig file, printing one line per
        finding, with the output kept at 0 V; returns the exit code (0: every step passed).

        ``loopback`` names a spare analog input wired to the AO (or None); ``seconds`` is how long to
        run the paced loop. The default (a backend with no hardware) refuses with a DriverError.
        """
        raise DriverError(f"backend {cls.name!r} has no rig check")

    @classmethod
    def check_options(cls, options: Any, source: str | None) -> None:
        """``ieap-rt check``: what the schema alone cannot check in parsed ``options`` (files they name,
        relative to the config ``source``); raises ConfigError (one line). Default: nothing."""

    @classmethod
    def prepare_emergency_stop(cls, setup: BackendSetup, options: Any) -> EmergencyStop:
        """Setup, in the guardian process when it starts (the supervisor forks the loop only after
        this returned): make ready now whatever the emergency stop would otherwise do first and
        slowly, and return the stop itself, which the guardian calls when the loop stops beating
        (it has 100 ms from the last heartbeat to 0 V). What to prepare: imports, the vendor library,
        parsed options; not what the loop will open (a device, a port), which is the loop's.

        The stop never raises and returns ``[(event, CLOCK_MONOTONIC ns)]``, what it did when (the
        guardian records it; ``[]`` says nothing). This may raise :class:`~ieap_rt.errors.DriverError`;
        the guardian then warns and falls back to :meth:`emergency_stop`. The default prepares nothing
        and calls :meth:`emergency_stop` (enough for a backend whose stop is quick, like the simulated
        plant's).
        """
        return unprepared_emergency_stop(cls, setup, options)


def unprepared_emergency_stop(cls: type[Backend], setup: BackendSetup, options: Any) -> EmergencyStop:
    """The stop that prepares nothing: a call of ``cls.emergency_stop(setup, options)``, no events."""
    def stop() -> list[tuple[str, int]]:
        cls.emergency_stop(setup, options)
        return []

    return stop


def available_backends() -> list[str]:
    """Names of the installed backend plugins."""
    return sorted({ep.name for ep in entry_points(group=ENTRY_POINT_GROUP)})


def load_backend(name: str) -> type[Backend]:
    """The backend class registered under ``name``.

    Raises
    ------
    DriverNotFound
        No plugin of that name is installed (the message lists the installed ones).
    DriverError
        The plugin is installed but fails to import (the message names it and the cause).
    """
    eps = [ep for ep in entry_points(group=ENTRY_POINT_GROUP) if ep.name == name]
    if not eps:
        known = ", ".join(available_backends()) or "none"
        raise DriverNotFound(f"backend {name!r} is not installed (installed: {known})")
    try:
        cls = eps[0].load()
    except Exception as exc:  # a broken plugin: say which and why, never 'not found'
        raise DriverError(f"backend {name!r} ({eps[0].value}) failed to load: {type(exc).__name__}: {exc}") from exc
    if not (isinstance(cls, type) and issubclass(cls, Backend)):
        raise DriverError(f"backend {name!r} ({eps[0].value}) is not an ieap_rt Backend subclass")
    return cls
