"""The lab server against requests it must refuse: another origin, another Host (DNS rebinding), no
token, a body that is not JSON, too large or malformed. Each refusal is a 4xx with one line, counted
and logged (rejected.csv, bounded), and the session is unchanged: not aborted, no frame taken.
"""

from __future__ import annotations

import csv
import json
import socket
import threading
import time

import pytest
import uvicorn
from fastapi.testclient import TestClient
from test_lab import _free_port, setup  # noqa: F401 - setup is a fixture

from paddlebot.lab.app import create_app
from paddlebot.lab.guard import HostRule, Limits
from paddlebot.lab.rig import frame_rows
from paddlebot.lab.serve import build_lab

TOKEN = "test-session-token-0123456789"
BASE = "http://127.0.0.1:8050"
JSON = {"Content-Type": "application/json"}
AUTH = {"Authorization": f"Bearer {TOKEN}"}


@pytest.fixture
def lab(setup, tmp_path):  # noqa: F811 - the fixture imported above
    """A session waiting for its start (no controller thread: nothing else posts or decides)."""
    req, pb, _ = setup
    lab = build_lab(req, tmp_path / "log", problem=pb, autostart=False, token=TOKEN)
    yield lab
    lab.session.close()


def rest_frame(lab, t: float = -1.0) -> list[dict]:
    return frame_rows(lab.session.robots, t, lab.session.problem.starts_m)


def rejected_rows(lab) -> list[dict]:
    path = lab.session.dir / "rejected.csv"
    if not path.exists():
        return []
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def assert_untouched(lab) -> None:
    st = lab.session.state()
    assert st["status"] == "waiting" and st["frames"] == 0, st


def test_a_host_that_does_not_name_the_server_is_refused_on_every_endpoint(lab):
    """DNS rebinding: a page on evil.example, its name re-pointed at 127.0.0.1, sends Host: evil.example."""
    client = TestClient(lab.app, base_url="http://evil.example:8050", headers={**AUTH, **JSON})
    gets = ["/", "/static/dashboard.js", "/static/plotly.min.js", "/state", "/command", "/dashboard", "/events"]
    for path in gets:
        r = client.get(path)
        assert r.status_code == 403 and "evil.example" in r.json()["error"], (path, r.status_code)
        assert TOKEN not in r.text
    for path, body in (("/frames", rest_frame(lab)), ("/control/start", {}), ("/control/abort", {})):
        r = client.post(path, json=body)
        assert r.status_code == 403, (path, r.status_code)
    assert_untouched(lab)
    n = len(gets) + 3
    assert lab.session.rejected == n and [r["status"] for r in rejected_rows(lab)] == ["403"] * n
    ok = TestClient(lab.app, base_url=BASE)
    for host in ("127.0.0.1:8050", "localhost:8050", "[::1]:8050", "LOCALHOST", "localhost.:9000"):
        assert ok.get("/state", headers={"Host": host}).status_code == 200, host


def test_the_host_names_of_a_server_bound_beyond_the_loopback():
    loop = HostRule("127.0.0.1")
    assert loop.allows("127.0.0.1:1") and loop.allows("localhost") and loop.allows("[::1]:80")
    assert not loop.allows("192.168.1.7:8050")  # bound to the loopback, only its names
    assert not loop.allows("evil.example:8050") and not loop.allows("127.0.0.1.evil.example")
    wide = HostRule("0.0.0.0", allow=["labpc.local"])
    assert wide.allows("192.168.1.7:8050") and wide.allows("[fe80::1]:8050")  # an IP literal cannot be rebound
    assert wide.allows("labpc.local:8050") and wide.allows(socket.gethostname() + ":8050")
    assert not wide.allows("evil.example:8050") and not wide.allows("labpc.local.evil.example")


