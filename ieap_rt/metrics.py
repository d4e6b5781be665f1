"""The paper's figures of merit from sampled data: step responses (Tables 2, 3), sine tracking
(Table 4), random tracking (Table 5), long runs (Table 6, Figs. 16-17), pure numpy.

Two levels:

- :func:`step_metrics`, :func:`sine_fit`, :func:`window_rms` work on arrays (the design's simulations
  use :func:`step_metrics` too);
- :func:`analyze` works on one run: its root attributes and its ``/samples`` columns (anything that
  slices like ``col[a:b] -> ndarray``: the run file's lazy columns, or plain arrays), reading long
  runs block by block. It knows nothing of files (``ieap_rt.report`` opens them).

Step figures, measured from the step time ``t0`` and relative to the reference height ``h`` (not to
the final value, which a drifting or not yet settled response may miss)::

    td  delay time       first time y reaches 50 % of h
    tr  rise time        from 10 % to 90 % of h (first crossings)
    tp  peak time        time of the largest value (for h > 0), NaN when the response never
                         exceeds h (overdamped: the paper's mark "a")
    PO  overshoot [%]    100 (y_peak - h) / |h|, 0 when it never exceeds h
    ts  settling time    the time after which |y - h| stays within band |h| (5 %) to the end of
                         the record; NaN when the last sample is outside the band

Crossing times are interpolated linearly between samples, so the figures are not quantized to the
sample period. A negative step is measured on the mirrored response.

Examples
--------
>>> import numpy as np
>>> t = np.linspace(0, 1, 10001)
>>> m = step_metrics(t, 1 - np.exp(-t / 0.05), 1.0)
>>> round(m.ts_s, 4)  # -tau ln 0.05
0.1498
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

import numpy as np

from .errors import ConfigError
from .references import rebuild_reference

__all__ = [
    "StepMetrics",
    "step_metrics",
    "settling_time",
    "settling_times",
    "sine_fit",
    "window_rms",
    "RunAnalysis",
    "analyze",
    "run_kind",
    "LONG_RUN_S",
    "RANDOM_WINDOW_S",
    "STEP_WINDOW_S",
    "JSON_KEYS",
]

#: a root attribute the reader's upgrade of an older run file adds (in memory) when it could not
#: rebuild something: the analysis lists it among its notes (ieap_rt.datalog.upgrade)
UPGRADE_NOTE = "upgrade_note"


@dataclass(frozen=True)
class StepMetrics:
    """Figures of one step response; times in seconds from the step, NaN where not reached."""

    td_s: float
    tr_s: float
    tp_s: float
    po_pct: float
    ts_s: float
    peak: float

    def as_dict(self) -> dict[str, float | None]:
        """The five figures of the paper (td, tr, tp, PO, ts), NaN as None (JSON null)."""
        d = asdict(self)
        d.pop("peak")
        return {k: (None if not math.isfinite(v) else float(v)) for k, v in d.items()}

    @property
    def settled(self) -> bool:
        """True when the response ends inside the band."""
        return math.isfinite(self.ts_s)


def _first_crossing(t: np.ndarray, y: np.ndarray, level: float) -> float:
    """First time y (rising) reaches ``level``, interpolated; NaN if never."""
    idx = np.flatnonzero(y >= level)
    if idx.size == 0:
        return math.nan
    k = int(idx[0])
    if k == 0:
        return float(t[0])
    y0, y1 = y[k - 1], y[k]
    frac = (level - y0) / (y1 - y0) if y1 != y0 else 1.0
    return float(t[k - 1] + frac * (t[k] - t[k - 1]))


def step_metrics(
    t: np.ndarray,
    y: np.ndarray,
    height: float,
    *,
    t0: float = 0.0,
    y0: float = 0.0,
    band: float = 0.05,
) -> StepMetrics:
    """Delay, rise, peak and settling times and overshoot of a sampled step response.

    Parameters
    ----------
    t, y
        Sample times [s] and the response (any unit; the same as ``height``), 1-D, same length.
    height
        The reference step height (nonzero), in the unit of ``y``.
    t0
        Time of the step [s]; samples before it are ignored and times are measured from it.
    y0
        The response's value before the step (subtracted).
    band
        Settling band as a fraction of |height| (paper: 0.05).

    Returns
    -------
    StepMetrics
        ``peak`` is the extreme of ``y - y0`` in the step's direction (same unit as ``y``).
    """
    t = np.asarray(t, dtype=float).ravel()
    y = np.asarray(y, dtype=float).ravel()
    if t.shape != y.shape or t.size < 2:
        raise ValueError("t and y must be 1-D of the same length >= 2")
    if height == 0 or not math.isfinite(height):
        raise ValueError("height must be finite and nonzero")
    keep = t >= t0
    t = t[keep] - t0
    sign = 1.0 if height > 0 else -1.0
    h = abs(height)
    y = sign * (y[keep] - y0)
    if t.size < 2:
        raise ValueError("no samples after the step time")
    td = _first_crossing(t, y, 0.5 * h)
    t10 = _first_crossing(t, y, 0.1 * h)
    t90 = _first_crossing(t, y, 0.9 * h)
    tr = t90 - t10 if math.isfinite(t10) and math.isfinite(t90) else math.nan
    k_peak = int(np.argmax(y))
    peak = float(y[k_peak])
    if peak > h:
        tp = float(t[k_peak])
        po = 100.0 * (peak - h) / h
    else:
        tp, po = math.nan, 0.0
    ts = float(settling_times(t, y, h, band))
    return StepMetrics(td_s=td, tr_s=tr, tp_s=tp, po_pct=po, ts_s=ts, peak=sign * peak)


def settling_times(t: np.ndarray, y: np.ndarray, height: float, band: float = 0.05) -> np.ndarray:
    """The settling time of step responses: the one definition every figure uses.

    The paper's (section 3, Tables 2 and 3): the time after which |y - h| stays within ``band`` |h|
    (5 %), h the reference height (not the final value, which a drifting response may miss). From
    samples, the time the response enters the band for the last time is interpolated linearly
    between the last sample outside and the next one, so the figure is not quantized to the sample
    period: taking the first sample inside instead ((k + 1) dt) is late by up to one period and
    moves in steps of it (0.5 ms at a 2 kHz search rate, more than the differences a tuner ranks).

    Parameters
    ----------
    t
        Sample times [s] from the step, (n,).
    y
        Responses relative to the level before the step, (n,) or (n, N) (one per column).
    height
        The step height (either sign; the band is symmetric about it).
    band
        The band as a fraction of |height|.

    Returns
    -------
    ndarray or float
        Per column: 0 when never outside the band, NaN when the last sample is outside it.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    Y = y[:, None] if y.ndim == 1 else y
    n = Y.shape[0]
    lim = band * abs(height)
    err = np.abs(Y - height)
    outside = err > lim
    any_out = outside.any(axis=0)
    last = n - 1 - np.argmax(outside[::-1], axis=0)
    ts = np.zeros(Y.shape[1])
    cols = np.flatnonzero(any_out & (last < n - 1))
    k = last[cols]
    e0, e1 = err[k, cols], err[k + 1, cols]
    frac = np.ones_like(e0)
    np.divide(e0 - lim, e0 - e1, out=frac, where=e0 != e1)
    ts[cols] = t[k] + np.clip(frac, 0.0, 1.0) * (t[k + 1] - t[k])
    ts[any_out & (last == n - 1)] = math.nan
    return ts[0] if y.ndim == 1 else ts


