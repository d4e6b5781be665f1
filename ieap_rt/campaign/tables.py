"""The campaign's report: ``report.md`` with tables laid out as the paper's Tables 2, 4, 5 and 6,
the paper's number beside each of ours, and ``campaign.json`` with every metric.

Cells read ``ours (paper)``. Marks as in the paper: ``a`` overdamped (no peak), ``b`` following the
reference failed before the intended end, ``10%`` a settling time for the 10 % band; an aborted
run's cell says when (``aborted at 4.6 s``), a run that failed at setup says so, with its reason
in the list of runs. The paper's numbers are :data:`PAPER` (``paper_results.yaml``, from the
paper's Tables 2-6).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path
from typing import Any

import yaml

from ..metrics import RunAnalysis
from ..report.command import fmt
from ..report.figures import MATERIAL_ORDER
from .config import CampaignConfig
from .runner import Outcome

__all__ = ["paper", "report_markdown", "campaign_json", "PAPER_FILE"]

PAPER_FILE = Path(__file__).with_name("paper_results.yaml")
#: the paper's sample-set number of each material
PAPER_NUMBER = {"cpc1": 1, "ipmc2": 2, "ipmc3": 3}
CTRL_NAMES = {"pi": "PI", "hinf": "H∞"}
FB_NAMES = {"laser": "laser", "ieap": "IEAP"}


@lru_cache(maxsize=1)
def paper() -> dict[str, Any]:
    """The paper's Tables 2-6 (``paper_results.yaml``)."""
    return yaml.safe_load(PAPER_FILE.read_text(encoding="utf-8"))


def _materials(items: Sequence[tuple[Outcome, RunAnalysis | None]]) -> list[str]:
    names = {o.run.material for o, _ in items}
    return [m for m in MATERIAL_ORDER if m in names] + sorted(names - set(MATERIAL_ORDER))


def _mat_head(m: str) -> str:
    return f"#{PAPER_NUMBER[m]} {m}" if m in PAPER_NUMBER else m


def _variant(o: Outcome) -> tuple:
    axes = o.run.axes
    ff = o.run.cfg.feedforward
    if ff.learning and not any(k in ("feedforward", "feedforward.learning") for k, _ in axes):
        # the reference entry's own feedforward section: its tables say so, as an axis's would
        axes = (*axes, ("feedforward.learning", True))
    return (o.run.reference_name, axes)


def _variant_text(v: tuple) -> str:
    name, axes = v
    return f"`{name}`" + "".join(f", {k} = {val}" for k, val in axes)


def _ours(o: Outcome, a: RunAnalysis | None, key: str, spec: str) -> str:
    if o.status == "setup-failed":
        return "setup failed"
    if o.status == "not-run":
        return "not run"
    if a is None:
        return "no file"
    text = fmt(a.metrics.get(key), spec)
    mark = a.marks.get(key)
    return text + (f" {mark}" if mark else "")


def _abort(a: RunAnalysis | None) -> str:
    if a is None or a.end_reason == "completed":
        return ""
    at = a.metrics.get("aborted_at_s")
    return f", aborted at {at:.3g} s" if at is not None else ", unfinished"


def _pv(value: Any, spec: str) -> str:
    if value is None:
        return "–"
    return fmt(float(value), spec)


def _cell(ours: str, theirs: str) -> str:
    return f"{ours} ({theirs})"


def _index(items):
    """(kind, variant) -> {(controller, feedback, material): (outcome, analysis)}."""
    out: dict[tuple, dict] = {}
    for o, a in items:
        kind = a.kind if a is not None else _planned_kind(o)
        out.setdefault((kind, _variant(o)), {})[(o.run.controller, o.run.feedback, o.run.material)] = (o, a)
    return out


def _planned_kind(o: Outcome) -> str:
    from ..metrics import run_kind

    return run_kind({"kind": o.run.cfg.reference.kind}, o.run.cfg.duration_s)


def _fb(cells: dict, c: str, f: str) -> str:
    """The feedback column: IEAP says which position estimator its runs used (observer, inverse)."""
    name = FB_NAMES.get(f, f)
    if f != "ieap":
        return name
    kinds = sorted({str(o.run.cfg.estimator.kind) for (cc, ff, _), (o, _a) in cells.items() if (cc, ff) == (c, f)})
    return f"{name} ({'/'.join(kinds)})" if kinds else name