def test_a_state_changing_request_needs_this_origin_json_and_the_token(lab):
    client = TestClient(lab.app, base_url=BASE)
    other = {"Origin": "http://127.0.0.1:9999"}
    cases = [  # (path, headers, body, status, words): none of them may abort the session or post a frame
        ("/control/abort", {**AUTH, **JSON, **other}, "{}", 403, "Origin"),
        ("/control/abort", {**AUTH, **JSON, "Origin": "null"}, "{}", 403, "Origin"),
        ("/control/abort", {**AUTH, **JSON, "Sec-Fetch-Site": "cross-site"}, "{}", 403, "cross-site"),
        ("/control/abort", {**AUTH, **JSON, "Sec-Fetch-Site": "same-site"}, "{}", 403, "cross-site"),
        ("/control/abort", {**AUTH, "Content-Type": "application/x-www-form-urlencoded"}, "a=1", 415, "application/json"),
        ("/control/abort", {**AUTH}, "", 415, "missing"),  # a no-cors fetch without a body
        ("/frames", {**AUTH, "Content-Type": "text/plain"}, json.dumps(rest_frame(lab)), 415, "text/plain"),
        ("/frames", {**AUTH, "Content-Type": "multipart/form-data; boundary=x"}, "--x--", 415, "multipart"),
        ("/control/abort", JSON, "{}", 401, "token"),
        ("/frames", JSON, json.dumps(rest_frame(lab)), 401, "token"),
        ("/frames", {**JSON, "Authorization": "Bearer wrong-token-0123456789"}, json.dumps(rest_frame(lab)), 401, "token"),
        ("/frames", {**JSON, "Authorization": f"Basic {TOKEN}"}, json.dumps(rest_frame(lab)), 401, "token"),
    ]
    for path, headers, body, status, words in cases:
        r = client.post(path, content=body, headers=headers)
        assert r.status_code == status and words in r.json()["error"] and "\n" not in r.json()["error"], (headers, r.text)
    assert_untouched(lab)
    assert lab.session.rejected == len(cases) == len(rejected_rows(lab))
    # the same requests from this origin, with JSON and the token in any case of the scheme (RFC 7235), pass
    for scheme in ("Bearer", "bearer", "BEARER"):
        h = {"Authorization": f"{scheme} {TOKEN}", **JSON, "Origin": BASE, "Sec-Fetch-Site": "same-origin"}
        assert client.post("/control/pause", content="{}", headers=h).status_code == 409  # reached: not started
    h = {**AUTH, "Content-Type": "application/json; charset=utf-8", "Origin": BASE}
    assert client.post("/frames", json=rest_frame(lab), headers=h).status_code == 200
    assert client.post(f"/frames?token={TOKEN}", json=rest_frame(lab, -0.5), headers=JSON).status_code == 200
    assert client.post("/control/start", headers={**AUTH, **JSON}).json()["status"] == "running"  # an empty body


def test_the_page_carries_the_token_only_where_it_may_be_read(setup, lab, tmp_path):
    client = TestClient(lab.app, base_url=BASE)
    r = client.get("/")
    assert f'<meta name="paddlebot-token" content="{TOKEN}">' in r.text
    assert r.headers["x-frame-options"] == "DENY" and "frame-ancestors 'none'" in r.headers["content-security-policy"]
    assert r.headers["cache-control"] == "no-store"
    assert client.get("/state").status_code == 200  # on the loopback, reads are open (no other origin can read them)
    req, pb, _ = setup
    wide = build_lab(req, tmp_path / "wide", problem=pb, host="0.0.0.0", autostart=False, token=TOKEN)
    client = TestClient(wide.app, base_url="http://192.168.1.7:8050")
    assert client.get("/").status_code == 200 and TOKEN not in client.get("/").text
    assert TOKEN in client.get(f"/?token={TOKEN}").text
    assert client.get("/state").status_code == 401 and client.get("/state", headers=AUTH).status_code == 200
    wide.session.close()


def test_a_session_always_has_a_token(setup, tmp_path):
    req, pb, _ = setup
    a = build_lab(req, tmp_path / "a", problem=pb, autostart=False)
    b = build_lab(req, tmp_path / "b", problem=pb, autostart=False)
    assert len(a.token) >= 22 and a.token != b.token  # 128 random bits each
    r = TestClient(a.app, base_url=BASE).post("/control/abort", json={})
    assert r.status_code == 401 and a.session.status == "waiting"
    a.session.close()
    b.session.close()


