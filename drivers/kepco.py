"""The Kepco BOP amplifier (a rig part): analog programming model, rating, and SCPI over RS-232.

The loop programs the BOP through its analog input from a DAQ AO (output = gain x program +
offset, the rig file's ``amplifier_*`` values; rating of the 20-10MC: +-20 V, +-10 A, limits above
it are refused when the rig file loads). SCPI over RS-232 is for setup and safety only, never
inside the loop. Sources: the Kepco BOP-MG / 1KW operator manual (BOP HIPWR 111315; §3.3.3.2,
§3.3.6, §3.5.6, appendix B), the BIT 4886 operator manual (P/N 243-1303; §4.1.1.1, appendix B), and
the public drivers that set a BOP's voltage-mode compliance (PyMeasure's ``KepcoBOP3612``, a BOP
36-12 with a BIT 4886: ``CURRent %g`` is "the compliance current" in voltage mode; magdynlab's
``KEPCO_BOP``).

**Two dialects** (:data:`DIALECTS`), chosen from the interface ``*IDN?`` names (:func:`interface_of`):

- ``MG`` (a 1 kW BOP's own SCPI), as below;
- ``BIT`` (a BIT 4886 / 4882 / 232 card, the only SCPI a 200 W BOP 20-10 has): the card has a *main*
  channel, the mode's own quantity, and a *limit* channel, the complementary one, both programmed
  with the same two commands (BIT 4886 manual §4.1.1.1): in voltage mode ``CURR <A>`` is the
  current limit (symmetric), read back with ``CURR?``. The card's appendix B documents no
  ``CURR:PROT``, no ``OUTP:MODE`` and no external reference mode, so none is sent: the off state is
  the card's own ``OUTP OFF`` (``kepco_output_off_mode`` is an MG setting), and the BOP's analog
  input programs the output beside the card's ``VOLT 0`` (read back with ``VOLT?``).

Whichever the dialect, a clamp command the unit answers with ``-113`` (undefined header) is retried
with the other dialect's (``CURR:PROT`` <-> ``CURR``), and the clamp that was accepted is read back
and compared before the output may come on; if neither is accepted the start is refused. MG::

    ESC                   clears the unit's input buffer; the BOP answers CR LF (§3.5.6.1)
    *IDN?                 -> KEPCO,BIT 4886 20-10 ... | KEPCO BOP BIT232 REV. 3.1 | KEPCO,BOP1KW 50-20 ...
                             (refused if not a Kepco BOP; the interface it names is reported)
    OUTP OFF, OUTP?       -> 0 (each switch is read back, B.13/B.14)
    SYST:REM ON           remote
    FUNC:MODE VOLT        voltage mode
    VOLT 0                the internal reference at 0
    OUTP:MODE RESISTIVE   what "output off" means (B.15-B.17, §3.3.6; the rig file's kepco_output_off_mode)
    CURR:PROT <A>         the voltage-mode current clamp: the *protection* limit (B.27-B.35, §3.3.3.2: "in
                          voltage mode the current protect channel is clamped to the limit value");
                          CURR:LIM is a software limit of the main channel that needs MEM:UPD (B.21)
    VOLT:MODE EXT         the analog input programs the output (+-10 V -> +-rated, B.94)
    each followed by SYST:ERR? -> 0,"No error" (so an error names its command), then read back:
    OUTP:MODE?, CURR:PROT? (compared with the rig file's amplifier_current_limit_a), VOLT:MODE? -> EXT

The line protocol (§3.5.6.2): CR or LF ends a line; **after every command line the BOP sends CR LF**
-- a command's reply is an empty line, a query's is its text, each ending CR LF. This client reads
that line after every command (an unread CR LF would be taken for the next query's reply). Echo
mode (§3.5.6.2.2, off by default) echoes every character back: the client refuses it with a message
that says to switch it off on the front panel, rather than parse around it. XON/XOFF bytes are never
data. RS-232 at the rig file's baud rate (the unit's is OFF by default: set it on the front panel,
§3.5.6), 8N1, XON/XOFF.

BIT (BIT 4886 manual §4.1.1.1; *unverified on the lab's unit*: the BIT 232's and BIT 4882's command
sets are taken to be the BIT 4886's, and whether the card knows ``SYST:REM`` -- the setup is refused
with -113 naming it if not)::

    ESC, *IDN?, OUTP OFF, OUTP? as above
    SYST:REM ON, FUNC:MODE VOLT, VOLT 0
    CURR <A>              the limit channel in voltage mode: the current clamp (§4.1.1.1)
    each followed by SYST:ERR?, then read back: CURR? (compared), VOLT? (0)

Output is enabled only while the loop is armed: OFF at configure, ON at arm, OFF at every stop
(safe_stop, the rollback of a failed start, emergency_stop from the supervisor).

Transports are passed in: :class:`KepcoBOP` takes any object with pyserial's ``write``,
``read_until``, ``in_waiting`` and ``read``, so tests hand it a pseudo-terminal (real pyserial, real
bytes) or a (sent, reply) protocol list.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass
from typing import Any, Callable

from ieap_rt.errors import DriverError

__all__ = ["KepcoBOP", "KepcoPart", "BopSettings", "Dialect", "DIALECTS", "dialect_of", "open_port", "interface_of",
           "OFF_MODES"]

_FLOW = bytes([0x11, 0x13])  # XON, XOFF: never data
ESC = b"\x1b"
#: the rig file's kepco_output_off_mode -> the OUTP:MODE argument (B.17's long forms)
OFF_MODES = {"resistive": "RESISTIVE", "active": "ACTIVE"}
#: how far a read-back protection limit may be from the one programmed [A]: the unit returns its
#: calibrated value (the BIT 4886 manual, B.2: VOLT 14 may read back 13.9997)
_PROT_TOL_A = 0.01


@dataclass(frozen=True)
class Dialect:
    """The SCPI a BOP's interface speaks for what :meth:`KepcoBOP.setup` programs."""

    name: str
    clamp: str  #: the voltage-mode current clamp (followed by the limit in A)
    clamp_query: str
    clamp_source: str  #: where the manual says it clamps
    off_mode: bool  #: OUTP:MODE is in its command set
    external_reference: bool  #: VOLT:MODE EXT is in its command set


