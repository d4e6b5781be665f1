"""The Kepco BOP driver: its SCPI exchange pair by pair, and over real pyserial to an emulated BOP."""

from __future__ import annotations

import time

import pytest

from ieap_rt.drivers.kepco import DIALECTS, KepcoBOP, KepcoPart, interface_of, open_port
from ieap_rt.errors import DriverError
from ieap_rt.rig import LabConfig

from ._bop import BopEmulator, ExpectedProtocol

IDN = "KEPCO,BIT 4886 20-10  08-04-2023,H249977,4.04-1.82"
IDN_MG = "KEPCO,BOP1KW 50-20 ,E156884, 2.01"
NO_ERROR = '0,"No error"'
UNDEFINED = '-113,"Undefined header"'


def _part(transport, **lab) -> KepcoPart:
    return KepcoPart(LabConfig(kepco_port="/dev/ttyX", **lab), opener=lambda port, baud, timeout: transport)


def _mg(**lab) -> dict:
    return dict(kepco_interface="MG", **lab)


def _setup_pairs(limit: str = "1.5000", prot_reply: str = "1.50000E+00", off: str = "RESISTIVE",
                 dialect: str = "BIT") -> list:
    """What configure exchanges, with the replies the manuals give: a BIT 4886 card's (§4.1.1.1,
    appendix B: CURR is the voltage mode's limit channel; VOLT? and CURR? in <exp_value> form) or the
    MG's (B.13-B.35), each line's CR LF as §3.5.6.2 says."""
    if dialect == "BIT":
        pairs = [("\x1b", ""), ("*IDN?", IDN), ("OUTP OFF", ""), ("OUTP?", "0")]
        for command in ("SYST:REM ON", "FUNC:MODE VOLT", "VOLT 0", f"CURR {limit}"):
            pairs += [(command, ""), ("SYST:ERR?", NO_ERROR)]
        return pairs + [("CURR?", prot_reply), ("VOLT?", "0.00000E+00")]
    pairs = [("\x1b", ""), ("*IDN?", IDN_MG), ("OUTP OFF", ""), ("OUTP?", "0")]
    for command in ("SYST:REM ON", "FUNC:MODE VOLT", "VOLT 0", f"OUTP:MODE {off}", f"CURR:PROT {limit}",
                    "VOLT:MODE EXT"):
        pairs += [(command, ""), ("SYST:ERR?", NO_ERROR)]
    return pairs + [("OUTP:MODE?", off), ("CURR:PROT?", prot_reply), ("VOLT:MODE?", "EXT")]


@pytest.mark.parametrize("dialect, lab, clamp, reference", [
    ("BIT", {}, "CURR", "analog input + card at 0 V"),
    ("MG", _mg(), "CURR:PROT", "EXT"),
])
def test_setup_arm_and_stop_exchange_exactly_these_pairs(dialect, lab, clamp, reference):
    with ExpectedProtocol(_setup_pairs(dialect=dialect) + [
        ("OUTP ON", ""), ("OUTP?", "1"),
        ("OUTP OFF", ""), ("OUTP?", "0"),
    ]) as port:
        part = _part(port, amplifier_current_limit_a=1.5, **lab)
        part.configure()
        part.arm()
        part.safe_stop()
        part.safe_stop()  # idempotent: nothing more is sent
        part.close()
    assert port.closed and part.idn == (IDN if dialect == "BIT" else IDN_MG)
    s = part.settings
    assert s is not None and s.protection_a == (1.5,) and s.clamp == clamp and s.volt_mode == reference
    assert f"current clamp +1.500 A by {clamp}" in part.describe()


def test_the_off_mode_is_the_rig_files():
    with ExpectedProtocol(_setup_pairs(off="ACTIVE", dialect="MG")) as port:
        part = _part(port, **_mg(amplifier_current_limit_a=1.5, kepco_output_off_mode="active"))
        part.configure()
    assert part.settings is not None and part.settings.off_mode == "ACTIVE"


