"""Running statistics of a run for the live view, the summary and the writer (outside the loop)."""

from __future__ import annotations

import math

import numpy as np

from .ring import CH, S_PEAK_U_V, S_RMS_ERR_M, S_RMS_EST_ERR_M, S_T_S

__all__ = ["RunStats"]


class RunStats:
    """RMS tracking error (reference minus laser: the paper's measure), RMS of estimate minus laser
    (how far the position estimate can be trusted, where the laser is present), peak |u|, last time.

    Feed it blocks of ring records with :meth:`update` (non-finite values are skipped: a NaN that
    tripped the watchdog must not hide the figures); :meth:`publish` writes the figures into the
    ring's stats slots for the display of another process.
    """

    def __init__(self) -> None:
        self.sum_sq_err = 0.0
        self.n_err = 0
        self.sum_sq_est = 0.0
        self.n_est = 0
        self.peak_u_v = 0.0
        self.last_t_s = math.nan

    def update(self, block: np.ndarray) -> None:
        """Account for a block of records (rows x CHANNELS)."""
        if not len(block):
            return
        e = block[:, CH["ref_m"]] - block[:, CH["laser_m"]]
        e = e[np.isfinite(e)]
        self.sum_sq_err += float(np.dot(e, e))
        self.n_err += e.size
        d = block[:, CH["est_m"]] - block[:, CH["laser_m"]]
        d = d[np.isfinite(d)]
        self.sum_sq_est += float(np.dot(d, d))
        self.n_est += d.size
        u = np.abs(block[:, CH["u_v"]])
        u = u[np.isfinite(u)]
        if u.size:
            self.peak_u_v = max(self.peak_u_v, float(u.max()))
        self.last_t_s = float(block[-1, CH["t_s"]])

    @property
    def rms_err_m(self) -> float:
        """RMS of reference - laser so far [m] (NaN before the first sample)."""
        return math.sqrt(self.sum_sq_err / self.n_err) if self.n_err else math.nan

    @property
    def rms_est_err_m(self) -> float:
        """RMS of estimate - laser so far [m] (NaN before the first sample or without a laser)."""
        return math.sqrt(self.sum_sq_est / self.n_est) if self.n_est else math.nan

    def publish(self, stats: np.ndarray) -> None:
        """Write the figures into a ring's ``stats`` slots."""
        stats[S_RMS_ERR_M] = self.rms_err_m
        stats[S_RMS_EST_ERR_M] = self.rms_est_err_m
        stats[S_PEAK_U_V] = self.peak_u_v
        stats[S_T_S] = self.last_t_s