def test_bodies_and_rows_beyond_the_limits_are_refused_with_413(setup, tmp_path):
    req, pb, _ = setup
    lab = build_lab(req, tmp_path / "log", problem=pb, autostart=False, token=TOKEN,
                    limits=Limits(max_body_bytes=20_000, max_rows=9))
    client = TestClient(lab.app, base_url=BASE, headers={**AUTH, **JSON})
    rows = rest_frame(lab, -3.0) + rest_frame(lab, -2.0) + rest_frame(lab, -1.0)  # 9 rows: the limit
    assert client.post("/frames", json=rows).status_code == 200
    r = client.post("/frames", json=rows + rest_frame(lab, -0.5))  # 12 rows
    assert r.status_code == 413 and "12 rows" in r.json()["error"] and "--max-rows" in r.json()["error"]
    big = json.dumps([{"time_s": -0.1, "robot": "A", "pad": "x" * 30_000}]).encode()
    r = client.post("/frames", content=big)  # Content-Length says it: refused before the body is read
    assert r.status_code == 413 and f"{len(big)} bytes" in r.json()["error"]

    def chunks():  # no Content-Length (chunked): refused while it streams in
        for _ in range(100):
            yield b" " * 1000

    r = client.post("/frames", content=chunks())
    assert r.status_code == 413 and "passes 20000 bytes" in r.json()["error"]
    assert client.post("/control/abort", content=b" " * 20_001).status_code == 413
    st = lab.session.state()
    assert st["status"] == "waiting" and st["frames"] == 3 and st["rejected"] == 4
    assert [r["status"] for r in rejected_rows(lab)] == ["413"] * 4
    lab.session.close()


def test_a_body_too_large_is_refused_before_it_is_sent(setup, tmp_path):
    """Over a socket: the headers of a 1 GB post get the 413 at once; the server never waits for the body."""
    req, pb, _ = setup
    lab = build_lab(req, tmp_path / "log", problem=pb, autostart=False, token=TOKEN)
    port = _free_port()
    srv = uvicorn.Server(uvicorn.Config(lab.app, host="127.0.0.1", port=port, log_level="warning"))
    th = threading.Thread(target=srv.run, daemon=True)
    th.start()
    try:
        deadline = time.monotonic() + 20
        while not srv.started and time.monotonic() < deadline:
            time.sleep(0.02)
        with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
            s.sendall(f"POST /frames HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nContent-Type: application/json\r\n"
                      f"Authorization: Bearer {TOKEN}\r\nContent-Length: 1000000000\r\n\r\n[".encode())
            answer = b""
            while b"}" not in answer:  # the headers, then the JSON body (or the server closed)
                chunk = s.recv(4096)
                if not chunk:
                    break
                answer += chunk
            answer = answer.decode()
        assert answer.startswith("HTTP/1.1 413") and "at most 2000000" in answer, answer
        assert lab.session.rejected == 1
    finally:
        srv.should_exit = True
        th.join(10)
        lab.session.close()


