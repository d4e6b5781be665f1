"""An emulated Kepco BOP on a pseudo-terminal, and a (sent, reply) protocol transport, both as the
BOP-MG / 1KW operator manual (BOP HIPWR 111315) describes the unit's RS-232 side, in either dialect:
the MG's own SCPI, or a BIT 4886 card's (BIT 4886 manual P/N 243-1303, §4.1.1.1, appendix B).

:class:`BopEmulator` holds the master side of a pty pair and answers on it as the instrument does;
the driver opens the slave side with real pyserial. What it does, and where the manual says so:

- CR or LF ends a line and starts its parsing; a CR LF (or LF CR) pair is one terminator
  (§3.5.6.1, §3.5.6.2: "only the first control character is returned");
- **after every parsed line it sends CR LF** (§3.5.6.2): a command's reply is that CR LF alone, a
  query's is its text ending in that CR LF;
- ESC clears the input buffer and answers CR LF (§3.5.6.1, §3.5.6.2);
- XOFF when a line arrives and XON when it has been handled (§3.5.6.2.1, XON/XOFF on by default);
- echo mode (§3.5.6.2.2; off by default): every character is sent back as it arrives;
- a header it does not know is queued as ``-113,"Undefined header"`` (SCPI's code, in the manual's
  error list) and answered like any command line; a value out of range as ``-222,"Data out of range"``;
- in voltage mode the output current is clamped at the *protection* limit, ``CURR:PROT`` (B.27-B.35,
  §3.3.3.2) -- :attr:`clamp_a` -- while ``CURR:LIM`` only sets the main channel's software limit
  (B.21), which clamps nothing in voltage mode; the protection limit is at most 1 % above the rating
  (B.33: "maximum is 1% greater than rated");
- ``OUTP:MODE ACTIVE|RESISTIVE|BATTERY`` (B.17), read back by ``OUTP:MODE?`` (B.18) in long form;
  ``CURR:PROT?`` returns one value (B.28's BOTH form), ``VOLT:MODE?`` FIX or EXT, ``FUNC:MODE?`` 0 | 1.

``dialect="BIT"`` (the default for an ``*IDN?`` naming a BIT card): the card's main and limit
channels (§4.1.1.1): in voltage mode ``VOLT`` programs the main channel and ``CURR <A>`` the limit
channel, the current the output is clamped at (symmetric, up to the rating), read back by ``VOLT?``
and ``CURR?`` (appendix B, the ``<exp_value>`` form); ``CURR:PROT``, ``CURR:LIM``, ``OUTP:MODE`` and
``VOLT:MODE``, which its appendix B does not list, are undefined headers (-113). The line protocol,
ESC, XON/XOFF and echo as the MG's (the card sits in the same BOP; its own RS-232 section was not
read in full).

Where the manual is silent, the emulator's choice: a query's reply and the terminator of its line are
one CR LF (not the reply's CR LF and then another); a BIT card's RS-232 line as the MG's.

It can be told to stay silent (timeouts), to answer with garbage, to leave its replies unterminated,
or to be another instrument. Every output switch is time-stamped (CLOCK_MONOTONIC ns when its bytes
were read), so an emergency stop's latency can be seen from the instrument's side.

:class:`ExpectedProtocol` is PyMeasure's ``expected_protocol`` idea: a transport that checks every
written line against a list of (sent, reply) pairs and fails on any pair left over. The replies are
the manual's: every line sent gets its reply and CR LF -- ``""`` for a command (the bare CR LF), the
text for a query, and ESC (sent as ``"\\x1b"``) gets ``""``.
"""

from __future__ import annotations

import os
import select
import threading
import time
import tty

XON, XOFF, ESC = b"\x11", b"\x13", b"\x1b"
CRLF = b"\r\n"

#: the BOP 20-10's rating (A); the protection limit may be set up to 1 % above it (B.33)
RATED_A = 10.0


