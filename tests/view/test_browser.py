"""The live page as a person uses it: a real headless Chromium (Debian's package, driven by
Playwright) opens the page of a simulated run, sees the plots move, presses Stop; the run file
then ends ``stopped:remote`` at 0 V. The same browser meets the refusals, a phone's screen, and
``ieap-rt watch`` of the finished run.

Playwright drives the system's Chromium (``executable_path``); ``playwright install`` (a download)
is never needed. Skipped only where no Chromium is installed, and never on CI (.ci/run installs it).
"""

from __future__ import annotations

import os
import shutil
import signal
import time
from pathlib import Path
from urllib.parse import urlsplit

import pytest

from ieap_rt.runner.exitcodes import EXIT_STOPPED

from .conftest import finish, start
from .test_stop_e2e import check_stopped_at_zero, data, wait_running

pytestmark = pytest.mark.browser


def _chromium() -> str:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    problem = None
    if exe is None:
        problem = "no Chromium on this machine (apt-get install chromium; .ci/run does)"
    else:
        try:
            import playwright.sync_api  # noqa: F401
        except ImportError:
            problem = "playwright is not installed (pip install -e '.[test]')"
    if problem is not None:
        if os.environ.get("CI"):
            pytest.fail(f"the browser tests must run on CI: {problem}")
        pytest.skip(problem)
    assert exe is not None
    return exe


@pytest.fixture(scope="module")
def browser():
    exe = _chromium()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=exe, args=["--no-sandbox", "--disable-gpu"])
        yield b
        b.close()


#: what the browser does when the page's tab is hidden or shown again (%s: "true" or "false")
HIDE = ("Object.defineProperty(document, 'hidden', {configurable: true, get: () => %s}); "
        "document.dispatchEvent(new Event('visibilitychange'))")


def _wait_js(page, expr: str, timeout_s: float = 60.0) -> None:
    """Wait until ``expr`` is true in the page. Polled from here with evaluate: Playwright's own
    wait_for_function evaluates a string with eval, which the page's Content-Security-Policy forbids."""
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if page.evaluate(expr):
            return
        page.wait_for_timeout(100)
    raise AssertionError(f"{expr} did not become true")


def _wait_text(page, selector: str, text: str, timeout_s: float = 30.0) -> str:
    t_end = time.monotonic() + timeout_s
    got = ""
    while time.monotonic() < t_end:
        got = page.inner_text(selector)
        if text in got:
            return got
        page.wait_for_timeout(100)
    raise AssertionError(f"{selector}: {text!r} did not appear (shows {got!r})")


