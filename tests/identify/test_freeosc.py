"""Free oscillation: a damped sinusoid of known wn and xi, and python-control's step response of G."""

import math

import control as ct
import numpy as np
import pytest

from ieap_rt.cli import main
from ieap_rt.errors import ConfigError
from ieap_rt.identify.freeosc import fit_free_oscillation, log_decrement
from ieap_rt.materials import load
from ieap_rt.models import actuation_tf


def _damped(t, f0, xi, amp=1e-3, phase=0.4, offset=0.2e-3):
    wn = 2 * math.pi * f0
    wd = wn * math.sqrt(1 - xi * xi)
    return offset + amp * np.exp(-xi * wn * t) * np.cos(wd * t + phase)


def test_damped_sinusoid_with_noise():
    rng = np.random.default_rng(3)
    t = np.arange(0, 3, 1e-3)
    x = _damped(t, 12.0, 0.05) + rng.normal(0, 5e-6, t.size)
    r = fit_free_oscillation(t, x, start_s=0.0)
    assert r.baseline == "constant"
    assert abs(r.natural_frequency_hz - 12.0) < 4 * r.natural_frequency_std_hz + 1e-6
    assert abs(r.damping_ratio - 0.05) < 4 * r.damping_ratio_std + 1e-6
    assert r.damping_ratio_std < 1e-3
    assert r.agree and abs(r.logdec_damping_ratio - 0.05) < 0.005


def test_log_decrement_closed_form():
    """delta = 2 pi xi / sqrt(1 - xi^2) between maxima of e^(-xi wn t) cos(wd t)."""
    t = np.arange(0, 2, 1e-4)
    y = _damped(t, 9.0, 0.08, offset=0.0, phase=0.0)
    xi, wn, n = log_decrement(t, y, 1e-9, 2 * math.pi * 9.0 * math.sqrt(1 - 0.08**2))
    assert xi == pytest.approx(0.08, rel=2e-3)
    assert wn / (2 * math.pi) == pytest.approx(9.0, rel=1e-3)
    assert n >= 10


@pytest.mark.parametrize("name", ["ipmc2", "ipmc3"])
def test_voltage_step_response_of_the_model(name):
    """A voltage step (the sim's stimulus): the slow pole's exponential is in the baseline."""
    m = load(name)
    t = np.arange(0, 3, 1e-4)
    _, y = ct.step_response(ct.ss(actuation_tf(m, reduced=True)), T=t)
    r = fit_free_oscillation(t, 2.0 * y)
    assert r.baseline == "exponential"
    assert r.natural_frequency_hz == pytest.approx(m.natural_frequency_hz, rel=1e-6)
    assert r.damping_ratio == pytest.approx(m.damping_ratio, rel=1e-6)
    assert r.logdec_damping_ratio == pytest.approx(m.damping_ratio, rel=0.02)


def test_csv_cli_and_bad_records(tmp_path, capsys):
    t = np.arange(0, 2, 1e-3)
    x = _damped(t, 8.7, 0.1)
    p = tmp_path / "knock.csv"
    p.write_text("t_s,x_mm\n" + "".join(f"{a!r},{b * 1e3!r}\n" for a, b in zip(t.tolist(), x.tolist())))
    assert main(["identify", "freeosc", str(p)]) == 0
    out = capsys.readouterr().out
    assert "f0 = 8.7 +-" in out and "xi = 0.1 +-" in out and "agrees" in out
    # a record with no oscillation in it
    q = tmp_path / "flat.csv"
    q.write_text("t_s,x_m\n" + "".join(f"{a!r},1e-3\n" for a in t.tolist()))
    assert main(["identify", "freeosc", str(q)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "ieap-rt: error:" in err
    with pytest.raises(ConfigError, match="too few samples"):
        fit_free_oscillation(t[:10], x[:10])
    with pytest.raises(ConfigError, match="NaN"):
        fit_free_oscillation(t, np.where(t > 1, np.nan, x))


def test_free_oscillation_from_an_open_loop_step_run(tmp_path, capsys):
    """The sim's stimulus: an open-loop voltage step through the runner; its run file gives f0, xi."""
    import yaml

    p = tmp_path / "step.yaml"
    p.write_text(yaml.safe_dump({"material": "ipmc2", "duration_s": 2.5, "controller": {
        "type": "open_loop", "open_loop": {"signal": "step", "amplitude_v": 2.0, "start_s": 0.5}}}))
    assert main(["run", str(p), "--sim", "--seed", "4", "--out", str(tmp_path)]) == 0
    run = next(tmp_path.glob("*.h5"))
    capsys.readouterr()
    from ieap_rt.identify.freeosc import free_oscillation_from_file

    r = free_oscillation_from_file(run)
    assert r.start_s == pytest.approx(0.5, abs=5e-3)  # the largest excursion after the voltage last changed
    assert r.natural_frequency_hz == pytest.approx(8.7, rel=0.01)
    assert r.damping_ratio == pytest.approx(0.1, rel=0.05)  # laser quantization (40 um) biases it a little
    assert main(["identify", "freeosc", str(run)]) == 0
    assert "f0 = 8.7" in capsys.readouterr().out