def settling_time(t: np.ndarray, y: np.ndarray, height: float, bands: tuple[float, ...] = (0.05, 0.10)) -> tuple[float, float | None]:
    """Settling time for the first band of ``bands`` the response ends inside, and that band.

    ``(ts_s, band)``; ``(nan, None)`` when the record ends outside every band. The paper gives the
    10 % band, flagged, where the 5 % band is never reached (Table 2, PI/laser #3). ``t`` from the
    step, ``y`` relative to the level before it, mirrored for a negative step (as in
    :func:`step_metrics`).
    """
    for band in bands:
        m = step_metrics(t, y, height, band=band)
        if math.isfinite(m.ts_s):
            return m.ts_s, band
    return math.nan, None


def sine_fit(y: np.ndarray, r: np.ndarray, period_samples: int) -> tuple[float, float]:
    """Gain and phase of ``y`` relative to ``r`` at the frequency of one period of ``period_samples``.

    Both are projected on exp(-j 2 pi i / P) over the whole periods they hold (a trailing partial
    period is dropped, so the mean and the other harmonics fall out exactly):
    ``Y / R = gain * exp(j phase)``. Returns ``(gain, phase_rad)``, phase in (-pi, pi], negative when
    ``y`` lags. NaN when there is not one whole period.

    Examples
    --------
    >>> import numpy as np
    >>> i = np.arange(3000); r = np.sin(2 * np.pi * i / 1000); y = 0.5 * np.sin(2 * np.pi * i / 1000 - 0.3)
    >>> [round(v, 6) for v in sine_fit(y, r, 1000)]
    [0.5, -0.3]
    """
    m = min(len(y), len(r)) // period_samples
    if m == 0:
        return math.nan, math.nan
    ph = np.exp(-2j * math.pi * np.arange(period_samples) / period_samples)
    Y = np.asarray(y[: m * period_samples], float).reshape(m, period_samples) @ ph
    R = np.asarray(r[: m * period_samples], float).reshape(m, period_samples) @ ph
    ratio = Y.sum() / R.sum()
    return float(abs(ratio)), float(np.angle(ratio))


