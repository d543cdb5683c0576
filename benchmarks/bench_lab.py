"""Benchmark of the lab session server. Run: `.venv/bin/python benchmarks/bench_lab.py [--skip-session]`.

Prints two tables.

1. **Frames under load**: a `paddlebot lab` server (its own process, as in a lab) for 10 robots (the
   paper's three designs at stiffnesses x0.6 ... x1.6, coarse model), a tracker in this process
   posting one frame of all 10 robots per request at 30 frames/s for ``--seconds`` of real time,
   and 3 dashboards open meanwhile (each: the server-sent events stream, and GET /dashboard once a
   second, as the page does). Rows: latency of POST /frames (p50, p95, p99, max, ms), frames posted,
   accepted and logged (positions.csv rows / 10). Targets: p95 <= 50 ms, no frame dropped.
2. **A simulated session against the batch loop** (unless ``--skip-session``): the paper's Sec 2.5
   signed-axes request (default model, 20 % scatter, 2 um noise, seed 0) as a lab session with the
   simulated rig at ``--speedup`` (default 1000) and as fast as it goes (0), against the batch closed
   loop (control.closedloop.controller.run_closed_loop) on a plant of the same seed: wall time,
   drive-clock time, phases, status; the ratio to the batch loop.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import httpx
import numpy as np
from rich.console import Console
from rich.table import Table

ROOT = Path(__file__).resolve().parents[1]
EX = ROOT / "examples" / "robots"

_SERVER = textwrap.dedent("""
    import sys
    from pathlib import Path
    from paddlebot.configfiles import load_robot
    from paddlebot.control.closedloop.montecarlo import problem_from_request
    from paddlebot.lab.serve import build_lab, serve
    from paddlebot.params import SolverSettings
    from paddlebot.studies.speedmap import speed_map
    req, cache, log, port = Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3]), int(sys.argv[4])
    coarse = SolverSettings(accuracy="fixed", segments=16, steps_per_stroke=16)
    fn = lambda cp, f, field=None: speed_map(load_robot(cp), f, field=field, settings=coarse, client="serial",
                                             cache_dir=cache)
    pb = problem_from_request(req, fn, 10e-3, 0)
    pb.solver = coarse
    serve(build_lab(req, log, problem=pb, autostart=False, token="bench-lab-session-token"), port=port, say=lambda m: print(m, flush=True))
