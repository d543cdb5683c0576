"""A live lab session: the closed loop (control.closedloop.controller) driven by a tracker and a coil driver.

:class:`LabSession` runs :func:`~paddlebot.control.closedloop.controller.run_closed_loop` in a thread on
a plant whose ``apply(phase)`` publishes the phase as the driver's next command and returns once the
tracker's frames reach the phase's end (docs/lab.md):

- the tracker posts frames (:meth:`LabSession.post_frames`, checked by :func:`~.frames.parse_frames`);
- the coil driver asks for the command (:meth:`LabSession.command`: play phase k, hold, or stop);
- the people watching start, pause (at the next phase boundary: a phase in play plays out, whole
  cycles, phase-continuous), resume or abort it, and read :meth:`LabSession.state`.

Nothing is lost: every accepted frame is appended to ``positions.csv`` (flushed before the tracker
hears "accepted"), every commanded phase to ``phase_table.csv`` (rewritten atomically) before the
driver can read it, every start / pause / resume / abort / end to ``events.jsonl``, every refused
request to ``rejected.csv`` (bounded: rejects.RejectLog). A session started again on the same log
directory reads them back: the controller, being deterministic, makes the logged decisions again on the logged frames (each
checked against the log: ``ReplayMismatchError`` otherwise), so no phase is commanded twice, and
carries on live from the phase that was in play.
"""

from __future__ import annotations

import csv
import json
import math
import os
import threading
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from ..control.closedloop.controller import run_closed_loop
from ..control.closedloop.problem import Problem, problem_key
from ..control.closedloop.plant import (
    POSITION_COLUMNS,
    Observation,
    ReplayMismatchError,
    append_positions,
    read_phase_table,
    read_positions,
)
from ..control.openloop.export import write_phase_table
from ..control.openloop.plan import Phase, Plan
from ..speedmap_format import read_speed_surface
from .frames import MAX_ROWS, TIME_EPS_S, Frame, FrameError, FrameStore, parse_frames
from .rejects import REJECTED_LOG_ROWS, RejectLog
from .rejects import wall_now as _now

__all__ = ["LabSession", "SessionAborted", "LogMismatchError", "check_log_dir", "LOG_FILES", "STATUSES", "AUTOSTART_FRAMES"]

#: running: playing; paused: holding at a phase boundary; converged: every robot within the tolerance;
#: aborted: by a person; stopped: the safety check turned the field off; ended: the loop gave up
#: (time budget, step limit, infeasible); waiting: for the start; error: the session could not go on.
STATUSES = ("waiting", "running", "paused", "converged", "aborted", "stopped", "ended", "error")
_OUTSIDE_STOP_ROWS = 30  # this many refused rows in a row of one robot outside the workspace: stop the field
#: --autostart with a real tracker: the session starts once every robot was seen at rest this many times
AUTOSTART_FRAMES = 10
_TRACK_POINTS = 4000  # the dashboard's tracked positions: the latest this many frames (and every phase end)


class SessionAborted(Exception):
    """The session was aborted or stopped while the controller waited."""


class LogMismatchError(ValueError):
    """A log directory that holds another session (request, settings or simulation), or is no session's log."""


#: A session log's files: a directory holding any of the others without ``session.json`` is not one.
LOG_FILES = ("session.json", "positions.csv", "phase_table.csv", "events.jsonl", "rejected.csv")


