"""Does the loop notice the live page? The done-when command of issue 22, paced, with and without the page
open in a headless Chromium, alternated, and what each run's file says of the loop: its compute time
per sample (p50, p99, p99.9, max) and its late samples; with the CPU each process used.

    python3 tools/view_timing.py [--config configs/hinf_ipmc2.yaml] [--duration 60] [--repeat 3]
                                 [--late-max N] [--out DIR]

Not under ``nice``: the run and the browser inherit it, and a user's browser is not niced (the
run's page server niceness and the loop's SCHED_FIFO are the run's own).

Each run is ``ieap-rt run CONFIG --sim --realtime --duration D [--view]`` exactly (the config as it
is: its realtime section, or the defaults), so a run may end early on ``watchdog:late`` (the table
says so; ``--late-max N`` sets the late watchdog in a copy of the config instead, so that every run
lasts its whole duration). The figures are read from the run file with h5py, not from the program's
summary: ``compute_ns`` of every sample but the first (which includes the loop's start), the samples
whose ``flags`` have the late bit (2), the longest run of late samples in a row (what the late
watchdog counts) and ``lateness_ns``. The CPU of each process is its utime + stime from
``/proc/PID/stat`` (from when the loop is first seen to the last value seen, sampled every 0.5 s)
divided by the loop's wall time; the
run's processes are told apart by their parent, session and nice value. Prints a markdown table.
"""

from __future__ import annotations

import argparse
import os
import re
import select
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
URL_RE = re.compile(r"(http://\S+/\?token=[A-Za-z0-9_-]+)")
TICK = os.sysconf("SC_CLK_TCK")


def _stat(pid: int) -> tuple[int, int, int, int, float] | None:
    """(ppid, session, nice, start tick, CPU seconds) of a process, or None if it is gone."""
    try:
        raw = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    f = raw[raw.rindex(")") + 2:].split()  # fields from 3 (state) on
    return int(f[1]), int(f[3]), int(f[16]), int(f[19]), (int(f[11]) + int(f[12])) / TICK


def _all() -> dict[int, tuple[int, int, int, int, float]]:
    out = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            s = _stat(int(d))
            if s is not None:
                out[int(d)] = s
    return out


def _descendants(procs: dict[int, tuple], root: int) -> set[int]:
    kids: dict[int, list[int]] = {}
    for pid, s in procs.items():
        kids.setdefault(s[0], []).append(pid)
    seen, todo = set(), [root]
    while todo:
        p = todo.pop()
        for c in kids.get(p, []):
            if c not in seen:
                seen.add(c)
                todo.append(c)
    return seen


def _browser_role(pid: int) -> str:
    """Chromium's processes by their --type (renderer: the page's scripts and drawing; gpu-process: its
    compositing, in software here); the driver (Playwright's node) is not the browser."""
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").split()
    except OSError:
        return "other"
    if not cmd or b"chrom" not in cmd[0]:
        return "driver"
    for a in cmd:
        if a.startswith(b"--type="):
            return "browser " + a[7:].decode()
    return "browser main"


class CpuMeter:
    """The CPU seconds of the run's processes (by role) and of the browser's (all of Chromium's)."""

    def __init__(self, run_pid: int, me: int) -> None:
        self.run_pid, self.me = run_pid, me
        self.cpu: dict[int, float] = {}
        self.base: dict[int, float] = {}
        self.role: dict[int, str] = {}
        self.started = False

    def sample(self) -> None:
        procs = _all()
        run = _descendants(procs, self.run_pid) | {self.run_pid}
        mine = _descendants(procs, self.me) - run - {self.run_pid}
        kids = sorted((p for p in run if procs.get(p, (0,))[0] == self.run_pid), key=lambda p: procs[p][3])
        for p in run | mine:
            if p not in procs:
                continue
            ppid, sid, nice, _start, cpu = procs[p]
            self.cpu[p] = max(self.cpu.get(p, 0.0), cpu)
            if not self.started:
                self.base[p] = cpu
            if p in self.role:
                continue
            if p in mine:
                self.role[p] = _browser_role(p)
            elif p == self.run_pid:
                self.role[p] = "supervisor"
            elif nice == 10 and ppid == self.run_pid:
                self.role[p] = "view server"
            elif sid == p:
                self.role[p] = "guardian"
            elif kids and p == kids[0]:
                self.role[p] = "writer"
        # the loop: the supervisor's last child that is none of the above (forked last)
        for p in reversed(kids):
            if p not in self.role and p != kids[0]:
                self.role[p] = "loop"
                self.started = True  # from now on: the CPU used while the loop runs
                break

    def by_role(self) -> dict[str, float]:
        out: dict[str, float] = {}
        for p, c in self.cpu.items():
            r = self.role.get(p, "other")
            out[r] = out.get(r, 0.0) + c - self.base.get(p, 0.0)
        out["browser"] = sum(c for r, c in out.items() if r.startswith("browser"))
        return out


def _config(src: Path, late_max: int | None, tmp: Path) -> Path:
    if late_max is None:
        return src
    text = src.read_text()
    if "watchdog:" in text:
        raise SystemExit(f"{src}: has its own watchdog section: give one without")
    dest = tmp / src.name  # the same name: the same controller from the artifact cache
    dest.write_text(text + f"\nwatchdog: {{late_max: {late_max}}}\n")
    return dest