DEEP = 100_000
MALFORMED = {  # body: status (each one line, counted, logged; never a 500)
    "nested list": ("[" * DEEP + "]" * DEEP, 400),
    "nested object": ('{"a":' * DEEP + "1" + "}" * DEEP, 400),
    "a row nested in lists": ("[" * 500 + "]" * 500, 422),
    "robot a list": ('{"time_s": -1, "robot": ["A"], "x_m": 0, "y_m": 0, "z_m": 0}', 422),
    "robot an object": ('{"time_s": -1, "robot": {"name": "A"}, "x_m": 0, "y_m": 0, "z_m": 0}', 422),
    "robot a number": ('{"time_s": -1, "robot": 1, "x_m": 0, "y_m": 0, "z_m": 0}', 422),
    "robot null": ('{"time_s": -1, "robot": null, "x_m": 0, "y_m": 0, "z_m": 0}', 422),
    "a 400-digit time": ('{"time_s": 1' + "0" * 400 + ', "robot": "A", "x_m": 0, "y_m": 0, "z_m": 0}', 422),
    "a negative 400-digit time": ('{"time_s": -1' + "0" * 400 + ', "robot": "A", "x_m": 0, "y_m": 0, "z_m": 0}', 422),
    "a 400-digit coordinate": ('{"time_s": -1, "robot": "A", "x_m": 9' + "9" * 400 + ', "y_m": 0, "z_m": 0}', 422),
    "a 5000-digit time": ('{"time_s": 1' + "0" * 5000 + ', "robot": "A"}', 400),  # beyond Python's int parsing limit
    "NaN time": ('{"time_s": NaN, "robot": "A", "x_m": 0, "y_m": 0, "z_m": 0}', 422),
    "Infinity": ('{"time_s": -1, "robot": "A", "x_m": Infinity, "y_m": 0, "z_m": 0}', 422),
    "-Infinity": ('{"time_s": -1, "robot": "A", "x_m": 0, "y_m": -Infinity, "z_m": 0}', 422),
    "1e999": ('{"time_s": -1, "robot": "A", "x_m": 0, "y_m": 0, "z_m": 1e999}', 422),
    "time a string": ('{"time_s": "-1", "robot": "A", "x_m": 0, "y_m": 0, "z_m": 0}', 422),
    "time true": ('{"time_s": true, "robot": "A", "x_m": 0, "y_m": 0, "z_m": 0}', 422),
    "coordinate a list": ('{"time_s": -1, "robot": "A", "x_m": [0], "y_m": 0, "z_m": 0}', 422),
    "row a number": ("[5]", 422),
    "row a string": ('"frames"', 422),
    "body null": ("null", 422),
    "no rows": ("[]", 422),
    "an empty body": ("", 400),
    "not UTF-8": (b'{"time_s": -1, "robot": "\xff\xfe"}', 400),
    "a lone surrogate robot": ('{"time_s": -1, "robot": "\\ud800", "x_m": 0, "y_m": 0, "z_m": 0}', 422),
    "a formula": ("=HYPERLINK(\"http://evil.example\")", 400),
}


def test_every_malformed_body_is_a_4xx_that_is_logged_and_counted(lab, capfd):
    client = TestClient(lab.app, base_url=BASE, headers={**AUTH, **JSON})
    for k, (name, (body, status)) in enumerate(MALFORMED.items()):
        r = client.post("/frames", content=body)
        assert r.status_code == status, (name, r.status_code, r.text[:200])
        reason = r.json()["error"]
        assert "\n" not in reason and len(reason) < 300, (name, reason)
        assert lab.session.rejected == k + 1, name
    for body in ("[1]", "[" * DEEP + "]" * DEEP, '"abort"', "{oops"):  # a control's body: empty or an object
        r = client.post("/control/abort", content=body)
        assert r.status_code in (400, 422), (body[:10], r.status_code)
    assert_untouched(lab)
    rows = rejected_rows(lab)
    assert len(rows) == lab.session.rejected == len(MALFORMED) + 4
    assert all(len(",".join(r.values())) < 1000 for r in rows)  # a body's first 300 characters
    assert not any(r["body"].startswith("=") for r in rows)  # no spreadsheet formula
    assert "Traceback" not in capfd.readouterr().err
    assert not (lab.session.dir / "server_errors.log").exists()


def test_rejected_csv_is_bounded_and_counts_beyond(setup, tmp_path):
    req, pb, _ = setup
    lab = build_lab(req, tmp_path / "log", problem=pb, autostart=False, token=TOKEN)
    lab.session.rejects.max_rows = 5
    client = TestClient(lab.app, base_url=BASE, headers={**AUTH, **JSON})
    for _ in range(20):
        assert client.post("/frames", content=b"{oops" + b"x" * 100_000).status_code == 400
    st = lab.session.state()
    assert st["rejected"] == 20 and st["rejected_unlogged"] == 15
    rows = rejected_rows(lab)
    assert len(rows) == 6 and rows[-1]["status"] == "-" and "the log is full (5 rows)" in rows[-1]["reason"]
    assert (lab.session.dir / "rejected.csv").stat().st_size < 6 * 500
    lab.session.close()
    again = build_lab(req, tmp_path / "log", problem=pb, autostart=False, token=TOKEN)
    assert again.session.rejected == 5  # the logged ones; the count beyond the cap is not kept across a restart
    again.session.close()