DIALECTS = {
    "MG": Dialect("MG", "CURR:PROT", "CURR:PROT?", "protection limit, BOP-MG manual B.27-B.35, §3.3.3.2",
                  off_mode=True, external_reference=True),
    "BIT": Dialect("BIT", "CURR", "CURR?", "limit channel, BIT 4886 manual §4.1.1.1", off_mode=False,
                   external_reference=False),
}


def dialect_of(interface: str) -> Dialect:
    """The dialect of an interface :func:`interface_of` named (``BIT ...`` -> BIT, else MG)."""
    return DIALECTS["BIT" if interface.startswith("BIT") else "MG"]


def open_port(port: str, baud: int, timeout_s: float) -> Any:
    """Setup: open the Kepco's serial port with pyserial (a device path or a pyserial URL)."""
    import serial

    try:
        return serial.serial_for_url(port, baudrate=baud, bytesize=8, parity="N", stopbits=1, xonxoff=True,
                                     timeout=timeout_s, write_timeout=timeout_s)
    except (serial.SerialException, ValueError, OSError) as exc:
        raise DriverError(f"Kepco BOP: cannot open serial port {port}: {exc}") from exc


def interface_of(idn: str) -> str:
    """The SCPI interface an ``*IDN?`` reply names: ``BIT 4886``, ``BIT 232``, ``BIT 4882``, ``MG``
    (the 1 kW units' own, e.g. ``KEPCO,BOP1KW 50-20 ,...`` or ``KEPCO,BOP 50-20MG,...``) or ``unknown``."""
    up = idn.upper()
    card = re.search(r"BIT\s*(4886|4882|232)", up)
    if card:
        return f"BIT {card.group(1)}"
    if "1KW" in up or re.search(r"BOP\s*\d+-\d+\s*MG", up):
        return "MG"
    return "unknown"


