"""``ieap-rt info RUN.h5``: a one-screen summary of a run file."""

from __future__ import annotations

import json
import math
import os
import sys
from typing import Any, TextIO

import numpy as np

from ..shm.ring import FLAG_LATE, FLAG_NAMES
from .reader import Run, open_run

__all__ = ["info_command", "summarize", "format_summary"]


def summarize(run: Run, block_rows: int = 1 << 20) -> dict[str, Any]:
    """Figures of a run, computed block by block (memory stays small for a 2 h run).

    The RMS tracking error is over the samples where ``ref_m - laser_m`` is finite; the peak
    ``|u_v|`` likewise.
    """
    m = run.meta
    n = run.n_samples
    s = run.samples
    sum_sq, n_err, peak_u, flag_counts = 0.0, 0, 0.0, {bit: 0 for bit in FLAG_NAMES}
    for k in range(0, n, block_rows):
        sl = slice(k, min(k + block_rows, n))
        e = s["ref_m"][sl] - s["laser_m"][sl]
        e = e[np.isfinite(e)]
        sum_sq += float(np.dot(e, e))
        n_err += e.size
        u = np.abs(s["u_v"][sl])
        u = u[np.isfinite(u)]
        if u.size:
            peak_u = max(peak_u, float(u.max()))
        if "flags" in s:
            flags = s["flags"][sl]
            for bit in flag_counts:
                flag_counts[bit] += int(np.count_nonzero(flags & bit))
    return {
        "path": str(run.path),
        "size_bytes": os.path.getsize(run.path),
        "config_name": m.get("config_name", "?"),
        "material": m.get("material", "?"),
        "controller": m.get("controller", "?"),
        "feedback": m.get("feedback", "?"),
        "backend": m.get("backend", "?"),
        "seed": m.get("seed"),
        "rate_hz": float(m["rate_hz"]),
        "start_utc": m.get("start_utc", "?"),
        "host": m.get("host", "?"),
        "ieap_rt_version": m.get("ieap_rt_version", "?"),
        "samples": n,
        "duration_s": n / float(m["rate_hz"]),
        "end_reason": run.end_reason,
        "end_t_s": m.get("end_t_s"),
        "trip_t_s": m.get("trip_t_s"),
        "late_samples": m.get("late_samples"),
        "late_flagged": flag_counts[FLAG_LATE],
        "rms_err_m": math.sqrt(sum_sq / n_err) if n_err else math.nan,
        "peak_u_v": peak_u if n else math.nan,
        "flag_counts": {FLAG_NAMES[b]: c for b, c in flag_counts.items()},
        "feedforward": _feedforward(m.get("feedforward")),
        "learning": _learning(run.learning),
    }


def _feedforward(text: Any) -> str:
    """One line of how the run's feedforward table was built (the ``feedforward`` attribute)."""
    if text is None:
        return "- (not recorded)"
    try:
        ff = json.loads(text)
    except (TypeError, ValueError):
        return "- (unreadable)"
    if not isinstance(ff, dict) or ff.get("enabled") is False:
        return "off"
    parts = []
    if isinstance(ff.get("order"), (int, float)):
        parts.append(f"Bessel order {int(ff['order'])}")
    if isinstance(ff.get("delay_s"), (int, float)):
        parts.append(f"preview {float(ff['delay_s']) * 1e3:.1f} ms")
    if isinstance(ff.get("peak_v"), (int, float)):
        need = ff.get("need_v")
        parts.append(f"table peak {float(ff['peak_v']):.3f} V"
                     + (f" (the reference needs {float(need):.3f} V)" if isinstance(need, (int, float)) else ""))
    if ff.get("input_curve"):
        parts.append("the input curve's inverse")
    return "on" + (": " + ", ".join(parts) if parts else "")