def test_an_internal_error_is_one_line_and_its_traceback_goes_to_a_bounded_file(lab, capfd):
    def broken() -> dict:
        raise RuntimeError("a bug in the extra state")

    app = create_app(lab.session, TOKEN, broken)
    client = TestClient(app, base_url=BASE)
    for _ in range(25):
        r = client.get("/state")
        assert r.status_code == 500 and r.json()["error"].startswith("internal error: RuntimeError: a bug")
    log = (lab.session.dir / "server_errors.log").read_text()
    assert log.count("Traceback (most recent call last)") == 20  # the first 20, then only counted
    assert lab.session.rejected == 25 and lab.session.rejects.internal_errors == 25
    assert "Traceback" not in capfd.readouterr().err


def test_frames_before_the_start_only_while_the_session_waits_for_them(lab):
    client = TestClient(lab.app, base_url=BASE, headers={**AUTH, **JSON})
    # a forged frame at t = 0 from a page (text/plain, no token) is refused: it cannot lock the tracker out
    forged = TestClient(lab.app, base_url=BASE).post("/frames", content=json.dumps(rest_frame(lab, 0.0)),
                                                     headers={"Content-Type": "text/plain"})
    assert forged.status_code == 415
    for k in range(10):  # the real tracker's rest frames
        assert client.post("/frames", json=rest_frame(lab, -1.0 + k * 0.1)).status_code == 200
    assert lab.session.state()["frames"] == 10
    assert client.post("/control/abort", json={}).json()["status"] == "aborted"
    r = client.post("/frames", json=rest_frame(lab, -0.05))  # before a start that will not come
    assert r.status_code == 409 and "aborted" in r.json()["error"]
    assert lab.session.state()["frames"] == 10


def test_lab_security_options_end_in_one_line(setup, tmp_path):
    from typer.testing import CliRunner

    from paddlebot.cli import app

    req, _, _ = setup
    cases = [
        (["--token", "short"], "--token: 16-200 characters"),
        (["--max-body-mb", "0"], "--max-body-mb 0"),
        (["--max-rows", "0"], "--max-rows 0"),
        (["--allow-host", "evil/x"], "--allow-host 'evil/x'"),
    ]
    for args, words in cases:
        res = CliRunner().invoke(app, ["lab", str(req), *args, "--log", str(tmp_path / "log")])
        assert res.exit_code == 2 and words in res.output and len(res.output.strip().splitlines()) == 1, (args, res.output)
    res = CliRunner().invoke(app, ["lab", str(req), "--log", str(tmp_path / "log")], env={"PADDLEBOT_LAB_TOKEN": "tooshort"})
    assert res.exit_code == 2 and "--token: 16-200" in res.output and "tooshort" not in res.output


def test_malformed_http_warns_on_stderr_a_bounded_number_of_times(setup, tmp_path, capfd):
    """uvicorn warns once per malformed HTTP request: a looping client's are shown 20 times, then no more."""
    import logging

    from paddlebot.lab.serve import RepeatsBounded, serve

    uv = logging.getLogger("uvicorn.error")
    for f in [f for f in uv.filters if isinstance(f, RepeatsBounded)]:  # an earlier serve()'s count
        uv.removeFilter(f)
    req, pb, _ = setup
    lab = build_lab(req, tmp_path / "log", problem=pb, autostart=False, token=TOKEN)
    port = _free_port()
    th = threading.Thread(target=serve, args=(lab, "127.0.0.1", port), daemon=True,
                          kwargs={"say": lambda m: None, "exit_when_done": True, "linger_s": 0.0})
    th.start()
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            break
        except OSError:
            time.sleep(0.05)
    for _ in range(50):
        with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
            s.sendall(b"NOT HTTP AT ALL\r\n\r\n")
            s.recv(4096)
    lab.session.control("abort")
    th.join(20)
    err = capfd.readouterr().err
    assert err.count("Invalid HTTP request received.") == 20 and "not shown again" in err, err[-500:]
    assert "Traceback" not in err
    lab.session.close()
