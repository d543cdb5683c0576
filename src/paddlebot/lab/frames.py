"""Tracked frames as a lab session receives them: checked once, at the door, and kept in time order.

A tracker posts frames as JSON rows with the positions CSV's columns (``time_s, robot, x_m, y_m, z_m``;
control.closedloop.plant): one object or a list of them. The rows of one request that share a
``time_s`` are one *frame*, complete on arrival; a robot without a row in it, or with ``x_m``, ``y_m``
and ``z_m`` all ``null``, was not seen (NaN in the :class:`~paddlebot.control.closedloop.plant.Observation`).
:func:`parse_frames` turns a request body into frames or raises :class:`FrameError` with one line
naming the row, the field, the value and what is allowed; :class:`FrameStore` keeps the accepted
frames in time order and hands out the frames of one phase.
"""

from __future__ import annotations

import bisect
import json
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..control.closedloop.plant import Observation

__all__ = ["Frame", "FrameError", "FrameStore", "parse_frames", "parse_json", "preview", "TIME_EPS_S", "MAX_ROWS"]

#: Frames within this of a phase's end complete it; times closer than this count as one instant (s).
TIME_EPS_S = 1e-6

#: The most rows one POST /frames may carry (413 beyond; `paddlebot lab --max-rows`): 10 robots at 30 frames/s
#: is 300 rows a second, so a tracker may batch half a minute of frames in one request.
MAX_ROWS = 10_000

_COORDS = ("x_m", "y_m", "z_m")


class FrameError(ValueError):
    """A request the session refuses: ``status`` (HTTP 4xx) and a one-line reason."""

    def __init__(self, status: int, reason: str) -> None:
        super().__init__(reason)
        self.status = status
        self.reason = reason


@dataclass(frozen=True)
class Frame:
    """One camera frame: its time (s, the drive clock) and every robot's position (n, 3) in m (NaN: not seen)."""

    time_s: float
    position_m: np.ndarray


def preview(v: object, n: int = 40) -> str:
    """A short one-line JSON rendering of a value from a request, for a reason (never recursing into
    a nested list or object, which may be nested beyond the interpreter's recursion limit)."""
    if isinstance(v, list):
        return f"a list of {len(v)}"
    if isinstance(v, dict):
        return f"an object of {len(v)} keys"
    text = json.dumps(v)
    return text if len(text) <= n else text[:n] + "..."


def _number(row: dict, key: str, j: int) -> float | None:
    v = row.get(key)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise FrameError(422, f"row {j}: {key} = {preview(v)} must be a number (m or s)")
    try:
        v = float(v)
    except OverflowError:  # an integer beyond the floats' range (hundreds of digits)
        raise FrameError(422, f"row {j}: {key} = an integer of {len(str(v))} digits must be a finite number") from None
    if not math.isfinite(v):
        raise FrameError(422, f"row {j}: {key} = {v} must be a finite number")
    return v


def parse_json(body: bytes | str) -> object:
    """The JSON of a request body, or FrameError 400 (not JSON, or nested beyond the recursion limit)."""
    try:
        return json.loads(body)
    except RecursionError:
        raise FrameError(400, "the body is JSON nested too deeply (a frame's rows are flat objects)") from None
    except (ValueError, UnicodeDecodeError) as err:
        raise FrameError(400, f"the body is not JSON ({str(err)[:80]})") from None