@pytest.mark.parametrize("dialect", ["BIT", "MG"])
@pytest.mark.parametrize("reply", ["2.00000E+00", "1.5,-2.0", "abc"])
def test_a_clamp_that_reads_back_otherwise_is_refused(reply, dialect):
    lab = _mg() if dialect == "MG" else {}
    with ExpectedProtocol(_setup_pairs(prot_reply=reply, dialect=dialect)[:-1]) as port:  # refused before the last
        with pytest.raises(DriverError, match=r"(current clamp reads back|CURR(:PROT)?\? answered)"):
            _part(port, amplifier_current_limit_a=1.5, **lab).configure()
    assert port.closed


def test_a_unit_without_its_dialects_clamp_falls_back_to_the_other_and_reads_that_back():
    """An MG-named unit that answers CURR:PROT with -113 gets the BIT card's CURR, and CURR? is compared."""
    pairs = _setup_pairs(dialect="MG")
    i = pairs.index(("CURR:PROT 1.5000", ""))
    pairs = (pairs[: i + 1] + [("SYST:ERR?", UNDEFINED), ("SYST:ERR?", NO_ERROR), ("CURR 1.5000", ""),
                               ("SYST:ERR?", NO_ERROR), ("VOLT:MODE EXT", ""), ("SYST:ERR?", NO_ERROR),
                               ("OUTP:MODE?", "RESISTIVE"), ("CURR?", "1.50000E+00"), ("VOLT:MODE?", "EXT")])
    with ExpectedProtocol(pairs) as port:
        part = _part(port, **_mg(amplifier_current_limit_a=1.5))
        part.configure()
    assert part.settings is not None and part.settings.clamp == "CURR" and part.settings.protection_a == (1.5,)


def test_a_unit_that_knows_neither_clamp_is_refused_and_never_switched_on():
    pairs = _setup_pairs()
    i = pairs.index(("CURR 1.5000", ""))
    pairs = pairs[: i + 1] + [("SYST:ERR?", UNDEFINED), ("SYST:ERR?", NO_ERROR), ("CURR:PROT 1.5000", ""),
                              ("SYST:ERR?", UNDEFINED), ("SYST:ERR?", NO_ERROR)]
    with ExpectedProtocol(pairs) as port:
        with pytest.raises(DriverError, match=r"neither CURR 1.5000 nor CURR:PROT 1.5000 is known to the unit"):
            _part(port, amplifier_current_limit_a=1.5).configure()
    assert port.closed


def test_another_error_after_the_clamp_is_not_a_fallback():
    pairs = _setup_pairs()
    i = pairs.index(("CURR 1.5000", ""))
    pairs = pairs[: i + 1] + [("SYST:ERR?", '-222,"Data out of range"'), ("SYST:ERR?", NO_ERROR)]
    with ExpectedProtocol(pairs) as port:
        with pytest.raises(DriverError, match=r"after CURR 1.5000: -222 Data out of range$"):
            _part(port, amplifier_current_limit_a=1.5).configure()


def test_an_interface_other_than_the_rig_files_is_refused():
    with ExpectedProtocol([("\x1b", ""), ("*IDN?", "KEPCO BOP BIT232 REV. 3.1")]) as port:
        with pytest.raises(DriverError, match=r"interface BIT 232\), but the rig file says kepco_interface: BIT 4886"):
            _part(port).configure()


@pytest.mark.parametrize("idn,interface", [
    ("KEPCO,BIT 4886 36-12  08-04-2023,H249977,4.04-1.82", "BIT 4886"),  # PyMeasure's test of a BOP 36-12
    ("KEPCO BOP BIT232 REV. 3.1", "BIT 232"),
    ("KEPCO,BOP1KW 50-20 ,E156884, 2.01", "MG"),
    ("KEPCO,BOP 50-20MG,E1234,4.12-4.12", "MG"),
    ("KEPCO,BOP 20-10,E1,1", "unknown"),
])
def test_the_interface_is_read_from_the_idn(idn, interface):
    assert interface_of(idn) == interface