def _rows(cells: dict) -> list[tuple[str, str]]:
    keys = {(c, f) for c, f, _ in cells}
    order = {"pi": 0, "hinf": 1}
    return sorted(keys, key=lambda k: (order.get(k[0], 9), k[0], k[1] != "laser", k[1]))


def _table2(cells: dict, mats: list[str], variant: tuple) -> list[str]:
    P = paper()["table2_step_experimental"]
    marks = P.get("marks", {})
    cols = [("td_s", "t_d (s)", ".3f"), ("tr_s", "t_r (s)", ".3f"), ("tp_s", "t_p (s)", ".3f"),
            ("po_pct", "PO (%)", ".3g"), ("ts_s", "t_s (s)", ".3f")]
    out = [f"### Table 2 — step responses ({_variant_text(variant)})", "",
           "| controller | feedback | material | " + " | ".join(c[1] for c in cols) + " | end |",
           "|---|---|---|" + "---|" * len(cols) + "---|"]
    short = {"td_s": "td", "tr_s": "tr", "tp_s": "tp", "po_pct": "po", "ts_s": "ts"}
    for c, f in _rows(cells):
        for m in mats:
            if (c, f, m) not in cells:
                continue
            o, a = cells[(c, f, m)]
            num = PAPER_NUMBER.get(m)
            pvals = (P.get(c, {}).get(f, {}) or {}).get(num) if num else None
            row = []
            for i, (key, _, spec) in enumerate(cols):
                theirs = "n/a" if pvals is None else _pv(pvals[i], spec)
                mk = marks.get(f"{c}/{f}/{num}/{short[key]}") or marks.get(f"{c}/{f}/{num}")
                if pvals is not None and mk and (pvals[i] is None or f"{c}/{f}/{num}/{short[key]}" in marks):
                    theirs += f" {mk}"
                row.append(_cell(_ours(o, a, key, spec), theirs))
            end = a.end_text if a is not None else o.status
            out.append(f"| {CTRL_NAMES.get(c, c)} | {_fb(cells, c, f)} | {_mat_head(m)} | " + " | ".join(row) + f" | {end} |")
    return out + [""]


def _table4(cells: dict, mats: list[str], variant: tuple, freq: float) -> list[str]:
    P = paper()["table4_sine"]
    pf = next((v for k, v in P.items() if k != "columns" and math.isclose(float(k), freq)), None)
    metrics = [("amplitude_pct", "amplitude (% of ref)", ".3g", 0), ("phase_deg", "phase wrt ref (deg)", ".3g", 1),
               ("rms_error_pct", "RMS error (%)", ".3g", 2)]
    out = [f"### Table 4 — sine tracking, {freq:g} Hz ({_variant_text(variant)})", "",
           "| controller | feedback | figure | " + " | ".join(_mat_head(m) for m in mats) + " |",
           "|---|---|---|" + "---|" * len(mats)]
    for c, f in _rows(cells):
        for key, label, spec, i in metrics:
            row = []
            for m in mats:
                if (c, f, m) not in cells:
                    row.append("")
                    continue
                o, a = cells[(c, f, m)]
                num = PAPER_NUMBER.get(m)
                pv = (((pf or {}).get(c, {}) or {}).get(f, {}) or {}).get(num) if num else None
                theirs = "n/a" if pv is None else _pv(pv[i], spec)
                row.append(_cell(_ours(o, a, key, spec), theirs) + (_abort(a) if i == 2 else ""))
            out.append(f"| {CTRL_NAMES.get(c, c)} | {_fb(cells, c, f)} | {label} | " + " | ".join(row) + " |")
    return out + [""]


def _band_key(a: RunAnalysis | None, o: Outcome) -> str:
    band = (a.reference.get("band_hz") if a is not None else None) or list(o.run.cfg.reference.band_hz)
    return f"{band[0]:g}-{band[1]:g}"