class BopEmulator:
    """A Kepco BOP 20-10 answering SCPI on the master side of a pty (run it with ``with``)."""

    def __init__(self, *, idn: str = "KEPCO,BIT 4886 20-10  08-04-2023,H249977,4.04-1.82", mode: str = "ok",
                 flow_control: bool = True, echo: bool = False, unknown: tuple[str, ...] = (),
                 dialect: str | None = None) -> None:
        self.idn = idn
        self.dialect = dialect or ("BIT" if "BIT" in idn.upper() else "MG")
        self.mode = mode  # ok | silent | garbage | noterm
        self.flow_control = flow_control
        self.echo = echo
        self.unknown = {h.upper() for h in unknown}  # headers this unit's interface does not know
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.port = os.ttyname(self.slave)
        self.received: list[str] = []
        self.escapes = 0
        self.state = {"remote": False, "func": "VOLT", "volt_mode": "FIX", "volt": 0.0, "curr_prot": RATED_A * 1.01,
                      "curr_lim": RATED_A, "off_mode": "ACTIVE", "output": False}
        if self.dialect == "BIT":  # the card's two channels (§4.1.1.1): no protect channel, no off mode
            self.state = {"remote": False, "func": "VOLT", "volt": 0.0, "curr": RATED_A, "output": False}
        self.errors: list[str] = []
        self.output_history: list[bool] = []
        self.output_ns: list[int] = []  # when each entry of output_history was received
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)

    @property
    def clamp_a(self) -> float:
        """The current the output is clamped at in voltage mode: the protection limit (MG, §3.3.3.2),
        the limit channel (BIT, §4.1.1.1)."""
        return float(self.state["curr" if self.dialect == "BIT" else "curr_prot"])

    def __enter__(self) -> "BopEmulator":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop = True
        self._thread.join(timeout=5)
        os.close(self.master)
        os.close(self.slave)

    def _send(self, data: bytes) -> None:
        os.write(self.master, data)

    def _run(self) -> None:
        buf = b""
        last_term = b""
        while not self._stop:
            ready, _, _ = select.select([self.master], [], [], 0.05)
            if not ready:
                continue
            try:
                chunk = os.read(self.master, 1024)
            except OSError:
                continue
            t_ns = time.perf_counter_ns()  # when the bytes arrived; CLOCK_MONOTONIC, as the guardian's and the stub's
            for byte in chunk:
                c = bytes([byte])
                if c == ESC:  # the input buffer cleared, CR LF back
                    buf, last_term = b"", b""
                    self.escapes += 1
                    if self.mode != "silent":
                        self._send(CRLF)
                    continue
                if c in (b"\r", b"\n"):
                    if not buf and last_term and c != last_term:  # the second half of CR LF / LF CR
                        last_term = b""
                        continue
                    last_term = c
                    self._line(buf, t_ns)
                    buf = b""
                    continue
                last_term = b""
                if self.echo:
                    self._send(c)
                buf += c

    def _line(self, line: bytes, t_ns: int) -> None:
        text = line.decode("ascii", "replace").strip()
        if text:
            self.received.append(text)
        if self.flow_control:
            self._send(XOFF)
        reply = self._answer(text, t_ns) if text else None
        if self.mode == "silent":
            pass
        elif self.mode == "garbage" and reply is not None:
            self._send(b"\xff\xfe\x00K\x9aEP\r\n")
        elif self.mode == "noterm" and reply is not None:
            self._send(reply.encode("ascii"))
        else:
            self._send((reply or "").encode("ascii") + CRLF)  # after every line, CR LF (§3.5.6.2)
        if self.flow_control:
            self._send(XON)

    def _answer(self, text: str, t_ns: int = 0) -> str | None:
        cmd, _, arg = text.upper().partition(" ")
        arg = arg.strip()
        st = self.state
        if cmd.rstrip("?") in self.unknown or cmd in self.unknown:
            self.errors.append('-113,"Undefined header"')
            return None
        if self.dialect == "BIT":
            return self._answer_bit(cmd, arg, t_ns)
        if cmd == "*IDN?":
            return self.idn
        if cmd == "SYST:ERR?":
            return self.errors.pop(0) if self.errors else '0,"No error"'
        if cmd == "OUTP?":
            return "1" if st["output"] else "0"
        if cmd == "OUTP:MODE?":
            return str(st["off_mode"])
        if cmd == "CURR:PROT?":
            return f"{st['curr_prot']:.5E}"
        if cmd == "VOLT:MODE?":
            return str(st["volt_mode"])
        if cmd == "FUNC:MODE?":
            return "0" if st["func"] == "VOLT" else "1"
        if cmd == "SYST:REM" and arg in ("ON", "OFF"):
            st["remote"] = arg == "ON"
        elif cmd == "FUNC:MODE" and arg in ("VOLT", "CURR"):
            st["func"] = arg
        elif cmd == "VOLT:MODE" and arg in ("FIX", "EXT", "LIST"):
            st["volt_mode"] = arg
        elif cmd == "VOLT":
            st["volt"] = float(arg)
        elif cmd == "OUTP:MODE" and arg in ("ACTIVE", "RESISTIVE", "BATTERY", "ACT", "RESI", "BATT"):
            st["off_mode"] = {"ACT": "ACTIVE", "RESI": "RESISTIVE", "BATT": "BATTERY"}.get(arg, arg)
        elif cmd == "CURR:PROT":
            value = float(arg)
            if not 0 < value <= RATED_A * 1.01:
                self.errors.append('-222,"Data out of range"')
            else:
                st["curr_prot"] = value
        elif cmd == "CURR:LIM":  # a software limit of the main channel (B.21): no clamp in voltage mode
            value = float(arg)
            if not 0 <= value <= RATED_A:
                self.errors.append('-222,"Data out of range"')
            else:
                st["curr_lim"] = value
        elif cmd == "OUTP" and arg in ("ON", "OFF"):
            st["output"] = arg == "ON"
            self.output_history.append(st["output"])
            self.output_ns.append(t_ns)
        else:
            self.errors.append('-113,"Undefined header"')
        return None


    def _answer_bit(self, cmd: str, arg: str, t_ns: int) -> str | None:
        """A BIT 4886 card's commands (§4.1.1.1, appendix B); anything else is -113."""
        st = self.state
        queries = {"*IDN?": lambda: self.idn, "SYST:ERR?": lambda: self.errors.pop(0) if self.errors else '0,"No error"',
                   "OUTP?": lambda: "1" if st["output"] else "0", "FUNC:MODE?": lambda: "0" if st["func"] == "VOLT" else "1",
                   "VOLT?": lambda: f"{st['volt']:.5E}", "CURR?": lambda: f"{st['curr']:.5E}"}
        if cmd in queries:
            return queries[cmd]()
        if cmd == "SYST:REM" and arg in ("ON", "OFF"):
            st["remote"] = arg == "ON"
        elif cmd == "FUNC:MODE" and arg in ("VOLT", "CURR"):
            st["func"] = arg
        elif cmd in ("VOLT", "CURR"):
            value, top = float(arg), (20.0 if cmd == "VOLT" else RATED_A)
            if abs(value) > top:
                self.errors.append('-222,"Data out of range"')
            else:
                st[cmd.lower()] = value
        elif cmd == "OUTP" and arg in ("ON", "OFF"):
            st["output"] = arg == "ON"
            self.output_history.append(st["output"])
            self.output_ns.append(t_ns)
        else:
            self.errors.append('-113,"Undefined header"')
        return None


