"""``ieap-rt model MATERIAL``: the key figures of a material's actuation and sensing models.

:func:`model_figures` computes them (a pure function returning a :class:`ModelFigures`),
:func:`format_figures` turns them into the text a lab user reads, :func:`plot_bode` draws the Bode
plots of G, H and F*H, and :func:`model_command` is what the CLI calls.

Units at this edge are the lab's: G in mm/V, H in A/mm, frequencies in Hz; everything inside is SI.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import models
from .errors import ConfigError, OutputError
from .materials import Material
from .models import load_material as load
from .outputs import save_figure

__all__ = [
    "FREQS_HZ",
    "BAND_HZ",
    "DEFAULT_LEAK_HZ",
    "ModelFigures",
    "model_figures",
    "format_figures",
    "plot_bode",
    "model_command",
]

#: Frequencies [Hz] at which |G| and its phase are reported (the paper's random references span 0.1-4 Hz).
FREQS_HZ: tuple[float, ...] = (0.5, 1.0, 2.0, 3.0)
#: The estimator's working band [Hz] over which its error is measured.
BAND_HZ: tuple[float, float] = (0.1, 10.0)
#: The leaky-integrator corner used when none is given (that of :func:`ieap_rt.models.inverse_sensing_ss`).
DEFAULT_LEAK_HZ = 0.02


@dataclass(frozen=True)
class ModelFigures:
    """The key figures of one material's models (SI unless the name says otherwise)."""

    material: str
    K_act_1_s: float  #: K of the actuation model (ke_a)
    gamma_act: float
    K_sens_1_s: float  #: K of the sensing model (ke_s)
    gamma_sens: float
    p0_nm_v: float  #: p(0) [N m / V]
    poles_G: tuple[complex, ...]  #: full G [rad/s]
    poles_G_reduced: tuple[complex, ...]
    zeros_G: tuple[complex, ...]  #: G has none (kept for completeness)
    poles_H: tuple[complex, ...]
    zeros_H: tuple[complex, ...]
    G0_mm_v: float
    freqs_hz: tuple[float, ...]
    G_mag_mm_v: tuple[float, ...]  #: |G(j 2 pi f)| of the full G at ``freqs_hz``
    G_phase_deg: tuple[float, ...]  #: its phase, continuous from 0 deg at DC
    sensor_gain_a_mm_1hz: float  #: |H(j 2 pi 1 Hz)| * 1e-3
    leak_hz: float
    band_hz: tuple[float, float]
    inverse_max_db: float  #: max | 20 log10 |F H| | over the band
    inverse_worst_phase_deg: float  #: the phase of F H farthest from 0 over the band
    poles_F: tuple[complex, ...]


def _sorted_roots(r: np.ndarray) -> tuple[complex, ...]:
    """Roots by increasing magnitude, tiny imaginary parts of real roots dropped."""
    r = np.asarray(r, dtype=complex).ravel()
    out = [complex(v.real, 0.0) if abs(v.imag) <= 1e-9 * max(abs(v), 1e-300) else complex(v) for v in r]
    return tuple(sorted(out, key=lambda v: (abs(v), v.imag)))


def _continuous_phase_deg(tf, freqs_hz: tuple[float, ...]) -> np.ndarray:
    """Phase of tf(j 2 pi f) [deg], unwrapped along a grid from 1 mHz so it is continuous from DC."""
    grid = np.unique(np.concatenate([np.logspace(-3, math.log10(max(freqs_hz)), 2000), freqs_hz]))
    resp = np.asarray(tf(2j * math.pi * grid)).ravel()
    phase = np.degrees(np.unwrap(np.angle(resp)))
    return np.interp(freqs_hz, grid, phase)