def _table5(groups: list[tuple[tuple, dict]], mats: list[str]) -> list[str]:
    P = paper()["table5_random"]
    bands = P.get("bands_hz", [])
    aborted = P.get("aborted_at_s", {})
    out = ["### Table 5 — random references: RMS error (mm)", "",
           "| band (Hz) | reference | controller | feedback | " + " | ".join(_mat_head(m) for m in mats) + " |",
           "|---|---|---|---|" + "---|" * len(mats)]
    for variant, cells in groups:
        for c, f in _rows(cells):
            row = []
            band = ""
            for m in mats:
                if (c, f, m) not in cells:
                    row.append("")
                    continue
                o, a = cells[(c, f, m)]
                band = _band_key(a, o)
                num = PAPER_NUMBER.get(m)
                pv = ((P.get(c, {}) or {}).get(f, {}) or {}).get(num) if num else None
                theirs = "n/a"
                if pv is not None and band in bands:
                    theirs = _pv(pv[bands.index(band)], ".3g")
                    at = aborted.get(f"{c}/{f}/{num}/{band}")
                    if at is not None:
                        theirs += f", aborted at {at:g} s"
                row.append(_cell(_ours(o, a, "rms_error_mm", ".3g") + _abort(a), theirs))
            out.append(f"| {band} | {_variant_text(variant)} | {CTRL_NAMES.get(c, c)} | {_fb(cells, c, f)} | "
                       + " | ".join(row) + " |")
    return out + [""]


def _table6(groups: list[tuple[tuple, dict]], mats: list[str]) -> list[str]:
    P = paper()["table6_long_sine"]["duration_s"]
    out = ["### Table 6 — long sine runs: duration reached (s) and cycles", "",
           "| reference | controller | feedback | planned | " + " | ".join(_mat_head(m) for m in mats) + " |",
           "|---|---|---|---|" + "---|" * len(mats)]
    for variant, cells in groups:
        for c, f in _rows(cells):
            row = []
            planned = ""
            for m in mats:
                if (c, f, m) not in cells:
                    row.append("")
                    continue
                o, a = cells[(c, f, m)]
                planned = f"{o.run.duration_s:g} s"
                num = PAPER_NUMBER.get(m)
                pv = (P.get(f) or {}).get(num) if (num and c == "hinf") else None
                cyc = "" if a is None else f", {fmt(a.metrics.get('cycles'), 'd')} cycles"
                end = "" if a is None or a.end_reason == "completed" else f", {a.end_reason}"
                row.append(_cell(_ours(o, a, "duration_s", ".5g"), _pv(pv, ".5g") if pv is not None else "n/a") + cyc + end)
            out.append(f"| {_variant_text(variant)} | {CTRL_NAMES.get(c, c)} | {_fb(cells, c, f)} | {planned} | "
                       + " | ".join(row) + " |")
    note = ("The paper planned 2 h (laser) and 30 min (IEAP); #2/laser was halted by an external "
            "disturbance, #1/IEAP at 300 s to protect the actuators.")
    return [*out, "", note, ""]


def _slot_lines(items: Sequence[tuple[Outcome, RunAnalysis | None]]) -> list[str]:
    """Which design each controller column shows, where it is not the kind of its name (the paper's
    H-infinity slot runs the robust fixed-structure controller of the hinf_* configs)."""
    from ..design.controllers import get_kind

    ran: dict[str, set[str]] = {}
    for o, _ in items:
        ran.setdefault(o.run.controller, set()).add(o.run.cfg.controller.type)
    out = []
    for slot, types in sorted(ran.items()):
        if types != {slot}:
            shown = "; ".join(f"`{t}` ({get_kind(t).title})" for t in sorted(types))
            out.append(f"- the {CTRL_NAMES.get(slot, slot)} column shows {shown}, not the paper's design of that name "
                       "(the paper's numbers beside it are its own design's)")
    return out


def plant_profiles(items: Sequence[tuple[Outcome, RunAnalysis | None]]) -> list[str]:
    """The simulated plants the runs had; with more than one (a profile's mismatch is per material), each
    says which sample sets ran on it."""
    by_plant: dict[str, set[str]] = {}
    for o, a in items:
        if a is not None:
            by_plant.setdefault(a.plant_profile, set()).add(Path(o.run.material).stem)
    return [p if len(by_plant) == 1 else f"{p} for {', '.join(sorted(ms))}" for p, ms in sorted(by_plant.items())]


