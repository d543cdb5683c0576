"""The lab server against a web page of another origin, in a real browser (the system Chromium, as
tests/test_lab_browser.py drives it).

An attacker's page, served on another port of 127.0.0.1, tries what any page the operator visits can
do without asking: a plain HTML form auto-submitted to /control/abort, a ``text/plain`` form whose
body is a valid frame at t = 0, ``no-cors`` fetches, a JSON fetch (which needs a CORS preflight) and a
read of /state. A page on a name re-pointed at 127.0.0.1 (DNS rebinding) tries the same from "its own"
origin. Nothing gets through: the session is not aborted, no frame is taken, and every attempt that
reached the server is counted as refused. The dashboard of the server's own origin then still aborts.
"""

from __future__ import annotations

import csv
import threading
import time
from functools import partial
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer

import pytest
from test_lab import setup  # noqa: F401 - setup is a fixture
from test_lab_browser import ARGS, CHROMIUM, pytestmark, serve_lab  # noqa: F401 - pytestmark: skipped without a Chromium

from paddlebot.lab.serve import build_lab

EVIL = "evil.example"
FRAME = '[{"time_s": 0, "robot": "A", "x_m": 0, "y_m": 0, "z_m": 0}]'
ATTACK = """<!doctype html><html><head><meta charset="utf-8"><title>a page on another origin</title></head><body>
<iframe name="sink1"></iframe><iframe name="sink2"></iframe>
<form id="abort" action="LAB/control/abort" method="post" target="sink1"><input name="confirm" value="1"></form>
<form id="frame" action="LAB/frames" method="post" enctype="text/plain" target="sink2">
<input name='[{"time_s": 0, "robot": "A", "x_m": 0, "y_m": 0, "z_m": 0, "pad": "' value='"}]'></form>
<script>
async function attack() {
  document.getElementById("abort").submit();
  document.getElementById("frame").submit();
  const tries = [
    fetch("LAB/control/abort", { method: "POST", mode: "no-cors" }),
    fetch("LAB/control/abort", { method: "POST", mode: "no-cors", body: "{}", headers: { "Content-Type": "text/plain" } }),
    fetch("LAB/frames", { method: "POST", mode: "no-cors", body: 'FRAME', headers: { "Content-Type": "text/plain" } }),
    fetch("LAB/control/abort", { method: "POST", body: "{}", headers: { "Content-Type": "application/json" } }),
    fetch("LAB/state").then((r) => r.text()),
  ];
  const out = await Promise.allSettled(tries);
  document.body.dataset.results = out.map((o) => o.status).join(",");
}
attack();
</script></body></html>
"""


@pytest.fixture
def lab_server(setup, tmp_path):  # noqa: F811 - the fixture imported above
    """A real session (no simulated rig) waiting for its start, served on 127.0.0.1."""
    req, pb, _ = setup
    lab = build_lab(req, tmp_path / "log", problem=pb, autostart=False)
    served = serve_lab(lab)
    lab, url = next(served)
    yield lab, int(url.rsplit(":", 1)[1])
    next(served, None)  # stops the server, closes the session


@pytest.fixture
def attacker(lab_server, tmp_path):
    """The attacker's page, on another port of 127.0.0.1 (another origin)."""
    _, port = lab_server
    site = tmp_path / "attacker"
    site.mkdir()
    (site / "index.html").write_text(ATTACK.replace("LAB", f"http://127.0.0.1:{port}").replace("FRAME", FRAME))
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), partial(_Quiet, directory=str(site)))
    th = threading.Thread(target=httpd.serve_forever, daemon=True)
    th.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}/index.html"
    httpd.shutdown()
    httpd.server_close()


class _Quiet(SimpleHTTPRequestHandler):
    def log_message(self, *args) -> None:  # noqa: D102 - no request lines on stderr
        pass


def _refused(lab, n: int, timeout_s: float = 20.0) -> int:
    """Wait until the server has refused ``n`` requests (the browser's are asynchronous); the count."""
    deadline = time.monotonic() + timeout_s
    while lab.session.rejected < n and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.3)  # and no more arrive
    return lab.session.rejected


def test_a_page_of_another_origin_cannot_abort_the_session_or_post_a_frame(lab_server, attacker):
    from playwright.sync_api import sync_playwright

    lab, port = lab_server
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True,
                                     args=[*ARGS, f"--host-resolver-rules=MAP {EVIL} 127.0.0.1"])
        page = browser.new_page()
        page.goto(attacker)
        page.wait_for_function("document.body.dataset.results !== undefined", timeout=20_000)
        # the no-cors fetches resolve (opaque); the JSON post dies at its preflight; the read is not readable
        assert page.evaluate("document.body.dataset.results") == "fulfilled,fulfilled,fulfilled,rejected,rejected"
        # 2 forms + 3 no-cors posts + 1 preflight (OPTIONS) reached the server, each refused for its Origin
        assert _refused(lab, 6) == 6
        st = lab.session.state()
        assert st["status"] == "waiting" and st["frames"] == 0, st
        with open(lab.session.dir / "rejected.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
        assert sorted(r["endpoint"] for r in rows) == ["OPTIONS /control/abort"] + ["POST /control/abort"] * 3 + \
            ["POST /frames"] * 2, rows
        assert all(r["status"] == "403" and r["reason"].startswith("Origin ") for r in rows), rows

        # DNS rebinding: evil.example now resolves to 127.0.0.1, so its page and its requests are same-origin
        rebound = browser.new_page()
        r = rebound.goto(f"http://{EVIL}:{port}/")
        assert r.status == 403 and lab.token not in rebound.content()
        answers = rebound.evaluate("""async () => [
            (await fetch("/control/abort", { method: "POST", body: "{}", headers: { "Content-Type": "application/json" } })).status,
            (await fetch("/frames", { method: "POST", body: '%s', headers: { "Content-Type": "application/json" } })).status,
            (await fetch("/state")).status]""" % FRAME)
        assert answers == [403, 403, 403]
        _refused(lab, 10)
        with open(lab.session.dir / "rejected.csv", newline="") as fh:
            rows = [r for r in list(csv.DictReader(fh))[6:] if r["endpoint"] != "GET /favicon.ico"]  # the browser's own
        assert sorted(r["endpoint"] for r in rows) == ["GET /", "GET /state", "POST /control/abort", "POST /frames"], rows
        assert all(r["status"] == "403" and r["reason"].startswith(f'Host "{EVIL}:{port}"') for r in rows), rows
        st = lab.session.state()
        assert st["status"] == "waiting" and st["frames"] == 0, st

        # the dashboard of the server's own origin still drives the session (the page was given the token)
        own = browser.new_page()
        own.goto(f"http://127.0.0.1:{port}/")
        own.locator("#status").wait_for()
        own.wait_for_function("document.getElementById('status').textContent === 'waiting'", timeout=20_000)
        own.click("#abort")
        own.wait_for_function("document.getElementById('status').textContent === 'aborted'", timeout=20_000)
        assert lab.session.status == "aborted"
        browser.close()
