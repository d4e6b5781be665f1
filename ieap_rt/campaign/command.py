"""``ieap-rt campaign CAMPAIGN.yaml [--sim] [--jobs N] [--out DIR] [--resume] [--force] [--profile P] [--only GLOB]``.

Loads the campaign and every run config (a mistake: one line, exit 2, nothing runs), runs them
(:mod:`.runner`), analyzes every run file (:func:`ieap_rt.metrics.analyze`) and writes
into ``OUT`` (default ``runs/campaigns/NAME``)::

    OUT/report.md          the paper's Tables 2, 4, 5, 6 with the paper's number beside each of ours
    OUT/campaign.json      every run, its outcome and every metric
    OUT/figures/*.png      Figs. 10, 12-17
    OUT/runs/LABEL/*.h5    one run file per run

An ``OUT`` that holds an earlier campaign's files is refused unless ``--resume`` (finish it: runs
with a finished file made from the same config are not run again) or ``--force`` (its report,
figures and run files are deleted first); the two exclude each other. ``OUT`` belongs to one
campaign (its name, in ``OUT/.ieap-rt-campaign.json``): another campaign's directory is refused
even with ``--resume`` or ``--force``. One campaign at a time writes into ``OUT``: an exclusive lock
(``OUT/.ieap-rt-campaign.lock``, ``flock``) held for the whole command; a second one is refused in
one line naming the holder.

A campaign on the rig first asks each backend its runs use whether the hardware is there (as
``run`` does: exit 2, one line, nothing runs); ``--jobs`` and ``--profile`` are for ``--sim`` only.
Exit 0 when the report is written, whatever the runs' outcomes (they are in it); 128 + the signal's
number (130 SIGINT, 143 SIGTERM, 129 SIGHUP) when a signal stopped the campaign (the runs in
progress were stopped safely and recorded; the report covers what ran); 130 when it ended with runs
not run for another reason; 2 for a user error (one line, nothing ran or, for an unwritable report,
the run files are kept).
"""

from __future__ import annotations

import contextlib
import fcntl
import fnmatch
import json
import os
import shutil
import socket
import stat
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from datetime import datetime, timezone
from pathlib import Path

from ..errors import ConfigError, IeapError, OutputError, UsageError
from ..outputs import check_target, output_dir, write_file
from .config import CampaignConfig, load_campaign
from .runner import Outcome, Progress, Stopper, execute

__all__ = ["campaign_command", "OUTPUTS", "MARKER", "LOCK"]

#: what a campaign writes into OUT (and --force deletes)
OUTPUTS = ("report.md", "campaign.json", "figures", "runs")
#: which campaign OUT belongs to: {"campaign": name, "file": the campaign file}
MARKER = ".ieap-rt-campaign.json"
#: the lock file one campaign at a time holds (flock) while it writes into OUT
LOCK = ".ieap-rt-campaign.lock"


@contextlib.contextmanager
def _locked(out: Path, camp: CampaignConfig, check: Callable[[], None]) -> Iterator[None]:
    """Hold OUT's exclusive lock (``flock``, released by the kernel when the process ends, however);
    ``check`` runs once it is held, before the holder is written into the lock file (a refused
    campaign leaves every file as it was)."""
    p = out / LOCK
    try:
        fd = os.open(p, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
    except OSError as exc:
        raise OutputError(f"--out {out}: cannot create the lock file {LOCK}: {exc.strerror or exc}") from None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise OutputError(f"--out {out}: {LOCK} is not a regular file: remove it")
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 512, 0).decode("utf-8", "replace").strip() or "a process that has not said who"
            raise OutputError(f"--out {out}: in use by another campaign ({holder}); wait for it to end "
                              "or give another --out") from None
        check()
        os.ftruncate(fd, 0)
        os.pwrite(fd, (f"campaign {camp.name}, pid {os.getpid()} on {socket.gethostname()}, since "
                       f"{datetime.now(timezone.utc):%Y-%m-%dT%H:%M:%SZ}\n").encode(), 0)
        yield
    finally:
        os.close(fd)  # the runs' processes were forked with it open: they drop it when they exit


def _owner(out: Path) -> tuple[str | None, str]:
    """The name of the campaign OUT belongs to (None: no record of one) and where that is said."""
    for name, key in ((MARKER, "campaign"), ("campaign.json", "campaign")):
        p = out / name
        if not p.exists():
            continue
        try:
            data = json.loads(p.read_text(encoding="utf-8"))
            owner = data[key]
            if not isinstance(owner, str):
                raise TypeError(owner)
        except (OSError, ValueError, KeyError, TypeError):
            raise OutputError(f"--out {out}: {name} is unreadable: cannot tell which campaign the directory "
                              "belongs to; give another --out") from None
        return owner, name
    return None, ""


