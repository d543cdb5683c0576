"""The lab dashboard in a real browser: Playwright driving the system Chromium (`make install` installs
Debian's ``chromium`` when it is missing; Playwright's own browser download cannot run here).

A simulated session (the small request of test_lab, coarse model, x1000 real time) is started from
the page, paused and resumed there, and runs to convergence while the plots update; the errors the
page shows at the end are the server's.
"""

from __future__ import annotations

import os
import shutil
import threading
import time
from dataclasses import replace

import httpx
import pytest
import uvicorn
from test_lab import SIM, _free_port, setup  # noqa: F401 - setup is a fixture

from paddlebot.lab.serve import build_lab

CHROMIUM = os.environ.get("PADDLEBOT_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
        "--disable-component-update", "--disable-sync"]


@pytest.fixture
def server(setup, tmp_path):  # noqa: F811 - the fixture imported above
    req, pb, _ = setup
    lab = build_lab(req, tmp_path / "log", simulate=replace(SIM, speedup=1000.0), problem=pb, autostart=False)
    port = _free_port()
    srv = uvicorn.Server(uvicorn.Config(lab.app, host="127.0.0.1", port=port, log_level="warning"))
    th = threading.Thread(target=srv.run, daemon=True)
    th.start()
    lab.start()
    deadline = time.monotonic() + 20
    while not srv.started and time.monotonic() < deadline:
        time.sleep(0.05)
    yield lab, f"http://127.0.0.1:{port}"
    srv.should_exit = True
    th.join(10)
    lab.session.close()


def test_the_dashboard_starts_pauses_resumes_and_shows_the_servers_errors(server):
    assert CHROMIUM, "no system Chromium: `make install` installs Debian's chromium (apt-get install chromium)"
    from playwright.sync_api import expect, sync_playwright

    lab, url = server
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        page = browser.new_page()
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(url + "/")
        status = page.locator("#status")
        expect(status).to_have_text("waiting", timeout=20_000)
        page.click("#start")
        expect(status).to_have_text("running", timeout=10_000)
        page.wait_for_function("Number(document.body.dataset.updates || 0) >= 2", timeout=20_000)
        page.click("#pause")
        expect(status).to_have_text("paused", timeout=10_000)
        time.sleep(1.5)  # the phase in play plays out; no new one is commanded
        n = httpx.get(url + "/state").json()["phases_commanded"]
        time.sleep(1.0)
        st = httpx.get(url + "/state").json()
        assert st["status"] == "paused" and st["phases_commanded"] == n
        assert httpx.get(url + "/command").json()["command"] == "hold"
        drawn = int(page.evaluate("document.body.dataset.updates"))
        page.click("#resume")
        expect(status).to_have_text("converged", timeout=90_000)
        page.wait_for_function("document.body.dataset.drawnStatus === 'converged'", timeout=20_000)
        assert int(page.evaluate("document.body.dataset.updates")) > drawn + 1  # the plots kept updating
        st = httpx.get(url + "/state").json()
        assert st["status"] == "converged" and st["phases_commanded"] > n
        for robot, err in st["errors_m"].items():
            shown = page.locator(f'#robots tr[data-robot="{robot}"] td.err').inner_text()
            assert shown == f"{err * 1e6:.4g}" or float(shown) == pytest.approx(err * 1e6, rel=1e-3), (robot, shown, err)
            assert err <= st["tolerance_m"]
        for plot in ("xy", "xz", "errors", "maps"):
            assert page.locator(f"#{plot} .main-svg").count() >= 1
        page.screenshot(path=str(lab.session.dir / "dashboard.png"), full_page=True)
        assert errors == []
        browser.close()