def test_the_cr_lf_after_a_command_is_read_so_the_next_query_gets_its_own_reply():
    with ExpectedProtocol([("OUTP OFF", ""), ("OUTP?", "0")]) as port:
        bop = KepcoBOP(port)
        bop.write("OUTP OFF")
        assert port.in_waiting == 0, "the command's CR LF was read"
        assert bop.query("OUTP?") == "0"


def test_an_echoing_unit_is_refused_with_what_to_do():
    with ExpectedProtocol([("OUTP OFF", "OUTP OFF")]) as port:
        with pytest.raises(DriverError, match=r"echo mode is on; switch echo off on the unit's front panel"):
            KepcoBOP(port).write("OUTP OFF")


def test_a_pair_left_over_fails_the_protocol_test():
    with pytest.raises(AssertionError, match="pairs left over"):
        with ExpectedProtocol([("*IDN?", IDN), ("OUTP OFF", "")]) as port:
            KepcoBOP(port).identify()


def test_the_whole_error_queue_is_read_and_reported():
    with ExpectedProtocol([("SYST:ERR?", '-222,"Data out of range"'), ("SYST:ERR?", '-113,"Undefined header"'),
                           ("SYST:ERR?", NO_ERROR)]) as port:
        with pytest.raises(DriverError, match=r"after x: -222 Data out of range; -113 Undefined header$"):
            KepcoBOP(port).check("x")


def test_another_instrument_is_refused():
    with ExpectedProtocol([("*IDN?", "AGILENT TECHNOLOGIES,E3631A,0,2.1-5.0-1.0")]) as port:
        with pytest.raises(DriverError, match=r"\*IDN\? answered 'AGILENT.*: not a Kepco BOP"):
            KepcoBOP(port).identify()


def test_output_not_confirmed_is_an_error():
    with ExpectedProtocol([("OUTP ON", ""), ("OUTP?", "0")]) as port:
        with pytest.raises(DriverError, match=r"output ON not confirmed: OUTP\? answered '0'"):
            KepcoBOP(port).output(True)


def test_failed_stop_readback_sends_off_again_and_says_so():
    with ExpectedProtocol(_setup_pairs(limit="2.0000", prot_reply="2.00000E+00") + [
                           ("OUTP ON", ""), ("OUTP?", "1"),
                           ("OUTP OFF", ""), ("OUTP?", "1"), ("OUTP OFF", "")]) as port:
        part = _part(port)
        part.configure()
        part.arm()
        with pytest.raises(DriverError, match=r"output OFF not confirmed: OUTP\? answered '1' \(OUTP OFF sent again; "
                                              r"check the Kepco's output\)$"):
            part.safe_stop()


# ---------------------------------------------------------------- real pyserial on a pseudo-terminal


@pytest.mark.parametrize("dialect", ["BIT", "MG"])
def test_real_serial_setup_and_switching_against_the_emulated_bop(dialect):
    idn = {"MG": {"idn": IDN_MG}, "BIT": {}}[dialect]
    with BopEmulator(**idn) as bop:
        assert bop.dialect == dialect
        part = KepcoPart(LabConfig(kepco_port=bop.port, amplifier_current_limit_a=3.0,
                                   kepco_interface="MG" if dialect == "MG" else "BIT 4886"))
        part.configure()
        assert part.idn == bop.idn and bop.escapes == 1, "the unit's input buffer was cleared first"
        if dialect == "MG":
            assert bop.state == {"remote": True, "func": "VOLT", "volt_mode": "EXT", "volt": 0.0, "curr_prot": 3.0,
                                 "curr_lim": 10.0, "off_mode": "RESISTIVE", "output": False}
        else:
            assert bop.state == {"remote": True, "func": "VOLT", "volt": 0.0, "curr": 3.0, "output": False}
        assert bop.clamp_a == 3.0, "the dialect's clamp (MG: protection limit; BIT: limit channel) is programmed"
        assert bop.errors == []
        part.arm()
        assert bop.state["output"] is True
        part.safe_stop()
        part.close()
        assert bop.output_history == [False, True, False]
        assert "SYST:ERR?" in bop.received


