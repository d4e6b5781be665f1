"""Young's modulus (eq. 11) against a synthetic cantilever with a known modulus."""

import numpy as np
import pytest

from ieap_rt.cli import main
from ieap_rt.errors import ConfigError
from ieap_rt.identify.youngs import youngs_from_csv, youngs_modulus

L, W, T = 20e-3, 10e-3, 353e-6
IY = T**3 * W / 12


def _force(y_pa, defl):
    return 3 * y_pa * IY / L**3 * defl  # the cantilever's tip load for a tip deflection


def test_exact_data_give_the_modulus():
    d = np.linspace(0.5e-3, 4e-3, 8)
    r = youngs_modulus(_force(154e6, d) + 1e-3, d, length_m=L, width_m=W, thickness_m=T)  # gauge offset 1 mN
    assert r.youngs_modulus_pa == pytest.approx(154e6, rel=1e-10)
    assert r.intercept_n == pytest.approx(1e-3, rel=1e-6)
    assert r.std_pa < 1e-3 * r.youngs_modulus_pa


def test_uncertainty_is_calibrated():
    """The 95 % interval holds the true modulus in ~95 % of noisy benches (Monte Carlo)."""
    rng = np.random.default_rng(1)
    d = np.linspace(0.5e-3, 4e-3, 6)
    hits = 0
    n = 400
    for _ in range(n):
        P = _force(154e6, d) + rng.normal(0, 2e-4, d.size)
        r = youngs_modulus(P, d, length_m=L, width_m=W, thickness_m=T)
        hits += r.ci95_pa[0] <= 154e6 <= r.ci95_pa[1]
    assert 0.91 <= hits / n <= 0.99


def test_dimension_uncertainty_propagates():
    d = np.linspace(0.5e-3, 4e-3, 8)
    r = youngs_modulus(_force(154e6, d), d, length_m=L, width_m=W, thickness_m=T, thickness_std_m=3.53e-6)
    assert r.std_pa / r.youngs_modulus_pa == pytest.approx(0.03, rel=1e-3)  # 3 x 1 % of the thickness


def test_csv_and_cli(tmp_path, capsys):
    d = np.linspace(0.5e-3, 4e-3, 8)
    p = tmp_path / "bench.csv"
    p.write_text("# bending test\nforce_n,deflection_mm\n" + "".join(f"{float(f)!r},{float(x) * 1e3!r}\n" for f, x in zip(_force(140e6, d), d)))
    assert youngs_from_csv(p, length_m=L, width_m=W, thickness_m=T).youngs_modulus_pa == pytest.approx(140e6, rel=1e-9)
    assert main(["identify", "youngs", str(p), "--length-mm", "20", "--width-mm", "10", "--thickness-um", "353"]) == 0
    assert "Y = 140 MPa" in capsys.readouterr().out


@pytest.mark.parametrize(
    "text, message",
    [
        ("force_n,position_m\n1,2\n2,3\n3,4\n", "missing column 'deflection_m'"),
        ("force_n,deflection_m\n1,1e-3\n2,2e-3\n", "too few data rows: 2, need at least 3"),
        ("force_n,deflection_m\n1,1e-3\n2,abc\n3,3e-3\n", "line 3: column 'deflection_m': not a number: 'abc'"),
        ("force_n,deflection_m\n1,1e-3\nnan,2e-3\n3,3e-3\n", "line 3: column 'force_n': must be finite"),
        ("force_n,deflection_m\n1,1e-3\n2,1e-3\n3,1e-3\n", "all deflections are equal"),
        ("force_n,deflection_m\n3,1e-3\n2,2e-3\n1,3e-3\n", "the force falls as the deflection grows"),
        ("", "empty"),
    ],
)
def test_bad_csv_is_one_line_exit_2(tmp_path, capsys, text, message):
    p = tmp_path / "b.csv"
    p.write_text(text)
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        youngs_from_csv(p, length_m=L, width_m=W, thickness_m=T)
    assert main(["identify", "youngs", str(p), "--length-mm", "20", "--width-mm", "10", "--thickness-um", "353"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(p) in err


def test_bad_dimension_is_one_line(tmp_path, capsys):
    p = tmp_path / "b.csv"
    p.write_text("force_n,deflection_m\n1,1e-3\n2,2e-3\n3,3e-3\n")
    assert main(["identify", "youngs", str(p), "--length-mm", "-1", "--width-mm", "10", "--thickness-um", "353"]) == 2
    assert "--length-mm: must be a finite number > 0" in capsys.readouterr().err
    assert main(["identify", "youngs", str(tmp_path / "none.csv"), "--length-mm", "1", "--width-mm", "1",
                 "--thickness-um", "1"]) == 2
    assert "no such file" in capsys.readouterr().err
