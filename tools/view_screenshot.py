"""The screenshots of the live page in docs/: a paced simulated run with ``--view`` (as on the rig: the
page sees it at real speed), opened in a headless Chromium at a lab PC's and at a phone's size, then
stopped with the page's Stop button.

    python3 tools/view_screenshot.py [--config configs/hinf_ipmc2.yaml] [--at 8] [--out docs] [--late-max N]

``--late-max N``: the late watchdog at N in a copy of the config (a loaded shared machine's stalls
would otherwise end the run before the screenshot).

Writes OUT/view.png (1280 px wide), OUT/view-phone.png (390 px) and OUT/view-stopped.png (after Stop).
"""

from __future__ import annotations

import argparse
import re
import select
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _wait_js(page, expr: str, timeout_s: float) -> None:
    """Polled with evaluate: wait_for_function's eval is forbidden by the page's Content-Security-Policy."""
    t_end = time.monotonic() + timeout_s
    while not page.evaluate(expr):
        if time.monotonic() > t_end:
            raise SystemExit(f"{expr}: not true after {timeout_s:g} s")
        page.wait_for_timeout(100)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/hinf_ipmc2.yaml")
    ap.add_argument("--at", type=float, default=8.0, help="run time [s] of the screenshot")
    ap.add_argument("--out", default="docs")
    ap.add_argument("--late-max", type=int, default=None)
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    out = ROOT / args.out
    with tempfile.TemporaryDirectory() as tmp, sync_playwright() as p:
        cfg = args.config
        if args.late_max is not None:
            src = ROOT / args.config
            cfg = str(Path(tmp) / src.name)  # the same name: the same controller from the artifact cache
            Path(cfg).write_text(src.read_text() + f"\nwatchdog: {{late_max: {args.late_max}}}\n")
        cmd = [sys.executable, "-m", "ieap_rt.cli", "run", cfg, "--sim", "--realtime", "--duration", "60", "--seed", "1",
               "--out", tmp, "--view", "--view-port", "0"]
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        assert proc.stdout is not None
        url = None
        while url is None:
            ready, _, _ = select.select([proc.stdout], [], [], 1.0)
            line = proc.stdout.readline() if ready else ""
            m = re.search(r"(http://\S+/\?token=\S+)", line)
            url = m.group(1) if m else None
            if proc.poll() is not None:
                raise SystemExit("the run ended before it printed its URL")
        b = p.chromium.launch(executable_path=shutil.which("chromium"), args=["--no-sandbox", "--disable-gpu"])
        page = b.new_page(viewport={"width": 1280, "height": 900})
        page.goto(url)
        _wait_js(page, f"window.ieapView.lastT > {args.at}", 300)
        phone = b.new_page(viewport={"width": 390, "height": 844}, is_mobile=True, has_touch=True,
                           device_scale_factor=2)
        phone.goto(url)
        _wait_js(phone, "window.ieapView.overviewPoints > 10", 60)
        # the page draws only the plots in sight: bring the whole run's into sight before the full-page capture
        page.locator("#o-i").scroll_into_view_if_needed()
        _wait_js(page, "!window.ieapView.outOfSight.some((k) => k[0] === 'o')", 30)
        drawn = page.evaluate("window.ieapView.draws.overview")
        _wait_js(page, f"window.ieapView.draws.overview > {drawn} || window.ieapView.lastState.end_reason", 30)
        page.evaluate("window.scrollTo(0, 0)")
        page.screenshot(path=str(out / "view.png"), full_page=True)
        phone.screenshot(path=str(out / "view-phone.png"), full_page=False)
        page.click("#stop")
        _wait_js(page, "document.getElementById('status').textContent.startsWith('ended')", 60)
        page.screenshot(path=str(out / "view-stopped.png"), full_page=False)
        b.close()
        proc.wait(timeout=60)
        print(f"wrote {out / 'view.png'}, {out / 'view-phone.png'}, {out / 'view-stopped.png'}; run exit {proc.returncode}")


if __name__ == "__main__":
    main()
