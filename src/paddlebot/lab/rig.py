"""A simulated rig for a lab session: a simulated plant plays the coil driver and the tracker.

:class:`SimulatedRig` runs in a thread beside a :class:`~.session.LabSession`: it takes each phase the
session commands, plays it on a plant (control.closedloop.plant.SimulatedPlant, possibly wrapped in
track faults), and posts the plant's frames through :meth:`LabSession.post_frames`, the tracker's own
door (the same frame checks and the same log; in the server's process, so not through the HTTP
guard), ``speedup`` times faster than real time (0: as fast as
the simulation goes). With ``autostart`` it starts the session once its frames at rest are posted.
Restarted on a resumed session, it plays the logged phases again (the plant
is seeded, so its truth and frames are the same) and posts only the frames the log lacks.
"""

from __future__ import annotations

import json
import math
import threading
import time
from typing import Any

import numpy as np

from .frames import FrameError
from .session import LabSession

__all__ = ["SimulatedRig", "frame_rows"]


def frame_rows(robots: list[str], t: float, frame_m: np.ndarray) -> list[dict]:
    """One frame as POST /frames rows (a robot not seen, NaN, as nulls)."""
    rows = []
    for name, p in zip(robots, frame_m):
        seen = bool(np.all(np.isfinite(p)))
        rows.append({"time_s": float(t), "robot": name, "x_m": float(p[0]) if seen else None,
                     "y_m": float(p[1]) if seen else None, "z_m": float(p[2]) if seen else None})
    return rows


class SimulatedRig:
    """Driver and tracker played by ``plant`` (see the module docstring)."""

    def __init__(self, session: LabSession, plant: Any, speedup: float = 1000.0, autostart: bool = True) -> None:
        if not (speedup == 0 or (speedup > 0 and math.isfinite(speedup))):
            raise ValueError(f"speedup = {speedup!r} must be > 0 (x real time) or 0 (as fast as it goes)")
        self.session, self.plant, self.speedup, self.autostart = session, plant, float(speedup), autostart
        self.error: str | None = None
        self.truth: list[tuple[float, np.ndarray]] = []  # (time s, true positions m) at rest and at each phase's end
        self._thread: threading.Thread | None = None

    def start(self) -> threading.Thread:
        self._thread = threading.Thread(target=self._run, name="paddlebot-lab-rig", daemon=True)
        self._thread.start()
        return self._thread

    def true_positions_at(self, time_s: float) -> np.ndarray | None:
        """The true positions (m) at the last phase end at or before ``time_s`` (None: none yet)."""
        hits = [p for t, p in self.truth if t <= time_s + 1e-9 * max(abs(time_s), 1.0)]
        return hits[-1] if hits else None

    def _post(self, t: float, frame: np.ndarray) -> None:
        s = self.session
        if t <= s.store.last_time_s:
            return  # logged before a restart
        try:
            s.post_frames(json.dumps(frame_rows(s.robots, t, frame)))
        except FrameError:
            pass  # refused (logged in rejected.csv, e.g. outside the workspace): a real tracker goes on too

    def _run(self) -> None:
        s = self.session
        try:
            obs = self.plant.initial()
            self.truth.append((0.0, np.array(self.plant.true_positions_m, float)))
            for t, fr in zip(obs.time_s, obs.position_m):
                self._post(float(t), fr)
            if self.autostart and not s.started:  # once every frame at rest is in (the start takes them all)
                try:
                    s.control("start")
                except FrameError:
                    pass  # started meanwhile, or over
            k = 0
            while True:
                got = s.wait_for_phase(k)
                if got is None:
                    return
                phase, start, end = got
                obs = self.plant.apply(phase)
                self.truth.append((end, np.array(self.plant.true_positions_m, float)))
                wall0 = time.monotonic()
                for t, fr in zip(obs.time_s, obs.position_m):
                    if self.speedup > 0:
                        lag = wall0 + (float(t) - start) / self.speedup - time.monotonic()
                        if lag > 0:
                            time.sleep(lag)
                    if s.over:
                        return
                    self._post(float(t), fr)
                k += 1
        except Exception as err:
            self.error = f"{type(err).__name__}: {err}"
            with s.cv:
                if not s.over:
                    s.status, s.reason = "error", f"simulated rig: {self.error}"
                    s.version += 1
                    s.cv.notify_all()