@dataclass(frozen=True)
class BopSettings:
    """What :meth:`KepcoBOP.setup` programmed and read back (setup)."""

    off_mode: str
    protection_a: tuple[float, ...]
    volt_mode: str
    clamp: str = "CURR:PROT"  #: the command that set the clamp
    dialect: str = "MG"

    def describe(self) -> str:
        prot = ", ".join(f"{a:+.3f}" for a in self.protection_a)
        src = DIALECTS["BIT" if self.clamp == "CURR" else "MG"].clamp_source
        return (f"{self.dialect} dialect: current clamp {prot} A by {self.clamp} ({src}; read back), off = "
                f"{self.off_mode}, reference {self.volt_mode}")


class KepcoBOP:
    """SCPI client of a Kepco BOP over a serial transport (setup and safety only)."""

    def __init__(self, port: Any, *, where: str = "Kepco BOP", timeout_s: float = 1.0) -> None:
        """Setup: keep the transport (already open)."""
        self.port = port
        self.where = where
        self.timeout_s = timeout_s

    def _send(self, data: bytes, what: str) -> None:
        try:
            self.port.write(data)
        except Exception as exc:  # SerialTimeoutException, OSError: one line, never a traceback
            raise DriverError(f"{self.where}: cannot send {what!r}: {exc}") from exc

    def _discard_stale(self) -> None:
        """Read away what is already received (a late reply to an earlier query). Not
        ``reset_input_buffer``: tcflush(TCIFLUSH) also drops bytes the line discipline has not yet
        processed, and an XON among them is lost -- the output then stays stopped (IXON) and the next
        command times out on write (seen on the emulated BOP under load)."""
        try:
            waiting = int(getattr(self.port, "in_waiting", 0) or 0)
            if waiting > 0:
                self.port.read(waiting)
        except Exception as exc:
            raise DriverError(f"{self.where}: reading the serial input failed: {exc}") from exc

    def _line(self, after: str) -> str:
        """Setup: the next line the BOP sends (its CR LF removed; "" for the CR LF after a command)."""
        try:
            line = self.port.read_until(b"\n")
        except Exception as exc:
            raise DriverError(f"{self.where}: reading the reply to {after!r} failed: {exc}") from exc
        line = bytes(b for b in line if b not in _FLOW)
        if not line.endswith(b"\n"):
            got = f" (got {line[:40]!r})" if line else ""
            raise DriverError(f"{self.where}: no reply to {after!r} within {self.timeout_s:g} s{got}; check the "
                              "cable (null modem), the port, and the unit's baud rate and XON/XOFF (its baud rate is "
                              "OFF until set on the front panel, manual §3.5.6)")
        try:
            text = line.decode("ascii").strip()
        except UnicodeDecodeError:
            raise DriverError(f"{self.where}: garbled reply to {after!r}: {line[:40]!r}") from None
        if any(not c.isprintable() for c in text):
            raise DriverError(f"{self.where}: garbled reply to {after!r}: {line[:40]!r}")
        return text

    def _echoed(self, command: str, text: str) -> None:
        if text and text.upper().startswith(command.upper()):
            raise DriverError(f"{self.where}: the BOP echoes what it is sent ({command!r} came back): its echo mode "
                              "is on; switch echo off on the unit's front panel (manual §3.5.3.2, Table 3-16)")

    def clear(self, *, wait: bool = True) -> None:
        """Setup: ESC -- the unit clears its input buffer (a half line left by an earlier program) and
        answers CR LF (manual §3.5.6.1, §3.5.6.2); that CR LF is read away (``wait=False``: not waited
        for; the next query reads it away)."""
        self._discard_stale()
        self._send(ESC, "ESC")
        if not wait:
            return
        text = self._line("ESC")
        if text:
            raise DriverError(f"{self.where}: ESC answered {text!r}, expected the CR LF of a cleared input buffer")

    def send_line(self, command: str) -> None:
        """Setup: send one command line (what was received before is read away first)."""
        self._discard_stale()
        self._send(command.encode("ascii") + b"\n", command)

    def ack(self, command: str) -> None:
        """Setup: read the CR LF the BOP sends after a command line (§3.5.6.2); refuse anything else."""
        text = self._line(command)
        self._echoed(command, text)
        if text:
            raise DriverError(f"{self.where}: {command!r} answered {text!r}, expected only the CR LF the BOP sends "
                              "after a command line")

    def write(self, command: str) -> None:
        """Setup: send a command line and read the CR LF the BOP sends after it."""
        self.send_line(command)
        self.ack(command)

    def query(self, command: str) -> str:
        """Setup: send a query and return its reply line (without CR LF)."""
        self._discard_stale()
        self._send(command.encode("ascii") + b"\n", command)
        text = self._line(command)
        for _ in range(2):  # CR LFs still on their way from earlier lines (ESC, a command): the reply follows
            if text:
                break
            text = self._line(command)
        self._echoed(command, text)
        if not text:
            raise DriverError(f"{self.where}: {command!r} answered an empty line, expected a reply")
        return text

    def identify(self) -> str:
        """Setup: ``*IDN?``; refuses an instrument that is not a Kepco BOP."""
        idn = self.query("*IDN?")
        if not idn.upper().startswith("KEPCO") or ("BOP" not in idn.upper() and "BIT" not in idn.upper()):
            raise DriverError(f"{self.where}: *IDN? answered {idn!r}: not a Kepco BOP")
        return idn

    def errors(self) -> list[str]:
        """Setup: read the whole error queue (``SYST:ERR?`` until ``0,...``)."""
        found: list[str] = []
        for _ in range(32):
            reply = self.query("SYST:ERR?")
            code_text, _, msg = reply.partition(",")
            try:
                code = int(code_text)
            except ValueError:
                raise DriverError(f"{self.where}: SYST:ERR? answered {reply!r}, expected 'code,\"message\"'") from None
            if code == 0:
                return found
            found.append(f"{code} {msg.strip().strip(chr(34))}")
        raise DriverError(f"{self.where}: the error queue does not empty: {'; '.join(found[:3])}")

    def check(self, after: str) -> None:
        """Setup: raise if the error queue holds anything."""
        errs = self.errors()
        if errs:
            raise DriverError(f"{self.where}: after {after}: {'; '.join(errs)}")

    def command(self, command: str) -> None:
        """Setup: send a command line, then read the error queue so that an error names this command."""
        self.write(command)
        self.check(command)

    def setup(self, current_limit_a: float, off_mode: str = "resistive", dialect: Dialect = DIALECTS["MG"]) \
            -> BopSettings:
        """Setup: remote, voltage mode, 0 V, what off means (MG), the current clamp, the external (analog)
        reference (MG); every command's errors checked, then the mode, the clamp and the reference read
        back. A clamp command answered -113 is retried with the other dialect's (see the module doc)."""
        for command in ("SYST:REM ON", "FUNC:MODE VOLT", "VOLT 0"):
            self.command(command)
        mode = OFF_MODES[off_mode]
        if dialect.off_mode:
            self.command(f"OUTP:MODE {mode}")
        clamp = self._clamp(current_limit_a, dialect)
        if dialect.external_reference:
            self.command("VOLT:MODE EXT")
        if dialect.off_mode:
            got_mode = self.query("OUTP:MODE?").upper()
            if not mode.startswith(got_mode[:4]) or not got_mode.startswith(mode[:4]):
                raise DriverError(f"{self.where}: OUTP:MODE? answered {got_mode!r} after OUTP:MODE {mode}")
        else:
            got_mode = "the card's OUTP OFF (no OUTP:MODE)"
        query = DIALECTS["BIT" if clamp == "CURR" else "MG"].clamp_query
        reply = self.query(query)
        try:
            prot = tuple(float(v) for v in reply.split(","))
        except ValueError:
            raise DriverError(f"{self.where}: {query} answered {reply!r}, expected a current in A") from None
        if not prot or any(abs(abs(a) - current_limit_a) > _PROT_TOL_A for a in prot):
            raise DriverError(f"{self.where}: the current clamp reads back {reply!r} ({query}), not the "
                              f"{current_limit_a:g} A programmed (amplifier_current_limit_a)")
        if dialect.external_reference:
            volt_mode = self.query("VOLT:MODE?").upper()
            if not volt_mode.startswith("EXT"):
                raise DriverError(f"{self.where}: VOLT:MODE? answered {volt_mode!r} after VOLT:MODE EXT: the external "
                                  "reference is not selected")
        else:
            reply = self.query("VOLT?")
            try:
                volts = float(reply)
            except ValueError:
                raise DriverError(f"{self.where}: VOLT? answered {reply!r}, expected a voltage") from None
            if abs(volts) > 0.01:
                raise DriverError(f"{self.where}: VOLT? reads back {reply!r} after VOLT 0: the card's own program "
                                  "would add to the analog input")
            volt_mode = "analog input + card at 0 V"
        return BopSettings(got_mode, prot, volt_mode, clamp, dialect.name)

    def _clamp(self, current_limit_a: float, dialect: Dialect) -> str:
        """Setup: program the voltage-mode current clamp; the command that was accepted."""
        order = [dialect.clamp] + [d.clamp for d in DIALECTS.values() if d.clamp != dialect.clamp]
        refused = []
        for header in order:
            command = f"{header} {current_limit_a:.4f}"
            self.write(command)
            errs = self.errors()
            if not errs:
                return header
            if not all(e.startswith("-113") for e in errs):
                raise DriverError(f"{self.where}: after {command}: {'; '.join(errs)}")
            refused.append(command)
        raise DriverError(f"{self.where}: neither {' nor '.join(refused)} is known to the unit (-113 Undefined header): "
                          "the current clamp cannot be programmed, so the output stays off")

    def output(self, on: bool) -> None:
        """Setup/teardown: switch the output and read the state back."""
        self.write("OUTP ON" if on else "OUTP OFF")
        self.confirm_output(on)

    def confirm_output(self, on: bool) -> None:
        """Setup/teardown: read the output's state back (``OUTP?``); raise unless it is ``on``."""
        state = self.query("OUTP?")
        if state not in ("0", "1") or (state == "1") != on:
            raise DriverError(f"{self.where}: output {'ON' if on else 'OFF'} not confirmed: OUTP? answered {state!r}")