def check_log_dir(log_dir: str | Path) -> dict | None:
    """The logged session's ``session.json`` (None: no session logged there yet), or
    :class:`LogMismatchError` in one line when ``log_dir`` is not a session log: its ``session.json``
    is not one's, or it holds files of the log's names without one (a user's own files, which a
    session would append to)."""
    d = Path(log_dir)
    meta = d / LOG_FILES[0]
    new = "give a new --log directory to start a new session"
    if meta.exists():
        try:
            old = json.loads(meta.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError) as err:
            why = err.strerror if isinstance(err, OSError) else f"not JSON: {' '.join(str(err).split())}"
            raise LogMismatchError(f"--log {d}: {meta.name} is not a session log's ({why}); {new}") from None
        if not isinstance(old, dict) or not isinstance(old.get("key"), dict):
            raise LogMismatchError(f"--log {d}: {meta.name} is not a session log's (no session key in it); {new}")
        return old
    found = [n for n in LOG_FILES[1:] if (d / n).exists()]
    if found:
        raise LogMismatchError(f"--log {d}: holds {', '.join(found)} but no {meta.name}, so it is not a session log; "
                               f"{new} (or the directory of a logged session to resume it)")
    return None


@dataclass
class _Live:
    """What the dashboard shows, filled by the controller's observer (SI units)."""

    points: list[dict] = field(default_factory=list)  # per step: time_s, estimate, sd
    plan_ahead: list[list[list[float]]] = field(default_factory=list)  # per robot: positions along the plan
    maps: list[dict] = field(default_factory=list)  # per robot: learned mean and sd, [slice][frequency] on the nominal grid
    measured: list[list[list[float]]] = field(default_factory=list)  # per robot: (f Hz, U m/s, sd m/s, slice index)
    plan_time_s: float = math.nan
    first_plan_time_s: float = math.nan
    plans_cut: int = 0  # re-plans whose MILP stopped at its time limit (not repeatable on a resume)


