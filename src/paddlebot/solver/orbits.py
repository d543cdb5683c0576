"""Which periodic orbit a controlled solve returns: the levels' orbit check and the orbit rule.

A design can have more than one periodic orbit, and the levels of one controlled (or screening)
solve (solver.accuracy), each started from another's orbit, can settle on different ones, or all
on one that a march from rest does not reach. :func:`orbit_check` compares the tip ranges of the
levels that enter the estimate; :func:`orbit_rule` makes the orbit reached from rest the one
returned (docs/model.md, *More than one orbit*). The levels (``lv``) are solver.accuracy's
``_Levels``: ``solved``, ``segments``, ``get``, ``seed`` and ``march_from_rest``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..physics.geometry import end_angles as geometry_end_angles
from .periodic import PaddleSystem, PeriodicOrbit, SimulationError, periodic_orbit

#: Levels whose tip-angle ranges (min or max over the period) differ by more than this (deg) are
#: on different periodic orbits. On one orbit the levels agree within 3.7 deg (example robots,
#: 0.3-25 Hz, every level solved) and 8.8 deg (40 random short-cilium designs, coarse steps
#: included); different orbits were 40-146 deg apart (docs/model.md, *More than one orbit*).
ORBIT_TOL_DEG = 20.0
#: The march from rest of the orbit rule goes on until one period moves the state by less than this
#: fraction of the tip swing; the shooting then converges to the orbit the march was heading for.
REST_MARCH_TOL = 1e-2
#: ... or for at most this many periods (a slow mode can take thousands; by then the march has chosen
#: its orbit's basin, and the shooting finishes it).
REST_MARCH_MAX = 50


def tip_touches_body(tip_angle_min_deg: float, tip_angle_max_deg: float) -> bool:
    """Whether a stroke whose cilium tip swings over [min, max] deg (the tangent angle, from the swim
    axis) leaves (0, 180) deg, so that the cilium would touch the body: contact is not modelled, the
    stroke's numbers are then not physical."""
    return bool(tip_angle_min_deg <= 0.0 or tip_angle_max_deg >= 180.0)


class FromRest(Exception):
    """The orbit reached from rest is not the levels' orbit: solve again from it."""

    def __init__(self, rest: tuple[PaddleSystem, PeriodicOrbit], lv: Any) -> None:
        self.rest, self.lv = rest, lv


def _same_orbit(a: tuple[float, float], b: tuple[float, float]) -> bool:
    return max(abs(a[0] - b[0]), abs(a[1] - b[1])) <= ORBIT_TOL_DEG


def tip_range_deg(system: PaddleSystem, orbit: PeriodicOrbit) -> tuple[float, float]:
    """The tip angle's (min, max) over the orbit's period (deg). A shooting orbit's check period is
    cached (PaddleSystem.record), so this integrates nothing; a marched one costs one period, not
    counted in ``periods_integrated``."""
    tip = np.degrees(geometry_end_angles(system.P, system.record(orbit.y0)["theta"]))
    return float(tip.min()), float(tip.max())


def orbit_check(lv: Any, keys: list[tuple[int, int]], finest: tuple[int, int]) -> tuple[bool, str]:
    """Whether the levels ``keys`` are on one periodic orbit (tip ranges within ORBIT_TOL_DEG of
    the finest level's), and else a note naming the finest level's range and the farthest one."""
    if not all(isinstance(lv.solved[key][0], PaddleSystem) for key in keys):
        return True, ""  # (stand-in levels without a period to record: test doubles of _Levels._solve)
    ranges = {key: tip_range_deg(*lv.solved[key]) for key in keys}
    ref = ranges[finest]
    far = max(ranges, key=lambda key: max(abs(ranges[key][0] - ref[0]), abs(ranges[key][1] - ref[1])))
    lo, hi = ranges[far]
    if max(abs(lo - ref[0]), abs(hi - ref[1])) <= ORBIT_TOL_DEG:
        return True, ""
    return False, (f"the meshes settle on different periodic orbits: tip {ref[0]:.1f} <-> {ref[1]:.1f} deg on "
                   f"{lv.segments(finest[0])} links at {finest[1]} steps per stroke, {lo:.1f} <-> {hi:.1f} deg on "
                   f"{lv.segments(far[0])} links at {far[1]}; the speed is that of the {lv.segments(finest[0])}-link "
                   f"orbit, and its error estimate mixes orbits; check with solver.accuracy = 'fixed' at finer "
                   f"resolutions")


def orbit_rule(lv: Any, top: int, steps: int, consistent: bool, note: str) -> str:
    """The orbit rule (docs/model.md, *More than one orbit*): where the levels disagree, or the finest
    one's tip touches the body (the orbit a coarse level's Newton can fall onto, seen on one CPU and
    not another), the finest mesh is marched from rest (``lv.march_from_rest``). On that orbit:
    kept, the note says so. On another: :class:`FromRest` (the solve starts again from it). In a
    re-solve (``lv.seed`` set) the finest level is compared with the seed only."""
    finest = tip_range_deg(*lv.get(top, steps))
    if lv.seed is not None:
        if _same_orbit(finest, tip_range_deg(*lv.seed)):
            return note
        return (note + "; " if note else "") + ("the meshes started from the orbit a march from rest reaches "
                                                "settle on another one")
    if consistent and not tip_touches_body(*finest):
        return note
    confirmed = (f"the {lv.segments(top)}-link mesh marched from rest reaches the orbit returned"
                 if not consistent else "")
    system, y, marched, settled = lv.march_from_rest(top, steps)
    if _same_orbit(finest, marched):  # the march is on the returned orbit: no need to shoot it
        return "; ".join(x for x in (note, confirmed) if x)
    unsettled = (f"the {lv.segments(top)}-link mesh marched from rest does not settle within "
                 f"{REST_MARCH_MAX} periods (tip {marched[0]:.1f} <-> {marched[1]:.1f} deg at the last), so "
                 f"which orbit rest leads to is not known")
    if not settled:  # a Newton from far away is what the rule distrusts: the levels' orbit is kept
        return "; ".join(x for x in (note, unsettled) if x)
    try:
        rest = (system, periodic_orbit(system, y))
    except SimulationError:  # no orbit from the march's end within the periods allowed
        return "; ".join(x for x in (note, unsettled) if x)
    if not _same_orbit(finest, tip_range_deg(*rest)):
        raise FromRest(rest, lv)
    return "; ".join(x for x in (note, confirmed) if x)