def _run(cfg: Path, duration_s: float, out: Path, view: bool, browser) -> dict:
    cmd = [sys.executable, "-m", "ieap_rt.cli", "run", str(cfg), "--sim", "--realtime", "--duration", str(duration_s),
           "--out", str(out)] + (["--view", "--view-port", "0"] if view else [])
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert proc.stdout is not None
    meter = CpuMeter(proc.pid, os.getpid())
    page = None
    printed = ""
    next_sample = 0.0
    t_loop = None
    while True:
        ready, _, _ = select.select([proc.stdout], [], [], 0.05)
        if ready:
            line = proc.stdout.readline()
            if not line:
                break
            printed += line
            m = URL_RE.search(line)
            if m and view:
                page = browser.new_page(viewport={"width": 1280, "height": 900})
                page.goto(m.group(1))
        elif proc.poll() is not None:
            break
        if page is not None:
            page.wait_for_timeout(10)  # lets the browser's event loop run: it polls and draws as a user's would
        now = time.monotonic()
        if now >= next_sample:
            meter.sample()
            next_sample = now + 0.5
            if t_loop is None and "loop" in meter.role.values():
                t_loop = now
    proc.wait()
    wall = time.monotonic() - (t_loop or t0)
    updates = None
    if page is not None:
        updates = page.evaluate("window.ieapView.updates")
        page.close()
    m = re.search(r"run file (\S+\.h5)", printed)
    if not m:
        raise SystemExit(f"no run file:\n{printed}")
    f = figures(Path(m.group(1)))
    f.update(view=view, updates=updates, wall=wall, exit=proc.returncode,
             cpu={r: c / wall for r, c in meter.by_role().items()})
    return f


def figures(path: Path) -> dict:
    """The loop's figures from the run file itself (h5py; see the module doc)."""
    import h5py

    with h5py.File(path, "r") as h:
        s = h["samples"]
        c = s["compute_ns"][1:] / 1e3
        flags = s["flags"][:]
        lat = s["lateness_ns"][:] / 1e3
        reason = str(h.attrs.get("end_reason", "(unfinished)"))
    late = (flags & 2) != 0
    edges = np.diff(np.concatenate(([0], late.astype(np.int8), [0])))
    runs = np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)
    return {"reason": reason, "n": len(flags), "p50": np.percentile(c, 50), "p99": np.percentile(c, 99),
            "p999": np.percentile(c, 99.9), "max": c.max(), "late": int(late.sum()), "late_pct": 100 * late.mean(),
            "longest": int(runs.max()) if runs.size else 0, "lat999": np.percentile(lat, 99.9)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/hinf_ipmc2.yaml")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--late-max", type=int, default=None)
    ap.add_argument("--out", default=None, help="keep the run files here (default: a temporary directory)")
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    exe = shutil.which("chromium")
    if exe is None:
        raise SystemExit("no chromium (apt-get install chromium)")
    rows = []
    with tempfile.TemporaryDirectory() as tmp, sync_playwright() as p:
        out = Path(args.out) if args.out else Path(tmp) / "runs"
        browser = p.chromium.launch(executable_path=exe, args=["--no-sandbox", "--disable-gpu"])
        cfg = _config(ROOT / args.config, args.late_max, Path(tmp))
        for k in range(args.repeat):
            for view in (False, True):
                load = open("/proc/loadavg").read().split()[0]
                f = _run(cfg, args.duration, out, view, browser)
                f["k"], f["load"] = k, load
                rows.append(f)
                cpu = ", ".join(f"{r} {100 * c:.0f}%" for r, c in sorted(f["cpu"].items()))
                print(f"run {k + 1} {'page open' if view else 'no page  '}: {f['reason']} (exit {f['exit']}), compute "
                      f"p99.9 {f['p999']:.1f} us, late {f['late']}, longest {f['longest']}; load {load}; cpu: {cpu}",
                      file=sys.stderr, flush=True)
        browser.close()
    print(f"\n`ieap-rt run {args.config} --sim --realtime --duration {args.duration:g} [--view]`"
          + (f" (watchdog.late_max {args.late_max})" if args.late_max else "") + "\n")
    print("| run | page | load (1 min) | end reason | samples | compute p50 / p99 / p99.9 / max [us] | late samples | "
          "longest late run | CPU: loop / view server / browser |")
    print("|---|---|---|---|---|---|---|---|---|")
    for f in rows:
        page = f"open ({f['updates']} updates)" if f["view"] else "none"
        c = f["cpu"]
        print(f"| {f['k'] + 1} | {page} | {f['load']} | {f['reason']} | {f['n']} | {f['p50']:.1f} / {f['p99']:.1f} / "
              f"{f['p999']:.1f} / {f['max']:.0f} | {f['late']} ({f['late_pct']:.2f} %) | {f['longest']} | "
              f"{100 * c.get('loop', 0):.0f} % / {100 * c.get('view server', 0):.1f} % / {100 * c.get('browser', 0):.0f} % |")


if __name__ == "__main__":
    main()