def _learning(grp: dict[str, Any] | None) -> str | None:
    """One line of what learning across periods did (the ``/learning`` group), or None: no learning."""
    if grp is None:
        return None
    try:
        return _learning_line(grp)
    except (TypeError, ValueError, IndexError):  # a crafted or damaged group: say so, never a traceback
        return "- (the /learning group is unreadable)"


def _learning_line(grp: dict[str, Any]) -> str:
    verdict = np.atleast_1d(np.asarray(grp.get("verdict", []), dtype=np.int64))
    legend = {}
    for item in str(grp.get("verdicts", "")).split(","):
        code, _, name = item.strip().partition("=")
        if code.strip().lstrip("-").isdigit():
            legend[int(code)] = name.strip()
    counts = ", ".join(f"{int(np.count_nonzero(verdict == c))} {legend.get(int(c), c)}" for c in np.unique(verdict))
    rms = np.atleast_1d(np.asarray(grp.get("rms_laser_m", []), dtype=float))[9:]
    rms = rms[np.isfinite(rms)]
    gain = np.atleast_1d(np.asarray(grp.get("gain", []), dtype=float))
    text = f"{verdict.size} periods ({counts or 'none'})"
    if gain.size:
        text += f", gain now {gain[-1]:g}"
    c = grp.get("good_curve_c")
    if c is not None and str(grp.get("curve", "")).startswith("curve: u"):  # the curve was learned
        text += f", curve c {float(c):.4g}/V^2"
    if rms.size:
        text += f"; ref - laser per period from the 10th: mean {rms.mean() * 1e3:.4f} mm, worst {rms.max() * 1e3:.4f} mm"
    return text


def format_summary(d: dict[str, Any]) -> str:
    """The summary as text lines (at most ~17)."""
    end = d["end_reason"] if d["end_reason"] is not None else "absent: the run did not finish"
    if d["end_reason"] is not None and d["end_t_s"] is not None and math.isfinite(d["end_t_s"]):
        end += f" (at t = {d['end_t_s']:.4f} s)"
    if d.get("trip_t_s") is not None:
        end += f"; tripped or stopped at t = {float(d['trip_t_s']):.4f} s, then ramped to 0 V"
    if d["late_samples"] is not None:
        late = f"{d['late_samples']}"
    else:
        late = f"absent ({d['late_flagged']} samples flagged late)"
    flags = ", ".join(f"{k} {v}" for k, v in d["flag_counts"].items() if v) or "none"
    rows = [
        ("run file", f"{d['path']} ({d['size_bytes'] / 1e6:.1f} MB)"),
        ("config", d["config_name"]),
        ("material", d["material"]),
        ("controller", d["controller"]),
        ("feedback", d["feedback"]),
        ("backend", f"{d['backend']} at {d['rate_hz']:g} Hz"
         + (f", seed {int(d['seed'])}" if d.get("seed") is not None and int(d["seed"]) >= 0 else "")),
        ("started", f"{d['start_utc']} on {d['host']} (ieap-rt {d['ieap_rt_version']})"),
        ("duration", f"{d['duration_s']:.3f} s"),
        ("samples", f"{d['samples']}"),
        ("end reason", end),
        ("late samples", late),
        ("RMS error", f"{d['rms_err_m'] * 1e3:.4f} mm (ref - laser)" if math.isfinite(d["rms_err_m"])
         else "- (no position reference: an open-loop run)"),
        ("peak |u|", f"{d['peak_u_v']:.3f} V"),
        ("feedforward", d["feedforward"]),
        *([("learning", d["learning"])] if d.get("learning") else []),
        ("flags", flags),
    ]
    return "\n".join(f"{k:<13}{v}" for k, v in rows)


def info_command(path: str, out: TextIO | None = None) -> int:
    """Print the summary of a run file; returns 0.

    Raises
    ------
    RecorderError
        The path does not exist, is not HDF5, or is not a run file (the CLI prints it, exit 2).
    """
    with open_run(path) as run:
        text = format_summary(summarize(run))
    print(text, file=out or sys.stdout)
    return 0
