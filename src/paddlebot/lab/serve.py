"""`paddlebot lab`: a lab session from a PLAN_REQUEST, on a real or a simulated rig, served over HTTP.

:func:`build_lab` makes the closed loop's problem of the request (its speed maps, nominal plan and
workspace box, as `paddlebot control` does), the :class:`~.session.LabSession` on ``log_dir``
(resumed when it holds one), and with ``simulate`` the :class:`~.rig.SimulatedRig`; :func:`serve`
starts the controller and the rig and runs the app on uvicorn until interrupted.

*Decision:* a session always has a token (random, or ``--token``), on the loopback too: a web page
the operator visits can send requests to 127.0.0.1, so the loopback is no boundary for a browser
(docs/lab.md, Security). The terminal prints it for the tracker and the driver; the dashboard page
is given it by the server.
"""

from __future__ import annotations

import logging
import secrets
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..control.closedloop.problem import (
    Case,
    Problem,
    problem_from_request,
    trial_plant,
)
from ..control.closedloop.tracks import TrackFaults
from ..control.openloop.coil_export import coil_phase_table
from ..control.openloop.plan import Phase, Plan
from ..control.openloop.request import load_plan_request
from ..workflows.plan import request_speed_map_fn
from .app import create_app
from .guard import LOOPBACK, Limits
from .rig import SimulatedRig
from .session import LabSession

__all__ = ["SimulationOptions", "Lab", "build_lab", "serve", "LOOPBACK"]


@dataclass(frozen=True)
class SimulationOptions:
    """The simulated rig (SI units): fabrication scatter (cv), tracker noise, frame rate, seed, speedup."""

    scatter: float = 0.2
    noise_m: float = 2e-6
    frame_rate_Hz: float = 0.1
    seed: int = 0
    speedup: float = 1000.0
    faults: TrackFaults | None = None  # mis-detections, lost robots, a common drift (None: clean tracks)

    def key(self) -> dict:
        """What a resumed simulation must share with the logged one (not the speedup)."""
        return {"scatter": self.scatter, "noise_m": self.noise_m, "frame_rate_Hz": self.frame_rate_Hz,
                "seed": self.seed, "faults": repr(self.faults)}


@dataclass
class Lab:
    session: LabSession
    rig: SimulatedRig | None
    token: str  # the session token: state-changing requests (beyond the loopback every request) need it
    app: Any

    def start(self) -> None:
        self.session.start_controller()
        if self.rig is not None:
            self.rig.start()


def _coil_rows(problem: Problem) -> Callable[[Phase], dict] | None:
    if problem.coils is None:
        return None
    system = problem.coils.system

    def rows(ph: Phase) -> dict:
        r = coil_phase_table(Plan(phases=[ph], robots=problem.names), system)[0]
        return {k: r[k] for k in ("axis", "sign", "current_A", "peak_voltage_V", "rise_ms", "current_limit_A",
                                  "voltage_limit_V")}

    return rows