class ExpectedProtocol:
    """A transport that expects exactly these (sent, reply) pairs, in order; every reply gets the CR LF
    the BOP sends after each line (``""``: that CR LF alone, a command's reply).

    Used as a context manager, it fails if any pair is left over when the block ends.
    """

    def __init__(self, pairs: list[tuple[str, str]]) -> None:
        assert all(isinstance(reply, str) for _, reply in pairs), "the BOP answers every line (\"\" for a command)"
        self.pairs = list(pairs)
        self._pending = b""
        self.closed = False

    def write(self, data: bytes) -> int:
        assert self.pairs, f"unexpected write {data!r}: no pair left"
        sent, reply = self.pairs.pop(0)
        expected = ESC if sent == ESC.decode() else sent.encode("ascii") + b"\n"
        assert data == expected, f"sent {data!r}, expected {expected!r}"
        self._pending += reply.encode("ascii") + CRLF
        return len(data)

    def read_until(self, terminator: bytes = b"\n") -> bytes:
        i = self._pending.find(terminator)
        if i < 0:  # a timeout: what there is
            out, self._pending = self._pending, b""
            return out
        out, self._pending = self._pending[: i + 1], self._pending[i + 1:]
        return out

    @property
    def in_waiting(self) -> int:
        return len(self._pending)

    def read(self, n: int) -> bytes:
        out, self._pending = self._pending[:n], self._pending[n:]
        return out

    def reset_input_buffer(self) -> None:
        self._pending = b""

    def close(self) -> None:
        self.closed = True

    def __enter__(self) -> "ExpectedProtocol":
        return self

    def __exit__(self, exc_type, *exc) -> None:
        if exc_type is None:
            assert not self.pairs, f"pairs left over: {self.pairs}"
