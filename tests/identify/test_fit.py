"""The fit against responses of known parameters (python-control's models of ieap_rt.models)."""

import math

import numpy as np
import pytest
import yaml

from ieap_rt.cli import main
from ieap_rt.identify.fit import FITTED, fit_sweep, misfit_figures
from ieap_rt.identify.sweepfile import dump_sweep, load_sweep
from ieap_rt.materials import load

from ._synth import log_freqs, model_sweep


def _perturbed(m, seed=0, sd=0.4):
    rng = np.random.default_rng(seed)
    return m.replace(**{n: getattr(m, n) * math.exp(rng.normal(0, sd)) for n in FITTED})


@pytest.mark.parametrize("name", ["ipmc2", "cpc1"])
def test_fit_recovers_the_responses_from_a_perturbed_start(name):
    truth = load(name)
    sw = model_sweep(truth, log_freqs(), material=name)
    start = _perturbed(truth, seed=1)
    before = misfit_figures(start, sw)
    assert max(before["actuation"][0], before["sensing"][0]) > 1.0  # the start is visibly wrong
    res = fit_sweep(sw, start, n_starts=4)
    assert res.converged
    after = misfit_figures(res.material, sw)
    assert after["actuation"][0] < 0.01 and after["actuation"][1] < 0.05
    assert after["sensing"][0] < 0.01 and after["sensing"][1] < 0.05
    # positivity by reparametrization: the signs are the start's
    for n in FITTED:
        assert np.sign(getattr(res.material, n)) == np.sign(getattr(truth, n))


def test_what_the_data_determine():
    """The 0.2-15 Hz band: r2' (the fast electrical pole, ~1e7 rad/s) is not determined, the
    sensing pole's permittivity is; every parameter alone is sharp, together several are not."""
    truth = load("ipmc2")
    sw = model_sweep(truth, log_freqs(), noise=1e-3)
    res = fit_sweep(sw, _perturbed(truth, seed=2), n_starts=3)
    det = {d.name: d for d in res.determination}
    assert det["through_resistance_ohm_m"].verdict == "not determined"
    assert det["permittivity_sensor_f_m"].verdict == "determined"
    assert all(d.sd_fixed < 0.05 or d.name == "through_resistance_ohm_m" for d in res.determination)
    assert 3 <= len(res.combinations) < len(FITTED)
    # the correlation matrix is one: symmetric, unit diagonal
    assert np.allclose(res.correlation, res.correlation.T) and np.allclose(np.diag(res.correlation), 1)


def test_fit_command_writes_a_material_that_loads(tmp_path, capsys):
    truth = load("ipmc2")
    sw_path = tmp_path / "sweep.yaml"
    sw_path.write_text(dump_sweep(model_sweep(truth, log_freqs())))
    start = tmp_path / "start.yaml"
    from ieap_rt.identify.materialfile import material_yaml

    start.write_text(material_yaml(_perturbed(truth, seed=3).replace(name="start"), ["perturbed ipmc2"], {}))
    out = tmp_path / "fitted.yaml"
    assert main(["identify", "fit", str(sw_path), "--material", str(start), "--out", str(out), "--starts", "3"]) == 0
    text = capsys.readouterr().out
    assert "the data determine" in text and "not determined" in text
    fitted = load(out)
    assert fitted.name == "fitted"
    assert max(v for pair in misfit_figures(fitted, load_sweep(sw_path)).values() for v in pair) < 0.05
    raw = out.read_text()
    assert "FITTED (start" in raw and "carried over from the start material" in raw
    assert (tmp_path / "fitted.png").stat().st_size > 10_000
    # measured values carried over
    assert fitted.youngs_modulus_pa == truth.youngs_modulus_pa and fitted.natural_frequency_hz == truth.natural_frequency_hz
    # nothing overwritten without --force
    before = out.read_text()
    assert main(["identify", "fit", str(sw_path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "exists; not overwritten (use --force)" in err and err.count("\n") == 1
    assert out.read_text() == before
    assert main(["identify", "fit", str(sw_path), "--out", str(out), "--force", "--starts", "1"]) == 0


def test_a_fit_that_does_not_converge_is_one_line(tmp_path, capsys):
    sw_path = tmp_path / "sweep.yaml"
    sw_path.write_text(dump_sweep(model_sweep(load("ipmc2"), log_freqs())))
    out = tmp_path / "f.yaml"
    assert main(["identify", "fit", str(sw_path), "--out", str(out), "--starts", "1", "--max-evaluations", "20"]) == 2
    err = capsys.readouterr().err
    assert "did not converge" in err and err.count("\n") == 1
    assert not out.exists()


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d.pop("points"), "points: missing"),
        (lambda d: d["points"].__setitem__(slice(2, None), []), "need at least 3 frequencies"),
        (lambda d: d["points"][1].__setitem__("position_mag_m_v", -1.0), "points[1].position_mag_m_v: must be > 0"),
        (lambda d: d["points"][1].pop("sensing_phase_deg"), "points[1].sensing_phase_deg: missing"),
        (lambda d: d.__setitem__("kind", "something"), "not a sweep file"),
        (lambda d: d["points"].reverse(), "frequencies must increase"),
    ],
)
def test_bad_sweep_files(tmp_path, capsys, edit, message):
    data = yaml.safe_load(dump_sweep(model_sweep(load("ipmc2"), log_freqs(n=6))))
    edit(data)
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(data))
    assert main(["identify", "fit", str(p), "--out", str(tmp_path / "f.yaml")]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
