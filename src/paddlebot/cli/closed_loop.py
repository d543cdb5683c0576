"""Commands of the closed loop: ``control`` (Monte Carlo trials) and ``lab`` (a live session server)."""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import List, Optional

import typer
from rich.table import Table

from .. import units
from ..errors import ConfigError
from .common import app, checked_dir, cluster_errors, cluster_options, console, fail, one_line_warnings


@app.command()
def control(
    request_toml: Path = typer.Argument(..., help="plan request (TOML)"),
    trials: int = typer.Option(20, "--trials", help="seeded trials per case"),
    scatter: str = typer.Option("0.2", "--scatter", help="fabrication scatter (cv), one case per comma-separated value"),
    noise_um: float = typer.Option(2.0, "--noise-um", help="tracker noise, sd per coordinate (um)"),
    systematic: bool = typer.Option(False, "--systematic", help="add a case: each robot's speed x a smooth factor in [0.6, 2]"),
    frame_rate: float = typer.Option(0.1, "--frame-rate", help="tracker frames per second (phase-locked)"),
    seed: int = typer.Option(0, "--seed", help="base seed of the trials"),
    margin_mm: float = typer.Option(10.0, "--workspace-margin-mm", help="workspace box: the nominal path +- this"),
    oracle: int = typer.Option(50, "--oracle-frequencies", help="plan on the true maps at this many frequencies (0: no)"),
    out: Path = typer.Option(Path("out/control"), "--out", help="output directory"),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Dask scheduler address"),
    workers: Optional[int] = typer.Option(None, "--workers", help="local worker processes"),
    serial: bool = typer.Option(False, "--serial", help="run the trials in this process (no Dask)"),
) -> None:
    """Closed-loop control in simulation: Monte Carlo of closed against open loop; writes figures, a table, control.md."""
    import sys

    from ..cluster import dask_client
    from ..control.closedloop.problem import Case, ControlRequestError, load_closed_loop_request
    from ..control.openloop.planner import InfeasiblePlanError
    from ..studies.speedmap import SpeedMapError
    from ..workflows.closed_loop import run_control_request

    try:
        levels = [float(v) for v in scatter.split(",")]
    except ValueError:
        fail(f"--scatter {scatter!r}: give coefficients of variation, e.g. 0.2 or 0,0.1,0.2")
    if any(not (0 <= v <= 2) for v in levels):
        fail(f"--scatter {scatter}: each coefficient of variation must lie in [0, 2]")
    if trials < 1:
        fail(f"--trials {trials}: must be >= 1")
    if not (0 <= noise_um <= 1e4):
        fail(f"--noise-um {noise_um:g}: must lie in [0, 10000] um")
    if not (0 < frame_rate <= 1e3):
        fail(f"--frame-rate {frame_rate:g}: must lie in (0, 1000] frames per second")
    if not (0 <= margin_mm <= 1e3):
        fail(f"--workspace-margin-mm {margin_mm:g}: must lie in [0, 1000] mm")
    if not (oracle == 0 or 2 <= oracle <= 1000):
        fail(f"--oracle-frequencies {oracle}: 0 (no oracle) or 2-1000")
    if seed < 0:
        fail(f"--seed {seed}: must be >= 0")
    from ..workflows import hydro

    cluster_options(scheduler, workers)
    try:  # the request and every robot (and coil) file it names, before a cluster is started
        load_closed_loop_request(request_toml)
        robots = hydro.request_robots_checked(request_toml, "control")
    except (ConfigError, ControlRequestError) as e:
        fail(str(e))
    cases = [Case(f"scatter {v:.0%}", v, units.from_um(noise_um), frame_rate_Hz=frame_rate) for v in levels]
    if systematic:
        cases.append(Case("systematic factor 0.6-2", 0.0, units.from_um(noise_um), factor_range=(0.6, 2.0),
                          frame_rate_Hz=frame_rate, time_target=2.0))
    checked_dir(out, create=False)
    cluster = contextlib.nullcontext(None) if serial else dask_client(scheduler, workers)
    with cluster_errors(), one_line_warnings(), cluster as client:
        checked_dir(out)  # once the scheduler answered
        console.print(hydro.describe(robots), soft_wrap=True, markup=False)
        try:
            res = run_control_request(request_toml, out, None,
                                      cases=cases, trials=trials, seed=seed, client=client, oracle_frequencies=oracle,
                                      workspace_margin_m=units.from_mm(margin_mm), command="paddlebot " + " ".join(sys.argv[1:]),
                                      log=lambda m: console.log(m))
        except (ConfigError, ControlRequestError, InfeasiblePlanError, SpeedMapError) as e:
            fail(str(e))
    t = Table(title=f"closed against open loop ({trials} trials per case)")
    for c in ("case", "loop", "all within tol", "in time", "in time x max(nominal, oracle)",
              "median / 95th / max error (um)", "time / nominal (median)"):
        t.add_column(c)
    for r in res["rows"]:
        if r["robot"] == "all":
            closed = r["loop"] == "closed"
            t.add_row(r["case"], r["loop"], f"{r['all_within_tol']:.0%}",
                      f"{r['all_within_tol_in_time']:.0%}" if closed else "-",
                      f"{r['all_within_tol_in_oracle_time']:.0%}" if closed else "-",
                      f"{r['median_um']:.3g} / {r['p95_um']:.3g} / {r['max_um']:.3g}", f"{r['time_ratio_median']:.2f}")
    console.print(t)
    console.print(f"wrote {res['files']['control_md']} (figures and tables beside it)")


