"""Running statistics of a run for the live view and the summary (outside the loop process)."""

from __future__ import annotations

import math

import numpy as np

from .ring import CH, S_PEAK_U_V, S_RMS_ERR_M, S_T_S

__all__ = ["RunStats"]


class RunStats:
    """RMS tracking error (reference minus laser: the paper's measure), peak |u|, last time.

    Feed it blocks of ring records with :meth:`add`; :meth:`publish` writes the figures into the
    ring's stats slots for the display of another process.
    """

    def __init__(self) -> None:
        self.n = 0
        self.sum_sq_err = 0.0
        self.peak_u_v = 0.0
        self.t_s = 0.0

    def add(self, block: np.ndarray) -> None:
        """Account for a block of records (rows x CHANNELS)."""
        if block.shape[0] == 0:
            return
        err = block[:, CH["ref_m"]] - block[:, CH["laser_m"]]
        self.sum_sq_err += float(np.dot(err, err))
        self.n += block.shape[0]
        self.peak_u_v = max(self.peak_u_v, float(np.max(np.abs(block[:, CH["u_v"]]))))
        self.t_s = float(block[-1, CH["t_s"]])

    @property
    def rms_err_m(self) -> float:
        """RMS of reference - laser so far [m] (NaN before the first sample)."""
        return math.sqrt(self.sum_sq_err / self.n) if self.n else float("nan")

    def publish(self, stats: np.ndarray) -> None:
        """Write the figures into a ring's ``stats`` slots."""
        stats[S_RMS_ERR_M] = self.rms_err_m
        stats[S_PEAK_U_V] = self.peak_u_v
        stats[S_T_S] = self.t_s