def report_markdown(camp: CampaignConfig, items: Sequence[tuple[Outcome, RunAnalysis | None]], *, sim: bool,
                    profile: str | None, figures: Sequence[Path], out: Path, started: str, wall_s: float) -> str:
    """The text of ``report.md``."""
    mats = _materials(items)
    profiles = plant_profiles(items)
    n_done = sum(o.status == "done" for o, _ in items)
    n_completed = sum(a is not None and a.end_reason == "completed" for _, a in items)
    plant = ("simulated plant, profile " + "; ".join(profiles or [profile or "default"])) if sim else "the rig"
    L = [f"# Campaign `{camp.name}`", "",
         f"- campaign file: `{camp.source}`; base config `{camp.base}`",
         f"- runs on: **{plant}**" + ("" if sim else f"; {camp.pause_s:g} s pause between runs"),
         (f"- started {started}; {len(items)} runs: {n_done} ran ({n_completed} completed, "
          f"{n_done - n_completed} ended early), {sum(o.status == 'setup-failed' for o, _ in items)} failed at setup, "
          f"{sum(o.status == 'error' for o, _ in items)} errors, {sum(o.status == 'not-run' for o, _ in items)} "
          f"not run; {wall_s:.0f} s wall"),
         ("- cells: **ours (paper)**; the paper's numbers are its Tables 2, 4, 5, 6 (experimental, on the rig). "
          "Position is the laser's in every run. Marks: a = overdamped (no peak), b = following failed before "
          "the intended end, 10% = settling time for the 10 % band (5 % never reached)."), *_slot_lines(items), ""]
    idx = _index(items)
    keys = sorted(idx, key=lambda k: (k[0], str(k[1])))
    for kind, variant in keys:
        if kind == "step":
            L += _table2(idx[(kind, variant)], mats, variant)
    sines = []
    for kind, variant in keys:
        if kind == "sine":
            cells = idx[(kind, variant)]
            o, a = next(iter(cells.values()))
            f = float(o.run.cfg.reference.frequency_hz or 0.0)
            sines.append((f, variant, cells))
    for f, variant, cells in sorted(sines, key=lambda x: (x[0], str(x[1]))):
        L += _table4(cells, mats, variant, f)
    rand = [(v, idx[(k, v)]) for k, v in keys if k == "random"]
    if rand:
        L += _table5(rand, mats)
    longs = [(v, idx[(k, v)]) for k, v in keys if k == "long"]
    if longs:
        L += _table6(longs, mats)
    if figures:
        L += ["## Figures", ""] + [f"- [{p.name}]({p.relative_to(out).as_posix()})" for p in figures] + [""]
    L += ["## Runs", "", "| run | plant | result | file |", "|---|---|---|---|"]
    for o, a in items:
        if o.status == "done" and a is not None:
            res = a.end_text
        else:
            res = f"{o.status}: {o.reason}".replace("|", "/")
        plant_txt = a.plant_profile if a is not None else ""
        where = o.path.relative_to(out).as_posix() if o.path and o.path.is_relative_to(out) else (str(o.path) if o.path else "")
        L.append(f"| {o.run.label} | {plant_txt} | {res}{' (resumed)' if o.resumed else ''} | {where} |")
    return "\n".join(L) + "\n"


def campaign_json(camp: CampaignConfig, items: Sequence[tuple[Outcome, RunAnalysis | None]], *, sim: bool,
                  out: Path, started: str, wall_s: float) -> dict[str, Any]:
    """Every run with every metric (NaN as null)."""
    runs = []
    for o, a in items:
        runs.append({
            "label": o.run.label, "material": o.run.material, "controller": o.run.controller,
            "feedback": o.run.feedback, "reference": o.run.reference_name,
            "axes": {k: v for k, v in o.run.axes}, "planned_s": o.run.duration_s,
            "status": o.status, "reason": o.reason, "resumed": o.resumed,
            "file": str(o.path) if o.path else None, "wall_s": round(o.wall_s, 3), "setup_notes": o.notes,
            "started_unix": o.started_unix, "ended_unix": o.ended_unix,
            "kind": a.kind if a is not None else None,
            "end_reason": a.end_reason if a is not None else None,
            "plant_profile": a.plant_profile if a is not None else None,
            "metrics": a.json_metrics() if a is not None else {},
            "marks": a.marks if a is not None else {},
        })
    return {"campaign": camp.name, "file": camp.source, "sim": sim, "started_utc": started,
            "wall_s": round(wall_s, 1), "out": str(out), "runs": runs}