@app.command()
def lab(
    request_toml: Path = typer.Argument(..., help="plan request (TOML)"),
    simulate: bool = typer.Option(False, "--simulate", help="a simulated rig plays the coil driver and the tracker"),
    scatter: float = typer.Option(0.2, "--scatter", help="simulated robots: fabrication scatter (cv)"),
    noise_um: float = typer.Option(2.0, "--noise-um", help="tracker noise, sd per coordinate (um): the simulated "
                                   "tracker's, and what the estimator assumes"),
    speedup: float = typer.Option(1000.0, "--speedup", help="simulated rig: x real time (0: as fast as it goes)"),
    frame_rate: float = typer.Option(0.1, "--frame-rate", help="simulated tracker: frames per second (phase-locked)"),
    seed: int = typer.Option(0, "--seed", help="simulated robots and noise"),
    outliers: float = typer.Option(0.0, "--outliers", help="simulated tracker: fraction of robot-frames mis-detected "
                                   "300 um off"),
    missing: float = typer.Option(0.0, "--missing", help="simulated tracker: fraction of robot-frames lost (bursts of 3)"),
    drift_um_s: float = typer.Option(0.0, "--drift-um-s", help="simulated fluid: a common drift of every robot (um/s; "
                                     "0.002 is slow)"),
    host: str = typer.Option("127.0.0.1", "--host", help="bind address (beyond the loopback every request needs the "
                             "token)"),
    port: int = typer.Option(8050, "--port", help="TCP port"),
    token: Optional[str] = typer.Option(None, "--token", envvar="PADDLEBOT_LAB_TOKEN", show_default=False,
                                        help="the session token (default: a fresh random one, printed at the start)"),
    allow_host: Optional[List[str]] = typer.Option(None, "--allow-host", help="another name of this server that "
                                                   "requests may give as Host (repeatable)"),
    max_body_mb: float = typer.Option(2.0, "--max-body-mb", help="the largest request body (MB; 413 beyond)"),
    max_rows: int = typer.Option(10_000, "--max-rows", help="the most rows one POST /frames may carry (413 beyond)"),
    log: Path = typer.Option(Path("out/lab"), "--log", help="session log directory (an existing one is resumed)"),
    autostart: Optional[bool] = typer.Option(None, "--autostart/--no-autostart",
                                             help="start once every robot is seen at rest (default: with --simulate)"),
    margin_mm: float = typer.Option(10.0, "--workspace-margin-mm", help="workspace box: the nominal path +- this"),
    exit_when_done: bool = typer.Option(False, "--exit-when-done", help="stop serving once the session is over "
                                        "(exit 0 when it converged, 1 otherwise)"),
) -> None:
    """A live closed-loop session: tracker and coil driver over HTTP, a browser dashboard, a resumable log."""
    from ..control.closedloop.problem import ControlRequestError
    from ..control.openloop.planner import InfeasiblePlanError
    from ..lab.guard import Limits
    from ..lab.serve import SimulationOptions, build_lab, serve
    from ..lab.session import LogMismatchError, check_log_dir
    from ..studies.speedmap import SpeedMapError

    if not (0 <= scatter <= 2):
        fail(f"--scatter {scatter:g}: a coefficient of variation in [0, 2]")
    if not (0 <= noise_um <= 1e4):
        fail(f"--noise-um {noise_um:g}: must lie in [0, 10000] um")
    if not (speedup == 0 or 0 < speedup <= 1e7):
        fail(f"--speedup {speedup:g}: x real time in (0, 1e7], or 0 (as fast as it goes)")
    if not (0 < frame_rate <= 1e3):
        fail(f"--frame-rate {frame_rate:g}: must lie in (0, 1000] frames per second")
    if seed < 0:
        fail(f"--seed {seed}: must be >= 0")
    if not (0 < port < 65536):
        fail(f"--port {port}: must lie in 1-65535")
    import re

    if token is not None and not re.fullmatch(r"[A-Za-z0-9._~-]{16,200}", token):
        fail("--token: 16-200 characters of A-Z, a-z, 0-9 and . _ ~ - (the value is not shown)")
    for name in allow_host or []:
        if not re.fullmatch(r"[A-Za-z0-9.-]{1,253}|\[[0-9A-Fa-f:.]+\]", name):
            fail(f"--allow-host {name!r}: a host name (letters, digits, '.', '-') or a bracketed IPv6 address")
    if not (0.001 <= max_body_mb <= 1000):
        fail(f"--max-body-mb {max_body_mb:g}: must lie in [0.001, 1000] MB")
    if not (1 <= max_rows <= 10_000_000):
        fail(f"--max-rows {max_rows}: must lie in 1-10000000")
    if not (0 <= margin_mm <= 1e3):
        fail(f"--workspace-margin-mm {margin_mm:g}: must lie in [0, 1000] mm")
    from ..control.closedloop.problem import load_closed_loop_request
    from ..workflows import hydro

    try:  # the request and every robot file it names, before any computing
        load_closed_loop_request(request_toml)
        robots = hydro.request_robots_checked(request_toml, "lab")
    except (ConfigError, ControlRequestError) as e:
        fail(str(e))
    import socket

    try:  # the address, before the speed maps are computed
        with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as sock:
            sock.bind((host, port))
    except OSError as e:
        fail(f"--host {host} --port {port}: cannot serve there ({e.strerror or e})")
    checked_dir(log, "--log")
    try:  # a log that is not a session's (before the speed maps are computed)
        check_log_dir(log)
    except LogMismatchError as e:
        fail(str(e))
    for name, v in (("--outliers", outliers), ("--missing", missing)):
        if not (0 <= v < 0.5):
            fail(f"{name} {v:g}: a fraction of robot-frames in [0, 0.5)")
    if not (0 <= drift_um_s < 10):
        fail(f"--drift-um-s {drift_um_s:g}: must lie in [0, 10) um/s")
    from ..control.closedloop.tracks import TrackFaults

    faults = TrackFaults(outlier_frac=outliers, missing_frac=missing, drift_m_s=units.from_um(drift_um_s))
    sim = (SimulationOptions(scatter, units.from_um(noise_um), frame_rate, seed, speedup, None if faults.none else faults)
           if simulate else None)
    console.print(hydro.describe(robots), soft_wrap=True, markup=False)
    with one_line_warnings():
        try:
            console.log("speed maps and the nominal plan")
            built = build_lab(request_toml, log, simulate=sim, host=host, autostart=autostart,
                              workspace_margin_m=units.from_mm(margin_mm), noise_m=units.from_um(noise_um),
                              token=token, allow_hosts=tuple(allow_host or ()),
                              limits=Limits(max_body_bytes=int(max_body_mb * 1e6), max_rows=max_rows))
        except (ConfigError, ControlRequestError, InfeasiblePlanError, SpeedMapError, LogMismatchError) as e:
            fail(str(e))
        if built.session.resumed:
            console.print(f"resuming the session in {log}: {len(built.session.store)} frames, "
                          f"{len(built.session.logged)} phases logged", soft_wrap=True, markup=False)
        try:
            status = serve(built, host, port, say=lambda m: console.print(m, soft_wrap=True, markup=False),
                           exit_when_done=exit_when_done)
        except OSError as e:
            fail(f"--host {host} --port {port}: {e.strerror or e}")
    st = built.session.state()
    errs = ", ".join(f"{n} {units.um(e):.3g}" for n, e in st["errors_m"].items() if e is not None)
    console.print(f"session {status} ({st['reason']}) after {st['program_end_s'] / 3600:.3g} h of drive, "
                  f"{st['phases_commanded']} phases; estimated errors (um): {errs}; log: {log}", soft_wrap=True,
                  markup=False)
    if exit_when_done and status != "converged":
        raise typer.Exit(1)
