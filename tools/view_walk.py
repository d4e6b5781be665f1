"""Issue 22's done-when, step by step as a person does it, each step printed (docs/view.md): the run
prints its URL, requests without the token are refused, the page shows the run live, Stop on the page
ends it stopped:remote at 0 V (exit 5), and ``ieap-rt watch`` shows the finished run.

    python3 tools/view_walk.py [--late-max N]

``--late-max N``: the late watchdog at N in a copy of configs/hinf_ipmc2.yaml (a loaded shared
machine's stalls may end the run before Stop is pressed). Needs Debian's Chromium and Playwright.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
URL_RE = re.compile(r"(http://\S+/\?token=[A-Za-z0-9_-]+)")


def get(url: str) -> tuple[int, bytes]:
    try:
        with urllib.request.urlopen(url, timeout=10) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.read()


def start(args: list[str]) -> tuple[subprocess.Popen, str, str]:
    """Start ``ieap-rt ARGS``, echo what it prints up to its URL; returns the process, the URL, the text."""
    p = subprocess.Popen([sys.executable, "-m", "ieap_rt.cli"] + args, cwd=ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True)
    assert p.stdout is not None
    out = ""
    while True:
        line = p.stdout.readline()
        if not line:
            raise SystemExit(f"ieap-rt {' '.join(args)}: no URL printed")
        out += line
        print("   |", line.rstrip())
        m = URL_RE.search(line)
        if m:
            return p, m.group(1), out


def wait(page, cond, timeout_s: float) -> None:
    t_end = time.monotonic() + timeout_s
    while not cond() and time.monotonic() < t_end:
        page.wait_for_timeout(100)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--late-max", type=int, default=None)
    args = ap.parse_args()
    import h5py
    from playwright.sync_api import sync_playwright

    tmp = Path(tempfile.mkdtemp(prefix="ieap-walk-"))
    cfg = "configs/hinf_ipmc2.yaml"
    if args.late_max is not None:
        cfg = str(tmp / "hinf_ipmc2.yaml")  # the same name: the same controller from the artifact cache
        Path(cfg).write_text((ROOT / "configs/hinf_ipmc2.yaml").read_text()
                             + f"\nwatchdog: {{late_max: {args.late_max}}}\n")
    cmd = ["run", cfg, "--sim", "--realtime", "--duration", "60", "--view", "--out", str(tmp / "runs")]
    print(f"$ ieap-rt {' '.join(cmd)}   (load average {open('/proc/loadavg').read().split()[0]})")
    proc, url, out = start(cmd)
    base = url.split("?")[0]
    print(f"1. URL printed: {url[:60]}...")
    print(f"2. without the token: GET {base} -> {get(base)[0]}; api/data -> {get(base + 'api/data')[0]}; "
          f"a wrong token -> {get(base + '?token=x')[0]}")
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=shutil.which("chromium"), args=["--no-sandbox", "--disable-gpu"])
        page = b.new_page(viewport={"width": 1280, "height": 900})
        page.goto(url)
        wait(page, lambda: page.evaluate("window.ieapView.windowPoints > 100 || "
                                         "!!(window.ieapView.lastState && window.ieapView.lastState.end_reason)"), 60)
        t0, n0 = page.evaluate("[window.ieapView.lastT, window.ieapView.updates]")
        page.wait_for_timeout(3000)
        t1, n1 = page.evaluate("[window.ieapView.lastT, window.ieapView.updates]")
        print(f"3. the page: '{page.inner_text('#status')}', its t {t0:.2f} -> {t1:.2f} s in 3 s ({n1 - n0} updates); "
              f"time '{page.inner_text('#elapsed')}', late samples '{page.inner_text('#late')}'")
        page.wait_for_timeout(5000)
        if not page.is_visible("#stop"):
            proc.wait()
            print(f"   the run ended before Stop could be pressed: '{page.inner_text('#status')}'; "
                  f"ieap-rt run exited {proc.returncode}")
            b.close()
            sys.exit(1)
        page.click("#stop")
        print(f"4. Stop pressed at the page's t = {page.evaluate('window.ieapView.lastT'):.2f} s: "
              f"'{page.inner_text('#message')}'")
        wait(page, lambda: page.inner_text("#status").startswith("ended"), 60)
        print(f"   the page: '{page.inner_text('#status')}', end reason '{page.inner_text('#end-reason')}', "
              f"peak |u| / now '{page.inner_text('#peak-u')}'")
        assert proc.stdout is not None
        rest = proc.stdout.read()
        proc.wait()
        for line in rest.splitlines():
            print("   |", line)
        print(f"5. ieap-rt run exited {proc.returncode}")
        m = re.search(r"run file (\S+\.h5)", out + rest)
        if m is None:
            raise SystemExit("no run file printed")
        run_file = m.group(1)
        with h5py.File(run_file, "r") as h:
            s = h["samples"]
            flags, u = s["flags"][:], s["u_v"][:]
            print(f"6. the run file: end_reason {h.attrs['end_reason']!r}, trip_t_s {h.attrs.get('trip_t_s')}, "
                  f"{len(u)} samples, the last row's u_v {float(u[-1])!r}, rows flagged stopping "
                  f"{int(((flags & 32) != 0).sum())}, late samples {int(((flags & 2) != 0).sum())}")
        w, wurl, _ = start(["watch", run_file, "--view-port", "0"])
        wbase = wurl.split("?")[0]
        page.goto(wurl)
        wait(page, lambda: page.inner_text("#status").startswith("ended")
             and page.evaluate("window.ieapView.overviewPoints") >= 100, 120)
        print(f"7. ieap-rt watch of the finished run: '{page.inner_text('#status')}', '{page.inner_text('#facts')}', "
              f"{page.evaluate('window.ieapView.overviewPoints')} points in the whole run's plots, "
              f"Stop shown: {page.is_visible('#stop')}")
        st, body = get(wurl.replace("/?", "/api/data?"))
        print(f"   its api/data with the token -> {st} (end_reason {json.loads(body)['state']['end_reason']!r}); "
              f"without -> {get(wbase + 'api/data')[0]}; its page without -> {get(wbase)[0]}")
        w.send_signal(2)
        w.wait(timeout=30)
        print(f"   Ctrl-C ends the watch: exit {w.returncode}")
        b.close()
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