def _check_out(out: Path, camp: CampaignConfig, *, resume: bool, force: bool) -> None:
    """Refuse an OUT of another campaign, or one with earlier files without --resume/--force; with
    --force delete them (never what a link points to); record OUT's campaign."""
    owner, where = _owner(out)
    if owner is not None and owner != camp.name:
        raise OutputError(f"--out {out}: belongs to campaign {owner!r} ({where}), not {camp.name!r}: "
                          "give another --out (nothing there was changed)")
    earlier = [name for name in OUTPUTS if os.path.lexists(out / name)]
    if earlier and not (resume or force):
        raise OutputError(f"--out {out}: holds an earlier campaign's files ({', '.join(earlier)}); "
                          "--resume continues it, --force replaces it")
    for name in ("report.md", "campaign.json"):
        check_target(out / name, name)
    for name in ("figures", "runs"):
        p = out / name
        if os.path.lexists(p) and (p.is_symlink() or not p.is_dir()):
            if not force:
                raise OutputError(f"--out {out}: {name} is not a directory (a link or a file): remove it")
    if force:
        for name in earlier:
            p = out / name
            try:
                shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()
            except OSError as exc:
                raise OutputError(f"--out {out}: --force: cannot delete {name}: {exc.strerror or exc}") from None
    write_file(out / MARKER, json.dumps({"campaign": camp.name, "file": str(Path(camp.source).absolute())}) + "\n",
               "campaign marker")


def _analyze(o: Outcome, out: Path):
    """The analysis of the run's file (the one it wrote, or the newest in its directory)."""
    from ..report.command import analyze_file
    from .runner import run_dir

    path = o.path
    if path is None and o.status in ("done", "error"):
        files = sorted(run_dir(out, o.run.label).glob("*.h5"))
        path = files[-1] if files else None
    if path is None:
        return None
    o.path = path
    try:
        return analyze_file(path)
    except IeapError as exc:
        o.notes.append(f"report: {exc}")
        return None


def campaign_command(path: str, *, sim: bool, jobs: int | None, out: str | None, resume: bool, force: bool,
                     profile: str | None = None, only: Sequence[str] = (), view=None) -> int:
    """The ``campaign`` sub-command; returns 0 when the report is written.

    ``only``: shell patterns of run labels (``'*_step'``, ``'hinf_*_long*'``); the campaign is then
    those runs (its report too). ``view``: serve the campaign's live page (docs/view.md).
    """
    if resume and force:
        raise UsageError("--resume and --force exclude each other: --resume continues the campaign in --out, "
                         "--force deletes it first")
    if out is not None and (not out.strip() or "\0" in out):
        raise UsageError(f"--out: {out!r} is not a usable path; give the campaign's output directory")
    if profile is not None and not sim:
        raise UsageError(f"--profile {profile}: only with --sim (the rig has no simulated plant profile)")
    if jobs is not None and not sim:
        raise UsageError(f"--jobs {jobs}: only with --sim (on the rig the runs go one at a time)")
    from ..view.attach import check_view_options

    if view is not None:
        check_view_options(view)
    camp, runs = load_campaign(path)
    if only:
        runs = [r for r in runs if any(fnmatch.fnmatchcase(r.label, pat) for pat in only)]
        if not runs:
            raise ConfigError(f"--only {' '.join(only)}: no run of {camp.source} has a matching label")
    if jobs is not None and jobs < 1:
        raise ConfigError(f"--jobs: must be >= 1, got {jobs}")
    from ..design.feedforward import refuse_unreachable

    # as `check` and `run` refuse it: one line before any run (was: that run 'setup-failed', the rest ran, exit 0)
    refuse_unreachable([r.exp for r in runs], camp.source or path, [r.label for r in runs])
    if not sim:  # the rig's hardware is there, or one line now (not every run "setup-failed" and exit 0)
        _preflight(runs)
    if profile is not None:
        _check_profile("--profile", profile)
    elif sim and camp.plant_profile is not None:
        _check_profile(f"{camp.source}: plant_profile", camp.plant_profile)
    profile = profile if profile is not None else camp.plant_profile
    if not sim:
        profile = None  # the rig has no profile; the report says "the rig"
    out_dir = (Path(out) if out is not None else Path("runs") / "campaigns" / camp.name).absolute()
    output_dir(out_dir, "--out")
    stopper = Stopper().install()
    try:
        with _locked(out_dir, camp, lambda: _check_out(out_dir, camp, resume=resume, force=force)):
            code = _campaign(camp, runs, path, out_dir, sim=sim, jobs=jobs, profile=profile, resume=resume,
                             stopper=stopper, view=view)
    finally:
        stopper.restore()
    return code