def window_rms(e: np.ndarray, window: int) -> np.ndarray:
    """RMS of ``e`` over consecutive whole windows of ``window`` samples (a partial tail is dropped);
    non-finite samples are left out of their window (NaN for a window without any)."""
    e = np.asarray(e, float)
    m = e.size // window
    seg = e[: m * window].reshape(m, window)
    fin = np.isfinite(seg)
    n = fin.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.sqrt(np.where(fin, seg * seg, 0.0).sum(axis=1) / n)


# --------------------------------------------------------------------------------------------------
# One run

#: a sine planned this long or longer is a long run (Table 6: 30 min and 2 h; Table 4's runs: 30 s)
LONG_RUN_S = 60.0
#: Fig. 14: the random runs' RMS error over each 0.5 s
RANDOM_WINDOW_S = 0.5
#: step figures read at most this much of a step run (the paper's runs: 15 s)
STEP_WINDOW_S = 120.0
#: samples read at a time from a run file (8 MiB per channel)
BLOCK_SAMPLES = 1 << 20
#: the metrics ``ieap-rt report --json`` gives for each kind (the campaign tables use them too)
JSON_KEYS: dict[str, tuple[str, ...]] = {
    "step": ("td_s", "tr_s", "tp_s", "po_pct", "ts_s"),
    "sine": ("amplitude_pct", "phase_deg", "rms_error_pct"),
    "random": ("rms_error_mm",),
    "long": ("duration_s", "cycles"),
    "constant": (),
}


class ColumnLike(Protocol):
    def __getitem__(self, index: slice) -> np.ndarray: ...


@dataclass
class RunAnalysis:
    """What :func:`analyze` found in one run.

    ``metrics`` (numbers, None where not defined; see :func:`analyze` for each definition),
    ``marks`` (metric -> the paper's note: ``a`` overdamped, ``b`` following failed before the
    intended end, ``10%`` settling time for the 10 % band), ``notes`` (one line each, for a reader),
    ``series`` (small arrays for the figures).
    """

    kind: str
    end_reason: str | None
    material: str
    controller: str
    feedback: str
    label: str
    backend: str
    plant_profile: str
    reference: dict[str, Any]
    metrics: dict[str, Any] = field(default_factory=dict)
    marks: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    series: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def end_text(self) -> str:
        """``completed``, ``aborted at 17.0 s (watchdog:saturation)`` or ``unfinished ...``."""
        at = self.metrics.get("aborted_at_s")
        if self.end_reason is None:
            return f"unfinished (no end reason: killed?) after {self.metrics.get('recorded_s', 0.0):.3g} s"
        if self.end_reason == "completed":
            return "completed"
        return f"aborted at {at:.3g} s ({self.end_reason})" if at is not None else self.end_reason

    def json_metrics(self) -> dict[str, Any]:
        """The kind's keys first (``JSON_KEYS``), then every other metric; NaN as None."""
        keys = list(JSON_KEYS.get(self.kind, ())) + [k for k in self.metrics if k not in JSON_KEYS.get(self.kind, ())]
        return {k: _jsonable(self.metrics.get(k)) for k in keys}


