"""`paddlebot lab`: the session server's API, its log and resume, bad input, and the simulated rig.

A small request (three robots, 60-110 um moves, 8 frequencies) on the coarse model (16 x 16, one
mesh: the physics of the defaults at a sixth of the cost), so that a whole session takes seconds.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from paddlebot.configfiles import load_robot
from paddlebot.control.closedloop.controller import run_closed_loop
from paddlebot.control.closedloop.montecarlo import (
    Case,
    problem_from_request,
    trial_plant,
)
from paddlebot.control.closedloop.plant import (
    SimulatedPlant,
    read_phase_table,
    read_positions,
)
from paddlebot.control.openloop.plan import Phase
from paddlebot.lab.frames import FrameError, parse_frames
from paddlebot.lab.rig import frame_rows
from paddlebot.lab.serve import SimulationOptions, build_lab
from paddlebot.params import SolverSettings
from paddlebot.studies.speedmap import speed_map

EX = Path(__file__).resolve().parents[1] / "examples" / "robots"
COARSE = SolverSettings(accuracy="fixed", segments=16, steps_per_stroke=16)
SIM = SimulationOptions(scatter=0.2, noise_m=2e-6, frame_rate_Hz=0.1, seed=3, speedup=0)

REQUEST = (
    f'[[robots]]\nname = "A"\nconfig = "{EX.as_posix()}/robot1.toml"\nstart_mm = [0.0, 0.0, 0.0]\ntarget_mm = [0.1, 0.06, 0.0]\n'
    f'[[robots]]\nname = "B"\nconfig = "{EX.as_posix()}/robot2.toml"\nstart_mm = [0.5, 0.0, 0.0]\ntarget_mm = [0.56, 0.05, 0.02]\n'
    f'[[robots]]\nname = "C"\nconfig = "{EX.as_posix()}/robot3.toml"\nstart_mm = [1.0, 0.0, 0.0]\ntarget_mm = [1.05, 0.1, 0.0]\n'
    '[planner]\ndirections = "signed-axes"\nwhole_cycles = true\nposition_tol_m = 10e-6\n'
    '[planner.frequencies_Hz]\nmin = 0.5\nmax = 20.0\ncount = 8\n'
)


def coarse_problem(req: Path, cache: Path):
    fn = lambda cp, f, field=None: speed_map(load_robot(cp), f, field=field, settings=COARSE,
                                             client="serial", cache_dir=cache)
    pb = problem_from_request(req, fn, 10e-3, 0)
    pb.solver = COARSE
    return pb


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    d = tmp_path_factory.mktemp("lab")
    req = d / "small.toml"
    req.write_text(REQUEST)
    return req, coarse_problem(req, d / "cache"), d


def api(lab) -> TestClient:
    """The API as the tracker, the driver and the dashboard call it: this server's Host, JSON bodies,
    the session token."""
    return TestClient(lab.app, base_url="http://127.0.0.1:8050",
                      headers={"Authorization": f"Bearer {lab.token}", "Content-Type": "application/json"})


def _positions_rows(path: Path) -> list[tuple[str, str]]:
    with open(path, newline="") as fh:
        return [(r["time_s"], r["robot"]) for r in csv.DictReader(fh)]


def test_a_simulated_session_makes_the_batch_loops_decisions_and_logs_every_frame_once(setup, tmp_path):
    req, pb, _ = setup
    lab = build_lab(req, tmp_path / "log", simulate=SIM, problem=pb)
    lab.start()
    assert lab.session.wait(120), lab.session.state()
    st = lab.session.state()
    assert st["status"] == "converged" and st["rejected"] == 0
    assert max(st["errors_m"].values()) <= pb.controller.tolerance_m
    plant = lab.rig.plant  # the rig's truth: within the tolerance too
    assert np.all(np.linalg.norm(plant.true_positions_m - pb.targets_m, axis=1) <= pb.controller.tolerance_m)
    # the batch loop on a plant of the same seed commands the same phases, bit for bit
    batch_plant = trial_plant(lab.session.problem, Case("lab", SIM.scatter, SIM.noise_m, frame_rate_Hz=SIM.frame_rate_Hz),
                              SIM.seed)
    res = run_closed_loop(batch_plant, pb.robots, pb.maps, pb.targets_m, lab.session.problem.controller, solver=COARSE)
    logged = read_phase_table(tmp_path / "log" / "phase_table.csv")
    assert [p.model_dump() for p in logged] == [p.model_dump() for p in res.executed.phases]
    # every frame the plant took is logged once, exactly
    rows = _positions_rows(tmp_path / "log" / "positions.csv")
    assert len(rows) == len(set(rows)) == sum(o.n_frames for o in plant.observations) * 3
    _, t, pos = read_positions(tmp_path / "log" / "positions.csv", pb.names)
    np.testing.assert_array_equal(t, np.concatenate([o.time_s for o in plant.observations]))
    np.testing.assert_array_equal(pos, np.concatenate([o.position_m for o in plant.observations]))
    assert (tmp_path / "log" / "result.nc").is_file()
    lab.session.close()


def test_frames_are_checked_with_one_line_reasons():
    robots = ["A", "B"]
    box = (np.array([-1e-3] * 3), np.array([1e-3] * 3))
    ok = parse_frames(json.dumps([{"time_s": 1.0, "robot": "A", "x_m": 0, "y_m": 0, "z_m": 0},
                                  {"time_s": 1.0, "robot": "B", "x_m": None, "y_m": None, "z_m": None}]), robots, box)
    assert len(ok) == 1 and np.isnan(ok[0].position_m[1]).all() and np.all(ok[0].position_m[0] == 0)
    cases = {
        b"not json": (400, "not JSON"),
        b'[{"time_s": 1, "x_m": 0, "y_m": 0, "z_m": 0}]': (422, "lacks robot"),
        b'{"time_s": 1, "robot": "Q", "x_m": 0, "y_m": 0, "z_m": 0}': (422, "unknown robot \"Q\""),
        b'{"time_s": 1, "robot": "A", "x_m": NaN, "y_m": 0, "z_m": 0}': (422, "x_m = nan must be a finite number"),
        b'{"time_s": 1, "robot": "A", "x_m": "1", "y_m": 0, "z_m": 0}': (422, "x_m = \"1\" must be a number"),
        b'{"time_s": 1, "robot": "A", "x_m": 0, "y_m": null, "z_m": 0}': (422, "all null"),
        b'{"time_s": 1, "robot": "A", "x_m": 0.5, "y_m": 0, "z_m": 0}': (422, "outside the workspace"),
        b'[{"time_s": 1, "robot": "A", "x_m": 0, "y_m": 0, "z_m": 0}, {"time_s": 1, "robot": "A", "x_m": null, '
        b'"y_m": null, "z_m": null}]': (422, "twice in the frame"),
        b'[]': (422, "no rows"),
    }
    for body, (status, words) in cases.items():
        with pytest.raises(FrameError) as e:
            parse_frames(body, robots, box)
        assert e.value.status == status and words in e.value.reason and "\n" not in e.value.reason, (body, e.value.reason)


def _drive(client: TestClient, plant: SimulatedPlant, robots: list[str], per_post: int = 30, bad_every: int = 0) -> dict:
    """A fake coil driver and tracker over the API: play each commanded phase once on ``plant`` (built
    from the command's fields, as a driver would) and post its frames, ``per_post`` frames per request
    (one second of frames at 30 frames/s); every ``bad_every``-th request also post a bad one (each
    kind in turn)."""
    obs = plant.initial()
    for t, fr in zip(obs.time_s, obs.position_m):
        assert client.post("/frames", json=frame_rows(robots, float(t), fr)).status_code == 200
    assert client.post("/control/start").json()["status"] == "running"
    played, n, posts, kinds, last = -1, 0, 0, {}, float(obs.time_s[-1])
    bad = [
        (lambda t: b"{oops", 400),
        (lambda t: json.dumps({"time_s": t + 1e-3, "robot": "Z", "x_m": 0, "y_m": 0, "z_m": 0}), 422),
        (lambda t: json.dumps({"time_s": last, "robot": "A", "x_m": 0, "y_m": 0, "z_m": 0}), 409),  # a repeated time
        (lambda t: json.dumps({"time_s": t + 1e-3, "robot": "A", "x_m": 0, "y_m": float("nan"), "z_m": 0}), 422),
        (lambda t: json.dumps({"time_s": t + 1e-3, "robot": "A", "x_m": 1.0, "y_m": 0, "z_m": 0}), 422),  # 1 m away
    ]
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline:
        cmd = client.get("/command").json()
        if cmd["command"] == "stop":
            return {"command": cmd, "frames": n, "bad": kinds}
        if cmd["command"] == "hold" or cmd["index"] == played:
            time.sleep(0.002)
            continue
        assert cmd["index"] == played + 1
        played = cmd["index"]
        ph = Phase(axis=cmd["axis_vector"], waveform=cmd["waveform"], frequency_Hz=cmd["frequency_Hz"],
                   amplitude_T=cmd["amplitude_T"], duty=cmd["duty"], n_cycles=cmd["cycles"])  # what a driver plays
        obs = plant.apply(ph)
        for k in range(0, obs.n_frames, per_post):
            posts += 1
            if bad_every and posts % bad_every == 0:
                make, status = bad[sum(kinds.values()) % len(bad)]
                r = client.post("/frames", content=make(float(obs.time_s[k])))
                assert r.status_code == status and "\n" not in r.json()["error"], r.json()
                kinds[status] = kinds.get(status, 0) + 1
            rows = [row for t, fr in zip(obs.time_s[k:k + per_post], obs.position_m[k:k + per_post])
                    for row in frame_rows(robots, float(t), fr)]
            r = client.post("/frames", json=rows)
            assert r.status_code == 200, r.json()
            n += min(per_post, obs.n_frames - k)
            last = float(obs.time_s[min(k + per_post, obs.n_frames) - 1])
    raise AssertionError("the session did not end in time")


def test_a_tracker_at_30_frames_per_second_over_the_api(setup, tmp_path):
    """A short session (30-60 um moves, 60 s probes) tracked at 30 frames/s (~40,000 frames)."""
    req, _, d = setup
    tiny = d / "tiny.toml"
    tiny.write_text(REQUEST.replace("[0.1, 0.06, 0.0]", "[0.03, 0.02, 0.0]").replace("[0.56, 0.05, 0.02]", "[0.52, 0.025, 0.01]")
                    .replace("[1.05, 0.1, 0.0]", "[1.02, 0.03, 0.0]"))
    pb = coarse_problem(tiny, d / "cache")
    pb.controller = replace(pb.controller, probe_s=60.0)
    lab = build_lab(tiny, tmp_path / "log", problem=pb, autostart=False)
    plant = SimulatedPlant(pb.robots, pb.starts_m, scatter=0.2, noise_m=2e-6, frame_rate_Hz=30.0, seed=5,
                           settings=COARSE)
    lab.start()
    with api(lab) as client:
        assert client.get("/command").json()["command"] == "hold"
        assert client.post("/control/pause").status_code == 409  # not started
        out = _drive(client, plant, pb.names, bad_every=97)
        st = client.get("/state").json()
    assert st["status"] == "converged", st
    assert out["frames"] > 10_000
    assert np.all(np.linalg.norm(plant.true_positions_m - pb.targets_m, axis=1) <= pb.controller.tolerance_m)
    assert set(out["bad"]) == {400, 409, 422} and st["rejected"] == sum(out["bad"].values())
    rows = _positions_rows(tmp_path / "log" / "positions.csv")
    assert len(rows) == len(set(rows)) == (out["frames"] + 10) * 3  # every frame once (+ the 10 at rest)
    with open(tmp_path / "log" / "rejected.csv") as fh:
        assert sum(1 for _ in fh) == st["rejected"] + 1
    lab.session.close()


def test_a_token_guards_the_api_beyond_the_loopback(setup, tmp_path):
    req, pb, _ = setup
    lab = build_lab(req, tmp_path / "log", problem=pb, host="0.0.0.0", autostart=False)
    assert lab.token
    with TestClient(lab.app, base_url="http://127.0.0.1:8050") as client:
        assert client.get("/").status_code == 200  # the page itself (it reads the token from its URL)
        for path in ("/state", "/command", "/events"):
            r = client.get(path)
            assert r.status_code == 401 and "token" in r.json()["error"]
        assert client.post("/frames", json=[]).status_code == 401
        assert client.get("/state", headers={"Authorization": f"Bearer {lab.token}"}).status_code == 200
        assert client.get(f"/state?token={lab.token}").json()["status"] == "waiting"
    lab.session.close()


_SERVER = textwrap.dedent("""
    import sys
    sys.path.insert(0, {tests!r})
    from pathlib import Path
    from test_lab import coarse_problem, SIM
    from dataclasses import replace
    from paddlebot.lab.serve import build_lab, serve
    req, cache, log, port = Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3]), int(sys.argv[4])
    lab = build_lab(req, log, simulate=replace(SIM, speedup=1500.0), problem=coarse_problem(req, cache))
    serve(lab, port=port, say=lambda m: print(m, flush=True))