def parse_frames(body: bytes | str, robots: Sequence[str],
                 box_m: tuple[np.ndarray, np.ndarray] | None = None, max_rows: int = MAX_ROWS) -> list[Frame]:
    """The frames of one POST /frames body, in time order (see the module docstring). Raises
    FrameError: 400 not JSON; 413 more than ``max_rows`` rows; 422 a malformed row, an unknown
    robot, a robot twice in a frame, NaN, or a position outside the workspace box ``box_m``
    ((low, high) corners, m)."""
    data = parse_json(body)
    rows = data if isinstance(data, list) else [data]
    if not rows:
        raise FrameError(422, "no rows: post one row object or a list of them (time_s, robot, x_m, y_m, z_m)")
    if len(rows) > max_rows:
        raise FrameError(413, f"{len(rows)} rows in one request: at most {max_rows} (paddlebot lab --max-rows); "
                              f"post the frames in several requests")
    index = {name: k for k, name in enumerate(robots)}
    frames: dict[float, np.ndarray] = {}
    seen: set[tuple[float, int]] = set()
    for j, row in enumerate(rows):
        if not isinstance(row, dict):
            raise FrameError(422, f"row {j}: {preview(row)} is not an object with time_s, robot, x_m, y_m, z_m")
        missing = [k for k in ("time_s", "robot") if k not in row]
        if missing:
            raise FrameError(422, f"row {j}: lacks {', '.join(missing)} (a row has time_s, robot, x_m, y_m, z_m)")
        t = _number(row, "time_s", j)
        if t is None:
            raise FrameError(422, f"row {j}: time_s = null must be a number (s)")
        name = row["robot"]
        if not isinstance(name, str) or name not in index:
            raise FrameError(422, f"row {j}: unknown robot {preview(name)} (the session's robots: {', '.join(robots)})")
        xyz = [_number(row, c, j) for c in _COORDS]
        if any(v is None for v in xyz) and not all(v is None for v in xyz):
            raise FrameError(422, f"row {j}: give x_m, y_m and z_m all (a position) or all null (robot not seen)")
        frame = frames.setdefault(t, np.full((len(robots), 3), np.nan))
        k = index[name]
        if (t, k) in seen:
            raise FrameError(422, f"row {j}: robot {name!r} twice in the frame at time_s = {t!r} s")
        if xyz[0] is not None:
            p = np.array(xyz)
            if box_m is not None and (np.any(p < box_m[0]) or np.any(p > box_m[1])):
                lo, hi = (np.asarray(c) * 1e3 for c in box_m)
                raise FrameError(422, f"row {j}: {name} at ({p[0] * 1e3:.3f}, {p[1] * 1e3:.3f}, {p[2] * 1e3:.3f}) mm is "
                                      f"outside the workspace x [{lo[0]:.2f}, {hi[0]:.2f}], y [{lo[1]:.2f}, {hi[1]:.2f}], "
                                      f"z [{lo[2]:.2f}, {hi[2]:.2f}] mm")
            frame[k] = p
        seen.add((t, k))
    return [Frame(t, frames[t]) for t in sorted(frames)]


class FrameStore:
    """Accepted frames in time order (times strictly increasing)."""

    def __init__(self, robots: Sequence[str]) -> None:
        self.robots = list(robots)
        self.times: list[float] = []
        self.positions: list[np.ndarray] = []

    def __len__(self) -> int:
        return len(self.times)

    @property
    def last_time_s(self) -> float:
        return self.times[-1] if self.times else -math.inf

    def check_next(self, time_s: float) -> None:
        """FrameError 409 unless a frame at ``time_s`` would come after every stored one."""
        if time_s <= self.last_time_s:
            raise FrameError(409, f"time_s = {time_s!r} s is not after the last frame's {self.last_time_s!r} s "
                                  f"(frame times must increase)")

    def add(self, frame: Frame) -> None:
        self.check_next(frame.time_s)
        self.times.append(frame.time_s)
        self.positions.append(frame.position_m)

    def between(self, start_s: float, end_s: float) -> Observation:
        """The frames with ``start_s < time_s <= end_s + TIME_EPS_S`` (a phase's frames: docs/closed_loop.md)."""
        lo = bisect.bisect_right(self.times, start_s + TIME_EPS_S) if math.isfinite(start_s) else 0
        hi = bisect.bisect_right(self.times, end_s + TIME_EPS_S)
        n = len(self.robots)
        pos = np.array(self.positions[lo:hi]).reshape(hi - lo, n, 3)
        return Observation(np.array(self.times[lo:hi], dtype=float), pos)

    def seen(self, until_s: float) -> np.ndarray:
        """(n,) how many frames up to ``until_s`` saw each robot."""
        hi = bisect.bisect_right(self.times, until_s + TIME_EPS_S)
        if hi == 0:
            return np.zeros(len(self.robots), dtype=int)
        return np.sum(np.isfinite(np.array(self.positions[:hi])[:, :, 0]), axis=0)