class KepcoPart:
    """The amplifier part of the rig backend: its output is on only while the loop is armed."""

    def __init__(self, lab, opener: Callable[[str, int, float], Any] = open_port) -> None:
        """Setup: keep the rig file; nothing opened."""
        self.lab = lab
        self.opener = opener
        self.port = None
        self.bop: KepcoBOP | None = None
        self.idn = ""
        self.settings: BopSettings | None = None
        self.on = False

    @staticmethod
    def connect(lab, opener: Callable[[str, int, float], Any] = open_port) -> tuple[Any, KepcoBOP]:
        """Setup: open the port and clear the unit's input buffer (ESC); the port and its client."""
        port = opener(lab.kepco_port, lab.kepco_baud, lab.kepco_timeout_s)
        bop = KepcoBOP(port, where=f"Kepco BOP on {lab.kepco_port}", timeout_s=lab.kepco_timeout_s)
        try:
            bop.clear()
        except BaseException:
            port.close()
            raise
        return port, bop

    @staticmethod
    def identify(lab, bop: KepcoBOP) -> str:  # (the rig file's interface then picks the dialect)
        """Setup: ``*IDN?``, and the interface it names against the rig file's ``kepco_interface``."""
        idn = bop.identify()
        found = interface_of(idn)
        if found != lab.kepco_interface:
            raise DriverError(f"{bop.where}: *IDN? answered {idn!r} (interface {found}), but the rig file says "
                              f"kepco_interface: {lab.kepco_interface}; set it to what the unit has")
        return idn

    def configure(self) -> None:
        """Setup: open the port, clear it, identify, output OFF, then voltage mode, off mode, protection
        limit and external reference, each read back."""
        lab = self.lab
        self.port, self.bop = self.connect(lab, self.opener)
        try:
            self.idn = self.identify(lab, self.bop)
            self.bop.output(False)
            self.settings = self.bop.setup(lab.amplifier_current_limit_a, lab.kepco_output_off_mode,
                                           dialect_of(lab.kepco_interface))
        except BaseException as exc:
            try:
                self.close()
            except DriverError as close_exc:  # said with the error that made the close necessary
                raise DriverError(f"{exc}; and {close_exc}") from exc
            raise

    def arm(self) -> None:
        """Setup: output ON (the DAQ holds 0 V on the program input)."""
        if self.bop is None:
            raise DriverError("Kepco BOP: arm() before configure()")
        self.on = True  # from here a stop must switch it off, even if the read-back fails
        self.bop.output(True)

    def safe_stop(self) -> None:
        """Teardown, idempotent: output OFF (read back); if that fails, OFF sent blindly once more and a
        DriverError says what failed (the output's state is then unknown)."""
        if self.bop is None or not self.on:
            return
        try:
            self.bop.output(False)
            self.on = False
        except DriverError as exc:
            again = "OUTP OFF sent again"
            try:
                self.bop.write("OUTP OFF")
            except DriverError as exc2:
                again = f"OUTP OFF sent again, and that failed too: {exc2}"
            raise DriverError(f"{exc} ({again}; check the Kepco's output)") from exc

    def close(self) -> None:
        """Teardown, idempotent: close the port (a DriverError if closing it failed)."""
        port, self.port, self.bop = self.port, None, None
        if port is not None:
            try:
                port.close()
            except Exception as exc:
                raise DriverError(f"Kepco BOP: closing {self.lab.kepco_port} failed: {exc}") from exc

    def describe(self) -> str:
        """Setup: one line."""
        amp = self.lab.amplifier_model
        idn = f", {self.idn}" if self.idn else ""
        settings = f"; {self.settings.describe()}" if self.settings else ""
        return (f"{amp.model} on {self.lab.kepco_port} (SCPI via {self.lab.kepco_interface}{idn}{settings}; "
                "output on only while armed)")

    @staticmethod
    def warm() -> None:
        """Setup, in the guardian: import pyserial now, not at the emergency."""
        import serial  # noqa: F401

    @classmethod
    def emergency(cls, lab, opener: Callable[[str, int, float], Any] = open_port) -> list[tuple[str, int]]:
        """Teardown from another process: a fresh connection, ESC (the dead loop may have left half a
        line in the unit's buffer) and output OFF, then read back (raises DriverError); returns when
        OUTP OFF was written and when OUTP? confirmed it (CLOCK_MONOTONIC ns). "Written" is handed to
        the serial driver: at 9600 baud its 9 bytes take ~9 ms more on the wire."""
        port = opener(lab.kepco_port, lab.kepco_baud, lab.kepco_timeout_s)
        bop = KepcoBOP(port, where=f"Kepco BOP on {lab.kepco_port}", timeout_s=lab.kepco_timeout_s)
        try:
            # ESC and OUTP OFF back to back: the OFF goes out even if the unit is slow to answer the ESC;
            # both CR LFs are read away by the query that confirms it
            bop.clear(wait=False)
            bop._send(b"OUTP OFF\n", "OUTP OFF")
            sent = time.perf_counter_ns()
            bop.confirm_output(False)
            return [("OUTP OFF written", sent), ("OUTP? 0", time.perf_counter_ns())]
        finally:
            port.close()
