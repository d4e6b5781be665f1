"""Open loop: the same loop, backend, limiter and watchdogs, driven by a voltage signal."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import dlsim

from ieap_rt.cli import main
from ieap_rt.config import parse
from ieap_rt.design.controllers.openloop import OpenLoopConfig, build_voltage_signal, played_frequency
from ieap_rt.errors import ConfigError
from ieap_rt.experiment_config import ExperimentConfig, resolve_config
from ieap_rt.rt.loop import END_FINISH, END_NONFINITE, END_RANGE, build_loop, run_plan
from ieap_rt.rt.setup import prepare
from ieap_rt.shm.ring import CH, FLAG_ENDING, FLAG_WATCHDOG, Ring

from ._plans import DT, IDEAL, make_sim


def _cfg(open_loop: dict, **kw) -> ExperimentConfig:
    data = {"material": "ipmc2", "controller": {"type": "open_loop", "open_loop": open_loop}, "duration_s": 0.5,
            "sim": dict(IDEAL), **kw}
    return parse(ExperimentConfig, data, source="test.yaml")


def _run(prep, backend=None):
    plan = prep.plan
    be = backend or make_sim(prep.material, prep.cfg.lab, **IDEAL)
    ring = Ring(plan.n_samples + 4096)
    fn, _ = build_loop(plan)
    end, k, trip_k, *_ = run_plan(fn, plan, be, ring)
    return end, k, trip_k, ring.data[:k].copy(), be


@pytest.mark.parametrize("signal", [
    {"signal": "sine", "amplitude_v": 2.0, "frequency_hz": 7.0},
    {"signal": "multisine", "amplitude_v": 2.5, "frequencies_hz": [2.0, 6.0, 14.0]},
    {"signal": "step", "amplitude_v": 1.0, "start_s": 0.05, "stop_s": 0.2},
])
def test_open_loop_matches_dlsim_of_the_plant(signal):
    """The recorded position and current are the discrete plant's response to the voltage table."""
    prep = prepare(resolve_config(_cfg(signal)), sim=True, pacing="free", seed=1)
    end, k, _, rec, be = _run(prep)
    assert end == END_FINISH and k == prep.plan.n_samples
    k = int(np.flatnonzero(rec[:, CH["flags"]].astype(int) & FLAG_ENDING)[0])  # before the closing ramp
    rec = rec[:k]
    sig = build_voltage_signal(prep.cfg.controller.section, 1 / DT)
    u = np.array([sig.head[i] if i < len(sig.head) else sig.cycle[(i - len(sig.head)) % len(sig.cycle)]
                  for i in range(k)])
    assert np.array_equal(rec[:, CH["u_v"]], u)
    A, B, C, D = be.discrete_plant()
    _, y, _ = dlsim((A, B, C, D, DT), u.reshape(-1, 1))
    for j, ch in ((0, "laser_m"), (1, "sensor_a")):
        assert np.max(np.abs(rec[:, CH[ch]] - y[:, j])) <= 1e-9 * np.max(np.abs(y[:, j])), ch
    assert np.all(np.isnan(rec[:, CH["ref_m"]]))  # no position reference in open loop
    # and the run closes with the ramp to 0 V, as a closed-loop run does
    _, _, _, full, _ = _run(prep)
    assert full[-1, CH["u_v"]] == 0.0 and np.all(full[k:, CH["flags"]].astype(int) & FLAG_ENDING)


def test_open_loop_keeps_the_range_watchdog():
    """A laser range of 0.1 mm: the sine's motion trips it and the command ramps to 0 V."""
    cfg = _cfg({"signal": "sine", "amplitude_v": 2.0, "frequency_hz": 2.0}, lab={"laser_range_m": 1e-4})
    prep = prepare(resolve_config(cfg), sim=True, pacing="free", seed=1)
    end, k, trip_k, rec, _ = _run(prep)
    assert end == END_RANGE and 0 < trip_k < prep.plan.n_samples
    assert rec[-1, CH["u_v"]] == 0.0
    assert np.all(rec[trip_k:, CH["flags"]].astype(int) & FLAG_WATCHDOG)
    ramp = np.abs(rec[trip_k:, CH["u_v"]])
    assert np.all(np.diff(ramp) <= 1e-15)