def model_figures(material: str | Material, leak_hz: float | None = None) -> ModelFigures:
    """Compute the key figures of a material's models (pure: no printing, no files).

    Parameters
    ----------
    material
        A shipped name (``"ipmc2"``), a path to a material YAML, or a loaded :class:`Material`.
    leak_hz
        The estimator's leaky-integrator corner [Hz]; ``None`` for the default (0.02 Hz).

    Raises
    ------
    ConfigError
        The material cannot be loaded.
    ModelError
        A model cannot be built (for example ``leak_hz <= 0``).
    """
    m = material if isinstance(material, Material) else load(material)
    leak = DEFAULT_LEAK_HZ if leak_hz is None else float(leak_hz)
    act = models.actuation_constants(m)
    sen = models.sensing_constants(m)
    gamma_sens = m.half_thickness_m * math.sqrt(sen.K_1_s / m.diffusivity_m2_s)
    G = models.actuation_tf(m)
    Gr = models.actuation_tf(m, reduced=True)
    H = models.sensing_tf(m)
    F = models.inverse_sensing_ss(m, leak_hz=leak)
    freqs = tuple(float(f) for f in FREQS_HZ)
    resp = np.asarray(G(2j * math.pi * np.array(freqs))).ravel()
    max_db, worst_phase = models.inverse_error(m, F, BAND_HZ[0], BAND_HZ[1])
    return ModelFigures(
        material=m.name,
        K_act_1_s=act.K_1_s,
        gamma_act=act.gamma,
        K_sens_1_s=sen.K_1_s,
        gamma_sens=gamma_sens,
        p0_nm_v=act.p0_nm_v,
        poles_G=_sorted_roots(G.poles()),
        poles_G_reduced=_sorted_roots(Gr.poles()),
        zeros_G=_sorted_roots(G.zeros()),
        poles_H=_sorted_roots(H.poles()),
        zeros_H=_sorted_roots(H.zeros()),
        G0_mm_v=float(np.real(G(0))) * 1e3,
        freqs_hz=freqs,
        G_mag_mm_v=tuple(float(v) for v in np.abs(resp) * 1e3),
        G_phase_deg=tuple(float(v) for v in _continuous_phase_deg(G, freqs)),
        sensor_gain_a_mm_1hz=float(abs(np.asarray(H(2j * math.pi)).item())) * 1e-3,
        leak_hz=leak,
        band_hz=BAND_HZ,
        inverse_max_db=max_db,
        inverse_worst_phase_deg=worst_phase,
        poles_F=_sorted_roots(F.poles()),
    )


def _roots_text(roots: tuple[complex, ...]) -> str:
    if not roots:
        return "none"
    parts = []
    for r in roots:
        if r.imag == 0:
            parts.append(f"{r.real:.4g}")
        else:
            parts.append(f"{r.real:.4g}{r.imag:+.4g}j")
    return ", ".join(parts)


def format_figures(fig: ModelFigures) -> str:
    """The figures as the text ``ieap-rt model`` prints (roots in rad/s)."""
    lines = [
        f"material {fig.material}",
        (
            f"  actuation (ke_a): K = {fig.K_act_1_s:.4g} 1/s, gamma = {fig.gamma_act:.4g}, "
            f"p(0) = {fig.p0_nm_v:.4g} N m/V"
        ),
        f"  sensing   (ke_s): K = {fig.K_sens_1_s:.4g} 1/s, gamma = {fig.gamma_sens:.4g}",
        "G(s) = X/V  voltage -> tip position (roots in rad/s)",
        f"  poles (full):     {_roots_text(fig.poles_G)}",
        f"  poles (reduced):  {_roots_text(fig.poles_G_reduced)}   (fast electrical pole dropped, DC gain kept)",
        f"  zeros:            {_roots_text(fig.zeros_G)}",
        f"  G(0) = {fig.G0_mm_v:.4g} mm/V",
    ]
    for f, mag, ph in zip(fig.freqs_hz, fig.G_mag_mm_v, fig.G_phase_deg):
        lines.append(f"  {f:>4g} Hz: |G| = {mag:.4g} mm/V, phase = {ph:.1f} deg")
    lines += [
        "H(s) = i/x  tip position -> sensor short-circuit current (improper: 5 zeros, 3 poles)",
        f"  poles:  {_roots_text(fig.poles_H)}",
        f"  zeros:  {_roots_text(fig.zeros_H)}",
        f"  sensor gain at 1 Hz: {fig.sensor_gain_a_mm_1hz:.4g} A/mm",
        f"F(s) = estimator x_est/i  (leaky integrator corner {fig.leak_hz:g} Hz)",
        f"  poles:  {_roots_text(fig.poles_F)}",
        (
            f"  error over {fig.band_hz[0]:g}-{fig.band_hz[1]:g} Hz: max deviation of |F H| from 0 dB = "
            f"{fig.inverse_max_db:.3f} dB, worst phase {fig.inverse_worst_phase_deg:.1f} deg"
        ),
    ]
    return "\n".join(lines)