""")


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _get(port: int, path: str) -> dict | None:
    import httpx

    try:
        return httpx.get(f"http://127.0.0.1:{port}{path}", timeout=2.0).json()
    except httpx.HTTPError:
        return None


def test_a_killed_server_resumes_from_its_log_exactly(setup, tmp_path):
    """kill -9 mid-session, start again on the same --log: the same phases, the same frames, each once."""
    req, pb, d = setup
    ref = build_lab(req, tmp_path / "ref", simulate=SIM, problem=pb)  # uninterrupted, as fast as it goes
    ref.start()
    assert ref.session.wait(120) and ref.session.status == "converged"
    ref.session.close()
    script = tmp_path / "server.py"
    script.write_text(_SERVER.format(tests=str(Path(__file__).parent)))
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    args = [sys.executable, str(script), str(req), str(d / "cache"), str(tmp_path / "log")]
    port = _free_port()
    p = subprocess.Popen([*args, str(port)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline, st = time.monotonic() + 120, None
        while time.monotonic() < deadline:
            st = _get(port, "/state")
            if st and st["phases_commanded"] >= 6:
                break
            time.sleep(0.05)
        assert st and st["phases_commanded"] >= 6 and st["status"] == "running", st
    finally:
        p.send_signal(signal.SIGKILL)
        p.wait()
    killed_at = read_phase_table(tmp_path / "log" / "phase_table.csv")
    port = _free_port()
    said = tmp_path / "terminal.txt"
    with open(said, "w") as out:
        p = subprocess.Popen([*args, str(port)], env=env, stdout=out, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            st = _get(port, "/state")
            if st and st["status"] not in ("waiting", "running"):
                break
            time.sleep(0.1)
        assert st and st["status"] == "converged" and st["resumed"], st
        while "session converged" not in said.read_text() and time.monotonic() < deadline:
            time.sleep(0.05)  # the terminal says so too, with the server still up
        assert f"session converged after {st['program_end_s'] / 3600:.3g} h of drive, {st['phases_commanded']} phases" \
            in said.read_text(), said.read_text()
    finally:
        p.terminate()
        p.wait(10)
    again = read_phase_table(tmp_path / "log" / "phase_table.csv")
    want = read_phase_table(tmp_path / "ref" / "phase_table.csv")
    assert [q.model_dump() for q in again] == [q.model_dump() for q in want]
    assert [q.model_dump() for q in again[:len(killed_at)]] == [q.model_dump() for q in killed_at]
    rows = _positions_rows(tmp_path / "log" / "positions.csv")
    assert len(rows) == len(set(rows))
    assert rows == _positions_rows(tmp_path / "ref" / "positions.csv")
    events = [json.loads(x)["event"] for x in (tmp_path / "log" / "events.jsonl").read_text().splitlines()]
    assert events.count("phase") == len(want) and "resume-log" in events


def test_lab_command_mistakes_end_in_one_line(setup, tmp_path):
    from typer.testing import CliRunner

    from paddlebot.cli import app

    req, pb, _ = setup
    runner = CliRunner()
    cases = [
        ([str(tmp_path / "missing.toml")], "missing.toml"),
        ([str(req), "--speedup", "-1"], "--speedup -1"),
        ([str(req), "--port", "70000"], "--port 70000"),
        ([str(req), "--scatter", "3"], "--scatter 3"),
        ([str(req), "--log", str(req)], "is a file"),
    ]
    import socket

    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    cases.append(([str(req), "--port", str(busy.getsockname()[1])], "cannot serve there"))
    for args, words in cases:
        res = runner.invoke(app, ["lab", *args, "--log", str(tmp_path / "log")] if "--log" not in args else ["lab", *args])
        assert res.exit_code == 2 and words in res.output and len(res.output.strip().splitlines()) == 1, (args, res.output)
    busy.close()
    # a log of another session is not resumed
    other = tmp_path / "other"
    other.mkdir()
    (other / "session.json").write_text(json.dumps({"key": {"problem": "something else"}}))
    with pytest.raises(Exception, match="holds a session of another problem"):
        build_lab(req, other, problem=pb)


def test_a_robot_tracked_outside_the_workspace_stops_the_field(setup, tmp_path):
    req, pb, _ = setup
    lab = build_lab(req, tmp_path / "log", problem=pb, autostart=False)
    s, lo = lab.session, lab.session.box_m[0]
    inside = pb.starts_m
    for k in range(29):  # refused one by one (a glitch), the session carries on
        fr = inside.copy()
        fr[1] = lo - 1e-3
        with pytest.raises(FrameError, match="outside the workspace"):
            s.post_frames(json.dumps(frame_rows(pb.names, -10.0 + k * 0.1, fr)))
        assert s.status == "waiting"
    s.post_frames(json.dumps(frame_rows(pb.names, -5.0, inside)))  # seen inside again: the count restarts
    for k in range(30):
        fr = inside.copy()
        fr[1] = lo - 1e-3
        with pytest.raises(FrameError):
            s.post_frames(json.dumps(frame_rows(pb.names, -4.0 + k * 0.1, fr)))
    assert s.status == "stopped" and "B tracked outside the workspace in 30 frames" in s.reason
    assert s.command()["command"] == "stop" and s.rejected == 59
    s.close()


def test_a_session_on_faulty_tracks_converges_and_its_log_replays(setup, tmp_path):
    """Mis-detections 300 um off, lost robots and a slow drift, through the rig and the API's checks:
    the session converges, every frame is logged as posted (lost robots as empty coordinates), and
    the batch loop on a ReplayPlant of the log makes the same decisions."""
    from paddlebot.control.closedloop.plant import ReplayPlant
    from paddlebot.control.closedloop.tracks import TrackFaults

    req, pb, _ = setup
    sim = replace(SIM, faults=TrackFaults(outlier_frac=0.05, missing_frac=0.05, drift_m_s=2e-9))
    lab = build_lab(req, tmp_path / "log", simulate=sim, problem=pb)
    lab.start()
    assert lab.session.wait(120)
    st = lab.session.state()
    assert st["status"] == "converged" and st["rejected"] == 0, st
    true = lab.rig.true_positions_at(st["estimate_time_s"])
    assert np.all(np.linalg.norm(true - pb.targets_m, axis=1) <= pb.controller.tolerance_m)
    _, t, pos = read_positions(tmp_path / "log" / "positions.csv", pb.names)
    seen = np.isfinite(pos[:, :, 0])
    assert 0.02 < 1 - seen.mean() < 0.09  # lost robot-frames, kept in the log as such
    log = tmp_path / "log"
    replay = ReplayPlant(log / "phase_table.csv", log / "positions.csv")
    res = run_closed_loop(replay, pb.robots, pb.maps, pb.targets_m, lab.session.problem.controller, solver=COARSE)
    assert [p.model_dump() for p in res.executed.phases] == [p.model_dump() for p in lab.session.commanded]
    lab.session.close()


def test_an_aborted_session_stays_aborted_when_started_again(setup, tmp_path):
    req, pb, _ = setup
    lab = build_lab(req, tmp_path / "log", problem=pb, autostart=False)
    with api(lab) as client:
        assert client.post("/frames", content=b"nonsense").status_code == 400
        assert client.post("/control/abort").json()["status"] == "aborted"
        assert client.get("/command").json()["command"] == "stop"
        assert client.post("/control/resume").status_code == 409
    lab.session.close()
    again = build_lab(req, tmp_path / "log", problem=pb, autostart=False)
    st = again.session.state()
    assert st["status"] == "aborted" and st["resumed"] and st["rejected"] == 1
    assert again.session.command()["command"] == "stop"
    again.session.close()
