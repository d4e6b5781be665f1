"""An emulated Kepco BOP on a pseudo-terminal, and a (sent, reply) protocol transport.

:class:`BopEmulator` holds the master side of a pty pair and answers on it as the instrument does
(BOP-MG command set, replies ending in CR LF, XOFF when a line arrives and XON when done, the
RS-232 flow control the manual describes); the driver opens the slave side with real pyserial.
It can be told to stay silent (timeouts), to answer with garbage, or to be another instrument.
Every output switch is time-stamped (CLOCK_MONOTONIC ns when its bytes were read), so an
emergency stop's latency can be seen from the instrument's side.

:class:`ExpectedProtocol` is PyMeasure's ``expected_protocol`` idea: a transport that checks every
written command against a list of (sent, reply) pairs and fails on any pair left over.
"""

from __future__ import annotations

import os
import select
import threading
import time
import tty

XON, XOFF = b"\x11", b"\x13"


class BopEmulator:
    """A Kepco BOP 20-10 answering SCPI on the master side of a pty (run it with ``with``)."""

    def __init__(self, *, idn: str = "KEPCO,BOP 20-10MG,E1234,4.12-4.12", mode: str = "ok",
                 flow_control: bool = True) -> None:
        self.idn = idn
        self.mode = mode  # ok | silent | garbage | noterm
        self.flow_control = flow_control
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.port = os.ttyname(self.slave)
        self.received: list[str] = []
        self.state = {"remote": False, "func": "VOLT", "volt_mode": "FIX", "volt": 0.0, "curr_lim": 10.0,
                      "output": False}
        self.errors: list[str] = []
        self.output_history: list[bool] = []
        self.output_ns: list[int] = []  # when each entry of output_history was received
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)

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
        while not self._stop:
            ready, _, _ = select.select([self.master], [], [], 0.05)
            if not ready:
                continue
            try:
                chunk = os.read(self.master, 1024)
            except OSError:
                continue
            t_ns = time.perf_counter_ns()  # when the bytes arrived; CLOCK_MONOTONIC, as the guardian's and the stub's
            buf += chunk
            while b"\n" in buf or b"\r" in buf:
                cut = min(i for i in (buf.find(b"\n"), buf.find(b"\r")) if i >= 0)
                line, buf = buf[:cut], buf[cut + 1:]
                text = line.decode("ascii", "replace").strip()
                if not text:
                    continue
                self.received.append(text)
                if self.flow_control:
                    self._send(XOFF)
                reply = self._answer(text, t_ns)
                if reply is not None and self.mode != "silent":
                    if self.mode == "garbage":
                        self._send(b"\xff\xfe\x00K\x9aEP\r\n")
                    elif self.mode == "noterm":
                        self._send(reply.encode("ascii"))
                    else:
                        self._send(reply.encode("ascii") + b"\r\n")
                if self.flow_control:
                    self._send(XON)

    def _answer(self, text: str, t_ns: int = 0) -> str | None:
        cmd, _, arg = text.upper().partition(" ")
        st = self.state
        if cmd == "*IDN?":
            return self.idn
        if cmd == "SYST:ERR?":
            return self.errors.pop(0) if self.errors else '0,"No error"'
        if cmd == "OUTP?":
            return "1" if st["output"] else "0"
        if cmd == "SYST:REM":
            st["remote"] = arg == "ON"
        elif cmd == "FUNC:MODE" and arg in ("VOLT", "CURR"):
            st["func"] = arg
        elif cmd == "VOLT:MODE" and arg in ("FIX", "EXT", "LIST"):
            st["volt_mode"] = arg
        elif cmd == "VOLT":
            st["volt"] = float(arg)
        elif cmd == "CURR:LIM":
            value = float(arg)
            if value > 10.0:
                self.errors.append('-222,"Data out of range"')
            else:
                st["curr_lim"] = value
        elif cmd == "OUTP" and arg in ("ON", "OFF"):
            st["output"] = arg == "ON"
            self.output_history.append(st["output"])
            self.output_ns.append(t_ns)
        else:
            self.errors.append('-100,"Command error"')
        return None


class ExpectedProtocol:
    """A transport that expects exactly these (sent, reply) pairs, in order (``reply`` None: no reply).

    Used as a context manager, it fails if any pair is left over when the block ends.
    """

    def __init__(self, pairs: list[tuple[str, str | None]]) -> None:
        self.pairs = list(pairs)
        self._pending = b""
        self.closed = False

    def write(self, data: bytes) -> int:
        assert self.pairs, f"unexpected write {data!r}: no pair left"
        sent, reply = self.pairs.pop(0)
        assert data == sent.encode("ascii") + b"\n", f"sent {data!r}, expected {sent!r}"
        if reply is not None:
            self._pending += reply.encode("ascii") + b"\r\n"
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
