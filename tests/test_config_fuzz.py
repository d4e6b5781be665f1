"""Fuzz the config loader: every generated document gives exit 0 or one error line, never an exception.

Documents are a valid experiment config with random keys set to random values (any YAML type, huge
and non-finite numbers, NUL bytes, deep nesting, unknown keys) and random YAML text; each is checked
with ``ieap-rt check`` in-process, as a user runs it.
"""

from __future__ import annotations

import contextlib
import io
import tempfile
from pathlib import Path

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ieap_rt.cli import main

SECTIONS = {
    "": ["name", "material", "feedback", "rate_hz", "u_max_v", "duration_s", "rig", "source", "bogus"],
    "controller": ["type", "path", "discretization", "hinf", "pi"],
    "reference": ["kind", "amplitude_mm", "start_s", "frequency_hz", "offset_mm", "band_hz", "rms_mm", "period_s"],
    "watchdog": ["saturation_window_s", "late_max", "ramp_s", "end_ramp_s", "laser_range", "guardian_timeout_s"],
    "record": ["enabled", "out_dir", "flush_s", "ring_s"],
    "realtime": ["spin_us", "priority", "cpu", "mlockall"],
    "estimator": ["leak_hz", "discretization"],
    "lab": ["laser_range_m", "amplifier_limit_v", "dac_bits", "laser_v_per_m"],
    "backend": ["driver", "options"],
    "sim": ["laser_noise_m", "sensor_noise_a", "profile"],
}

scalars = st.one_of(
    st.none(), st.booleans(),
    st.integers(min_value=-(10**30), max_value=10**30), st.sampled_from([10**400, -(10**400), 2**63, 2**64]),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0.0, -0.0, 1e-300, 1e300, 5000.0, 0.5, 3.0]),
    st.text(max_size=30), st.sampled_from(["\x00", "../../x", "/dev/zero", "ipmc2", "hinf", "pi", "sine", "step"]),
)
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                      st.dictionaries(st.text(max_size=8), inner, max_size=4)),
                      max_leaves=12)


@st.composite
def documents(draw) -> str:
    if draw(st.integers(0, 9)) == 0:  # raw text, for the YAML reader itself
        return draw(st.text(max_size=200))
    doc: dict = {"material": "ipmc2", "controller": {"type": draw(st.sampled_from(["pi", "hinf"]))}}
    for _ in range(draw(st.integers(1, 4))):
        section = draw(st.sampled_from(sorted(SECTIONS)))
        key = draw(st.sampled_from(SECTIONS[section]))
        value = draw(values)
        if section:
            sec = doc.get(section)
            if not isinstance(sec, dict):
                sec = doc[section] = {}
            sec[key] = value
        else:
            doc[key] = value
    return yaml.safe_dump(doc, allow_unicode=True)


@settings(max_examples=250, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])  # the same documents every run: CI never flakes
@given(text=documents())
def test_check_gives_exit_0_or_one_line(text):
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "fuzz.yaml"
        p.write_text(text, encoding="utf-8", errors="surrogatepass")
        err_buf, out_buf = io.StringIO(), io.StringIO()
        with contextlib.redirect_stderr(err_buf), contextlib.redirect_stdout(out_buf):
            code = main(["check", str(p)])
        err = err_buf.getvalue()
    assert code in (0, 2), (code, err, text)
    if code == 2:
        assert err.count("\n") == 1 and err.startswith("ieap-rt: error: "), (err, text)
    else:
        assert err == "", (err, text)