def plot_bode(material: str | Material, path: str | Path, leak_hz: float | None = None) -> Path:
    """Draw the Bode plots (magnitude and phase) of G, H and F*H into a PNG file.

    Uses matplotlib's Agg canvas explicitly (no display, no change to pyplot's global backend).

    Raises
    ------
    ConfigError
        The file cannot be written (one line: the path and why) or its format is not supported.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    p = Path(path)
    m = material if isinstance(material, Material) else load(material)
    leak = DEFAULT_LEAK_HZ if leak_hz is None else float(leak_hz)
    F = models.inverse_sensing_ss(m, leak_hz=leak)
    G = models.actuation_tf(m)
    Gr = models.actuation_tf(m, reduced=True)
    H = models.sensing_tf(m)
    f = np.logspace(-2, 3, 600)
    s = 2j * math.pi * f
    g = np.asarray(G(s)).ravel() * 1e3  # mm/V
    gr = np.asarray(Gr(s)).ravel() * 1e3
    h = np.asarray(H(s)).ravel() * 1e-3  # A/mm
    fh = np.asarray(F(s)).ravel() * np.asarray(H(s)).ravel()

    fig = Figure(figsize=(13, 6.5), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 3, sharex=True)
    curves = (
        ("G: voltage -> position", "|G| [mm/V]", [(g, "full"), (gr, "reduced")]),
        ("H: position -> sensor current", "|H| [A/mm]", [(h, "H")]),
        ("F H: estimator x sensor", "|F H| [-]", [(fh, "F H")]),
    )
    for col, (title, ylabel, series) in enumerate(curves):
        ax_m, ax_p = axes[0, col], axes[1, col]
        for resp, label in series:
            ax_m.loglog(f, np.abs(resp), label=label)
            ax_p.semilogx(f, np.degrees(np.unwrap(np.angle(resp))), label=label)
        ax_m.set_title(title)
        ax_m.set_ylabel(ylabel)
        ax_p.set_ylabel("phase [deg]")
        ax_p.set_xlabel("frequency [Hz]")
        for ax in (ax_m, ax_p):
            ax.grid(True, which="both", alpha=0.3)
        if len(series) > 1:
            ax_m.legend()
    for ax in axes[:, 2]:
        ax.axvspan(*BAND_HZ, color="tab:green", alpha=0.1)
    fig.suptitle(f"{m.name}: Bode plots (estimator leak {leak:g} Hz; shaded: {BAND_HZ[0]:g}-{BAND_HZ[1]:g} Hz band)")
    fmt = p.suffix.lstrip(".").lower()
    if fmt not in fig.canvas.get_supported_filetypes():
        raise ConfigError(f"--plot {p}: unsupported image format {p.suffix or '(none)'!r}, expected e.g. .png")
    try:
        return save_figure(fig, p, "plot", dpi=110)
    except OutputError as exc:
        raise OutputError(f"--plot {exc}") from None


def model_command(material: str, leak_hz: float | None, plot: str | None) -> int:
    """Print the figures (and draw the plot first, so a bad path is the only output); return 0."""
    if leak_hz is not None:  # the estimator's own bounds on its corner, named by the flag
        from .config import parse
        from .design.estimators.inverse import InverseConfig

        parse(InverseConfig, {"leak_hz": leak_hz}, source="--leak-hz")
    figures = model_figures(material, leak_hz)
    if plot:
        plot_bode(material, plot, leak_hz)
    print(format_figures(figures))
    if plot:
        print(f"Bode plots written to {plot}")
    return 0