def test_watch_the_run_live_press_stop_and_see_it_end_at_0v(browser, tmp_path):
    out = tmp_path / "runs"
    proc, url, _ = start(["run", "configs/hinf_ipmc2.yaml", "--sim", "--duration", "600", "--out", str(out),
                          "--view", "--view-port", "0"])
    parts = urlsplit(url)
    base = f"{parts.scheme}://{parts.netloc}/"
    try:
        wait_running(url, 0.5)

        # another site, even one that knows the token, cannot press Stop (its Origin is not the page's)
        evil = browser.new_page()
        evil.route("http://127.0.0.9:9/", lambda route: route.fulfill(
            content_type="text/html", body=f"<script>fetch('{base}api/stop?{parts.query}', "
                                           "{method: 'POST', mode: 'no-cors'}); document.title = 'sent';</script>"))
        evil.goto("http://127.0.0.9:9/")
        _wait_js(evil, "document.title === 'sent'")
        evil.wait_for_timeout(1000)
        evil.close()
        st = data(url)["state"]
        assert st["running"] and not st["stopping"], st

        # the page without the token is refused
        bare = browser.new_page()
        bare.goto(base)
        assert "403 forbidden" in bare.inner_text("body")
        bare.close()

        context = browser.new_context(viewport={"width": 1280, "height": 900})
        page = context.new_page()
        errors: list[str] = []
        page.on("pageerror", lambda exc: errors.append(str(exc)))
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.goto(url)
        _wait_text(page, "#status", "running")
        _wait_js(page, "window.ieapView.windowPoints > 100")
        t0, n0 = page.evaluate("[window.ieapView.lastT, window.ieapView.updates]")
        # the plot moves on (waited for, not timed: a loaded machine updates the page later, not never)
        _wait_js(page, f"window.ieapView.lastT > {t0} && window.ieapView.updates > {n0}")
        assert page.locator("canvas").count() >= 6  # three plots of the window, three of the whole run
        assert " / 600.00 s" in page.inner_text("#elapsed")
        assert page.is_visible("#stop")

        # the connection drops (a phone's Wi-Fi, a laptop's lid) and comes back: the page goes on
        context.set_offline(True)
        _wait_text(page, "#status", "reconnecting")
        context.set_offline(False)
        _wait_text(page, "#status", "running")
        t2 = page.evaluate("window.ieapView.lastT")
        _wait_js(page, f"window.ieapView.lastT > {t2}")
        page.reload()  # and a reload starts from the run as it is now
        _wait_js(page, f"window.ieapView.windowPoints > 100 && window.ieapView.lastT > {t2}")
        errors.clear()  # the offline spell's failed fetches were expected

        # a hidden page (a background tab, a phone's dark screen) neither polls nor draws; shown, it goes on
        page.evaluate(HIDE % "true")
        _wait_js(page, "window.ieapView.paused")
        n_hidden = page.evaluate("window.ieapView.updates")
        page.wait_for_timeout(1000)
        assert page.evaluate("window.ieapView.updates") == n_hidden
        page.evaluate(HIDE % "false")
        _wait_js(page, f"window.ieapView.updates > {n_hidden} && !window.ieapView.paused")
        # the whole run's plots below the fold (a screen of 600 px): not drawn until scrolled into sight
        page.set_viewport_size({"width": 1280, "height": 600})
        page.evaluate("window.scrollTo(0, 0)")
        assert page.evaluate("document.getElementById('o-pos').getBoundingClientRect().top > window.innerHeight")
        _wait_js(page, "['opos', 'ou', 'oi'].every((k) => window.ieapView.outOfSight.includes(k))")
        drawn = page.evaluate("window.ieapView.draws.overview")
        page.wait_for_timeout(1500)
        assert page.evaluate("window.ieapView.draws.overview") == drawn
        page.locator("#o-i").scroll_into_view_if_needed()
        _wait_js(page, f"window.ieapView.draws.overview > {drawn}")
        page.set_viewport_size({"width": 1280, "height": 900})

        phone = browser.new_page(viewport={"width": 390, "height": 844}, is_mobile=True, has_touch=True)
        phone.goto(url)
        _wait_text(phone, "#status", "running")
        _wait_js(phone, "window.ieapView.windowPoints > 0")
        assert phone.evaluate("document.documentElement.scrollWidth <= window.innerWidth + 1")  # no sideways scrolling
        assert phone.is_visible("#stop")
        phone.close()

        page.click("#stop")
        _wait_text(page, "#status", "ended: stopped:remote")
        assert page.inner_text("#end-reason") == "stopped:remote"
        assert "0.000 V" in page.inner_text("#peak-u")  # the last command
        code, printed = finish(proc)
        assert not errors, errors
    except AssertionError as exc:  # what the run said is the first thing to know
        proc.kill()
        raise AssertionError(f"{exc}\nthe run printed:\n{proc.communicate()[0]}") from None
    finally:
        proc.kill()
    assert code == EXIT_STOPPED, printed
    run_file = Path(printed.split("run file ")[-1].strip())
    check_stopped_at_zero(run_file)
    assert parts.query.split("=", 1)[1].encode() not in run_file.read_bytes()  # the token is not in the record

    # the finished run, read-only, in `ieap-rt watch`
    watch, wurl, _ = start(["watch", str(run_file), "--view-port", "0"])
    try:
        page.goto(wurl)
        try:  # the watch reads the whole file first (~1 M samples a step)
            _wait_text(page, "#status", "ended: stopped:remote", timeout_s=120)
        except AssertionError as exc:
            raise AssertionError(f"{exc}; the server says {data(wurl)['state']}; the page had "
                                 f"{page.evaluate('JSON.stringify(window.ieapView.lastState)')} at {page.url}; "
                                 f"{errors}") from None
        _wait_js(page, "window.ieapView.overviewPoints > 100")
        assert not page.is_visible("#stop")
        assert "read-only" in page.inner_text("#facts")
    finally:
        watch.send_signal(signal.SIGINT)
        finish(watch)
