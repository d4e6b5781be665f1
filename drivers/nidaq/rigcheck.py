"""``ieap-rt rig check`` for the NI rig: what NI-DAQmx finds against the rig file, the Kepco, an
optional AO -> AI loopback, and the paced loop at the loop rate with 0 V out (late samples, clocks missed,
wake-up jitter against the clock grid: :func:`jitter_us`).

Every step prints one line per finding and says ``ok`` or ``FAIL``; the check returns 0 only if
nothing failed. The Kepco's output stays off throughout (the paced loop runs with the amplifier
part left out), so the check is safe with the actuators connected.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable

import numpy as np

from ieap_rt.errors import DriverError
from ieap_rt.rt.backend import BackendSetup
from ieap_rt.rig import to_measure
from ieap_rt.rt.realtime import enter_realtime, leave_realtime

from ..kepco import KepcoPart, dialect_of, interface_of
from .daq import NiDaq
from .library import load_library, probe, zero_output
from .options import NidaqOptions

__all__ = ["run_check", "jitter_us"]


def jitter_us(t_ns: np.ndarray, period_s: float) -> tuple[np.ndarray, int]:
    """Wake-up jitter [us] and the sample clocks missed between wake-ups (setup; after the loop).

    ``t_ns`` are the times the wait returned. Every return is at a clock edge plus the PC's wake-up
    latency, a late one too: NI documents that a wait called after its clock has passed "returns an
    error or warning and waits for the next Sample Clock pulse". So each gap between two returns spans
    a whole number of periods, m = max(1, round(gap / period)), and its jitter is gap - m * period
    (how far the wake-up moved against the clock grid); the m - 1 edges inside a gap are the clocks
    missed, summed as the second value. A gap within half a period of the next whole multiple would
    be counted against that multiple: the measure is for wake-up latencies below half a period. The
    DAQ's and the PC's clocks drift apart by ppm, which this local measure ignores.
    """
    period_us = period_s * 1e6
    gaps = np.asarray(np.diff(t_ns.astype(np.int64)), dtype=float) * 1e-3
    m = np.maximum(1.0, np.round(gaps / period_us))
    return np.asarray(gaps - m * period_us, dtype=float), int(np.sum(m - 1.0))


def _span(names: list[str]) -> str:
    """``ai0 .. ai31`` for a list of channel names (setup)."""
    if not names:
        return "none"
    return names[0] if len(names) == 1 else f"{names[0]} .. {names[-1]}"


def _loopback(lab, ai: str, say: Callable[[str], None]) -> bool:
    import nidaqmx
    from nidaqmx.constants import TerminalConfiguration
    from nidaqmx.stream_readers import AnalogSingleChannelReader
    from nidaqmx.stream_writers import AnalogSingleChannelWriter

    ok = True
    try:
        with nidaqmx.Task() as ao, nidaqmx.Task() as aitask:
            r = lab.ao_range_v
            ao.ao_channels.add_ao_voltage_chan(f"{lab.device}/{lab.ao.channel}", min_val=-r, max_val=r)
            aitask.ai_channels.add_ai_voltage_chan(f"{lab.device}/{ai}", terminal_config=TerminalConfiguration.RSE,
                                                  min_val=-10.0, max_val=10.0)
            writer = AnalogSingleChannelWriter(ao.out_stream, auto_start=True)
            reader = AnalogSingleChannelReader(aitask.in_stream)
            for v in (1.0, -1.0, 0.0):
                writer.write_one_sample(v, timeout=1.0)
                time.sleep(0.01)
                got = reader.read_one_sample(timeout=1.0)
                good = abs(got - v) <= 0.01 + 0.001 * abs(v)
                ok &= good
                say(f"  loopback {lab.ao.channel} {v:+.3f} V -> {ai} {got:+.4f} V: {'ok' if good else 'FAIL'}")
    except Exception as exc:
        say(f"  loopback: FAIL: {' '.join(str(exc).split())}")
        ok = False
    finally:
        zero_output(lab)
    return ok


def _kepco(lab, say: Callable[[str], None]) -> bool:
    """The Kepco as the loop's setup leaves it, output off throughout: ESC, ``*IDN?`` and the interface
    it names, output off, then remote, voltage mode, off mode, protection limit and external reference,
    each checked and read back (:meth:`~ieap_rt.drivers.kepco.KepcoBOP.setup`)."""
    where = f"  kepco {lab.kepco_port}"
    try:
        port, bop = KepcoPart.connect(lab)
    except DriverError as exc:
        say(f"{where}: FAIL: {exc}")
        return False
    ok = True
    try:
        idn = bop.identify()
        found = interface_of(idn)
        say(f"{where}: {idn}")
        good = found == lab.kepco_interface
        say(f"{where}: interface {found} (the rig file's kepco_interface: {lab.kepco_interface}): "
            + ("ok" if good else "FAIL: set kepco_interface to what the unit reports"))
        ok &= good
        bop.output(False)
        settings = bop.setup(lab.amplifier_current_limit_a, lab.kepco_output_off_mode, dialect_of(found))
        say(f"{where}: {settings.describe()}, output off: ok")
    except DriverError as exc:
        say(f"{where}: FAIL: {exc}")
        ok = False
    finally:
        port.close()
    return ok


def run_check(setup: BackendSetup, options: NidaqOptions, *, loopback: str | None, seconds: float,
              say: Callable[[str], None] = print) -> int:
    """The rig check; returns 0 if every step passed, 1 otherwise (DriverError if NI-DAQmx is missing)."""
    lab = setup.lab
    load_library()
    import nidaqmx.system

    failed = 0
    system = nidaqmx.system.System.local()
    say(f"NI-DAQmx {system.driver_version.major_version}.{system.driver_version.minor_version}."
        f"{system.driver_version.update_version}")
    for dev in system.devices:
        ai = [c.split("/")[-1] for c in dev.ai_physical_chans.channel_names]
        ao = [c.split("/")[-1] for c in dev.ao_physical_chans.channel_names]
        sim = " (simulated)" if dev.is_simulated else ""
        say(f"  device {dev.name}: {dev.product_type}{sim}, {len(ai)} AI ({_span(ai)}), {len(ao)} AO ({_span(ao)}), "
            f"AI ranges +-{', +-'.join(f'{r:g}' for r in sorted(set(abs(v) for v in dev.ai_voltage_rngs)))} V")
    problems = probe(lab)
    for name, ch in lab.ai_channels():
        bad = [p for p in problems if f"(ai_{name})" in p]
        say(f"  ai_{name}: {lab.device}/{ch.channel} {ch.terminal} +-{lab.ai_range_v(ch):g} V: "
            + ("FAIL: " + bad[0] if bad else "ok"))
    say(f"  ao: {lab.device}/{lab.ao.channel} +-{lab.ao_range_v:g} V: "
        + ("FAIL" if any("(ao)" in p for p in problems) else "ok"))
    if problems:
        for p in problems:
            if "(ai_" not in p and "(ao)" not in p:
                say(f"  FAIL: {p}")
        return 1
    if lab.kepco_port:
        failed += not _kepco(lab, say)
    else:
        say("  kepco: no serial port in the rig file (output switched by hand)")
    if loopback:
        failed += not _loopback(lab, loopback, say)
    # the paced loop, 0 V out, on the DAQ part alone (the amplifier's output stays off)
    opts = options
    be = NiDaq(setup, dataclasses.replace(opts, late_errors_to_warnings=True, kepco=False))
    n = max(1, int(round(seconds * setup.rate_hz)))
    t_ns = np.zeros(n, dtype=np.int64)
    late = 0
    clock = time.perf_counter_ns
    be.configure()
    enter_realtime(None, None, False, True)  # as the loop process does before arm (GC off, 1 us timer slack)
    try:
        be.arm()
        assert be.hot is not None
        wait, read, write = be.hot
        for k in range(n):
            late += bool(wait())
            t_ns[k] = clock()
            read()
            write(0.0)
    except DriverError as exc:
        say(f"  paced loop: FAIL: {exc}")
        failed += 1
        n = 0
    finally:
        leave_realtime()
        warnings = be.warnings
        for step in (be.safe_stop, be.close):
            try:
                step()
            except DriverError as exc:
                say(f"  paced loop: FAIL: {step.__name__}: {exc}")
                failed += 1
    if n:
        warm = min(opts.warmup_iters, n - 1)
        jit, missed = jitter_us(t_ns[warm:], 1.0 / setup.rate_hz)
        jit = np.abs(jit)
        p50, p99, p999 = np.percentile(jit, [50, 99, 99.9]) if len(jit) else (0.0, 0.0, 0.0)
        say(f"  paced loop {seconds:g} s at {setup.rate_hz:g} Hz, 0 V out: {n} samples, late {late} "
            f"({100.0 * late / n:.2f} %), clocks missed {missed}, NI-DAQmx warnings {warnings}; wake-up jitter "
            f"|gap - m period| p50 {p50:.1f} us, p99 {p99:.1f} us, p99.9 {p999:.1f} us, "
            f"max {jit.max() if len(jit) else 0.0:.1f} us")
    measure = to_measure(lab)
    if measure:
        say(f"  to measure: {len(measure)} figure(s) of the rig file are data-sheet values nobody measured on this rig:")
        for line in measure:
            say(f"    to measure: {line}")
    say("rig check: " + ("ok" if not failed else f"{failed} step(s) FAILED"))
    return 1 if failed else 0