def test_emergency_stop_switches_off_through_a_fresh_connection():
    with BopEmulator() as bop:
        bop.state["output"] = True
        KepcoPart.emergency(LabConfig(kepco_port=bop.port))
        assert bop.state["output"] is False and bop.escapes == 1


def test_the_emergency_stop_switches_off_a_unit_that_answers_nothing():
    """The OFF is sent right after the ESC, not after the ESC's CR LF: a unit that has stopped
    answering is still switched off, and the stop says it could not confirm it."""
    with BopEmulator(mode="silent") as bop:
        bop.state["output"] = True
        with pytest.raises(DriverError, match=r"no reply to 'OUTP\?'"):
            KepcoPart.emergency(LabConfig(kepco_port=bop.port, kepco_timeout_s=0.2))
        assert bop.state["output"] is False and bop.received == ["OUTP OFF", "OUTP?"]


def test_an_echoing_unit_on_a_real_serial_line_is_refused():
    with BopEmulator(echo=True) as bop:
        part = KepcoPart(LabConfig(kepco_port=bop.port, kepco_timeout_s=0.5))
        with pytest.raises(DriverError, match=r"echoes what it is sent \('\*IDN\?' came back\): its echo mode is on"):
            part.configure()
        assert bop.state["output"] is False


def test_a_unit_that_knows_no_clamp_is_refused_and_nothing_is_switched_on():
    with BopEmulator(unknown=("CURR",)) as bop:  # a BIT card without CURR: and it has no CURR:PROT either
        part = KepcoPart(LabConfig(kepco_port=bop.port, amplifier_current_limit_a=1.0))
        with pytest.raises(DriverError, match=r"neither CURR 1.0000 nor CURR:PROT 1.0000 is known"):
            part.configure()
        assert bop.output_history == [False] and part.port is None


@pytest.mark.parametrize("mode,message", [
    ("silent", r"no reply to 'ESC' within 0.2 s.*baud rate is OFF until set on the front panel"),
    ("garbage", r"garbled reply to '\*IDN\?'"),
    ("noterm", r"no reply to '\*IDN\?' within 0.2 s \(got b'KEPCO"),
])
def test_timeouts_and_garbage_are_one_line_errors(mode, message):
    with BopEmulator(mode=mode) as bop:
        part = KepcoPart(LabConfig(kepco_port=bop.port, kepco_timeout_s=0.2))
        t0 = time.monotonic()
        with pytest.raises(DriverError, match=message) as err:
            part.configure()
        assert "\n" not in str(err.value)
        if mode != "garbage":
            assert time.monotonic() - t0 >= 0.2, "the timeout was waited for"
        assert part.port is None, "the port is closed after a failed configure"


def test_a_limit_the_bop_refuses_is_reported_from_its_error_queue():
    with BopEmulator() as bop:
        port = open_port(bop.port, 9600, 1.0)
        try:
            with pytest.raises(DriverError, match=r"-222 Data out of range"):
                KepcoBOP(port).setup(12.0, dialect=DIALECTS["BIT"])
        finally:
            port.close()


def test_a_missing_port_is_one_line():
    with pytest.raises(DriverError, match=r"^Kepco BOP: cannot open serial port /dev/nonexistent_tty"):
        open_port("/dev/nonexistent_tty", 9600, 0.2)


def test_a_late_reply_is_read_away_before_the_next_query_without_flushing():
    """A reply that came after its query timed out is still in the input: the next query reads it
    away (it never flushes with tcflush, which can drop an XON not yet processed and leave the
    output stopped) and gets its own reply."""
    class NoFlush(ExpectedProtocol):
        def reset_input_buffer(self) -> None:
            raise AssertionError("tcflush(TCIFLUSH) can drop a pending XON")

    port = NoFlush([("OUTP?", "1")])
    port._pending = b'0,"No error"\r\n'  # the stale reply
    assert KepcoBOP(port).query("OUTP?") == "1"