def _campaign(camp: CampaignConfig, runs, path: str, out_dir: Path, *, sim: bool, jobs: int | None,
              profile: str | None, resume: bool, stopper: Stopper, view=None) -> int:
    """Run the campaign into a checked, locked ``out_dir``; returns the exit code."""
    from ..view.attach import start_view_of_runs
    from ..view.campaign import Planned
    from ..view.control import Control

    n_jobs = (jobs or os.cpu_count() or 1) if sim else 1
    started = datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    planned = sum(r.duration_s for r in runs)
    plant = f"plant profile {profile}" if profile else "the sim plugin's default plant profile"
    how = f"simulated ({plant}), {n_jobs} at a time" if sim else f"on the rig, one at a time, {camp.pause_s:g} s pause"
    print(f"ieap-rt campaign {camp.name}: {len(runs)} runs, {planned:.0f} s planned, {how}; output {out_dir}/",
          flush=True)
    t0 = time.monotonic()
    prog = Progress(len(runs), planned, n_jobs)
    control = Control.open("campaign", out_dir=out_dir, config=camp.name)
    from .runner import run_dir

    page = None if view is None else start_view_of_runs(
        view, "campaign", camp.name, [Planned(r.label, run_dir(out_dir, r.label)) for r in runs], control)
    try:
        outcomes = execute(runs, out_dir, sim=sim, jobs=n_jobs, pause_s=camp.pause_s, seed=camp.seed, profile=profile,
                           resume=resume, progress=prog, control=control, stopper=stopper)
    finally:
        if page is not None:
            page.close()
        if control is not None:
            control.close()
    items = [(o, _analyze(o, out_dir)) for o in outcomes]
    from ..report.figures import write_figures
    from .tables import campaign_json, report_markdown

    done = [a for _, a in items if a is not None]
    profiles = sorted({a.plant_profile for a in done})
    kept = f"; the run files are kept in {out_dir / 'runs'}/"
    try:
        figures = write_figures(done, out_dir / "figures", profile=", ".join(profiles) if sim else None)
        wall = time.monotonic() - t0
        write_file(out_dir / "report.md", report_markdown(camp, items, sim=sim, profile=profile, figures=figures,
                                                          out=out_dir, started=started, wall_s=wall), "report")
        write_file(out_dir / "campaign.json",
                   json.dumps(campaign_json(camp, items, sim=sim, out=out_dir, started=started, wall_s=wall), indent=1,
                              default=str) + "\n", "campaign.json")
    except OutputError as exc:
        raise OutputError(f"{exc}{kept}") from None
    bad = [o for o in outcomes if o.status != "done"]
    early = [a for a in done if a.end_reason != "completed"]
    print(f"campaign {camp.name}: {len(outcomes) - len(bad)} of {len(outcomes)} runs ran ({len(early)} ended early), "
          f"{len(bad)} did not; {wall:.0f} s wall; report {out_dir / 'report.md'}", flush=True)
    for o in bad:
        print(f"  {o.run.label}: {o.status}: {o.reason}", file=sys.stderr)
    again = (f"`ieap-rt campaign {path} --resume" + (" --sim" if sim else "") + f" --out {out_dir}` continues it")
    if stopper.signum is not None:
        print(f"ieap-rt: campaign stopped by {stopper.name}: the runs in progress were stopped at 0 V and recorded; "
              + again, file=sys.stderr)
        return 128 + int(stopper.signum)
    if any(o.status == "not-run" for o in outcomes):
        print("ieap-rt: campaign stopped; " + again, file=sys.stderr)
        return 130
    return 0


def _preflight(runs) -> None:
    """Setup: ask each backend the campaign's runs use whether its hardware is there, as ``run`` does
    before its first sample (a DriverError: one line, exit 2, nothing runs)."""
    from ..models import load_material
    from ..rt.setup import resolve_backend

    asked = set()
    for r in runs:
        key = (r.cfg.backend.driver, repr(r.cfg.lab), repr(r.cfg.backend.options))
        if key in asked:
            continue
        asked.add(key)
        cls, setup, opts = resolve_backend(r.cfg, load_material(r.cfg.material), False, None)
        cls.preflight(setup, opts)


def _check_profile(where: str, profile: str) -> None:
    """The sim plugin must know ``profile``: its options schema has a ``profile`` field that accepts it
    (checked before anything runs, so a typo is one line, not every run failing at setup)."""
    import dataclasses

    from ..config import parse
    from ..rt.backend import load_backend

    schema = load_backend("sim").options_schema
    names = {f.name for f in dataclasses.fields(schema)} if schema is not None else set()
    if schema is None or "profile" not in names:
        raise ConfigError(f"{where}: the installed sim plugin has no plant profiles (got {profile!r}); remove it")
    try:
        parse(schema, {"profile": profile}, source="sim")
    except ConfigError as exc:
        raise ConfigError(f"{where}: {str(exc).removeprefix('sim: ')}") from None