""")
_TOKEN = "bench-lab-session-token"  # the server's above: the tracker, the driver and the dashboards send it


def _ten_robot_request(d: Path) -> Path:
    from paddlebot.configfiles import load_robot
    from paddlebot.params import set_dotted
    from paddlebot.workflows.design import write_robot_toml

    rng = np.random.default_rng(0)
    text = ""
    for k, factor in enumerate(np.linspace(0.6, 1.6, 10)):
        base = load_robot(EX / f"robot{k % 3 + 1}.toml")
        r = set_dotted(base, "cilium.youngs_modulus_Pa", float(base.cilium.youngs_modulus_Pa) * float(factor))
        path = write_robot_toml(r, d / f"r{k}.toml")
        start = np.array([k * 0.6, 0.0, 0.0])
        target = start + rng.uniform(-0.2, 0.2, 3)
        text += (f'[[robots]]\nname = "r{k}"\nconfig = "{path.as_posix()}"\nstart_mm = {start.tolist()}\n'
                 f'target_mm = {target.tolist()}\n')
    text += ('[planner]\ndirections = "signed-axes"\nwhole_cycles = true\nposition_tol_m = 10e-6\n'
             '[planner.frequencies_Hz]\nmin = 0.5\nmax = 20.0\ncount = 24\n')
    req = d / "ten.toml"
    req.write_text(text)
    return req


def _next_command(client: httpx.Client, after: int) -> dict | None:
    """Wait for a play command after index ``after`` (None: the session stopped)."""
    while True:
        cmd = client.get("/command").json()
        if cmd["command"] == "stop":
            return None
        if cmd["command"] == "play" and cmd["index"] > after:
            return cmd
        time.sleep(0.01)


def _percentile(v: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(v), q))


def frames_under_load(seconds: float, dashboards: int = 3, rate: float = 30.0) -> dict:
    d = Path(tempfile.mkdtemp(prefix="bench_lab_"))
    req = _ten_robot_request(d)
    (d / "server.py").write_text(_SERVER)
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    url = f"http://127.0.0.1:{port}"
    proc = subprocess.Popen([sys.executable, str(d / "server.py"), str(req), str(d / "cache"), str(d / "log"), str(port)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        auth = {"Authorization": f"Bearer {_TOKEN}"}
        client = httpx.Client(base_url=url, timeout=10.0, headers=auth)
        deadline = time.monotonic() + 600
        while time.monotonic() < deadline:
            try:
                st = client.get("/state").json()
                break
            except httpx.HTTPError:
                time.sleep(0.5)
        robots = st["robots"]
        at = np.zeros((len(robots), 3))  # the robots stay where they start: the server's work is the same
        at[:, 0] = np.arange(len(robots)) * 0.6e-3
        frame = lambda t: [{"time_s": t, "robot": r, "x_m": p[0], "y_m": p[1], "z_m": p[2]}
                           for r, p in zip(robots, at)]
        for k in range(10):
            client.post("/frames", json=frame(-1.0 + k * 0.1))
        client.post("/control/start", json={})
        cmd = _next_command(client, -1)
        stop = threading.Event()
        fetched = [0] * dashboards

        def dashboard(i: int) -> None:
            c = httpx.Client(base_url=url, timeout=10.0, headers=auth)
            with c.stream("GET", "/events") as ev:
                last = 0.0
                for _ in ev.iter_lines():
                    if stop.is_set():
                        return
                    if time.monotonic() - last >= 1.0:
                        c.get("/dashboard").raise_for_status()
                        fetched[i] += 1
                        last = time.monotonic()

        threads = [threading.Thread(target=dashboard, args=(i,), daemon=True) for i in range(dashboards)]
        for th in threads:
            th.start()
        lat, accepted, posted, phases = [], 0, 0, 1
        t0 = time.monotonic()
        clock = cmd["start_s"]  # the drive clock: it stops at a phase's end until the next phase is commanded
        for k in range(int(seconds * rate)):
            time.sleep(max(0.0, t0 + k / rate - time.monotonic()))
            clock = min(clock + 1.0 / rate, cmd["end_s"])
            a = time.perf_counter()
            r = client.post("/frames", content=json.dumps(frame(clock)), headers={"content-type": "application/json"})
            lat.append((time.perf_counter() - a) * 1e3)
            posted += 1
            accepted += r.status_code == 200
            if clock >= cmd["end_s"]:
                cmd = _next_command(client, cmd["index"])
                if cmd is None:
                    break
                phases += 1
        stop.set()
        time.sleep(0.5)
    finally:
        proc.terminate()
        proc.wait(10)
    with open(d / "log" / "positions.csv", newline="") as fh:
        logged = sum(1 for row in csv.DictReader(fh) if float(row["time_s"]) > 0) / len(robots)
    return {"phases": phases, "p50": _percentile(lat, 50), "p95": _percentile(lat, 95), "p99": _percentile(lat, 99), "max": max(lat),
            "posted": posted, "accepted": accepted, "logged": logged, "fetches": sum(fetched),
            "robots": len(robots), "seconds": seconds}


def session_against_batch(speedups: list[float], seed: int = 0) -> list[dict]:
    from paddlebot.control.closedloop.controller import run_closed_loop
    from paddlebot.control.closedloop.montecarlo import (
        Case,
        problem_from_request,
        trial_plant,
    )
    from paddlebot.control.openloop.request import load_plan_request
    from paddlebot.lab.serve import SimulationOptions, build_lab
    from paddlebot.workflows.plan import request_speed_map_fn

    req = ROOT / "examples" / "plans" / "paper_sec25_signed.toml"
    pb = problem_from_request(req, request_speed_map_fn(load_plan_request(req)[0], "serial"), 10e-3, 0)
    rows = []
    sim = SimulationOptions(scatter=0.2, noise_m=2e-6, seed=seed)
    from dataclasses import replace

    ctl = replace(pb.controller, noise_m=sim.noise_m)
    t0 = time.perf_counter()
    res = run_closed_loop(trial_plant(pb, Case("lab", sim.scatter, sim.noise_m), seed), pb.robots, pb.maps, pb.targets_m,
                          ctl, solver=pb.solver)
    batch = time.perf_counter() - t0
    rows.append({"run": "batch closed loop", "wall": batch, "clock_h": res.total_time_s / 3600,
                 "phases": len(res.executed.phases), "status": res.status})
    for sp in speedups:
        with tempfile.TemporaryDirectory() as d:
            lab = build_lab(req, Path(d) / "log", simulate=replace(sim, speedup=sp), problem=pb)
            t0 = time.perf_counter()
            lab.start()
            lab.session.wait()
            wall = time.perf_counter() - t0
            st = lab.session.state()
            lab.session.close()
        rows.append({"run": f"lab session, speedup {sp:g}" if sp else "lab session, as fast as it goes", "wall": wall,
                     "clock_h": st["program_end_s"] / 3600, "phases": st["phases_commanded"], "status": st["status"]})
    for r in rows:
        r["ratio"] = r["wall"] / batch
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=20.0, help="real seconds of tracking at 30 frames/s")
    ap.add_argument("--speedup", type=float, default=1000.0)
    ap.add_argument("--skip-session", action="store_true", help="only the frames-under-load table")
    args = ap.parse_args()
    con = Console()
    r = frames_under_load(args.seconds)
    t = Table(title=f"POST /frames: {r['robots']} robots at 30 frames/s for {r['seconds']:g} s, 3 dashboards open "
                    f"(server in its own process)")
    for c in ("p50 (ms)", "p95 (ms)", "p99 (ms)", "max (ms)", "frames posted", "accepted", "logged", "phases",
              "dashboard fetches"):
        t.add_column(c, justify="right")
    t.add_row(*(f"{r[k]:.2f}" for k in ("p50", "p95", "p99", "max")), str(r["posted"]), str(r["accepted"]),
              f"{r['logged']:g}", str(r["phases"]), str(r["fetches"]))
    con.print(t)
    if args.skip_session:
        return
    rows = session_against_batch([args.speedup, 0.0])
    t = Table(title="Sec 2.5 signed-axes request, 20 % scatter, seed 0: lab session against the batch closed loop")
    for c in ("run", "wall (s)", "drive clock (h)", "phases", "status", "wall / batch"):
        t.add_column(c, justify="right")
    for r in rows:
        t.add_row(r["run"], f"{r['wall']:.1f}", f"{r['clock_h']:.2f}", str(r["phases"]), r["status"], f"{r['ratio']:.2f}")
    con.print(t)


if __name__ == "__main__":
    main()