def test_open_loop_keeps_the_nonfinite_watchdog():
    prep = prepare(resolve_config(_cfg({"signal": "sine", "amplitude_v": 1.0, "frequency_hz": 3.0})), sim=True,
                   pacing="free", seed=1)

    class NaNAt:
        def __init__(self, inner, at):
            self.inner, self.at, self.k = inner, at, 0
            self.wait = inner.wait
            self.raw = [0.0, 0.0, 0.0]

        def read(self):
            r = self.inner.read()
            self.raw[:] = r
            if self.k == self.at:
                self.raw[1] = math.nan
            return self.raw

        def write(self, ao):
            self.k += 1
            self.inner.write(ao)

    inner = make_sim(prep.material, prep.cfg.lab, **IDEAL)
    end, k, trip_k, rec, _ = _run(prep, NaNAt(inner, 1234))
    assert end == END_NONFINITE and trip_k == 1234
    assert rec[-1, CH["u_v"]] == 0.0


def test_a_signal_beyond_the_limit_is_refused_before_the_run(tmp_path, capsys):
    with pytest.raises(ConfigError, match=r"controller.open_loop.amplitude_v: the signal's peak 4 V is beyond u_max_v \(3.5 V\)"):
        prepare(resolve_config(_cfg({"signal": "sine", "amplitude_v": 4.0, "frequency_hz": 1.0})), sim=True,
                pacing="free")
    p = tmp_path / "ol.yaml"
    p.write_text("material: ipmc2\ncontroller: {type: open_loop, open_loop: {signal: step, amplitude_v: 5}}\n")
    assert main(["run", str(p), "--sim", "--out", str(tmp_path / "runs")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "beyond u_max_v" in err
    assert not (tmp_path / "runs").exists()
    assert main(["design", str(p)]) == 2  # refused when the config loads, as by check and run
    assert "beyond u_max_v" in capsys.readouterr().err
    p.write_text("material: ipmc2\ncontroller: {type: open_loop, open_loop: {signal: step, amplitude_v: 1}}\n")
    assert main(["design", str(p)]) == 2
    assert "nothing to design" in capsys.readouterr().err


def test_signal_tables():
    rate = 1 / DT
    s = build_voltage_signal(OpenLoopConfig(signal="sine", amplitude_v=2.0, frequency_hz=3.0), rate)
    assert len(s.cycle) == 3333 and s.frequencies_hz == (played_frequency(3.0, rate),)
    assert max(s.cycle) == pytest.approx(2.0, rel=1e-6)
    ms = build_voltage_signal(OpenLoopConfig(signal="multisine", amplitude_v=1.5, frequencies_hz=(0.5, 1.5, 4.0)), rate)
    y = np.asarray(ms.cycle)
    assert np.max(np.abs(y)) == pytest.approx(1.5)
    spec = np.abs(np.fft.rfft(y)) / y.size
    assert set(np.flatnonzero(spec > 1e-6)) == {1, 3, 8}  # the tones are harmonics of 0.5 Hz, nothing else
    burst = build_voltage_signal(OpenLoopConfig(signal="sine", amplitude_v=2.0, frequency_hz=10.0, start_s=0.1,
                                                stop_s=0.6), rate)
    assert len(burst.head) == 6000 and burst.cycle == [0.0] and burst.period_s is None
    assert burst.head[1000 + 250] == pytest.approx(2.0) and max(burst.head[:1000]) == 0.0  # 5 periods of 10 Hz
    st = build_voltage_signal(OpenLoopConfig(signal="step", amplitude_v=1.0, start_s=0.1, stop_s=0.3), rate)
    assert st.head.count(1.0) == 2000 and st.head[:1000] == [0.0] * 1000 and st.cycle == [0.0]


@pytest.mark.parametrize("section, message", [
    ({"signal": "sine"}, "frequency_hz: missing"),
    ({"signal": "multisine"}, "frequencies_hz: missing"),
    ({"signal": "multisine", "frequencies_hz": [1.0, 1.7]}, "frequencies_hz[1]: 1.7 Hz is not a multiple"),
    ({"signal": "step", "start_s": 1.0, "stop_s": 0.5}, "stop_s: must be after start_s"),
    ({"signal": "sinus"}, "did you mean 'sine'"),
])
def test_bad_open_loop_sections(section, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("]", r"\]")):
        _cfg(section)


def test_open_loop_without_a_signal_section_is_0_v(tmp_path, capsys):
    p = tmp_path / "rest.yaml"
    p.write_text("material: ipmc2\nduration_s: 0.2\ncontroller: {type: open_loop}\n")
    assert main(["run", str(p), "--sim", "--seed", "1", "--out", str(tmp_path)]) == 0
    assert "open loop, peak |u| 0.000 V" in capsys.readouterr().out