def _jsonable(v: Any) -> Any:
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(v) else None
    if isinstance(v, np.integer):
        return int(v)
    return v


def run_kind(definition: Mapping[str, Any], planned_s: float) -> str:
    """The analysis of a run (:data:`JSON_KEYS`): its reference kind's ``analysis`` (``step``,
    ``sine``, ``random``, ``constant``), ``long`` for a sine analysis planned at least
    :data:`LONG_RUN_S`; a kind this version does not know keeps its name (no figures)."""
    from .references import reference_kind, reference_kind_names

    name = str(definition.get("kind"))
    if name not in reference_kind_names():
        return name
    analysis = reference_kind(name).analysis
    return "long" if analysis == "sine" and planned_s >= LONG_RUN_S else analysis


def _plant_profile(meta: Mapping[str, Any]) -> str:
    """``rig`` for a run on the rig; for a simulated run its plant profile (``sim_profile``), with
    the model mismatch when it had one."""
    if not str(meta.get("backend", "")).startswith("sim"):
        return "rig"
    profile = str(meta["sim_profile"])
    factors = [meta.get(f"sim_mismatch_{k}") for k in ("freq", "gain", "damping", "slow_pole")]
    if any(f is not None and float(f) != 1.0 for f in factors):
        profile += f" (mismatch {meta.get('sim_mismatch', '')})"
    return profile


