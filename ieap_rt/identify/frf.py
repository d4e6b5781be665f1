"""Frequency responses from recorded signals: sine (or multisine) correlation over whole periods.

For a drive of known frequencies f_k (exact: the loop plays a table of n samples per period, so
f = rate / n), each recorded signal y is fitted over a block of whole periods by linear least squares
with the columns ``cos(w_k t), sin(w_k t)`` of every drive frequency plus ``1`` and ``t``::

    y(t) ~ c0 + c1 t + sum_k (a_k cos(w_k t) + b_k sin(w_k t)),   Y_k = a_k - j b_k

so Y_k is the complex amplitude (y = Re(Y_k e^(j w_k t))). The constant and the ramp absorb an
offset and a slow drift (the sensor's bias current wanders); over whole periods they are nearly
orthogonal to the tones, so a clean sine is estimated exactly. The response of a channel is the
ratio of its amplitude to the drive's, ``Y_k / U_k``, per block; the mean over the blocks is the
estimate and the blocks' spread its scatter (standard deviation of the magnitude in dB and of the
phase in degrees; the standard error of the mean is the scatter / sqrt(n_blocks)).

The first ``settle_s`` of a record are discarded (the transient of the actuator's slow pole and of
the link's resonance: ipmc2's decay in ~0.2 s, cpc1's slow pole 0.91 rad/s in ~3 s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError

__all__ = ["harmonic_amplitudes", "BlockResponse", "block_responses", "Response", "summarize", "unwrap_deg"]


def harmonic_amplitudes(y: np.ndarray, t_s: np.ndarray, freqs_hz: np.ndarray, harmonics: int = 1) -> np.ndarray:
    """Complex amplitudes Y_k of ``y`` at ``freqs_hz`` by least squares with an offset and a ramp.

    ``y`` may be 2-D (samples x channels): every channel is fitted with the same columns.
    ``harmonics`` > 1: the multiples 2..harmonics of each frequency are fitted too (not returned): a
    nonlinear plant's harmonics are then not partly taken by the ramp, which over a few periods is
    not orthogonal to them, and from it into the fundamental (an amplitude sweep, :mod:`.curve`).
    """
    t = np.asarray(t_s, float)
    tc = t - t.mean()
    w = 2.0 * math.pi * np.asarray(freqs_hz, float)
    cols = [np.ones_like(tc), tc / (np.ptp(tc) or 1.0)]
    for wk in w:
        cols.append(np.cos(wk * t))
        cols.append(np.sin(wk * t))
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    for h in range(2, int(harmonics) + 1):
        for wk in w:
            if dt and h * wk * dt < 0.5 * math.pi:  # below half the Nyquist frequency
                cols.append(np.cos(h * wk * t))
                cols.append(np.sin(h * wk * t))
    M = np.column_stack(cols)
    coef, *_ = np.linalg.lstsq(M, np.asarray(y, float), rcond=None)
    nf = w.size
    a = coef[2:2 + 2 * nf:2]
    b = coef[3:3 + 2 * nf:2]
    return a - 1j * b


@dataclass(frozen=True)
class BlockResponse:
    """Per-block complex ratios: ``ratios[channel]`` has shape (n_blocks, n_freqs)."""

    freqs_hz: np.ndarray
    drive: np.ndarray  #: the drive's complex amplitude per block and frequency
    ratios: dict[str, np.ndarray]


def block_responses(u: np.ndarray, outputs: dict[str, np.ndarray], *, rate_hz: float, period_samples: int,
                    freqs_hz: np.ndarray, settle_s: float, max_blocks: int = 10,
                    where: str = "sweep", harmonics: int = 1) -> BlockResponse:
    """Split the record after ``settle_s`` into blocks of whole periods and estimate each block.

    Parameters
    ----------
    u
        The drive (the loop's applied voltage ``u_v``), one value per sample from the drive's start.
    outputs
        ``{name: signal}`` of the same length (``laser_m``, ``sensor_a``).
    period_samples
        Samples per period of the drive (a sine: one period; a multisine: its base period).
    freqs_hz
        The drive's frequencies (multiples of ``rate_hz / period_samples``).
    max_blocks
        At most this many blocks (each block at least one period); at least 2 are needed.
    harmonics
        Fit the multiples up to this one too (:func:`harmonic_amplitudes`).

    Raises
    ------
    ConfigError
        Fewer than two whole periods after settling.
    """
    n = int(period_samples)
    k0 = int(math.ceil(settle_s * rate_hz / n)) * n  # settle to a whole number of periods
    periods = (len(u) - k0) // n
    if periods < 2:
        raise ConfigError(
            f"{where}: {periods} whole period(s) of {n / rate_hz:g} s after {k0 / rate_hz:g} s of settling; need at least 2"
        )
    nb = min(max_blocks, periods)
    per_block = periods // nb
    t = np.arange(per_block * n) / rate_hz
    names = list(outputs)
    Y = np.column_stack([np.asarray(u, float)] + [np.asarray(outputs[c], float) for c in names])
    drive = []
    ratios: dict[str, list] = {c: [] for c in names}
    for b in range(nb):
        s0 = k0 + b * per_block * n
        amps = harmonic_amplitudes(Y[s0 : s0 + per_block * n], t, freqs_hz, harmonics)  # (n_freqs, 1 + channels)
        U = amps[:, 0]
        drive.append(U)
        for j, c in enumerate(names):
            ratios[c].append(amps[:, j + 1] / U)
    return BlockResponse(np.asarray(freqs_hz, float), np.asarray(drive),
                         {c: np.asarray(v) for c, v in ratios.items()})


@dataclass(frozen=True)
class Response:
    """One channel's response at one frequency: mean and scatter over the blocks."""

    value: complex
    mag_std_db: float
    phase_std_deg: float
    n_blocks: int

    @property
    def mag_db(self) -> float:
        return 20.0 * math.log10(abs(self.value))


def summarize(ratios: np.ndarray) -> list[Response]:
    """Mean and scatter per frequency of per-block ratios (shape n_blocks x n_freqs).

    The mean is taken of the complex ratios; the phase scatter is that of the blocks' phases
    about the mean's (wrapped to +-180 deg first, so a phase near 180 deg does not look scattered).
    """
    out = []
    for k in range(ratios.shape[1]):
        r = ratios[:, k]
        mean = complex(np.mean(r))
        rel = r / mean
        db = 20.0 * np.log10(np.abs(rel))
        ph = np.degrees(np.angle(rel))
        dof = max(1, r.size - 1)
        out.append(Response(mean, float(np.sqrt(np.sum(db**2) / dof)), float(np.sqrt(np.sum(ph**2) / dof)), int(r.size)))
    return out


def unwrap_deg(phase_deg: np.ndarray) -> np.ndarray:
    """Phases [deg] along increasing frequency made continuous (the first one in (-180, 180])."""
    return np.degrees(np.unwrap(np.radians(np.asarray(phase_deg, float))))