def build_lab(request_path: str | Path, log_dir: str | Path, *, simulate: SimulationOptions | None = None,
              host: str = "127.0.0.1", autostart: bool | None = None, speed_map_fn: Any = None,
              problem: Problem | None = None, workspace_margin_m: float = 10e-3, noise_m: float = 2e-6,
              token: str | None = None, allow_hosts: tuple[str, ...] = (), limits: Limits = Limits()) -> Lab:
    """The session, its rig (with ``simulate``), the token (``token``, or a fresh random one) and the
    app (guard.Guard: ``host``, ``allow_hosts``, ``limits``). A simulated session starts by itself
    (``autostart`` None: when simulating). ``noise_m``: the tracker's noise the estimator assumes (sd
    per coordinate, m; simulating: the rig's)."""
    if problem is None:
        req = load_plan_request(request_path)[0]
        problem = problem_from_request(request_path, speed_map_fn or request_speed_map_fn(req, "serial"),
                                       workspace_margin_m, oracle_frequencies=0)
    key = {"simulation": simulate.key() if simulate is not None else None}
    twin_field = None if problem.coils is None else problem.coils.centre_field
    noise = simulate.noise_m if simulate is not None else noise_m
    problem = replace(problem, controller=replace(problem.controller, noise_m=max(noise, 1e-9)))
    autostart = simulate is not None if autostart is None else autostart
    session = LabSession(problem, log_dir, key_extra=key, coil_rows=_coil_rows(problem),
                         autostart=autostart and simulate is None, twin_field=twin_field)
    rig = None
    extra = None
    if simulate is not None:
        faults = None if simulate.faults is None or simulate.faults.none else simulate.faults
        plant = trial_plant(problem, Case("lab", simulate.scatter, simulate.noise_m, frame_rate_Hz=simulate.frame_rate_Hz,
                                          faults=faults), simulate.seed)
        rig = SimulatedRig(session, plant, simulate.speedup, autostart=autostart)

        def extra() -> dict:  # the simulation's truth where the estimate is, for the people watching (no decision reads it)
            true = rig.true_positions_at(session.state()["estimate_time_s"])
            if true is None:
                return {}
            return {"true_errors_m": dict(zip(session.robots, np.linalg.norm(true - session.targets_m, axis=1).tolist())),
                    "true_position_m": dict(zip(session.robots, true.tolist()))}

    token = token or secrets.token_urlsafe(16)  # 128 bits
    return Lab(session, rig, token, create_app(session, token, extra, bind_host=host, allow_hosts=tuple(allow_hosts),
                                               limits=limits))


class RepeatsBounded(logging.Filter):
    """Each message at most ``n`` times on stderr, then one line saying so: uvicorn warns once per
    malformed HTTP request ("Invalid HTTP request received."), which a looping client repeats forever."""

    def __init__(self, n: int = 20) -> None:
        super().__init__()
        self.n, self.seen = n, {}

    def filter(self, record: logging.LogRecord) -> bool:
        if len(self.seen) > 1000:  # keyed by the format string: uvicorn's are few
            self.seen.clear()
        k = self.seen[record.msg] = self.seen.get(record.msg, 0) + 1
        if k == self.n:
            record.msg, record.args = f"{record.getMessage()} (shown {self.n} times: not shown again)", ()
        return k <= self.n


def serve(lab: Lab, host: str = "127.0.0.1", port: int = 8050, say: Callable[[str], None] = print,
          exit_when_done: bool = False, linger_s: float = 3.0) -> str:
    """Start the controller (and the rig) and serve the app until interrupted (Ctrl-C keeps the log:
    the same --log resumes), or with ``exit_when_done`` until ``linger_s`` after the session is over
    (the dashboards' last update). Returns the session's status."""
    import uvicorn

    server = uvicorn.Server(uvicorn.Config(lab.app, host=host, port=port, log_level="warning",
                                           timeout_graceful_shutdown=2))
    quiet = logging.getLogger("uvicorn.error")  # after the Config, which configures uvicorn's logging
    if not any(isinstance(f, RepeatsBounded) for f in quiet.filters):
        quiet.addFilter(RepeatsBounded())
    lab.start()
    if host in LOOPBACK:  # the page is given the token by the server
        say(f"dashboard: http://localhost:{port}/")
    else:
        say(f"dashboard: http://{host}:{port}/?token={lab.token}")
    say(f"token: {lab.token} (the tracker and the coil driver send Authorization: Bearer TOKEN)")
    def watch() -> None:  # the terminal says when the session is over, not only the dashboard
        lab.session.wait()
        if not exit_when_done:
            st = lab.session.state()
            why = f" ({st['reason']})" if st["reason"] not in ("", st["status"]) else ""
            say(f"session {st['status']}{why} after {st['program_end_s'] / 3600:.3g} h of drive, "
                f"{st['phases_commanded']} phases; the dashboard stays up until Ctrl-C")
            return
        time.sleep(linger_s)
        server.should_exit = True

    threading.Thread(target=watch, name="paddlebot-lab-watch", daemon=True).start()
    server.run()
    if not server.started:
        raise OSError(f"cannot serve on {host}:{port} (in use, or not an address of this machine)")
    return lab.session.status