class LabSession:
    """One closed-loop session on a real or simulated rig (module docstring).

    ``problem``: the closed loop's problem (control.closedloop.problem.problem_from_request);
    ``log_dir``: the session's files (resumed when they exist); ``key_extra``: whatever else must
    match for a resume (e.g. the simulation's options); ``coil_rows(phase)``: per-axis currents and
    voltages of a phase for the driver (None: no coil system)."""

    def __init__(self, problem: Problem, log_dir: str | Path, *, key_extra: dict | None = None,
                 coil_rows: Callable[[Phase], dict] | None = None, autostart: bool = False,
                 solver: Any = None, twin_field: Callable[[Phase], Any] | None = None,
                 max_rejected_rows: int = REJECTED_LOG_ROWS) -> None:
        self.problem = problem
        self.robots = list(problem.names)
        self.targets_m = np.asarray(problem.targets_m, float)
        self.tolerance_m = float(problem.controller.tolerance_m)
        ws = problem.controller.workspace_m
        self.box_m = None if ws is None else (np.asarray(ws[0], float), np.asarray(ws[1], float))
        self.coil_rows = coil_rows
        self.autostart = autostart
        self.solver, self.twin_field = solver or problem.solver, twin_field
        self.dir = Path(log_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.cv = threading.Condition()
        self.store = FrameStore(self.robots)
        self.status, self.reason = "waiting", ""
        self.started = False
        self.pause_wanted = False
        self.commanded: list[Phase] = []
        self.logged: list[Phase] = []
        self.current: tuple[int, Phase, float, float] | None = None  # (index, phase, start s, end s)
        self.t_end = 0.0  # the commanded program's end (s, drive clock)
        self.version = 0  # bumped on every change the dashboard shows
        self.outside_rows = np.zeros(len(self.robots), dtype=int)
        self.live = _Live()
        self.result: Any = None
        self._track: list[tuple[float, np.ndarray]] = []
        self._thread: threading.Thread | None = None
        self._coils_of: tuple[int, dict | None] = (-1, None)  # the current phase's coil rows (index, rows)
        self._nominal_maps = _nominal_maps(problem)  # the dashboard's, fixed
        self.resumed = self._open_log({"problem": problem_key(problem), "robots": self.robots, **(key_extra or {})})
        self.rejects = RejectLog(self.dir, max_rejected_rows)  # every refused request (bounded log)

    # ------------------------------------------------------------------ the log
    def _open_log(self, key: dict) -> bool:
        meta, pos, table, events = (self.dir / n for n in ("session.json", "positions.csv", "phase_table.csv", "events.jsonl"))
        old = check_log_dir(self.dir)
        resumed = old is not None
        ended = None
        if old is not None:
            if old.get("key") != key:
                diff = sorted(k for k in set(key) | set(old.get("key", {})) if key.get(k) != old.get("key", {}).get(k))
                raise LogMismatchError(f"--log {self.dir}: holds a session of another {', '.join(diff)}; give a new "
                                       f"--log directory to start a new session")
            if pos.exists():
                _, t, p = read_positions(pos, self.robots)
                for tk, pk in zip(t, p):
                    self.store.add(Frame(float(tk), pk))
                    self._remember(float(tk), pk)
                _truncate_torn_line(pos)
            if table.exists():
                self.logged = read_phase_table(table)
            if events.exists():
                for line in events.read_text().splitlines():
                    try:
                        ev = json.loads(line)
                    except ValueError:
                        continue  # a torn last line
                    if ev.get("event") == "start":
                        self.started = True
                    elif ev.get("event") in ("pause", "resume"):
                        self.pause_wanted = ev["event"] == "pause"
                    elif ev.get("event") in ("abort", "stop"):  # a person's or the safety check's end stands
                        ended = ("aborted", "aborted by the operator") if ev["event"] == "abort" else ("stopped", ev["reason"])
        else:
            meta.write_text(json.dumps({"key": key, "created": _now()}, indent=1))
        new = not pos.exists() or pos.stat().st_size == 0
        self._positions = open(pos, "a", newline="")
        if new:
            csv.writer(self._positions).writerow(POSITION_COLUMNS)
            self._positions.flush()
        self._events = open(events, "a")
        if resumed:
            self._event("resume-log", frames=len(self.store), phases=len(self.logged))
        if self.started:
            self.status = "paused" if self.pause_wanted else "running"
        if ended is not None:
            self.status, self.reason = ended
        return resumed

    def _event(self, event: str, **info: Any) -> None:
        self._events.write(json.dumps({"event": event, "wall": _now(), "time_s": self.t_end, **info}) + "\n")
        self._events.flush()

    @property
    def rejected(self) -> int:
        """Refused requests (rejected.csv, and beyond its cap only counted)."""
        return self.rejects.count

    def _remember(self, t: float, p: np.ndarray) -> None:
        self._track.append((t, p))
        if len(self._track) > 2 * _TRACK_POINTS:
            self._track = self._track[-_TRACK_POINTS:]

    # ------------------------------------------------------------------ the tracker
    def post_frames(self, body: bytes | str, max_rows: int = MAX_ROWS) -> dict:
        """Accept one POST /frames body (frames.parse_frames) or raise FrameError (logged in rejected.csv;
        the session carries on). A frame at ``time_s <= 0`` precedes the first phase (robots at rest)
        and is taken only while the session waits for its start; later frames must lie within the
        commanded program."""
        try:
            frames = parse_frames(body, self.robots, None, max_rows)
            with self.cv:
                for fr in frames:
                    self._check_time(fr)
                outside = self._outside(frames)
                if outside:
                    raise FrameError(422, outside)
                for fr in frames:
                    self.store.add(fr)
                    self._remember(fr.time_s, fr.position_m)
                append_positions(self._positions, self.robots, Observation(np.array([fr.time_s for fr in frames]),
                                                                           np.array([fr.position_m for fr in frames])))
                self.version += 1
                self.cv.notify_all()
            return {"accepted": len(frames), "last_time_s": frames[-1].time_s}
        except FrameError as err:
            self.rejects.reject("POST /frames", err.status, err.reason, body)
            raise

    def _check_time(self, fr: Frame) -> None:
        self.store.check_next(fr.time_s)
        if fr.time_s <= 0 and self.status != "waiting":
            raise FrameError(409, f"time_s = {fr.time_s!r} s: the session is {self.status}; frames at time_s <= 0 "
                                  f"(robots at rest before the first phase) are taken only while it waits for the start")
        if fr.time_s > 0 and fr.time_s > self.t_end + TIME_EPS_S:
            raise FrameError(409, f"time_s = {fr.time_s!r} s lies beyond the commanded program, which ends at "
                                  f"{self.t_end!r} s (time_s is the drive clock: seconds of field played)")

    def _outside(self, frames: Sequence[Frame]) -> str:
        """The reason to refuse frames outside the workspace ('' when inside); a robot refused this way
        ``_OUTSIDE_STOP_ROWS`` times in a row stops the field (the safety check)."""
        if self.box_m is None:
            return ""
        lo, hi = self.box_m
        for fr in frames:
            seen = np.isfinite(fr.position_m[:, 0])
            out = seen & np.any((fr.position_m < lo) | (fr.position_m > hi), axis=1)
            self.outside_rows = np.where(out, self.outside_rows + 1, np.where(seen, 0, self.outside_rows))
            if out.any():
                i = int(np.argmax(out))
                p = fr.position_m[i] * 1e3
                if np.any(self.outside_rows >= _OUTSIDE_STOP_ROWS):
                    self._stop(f"safety: {self.robots[int(np.argmax(self.outside_rows))]} tracked outside the "
                               f"workspace in {_OUTSIDE_STOP_ROWS} frames in a row")
                return (f"{self.robots[i]} at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) mm, time_s = {fr.time_s!r} s, is "
                        f"outside the workspace x [{lo[0] * 1e3:.2f}, {hi[0] * 1e3:.2f}], y [{lo[1] * 1e3:.2f}, "
                        f"{hi[1] * 1e3:.2f}], z [{lo[2] * 1e3:.2f}, {hi[2] * 1e3:.2f}] mm")
        return ""

    # ------------------------------------------------------------------ the driver
    def command(self) -> dict:
        """What the coil driver plays now: ``play`` phase ``index`` (play each index once, from ``start_s``
        on the drive clock), ``hold`` (field off, clock stopped: waiting or paused) or ``stop``."""
        with self.cv:
            if self.status in ("converged", "aborted", "stopped", "ended", "error"):
                return {"command": "stop", "status": self.status, "reason": self.reason}
            if self.current is None:
                why = "paused" if self.status == "paused" else ("waiting for the start" if not self.started
                                                                 else "deciding the next phase")
                return {"command": "hold", "status": self.status, "reason": why}
            k, ph, start, end = self.current
            out = {"command": "play", "status": self.status, "index": k, **_phase_dict(ph), "start_s": start,
                   "end_s": end, "frame_due_s": end}
            if self.coil_rows is not None:
                out["coils"] = self.coil_rows(ph)
            return out

    def wait_for_phase(self, k: int, timeout_s: float | None = None) -> tuple[Phase, float, float] | None:
        """Block until phase k is commanded (its phase, start, end) or the session is over (None)."""
        with self.cv:
            ok = self.cv.wait_for(lambda: len(self.commanded) > k or self.over, timeout_s)
            if not ok or len(self.commanded) <= k:
                return None
            start = sum_durations(self.commanded[:k])
            return self.commanded[k], start, start + self.commanded[k].duration_s

    # ------------------------------------------------------------------ people
    def control(self, action: str) -> dict:
        """start | pause | resume | abort (FrameError 409 when the session is not in a state for it)."""
        with self.cv:
            if action == "start":
                if self.started:
                    raise FrameError(409, f"the session has already started (status {self.status})")
                seen = self.store.seen(0.0)
                if np.any(seen == 0):
                    lost = [n for n, s in zip(self.robots, seen) if s == 0]
                    raise FrameError(409, f"no frame at time_s <= 0 of {', '.join(lost)} yet: the tracker must see every "
                                          f"robot at rest before the first phase")
                self.started, self.status = True, "running"
            elif action in ("pause", "resume"):
                if self.over or not self.started:
                    raise FrameError(409, f"cannot {action}: the session is {self.status}")
                self.pause_wanted = action == "pause"
                self.status = "paused" if self.pause_wanted else "running"
            elif action == "abort":
                if self.over:
                    raise FrameError(409, f"cannot abort: the session is {self.status}")
                self.status, self.reason = "aborted", "aborted by the operator"
            else:
                raise FrameError(404, f"unknown action {action!r}: start, pause, resume or abort")
            self._event(action)
            self.version += 1
            self.cv.notify_all()
            return self.state_locked()

    def _stop(self, reason: str) -> None:
        self.status, self.reason = "stopped", reason
        self.current = None
        self._event("stop", reason=reason)
        self.version += 1
        self.cv.notify_all()

    @property
    def over(self) -> bool:
        return self.status in ("converged", "aborted", "stopped", "ended", "error")

    # ------------------------------------------------------------------ the controller
    def start_controller(self) -> threading.Thread:
        """Run the closed loop in a thread (returns it)."""
        self._thread = threading.Thread(target=self._run, name="paddlebot-lab-controller", daemon=True)
        self._thread.start()
        return self._thread

    def _run(self) -> None:
        pb = self.problem
        try:
            res = run_closed_loop(_LabPlant(self), pb.robots, pb.maps, pb.targets_m, pb.controller,
                                  solver=self.solver, twin_field=self.twin_field, observer=self._observe)
        except SessionAborted:
            return
        except ReplayMismatchError as err:
            self._fail(f"the log does not match this controller: {err}")
            return
        except Exception as err:  # noqa: BLE001 - an internal error: the state says it, error.log has the traceback
            (self.dir / "error.log").write_text(traceback.format_exc())
            self._fail(f"{type(err).__name__}: {err} (traceback in {self.dir / 'error.log'})")
            return
        res.dataset.to_netcdf(self.dir / "result.nc", engine="h5netcdf")  # before "over": a waiter may read it
        with self.cv:
            self.result = res
            self.current = None
            self.status = "converged" if res.converged else "ended"
            self.reason = res.status
            self._event("end", status=res.status, total_time_s=res.total_time_s)
            self.version += 1
            self.cv.notify_all()

    def _fail(self, reason: str) -> None:
        with self.cv:
            self.status, self.reason = "error", reason
            self._event("error", reason=reason)
            self.version += 1
            self.cv.notify_all()

    def _observe(self, event: str, loop: Any, info: dict) -> None:
        est = loop.est
        with self.cv:
            lv = self.live
            if event == "plan":
                cut = [ax for ax, i in info["plan"].per_axis.items() if "time limit" in str(i.get("status", ""))]
                if cut:  # a decision the clock cut short: a resumed session may not make it again
                    lv.plans_cut += 1
                    self._event("plan-cut-by-time-limit", axes=cut)
                lv.plan_time_s = float(info["plan"].total_time_s)
                if math.isnan(lv.first_plan_time_s):
                    lv.first_plan_time_s = lv.plan_time_s
                lv.plan_ahead = [[_finite_list(p) for p in path] for path in loop.path_ahead(info["sequence"])]
                if not lv.points:
                    lv.points.append(_point(0.0, est))
            else:
                lv.points.append(_point(loop.t, est))
            beliefs = est.beliefs()
            lv.maps = [{"mean": _finite_rows(b.mean_m_s), "sd": _finite_rows(b.sd_m_s)} for b in beliefs]
            lv.measured = [[[f, u, sd, k] for f, u, sd, k in b.measured] for b in beliefs]
            self.version += 1

    def wait(self, timeout_s: float | None = None) -> bool:
        """Block until the session is over (True) or the timeout passes (False)."""
        with self.cv:
            return self.cv.wait_for(lambda: self.over, timeout_s)

    def close(self) -> None:
        self._positions.close()
        self._events.close()

    # ------------------------------------------------------------------ what is shown
    def state(self) -> dict:
        with self.cv:
            return self.state_locked()

    def state_locked(self) -> dict:
        pts = self.live.points
        est = np.asarray(pts[-1]["estimate"]) if pts else np.full((len(self.robots), 3), np.nan)
        sd = np.asarray(pts[-1]["sd"]) if pts else np.full((len(self.robots), 3), np.nan)
        err = np.linalg.norm(self.targets_m - est, axis=1)
        cur = None
        if self.current is not None:
            k, ph, start, end = self.current
            cur = {"index": k, **_phase_dict(ph), "start_s": start, "end_s": end}
        coils = None
        if cur is not None and self.coil_rows is not None:
            if self._coils_of[0] != cur["index"]:
                self._coils_of = (cur["index"], self.coil_rows(self.current[1]))
            coils = self._coils_of[1]
        return {
            "status": self.status, "reason": self.reason, "version": self.version,
            "robots": self.robots, "tolerance_m": self.tolerance_m,
            "errors_m": {n: _finite(e) for n, e in zip(self.robots, err)},
            "estimate_m": {n: _finite_list(p) for n, p in zip(self.robots, est)},
            "estimate_sd_m": {n: _finite_list(s) for n, s in zip(self.robots, sd)},
            "targets_m": {n: t.tolist() for n, t in zip(self.robots, self.targets_m)},
            "time_s": max(self.store.last_time_s, 0.0) if len(self.store) else 0.0,
            "program_end_s": self.t_end, "phases_commanded": len(self.commanded), "frames": len(self.store),
            "rejected": self.rejected, "rejected_unlogged": self.rejects.unlogged, "current_phase": cur,
            "steps": max(len(pts) - 1, 0),
            "plan_time_s": _finite(self.live.plan_time_s), "first_plan_time_s": _finite(self.live.first_plan_time_s),
            "resumed": self.resumed, "coils": coils, "plans_cut_by_time_limit": self.live.plans_cut,
            "estimate_time_s": pts[-1]["time_s"] if pts else 0.0,  # the drive clock the estimates are for
        }

    def dashboard(self) -> dict:
        """Everything the dashboard draws (SI units): tracks, estimates, targets, plan ahead, maps."""
        with self.cv:
            lv = self.live
            track = self._track[-_TRACK_POINTS:]
            return {
                "state": self.state_locked(),
                "box_m": None if self.box_m is None else [self.box_m[0].tolist(), self.box_m[1].tolist()],
                "tracked": {"time_s": [t for t, _ in track],
                            "position_m": [[_finite_list(p[i]) for t, p in track] for i in range(len(self.robots))]},
                "points": {"time_s": [p["time_s"] for p in lv.points],
                           "estimate_m": [[_finite_list(p["estimate"][i]) for p in lv.points] for i in range(len(self.robots))],
                           "error_m": [[_finite(np.linalg.norm(self.targets_m[i] - p["estimate"][i])) for p in lv.points]
                                       for i in range(len(self.robots))]},
                "plan_ahead_m": lv.plan_ahead,
                "maps": {**self._nominal_maps, "learned": lv.maps, "measured": lv.measured},
            }


class _LabPlant:
    """The plant the controller drives in a session (see LabSession)."""

    def __init__(self, session: LabSession) -> None:
        self.s = session
        self.robots = session.robots

    def initial(self) -> Observation:
        s = self.s
        with s.cv:
            if s.autostart and not s.started:  # every robot seen at rest AUTOSTART_FRAMES times: start
                s.cv.wait_for(lambda: s.over or np.all(s.store.seen(0.0) >= AUTOSTART_FRAMES))
                if not s.over and not s.started:
                    s.started, s.status = True, "running"
                    s._event("start", auto=True)
                    s.version += 1
            s.cv.wait_for(lambda: s.started or s.over)
            if s.over:
                raise SessionAborted(s.status)
            return s.store.between(-math.inf, 0.0)

    def apply(self, phase: Phase) -> Observation:
        s = self.s
        with s.cv:
            k = len(s.commanded)
            replaying = k < len(s.logged)
            if not replaying:
                s.cv.wait_for(lambda: not s.pause_wanted or s.over)
            if s.over:
                raise SessionAborted(s.status)
            if replaying:
                ref = s.logged[k]
                if ref.model_dump() != phase.model_dump():
                    raise ReplayMismatchError(f"phase {k}: the controller commanded {phase.label} {phase.frequency_Hz!r} Hz x "
                                              f"{phase.n_cycles} cycles, the log has {ref.label} {ref.frequency_Hz!r} Hz x "
                                              f"{ref.n_cycles} cycles")
            s.commanded.append(phase)
            if not replaying:
                _write_atomic_table(s.commanded, s.robots, s.dir / "phase_table.csv")
                s._event("phase", index=k, axis=phase.label, frequency_Hz=phase.frequency_Hz,
                         amplitude_T=phase.amplitude_T, duty=phase.duty, cycles=phase.n_cycles)
            start = s.t_end
            s.t_end += phase.duration_s
            end = s.t_end
            s.current = (k, phase, start, end)
            s.version += 1
            s.cv.notify_all()
            s.cv.wait_for(lambda: s.store.last_time_s >= end - TIME_EPS_S or s.over)
            if s.over:
                raise SessionAborted(s.status)
            s.current = None
            return s.store.between(start, end)


# ----------------------------------------------------------------------------- helpers
def sum_durations(phases: Sequence[Phase]) -> float:
    """The phases' total duration (s), summed in order as the controller sums its clock."""
    t = 0.0
    for p in phases:
        t += p.duration_s
    return t


def _write_atomic_table(phases: Sequence[Phase], robots: Sequence[str], path: Path) -> None:
    tmp = path.with_suffix(".csv.tmp")
    write_phase_table(Plan(phases=list(phases), robots=list(robots)), tmp)
    os.replace(tmp, path)


def _truncate_torn_line(path: Path) -> None:
    """Cut a last line without its newline (a writer killed mid-row) so that appends start a new row."""
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with open(path, "r+b") as fh:
            fh.truncate(data.rfind(b"\n") + 1)


def _phase_dict(ph: Phase) -> dict:
    return {"axis": ph.label, "axis_vector": list(ph.axis_vector), "waveform": ph.waveform,
            "frequency_Hz": ph.frequency_Hz, "amplitude_T": ph.amplitude_T, "duty": ph.duty,
            "cycles": int(ph.n_cycles), "duration_s": ph.duration_s}


def _point(t: float, est: Any) -> dict:
    return {"time_s": float(t), "estimate": est.positions_m, "sd": est.position_sd_m}


def _nominal_maps(problem: Problem) -> dict:
    """The dashboard's fixed part of the speed maps (docs/lab.md): the grid's frequencies, its slices
    (amplitude, duty; a frequency map is one slice at the request's amplitude and 50 % duty) and the
    nominal speeds and their error estimates per robot, [slice][frequency] (None where excluded)."""
    data = [read_speed_surface(m, i, allow_nan=True) for i, m in enumerate(problem.maps)]
    d0 = data[0]
    amps = [float(a) if math.isfinite(a) else problem.controller.amplitude_T for a in d0.amplitudes_T]
    duties = [float(d) if math.isfinite(d) else 0.5 for d in d0.duties]
    slices = [{"amplitude_T": a, "duty": du, "label": f"{a * 1e3:.3g} mT, {du * 100:.3g} %"} for du in duties for a in amps]
    rows = lambda v: _finite_rows(np.asarray(v).reshape(len(slices), -1))  # noqa: E731
    return {"frequency_Hz": d0.frequencies_Hz.tolist(), "slices": slices,
            "nominal_m_s": [rows(d.speeds_m_s) for d in data], "nominal_sd_m_s": [rows(d.errors_m_s) for d in data]}


def _finite_rows(a: Any) -> list[list[float | None]]:
    return [_finite_list(r) for r in np.asarray(a, float)]


def _finite(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def _finite_list(p: Any) -> list[float | None]:
    return [_finite(float(v)) for v in np.asarray(p, float)]