def _finite0(x: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """``x`` with non-finite samples set to 0, and the mask of finite ones (None: all finite, the
    common case, without a copy)."""
    fin = np.isfinite(x)
    if fin.all():
        return x, None
    return np.where(fin, x, 0.0), fin


class _Scan:
    """Sums over samples [a, b) and over its whole windows of ``w`` samples (anchored at a), in one
    pass, block by block: squared tracking error (ref - laser), squared estimate error (est - laser),
    actuator power (u i), peak |u|, and the projections of position and reference on one period's
    phasor (as two real matrix-vector products: cos and sin). Non-finite samples are left out."""

    def __init__(self, cols: Mapping[str, ColumnLike], ref: str, a: int, b: int, w: int, *,
                 fourier: bool = False, est: bool = False, power: bool = False, peak: bool = False) -> None:
        self.m = m = max(0, (b - a) // w)
        self.e2 = np.zeros(m)
        self.ne = np.zeros(m)
        self.p = np.full(m, np.nan)
        self.Y = np.zeros(m, complex)
        self.R = np.zeros(m, complex)
        self.se2 = self.n_e = self.sest = self.n_est = 0.0
        self.peak_u = math.nan
        if fourier:
            ang = 2.0 * math.pi * np.arange(w) / w
            cs = np.stack([np.cos(ang), -np.sin(ang)], axis=1)  # x @ cs = [Re, Im] of sum x exp(-j ang)
        step = max(1, BLOCK_SAMPLES // w) * w
        i = 0
        for s in range(a, b, step):
            e = min(s + step, b)
            y = np.asarray(cols["laser_m"][s:e], float)
            r = np.asarray(cols[ref][s:e], float)
            err0, fin = _finite0(r - y)
            self.se2 += float(err0 @ err0)
            self.n_e += err0.size if fin is None else int(fin.sum())
            if est:
                de, fd = _finite0(np.asarray(cols["est_m"][s:e], float) - y)
                self.sest += float(de @ de)
                self.n_est += de.size if fd is None else int(fd.sum())
            u = np.asarray(cols["u_v"][s:e], float) if (peak or power) and "u_v" in cols else None
            if peak and u is not None and u.size:
                with np.errstate(invalid="ignore"):
                    pk = float(np.nanmax(np.abs(u))) if not np.isnan(u).all() else math.nan
                self.peak_u = pk if not math.isfinite(self.peak_u) else max(self.peak_u, pk)
            nw = (e - s) // w
            if nw == 0:
                continue
            k = nw * w
            seg = err0[:k].reshape(nw, w)
            self.e2[i : i + nw] = np.einsum("ij,ij->i", seg, seg)
            self.ne[i : i + nw] = w if fin is None else fin[:k].reshape(nw, w).sum(axis=1)
            if fourier:
                yc = _finite0(y[:k])[0].reshape(nw, w) @ cs
                rc = _finite0(r[:k])[0].reshape(nw, w) @ cs
                self.Y[i : i + nw] = yc[:, 0] + 1j * yc[:, 1]
                self.R[i : i + nw] = rc[:, 0] + 1j * rc[:, 1]
            if power and u is not None:
                pw = (u[:k] * np.asarray(cols["i_act_a"][s : s + k], float)).reshape(nw, w)
                with np.errstate(invalid="ignore"):
                    self.p[i : i + nw] = np.nanmean(np.where(np.isfinite(pw), pw, np.nan), axis=1)
            i += nw

    def rms(self) -> float:
        """RMS tracking error over [a, b) [m]."""
        return math.sqrt(self.se2 / self.n_e) if self.n_e else math.nan

    def rms_windows(self) -> np.ndarray:
        """RMS tracking error of each whole window [m]."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.sqrt(self.e2 / self.ne)

    def est_rms(self) -> float:
        return math.sqrt(self.sest / self.n_est) if self.n_est else math.nan


def analyze(meta: Mapping[str, Any], samples: Mapping[str, ColumnLike], n_samples: int) -> RunAnalysis:
    """The paper's figures of one run, from its root attributes and ``/samples`` columns.

    Position is always the laser's (``laser_m``), also in IEAP-feedback runs, as the paper measured.
    ``meta`` and ``samples`` are in the current run-file format (:func:`ieap_rt.datalog.open_run`
    upgrades an older file on reading). The reference is ``ref_raw_m`` (the reference the user
    asked for, before a 2-DOF prefilter). Metrics are taken over the samples the run *followed* its
    reference: up to the watchdog trip or stop (``trip_t_s``; the ramp to 0 V after it is left
    out), else every sample in the file (a killed run: up to its last flush).

    Every run:
        ``end_reason`` (None: unfinished), ``aborted_at_s`` (the trip or stop time, or the last
        sample of an unfinished file; None when completed), ``recorded_s``, ``followed_s``,
        ``late_samples`` (the loop's count; flagged samples in an unfinished file), ``peak_u_v``,
        ``rms_error_mm`` (ref - laser over the followed samples), and with IEAP feedback
        ``est_rms_error_mm`` (RMS of est - laser: the estimator's error as the laser saw it).
    step (Table 2):
        ``td_s, tr_s, tp_s, po_pct, ts_s`` of :func:`step_metrics` on the laser's response from the
        step (at most :data:`STEP_WINDOW_S`), relative to the step height, from the level before it.
        ``tp_s`` None and mark ``a`` when the response never passes the reference (overdamped;
        ``po_pct`` is then 0). ``ts_s`` for the 5 % band, else the 10 % band with mark ``10%``
        (``ts_band_pct`` says which), None when the run ended before its planned end (mark ``b``:
        following failed before the intended end) or never settled within 10 %.
    sine (Table 4, Figs. 12-13):
        ``amplitude_pct`` and ``phase_deg`` of the laser's position relative to the reference at the
        reference frequency, by :func:`sine_fit` over the whole periods from the sine's start;
        ``rms_error_pct``: RMS of ref - laser from the sine's start, in % of the amplitude; per
        period in ``series["rms_per_period_pct"]``.
    random (Table 5, Figs. 14-15):
        ``rms_error_mm`` over the run; per 0.5 s in ``series["rms_per_window_mm"]``.
    long (Table 6, Figs. 16-17):
        ``duration_s`` (how long it followed: the planned duration when completed, the trip time
        otherwise), ``cycles`` (whole periods completed), RMS error per period [mm] and the
        actuators' mean power per period (u_v x i_act_a, [W]) in ``series``, ``mean_power_w``,
        ``amplitude_pct``, ``phase_deg``, ``rms_error_pct`` as for a sine.
    """
    rate = float(meta["rate_hz"])
    definition = dict(json.loads(str(meta["reference"])))
    planned_n = int(definition.get("n_samples") or n_samples)
    planned_s = planned_n / rate
    end_reason = meta.get("end_reason")
    notes: list[str] = [str(meta[UPGRADE_NOTE])] if meta.get(UPGRADE_NOTE) else []
    kind = run_kind(definition, planned_s)
    a = RunAnalysis(
        kind=kind, end_reason=end_reason, material=str(meta.get("material", "?")),
        controller=str(meta.get("controller", "?")), feedback=str(meta.get("feedback", "?")),
        label=str(meta.get("config_name", "?")), backend=str(meta.get("backend", "?")),
        plant_profile=_plant_profile(meta), reference=definition, notes=notes,
    )
    M = a.metrics
    trip = meta.get("trip_t_s")
    k_end = n_samples
    if trip is not None and math.isfinite(float(trip)):
        k_end = min(n_samples, max(0, int(round(float(trip) * rate))))
    early = end_reason != "completed" or k_end < planned_n
    M["end_reason"] = end_reason
    M["aborted_at_s"] = (k_end / rate) if early else None
    M["recorded_s"] = n_samples / rate
    M["followed_s"] = k_end / rate
    M["planned_s"] = planned_s
    if meta.get("late_samples") is not None:
        M["late_samples"] = int(meta["late_samples"])
    elif "flags" in samples:
        M["late_samples"] = int(sum(np.count_nonzero(np.asarray(samples["flags"][s:min(s + BLOCK_SAMPLES, n_samples)]) & 2)
                                    for s in range(0, n_samples, BLOCK_SAMPLES)))
    ref = "ref_raw_m"
    if ref not in samples and "n_samples" in definition:
        try:  # a file without the reference channel: play the definition again
            samples = {**samples, ref: rebuild_reference(definition).samples(n_samples)}
            a.notes.append("no reference channel: the reference is rebuilt from its definition")
        except ConfigError as exc:
            a.notes.append(f"no reference channel and the definition cannot be rebuilt ({exc})")
    if "laser_m" not in samples or ref not in samples:
        a.notes.append("no laser_m or ref_m channel: no tracking figures")
        return a
    ieap = a.feedback == "ieap" and "est_m" in samples
    period = int(definition.get("period_samples") or 0)
    k0 = int(definition.get("start_sample") or 0)
    if kind in ("sine", "long") and period >= 2:
        amp_m = abs(float(definition.get("amplitude_mm", 0.0))) * 1e-3
        sc = _Scan(samples, ref, min(k0, k_end), k_end, period, fourier=True, est=ieap, power=(kind == "long"),
                   peak=True)
        pre = _Scan(samples, ref, 0, min(k0, k_end), max(1, k0), est=ieap, peak=True) if k0 else None
        peak_u = max((x for x in (sc.peak_u, pre.peak_u if pre else math.nan) if math.isfinite(x)), default=math.nan)
        Ysum, Rsum = sc.Y.sum(), sc.R.sum()
        ok = sc.m > 0 and abs(Rsum) > 0
        ratio = Ysum / Rsum if ok else complex(math.nan, math.nan)
        M["amplitude_pct"] = 100.0 * abs(ratio) if ok else math.nan
        M["phase_deg"] = math.degrees(float(np.angle(ratio))) if ok else math.nan
        M["rms_error_pct"] = 100.0 * sc.rms() / amp_m if amp_m else math.nan
        M["periods"] = sc.m
        M["frequency_hz"] = rate / period
        per = sc.rms_windows()
        a.series["rms_per_period_mm"] = per * 1e3
        a.series["rms_per_period_pct"] = 100.0 * per / amp_m if amp_m else per * np.nan
        tot_e2 = sc.se2 + (pre.se2 if pre else 0.0)
        tot_n = sc.n_e + (pre.n_e if pre else 0.0)
        M["rms_error_mm"] = 1e3 * math.sqrt(tot_e2 / tot_n) if tot_n else math.nan
        if ieap:
            s2, n2 = sc.sest + (pre.sest if pre else 0.0), sc.n_est + (pre.n_est if pre else 0.0)
            M["est_rms_error_mm"] = 1e3 * math.sqrt(s2 / n2) if n2 else math.nan
        if kind == "long":
            M["duration_s"] = k_end / rate
            M["cycles"] = sc.m
            a.series["power_per_period_w"] = sc.p
            M["mean_power_w"] = float(np.nanmean(sc.p)) if sc.m and np.isfinite(sc.p).any() else math.nan
        else:
            j0 = int(round(2.0 * rate))  # Fig. 13: the period beginning at 2 s
            if j0 + period <= k_end:
                a.series["period_t_s"] = np.arange(j0, j0 + period) / rate
                a.series["period_ref_mm"] = np.asarray(samples[ref][j0 : j0 + period], float) * 1e3
                a.series["period_pos_mm"] = np.asarray(samples["laser_m"][j0 : j0 + period], float) * 1e3
    else:
        w = int(round(RANDOM_WINDOW_S * rate)) if kind == "random" else max(1, k_end)
        sc = _Scan(samples, ref, 0, k_end, w, est=ieap, peak=True)
        peak_u = sc.peak_u
        M["rms_error_mm"] = 1e3 * sc.rms()
        if ieap:
            M["est_rms_error_mm"] = 1e3 * sc.est_rms()
        if kind == "random":
            a.series["rms_per_window_mm"] = sc.rms_windows() * 1e3
            j1 = min(k_end, int(round(2.0 * rate)))  # Fig. 15: the first 2 s
            a.series["first_t_s"] = np.arange(j1) / rate
            a.series["first_ref_mm"] = np.asarray(samples[ref][0:j1], float) * 1e3
            a.series["first_pos_mm"] = np.asarray(samples["laser_m"][0:j1], float) * 1e3
        if kind == "step":
            _step(a, samples, ref, definition, rate, k_end, early)
    if "u_v" in samples:
        M["peak_u_v"] = peak_u
    return a


def _step(a: RunAnalysis, samples: Mapping[str, ColumnLike], ref: str, d: Mapping[str, Any], rate: float,
          k_end: int, early: bool) -> None:
    M = a.metrics
    k0 = int(d.get("start_sample") or 0)
    height = float(d.get("amplitude_mm", 0.0)) * 1e-3
    level0 = float(d.get("offset_mm", 0.0)) * 1e-3
    k1 = min(k_end, k0 + int(round(STEP_WINDOW_S * rate)))
    j3 = min(k_end, int(round(3.0 * rate)))  # Fig. 10: tracking error over the first 3 s
    a.series["first_t_s"] = np.arange(j3) / rate
    a.series["error_mm"] = (np.asarray(samples[ref][0:j3], float) - np.asarray(samples["laser_m"][0:j3], float)) * 1e3
    for key in JSON_KEYS["step"]:
        M[key] = math.nan
    M["ts_band_pct"] = None
    if height == 0.0 or k1 - k0 < 2:
        a.notes.append("no step response to measure (zero height, or the run ended at the step)")
        return
    y = np.asarray(samples["laser_m"][k0:k1], float) - level0
    fin = np.isfinite(y)
    t = np.arange(k1 - k0)[fin] / rate
    y = y[fin]
    if y.size < 2:
        return
    m = step_metrics(t, y, height)
    M.update(td_s=m.td_s, tr_s=m.tr_s, tp_s=m.tp_s, po_pct=m.po_pct)
    if not math.isfinite(m.tp_s):
        a.marks["tp_s"] = "a"
    if early:
        a.marks["ts_s"] = "b"
        return
    ts, band = settling_time(t, y, height)
    M["ts_s"] = ts
    M["ts_band_pct"] = None if band is None else round(100 * band)
    if band is not None and band > 0.05:
        a.marks["ts_s"] = "10%"
