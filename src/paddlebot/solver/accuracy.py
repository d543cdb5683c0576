"""Mean speeds with a stated accuracy: Richardson extrapolation across nested meshes, checked steps.

The speed error of the discretization is second order in the link length and small in the step
(ROS34PW2, third order): on the zoned mesh (packing.link_lengths) it is a smooth c / n^2, so three
nested meshes of n/4, n/2 and n links (each zone's link count doubled per level) give two
Richardson extrapolants R = d_n + (d_n - d_{n/2}) / 3 and their difference estimates the error of
the finer one. The step error is estimated on the middle mesh from its speed at M and M/2 steps
per stroke (:func:`step_error`: half the change, exact for an observed order log2 3 and conservative
above; with the halving ratio observed over M/4, M/2, M, capped at the method's order 3, once the
steps have been doubled or when that ratio alone could bring the estimate within the tolerance:
then the middle mesh is solved at M/4 too, :meth:`_Levels.quarter`). It grows with n as the
bending modes stiffen, so the coarsest mesh would underestimate it.
The reported speed is the finer extrapolant; the estimate is the sum of both, and the resolution
is doubled, in whichever dimension has the larger share, until the estimate meets
max(atol, rtol |U|) (docs/model.md, *Accuracy*).

Every level after the first starts from the orbit of a coarser (or same-mesh) level, its link
angles interpolated along the arc length, and reuses that level's Krylov basis for its first
Newton steps: a warm level needs ~3-10 periods where a cold one needs 7-22.

``solver.accuracy = "screening"`` (:func:`solve_screening`, for searches that only rank designs):
the same machinery at the relative tolerance :data:`SCREENING_RTOL`, starting from half the steps
per stroke on the two coarsest meshes only (a two-mesh estimate, conservative); where that does not
meet the tolerance it refines as above, with three meshes (docs/model.md, *Screening*).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np

from .. import units
from ..params import Field, Robot, SolverSettings
from ..physics import packing
from ..physics.geometry import end_angles as geometry_end_angles
from ..physics.geometry import joint_positions
from .orbits import REST_MARCH_MAX, REST_MARCH_TOL, FromRest, orbit_check, orbit_rule
from .periodic import (
    DIVERGED,
    DivergenceError,
    PaddleSystem,
    PeriodicOrbit,
    SimulationError,
    periodic_orbit,
)


@dataclass
class ControlledOrbit:
    """A controlled steady state: the finest level's system and orbit (for the time series), the
    extrapolated displacement per period and its error estimate (m, body x), and how it was found."""

    system: PaddleSystem
    orbit: PeriodicOrbit
    displacement_m: float
    error_m: float
    space_error_m: float
    step_error_m: float
    periods: int
    levels: list[tuple[int, int, float]] = field(default_factory=list)  # (segments, steps, displacement m)
    link_steps: int = 0  # links x time steps integrated over every level: a machine-independent cost
    orbit_consistent: bool = True  # the levels of the estimate share one orbit (:func:`orbit_check`)
    orbit_note: str = ""  # where they do not: the two tip ranges that differ, and which orbit is returned
    resolved_from_rest: bool = False  # solved again from the orbit a march from rest reaches (orbit rule)

    @property
    def segments(self) -> int:
        return self.system.n

    @property
    def steps_per_stroke(self) -> int:
        return self.system.settings.steps_per_stroke


def _midpoints(P: np.ndarray) -> np.ndarray:
    s = joint_positions(P)
    return 0.5 * (s[1:] + s[:-1])


def transfer_matrix(P_from: np.ndarray, P_to: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The linear map of a state (link angles, disk angle) from one mesh to another: y_to = T y_from
    + c alpha0. Angles are interpolated linearly in arc length between the clamp (alpha0 at s = 0)
    and the link midpoints, extrapolated linearly past the last midpoint (as geometry.end_angle)."""
    s_from, s_to = _midpoints(P_from), _midpoints(P_to)
    nodes = np.concatenate([[0.0], s_from])  # node 0 is the clamp, not a state
    n_from, n_to = s_from.size, s_to.size
    T = np.zeros((n_to + 1, n_from + 1))
    c = np.zeros(n_to + 1)
    j = np.clip(np.searchsorted(nodes, s_to) - 1, 0, nodes.size - 2)
    w = (s_to - nodes[j]) / (nodes[j + 1] - nodes[j])
    rows = np.arange(n_to)
    for node, wt in ((j, 1.0 - w), (j + 1, w)):
        clamp = node == 0
        c[rows[clamp]] += wt[clamp]
        np.add.at(T, (rows[~clamp], node[~clamp] - 1), wt[~clamp])
    T[n_to, n_from] = 1.0
    return T, c


def warm_start(src: tuple[PaddleSystem, PeriodicOrbit],
               system: PaddleSystem) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray] | None]:
    """Start state and Krylov basis for ``system`` from a solved nearby level."""
    src_sys, src_orbit = src
    if src_sys.n == system.n and np.array_equal(src_sys.P, system.P):
        return src_orbit.y0.copy(), src_orbit.basis
    T, c = transfer_matrix(src_sys.P, system.P)
    y0 = T @ src_orbit.y0 + c * system.P[packing.I_ALPHA0]
    if src_orbit.basis is None:
        return y0, None
    # (M - I) V = AV carries over through the interpolation T: with T V = Q Rq, (M - I) Q ~ T AV Rq^-1
    V, AV = src_orbit.basis
    Q, Rq = np.linalg.qr(T @ V)
    d = np.abs(np.diag(Rq))
    if d.size == 0 or d.min() <= 1e-8 * d.max():
        return y0, None
    return y0, (Q, np.linalg.solve(Rq.T, (T @ AV).T).T)


#: Periods a level below the finest may take (a coarse mesh whose orbit the shooting cannot find
#: is taken as unresolved, and the meshes move up, instead of marching it out).
COARSE_MAX_PERIODS = 100


#: The step order of ROS34PW2 (the tableau's): the observed halving ratio is capped at 2^3.
STEP_ORDER = 3
#: The smallest observed order the step estimate assumes with two step counts (ratio 3 per halving).
STEP_ORDER_FLOOR = math.log2(3.0)


def step_ratio(d_by_steps: dict[int, float], steps: int) -> float | None:
    """The observed halving ratio of the step error at ``steps`` per stroke,
    |d(M/4) - d(M/2)| / |d(M/2) - d(M)|, capped at 2^STEP_ORDER (a pre-asymptotic M/4 looks
    super-convergent; the method's order is the most it can have in the limit) and floored at 1.25
    (no convergence seen); None without a solve at M/4."""
    quarter = d_by_steps.get(steps // 4) if steps % 4 == 0 else None
    change = abs(d_by_steps[steps] - d_by_steps[steps // 2])
    if quarter is None or change == 0.0:
        return None
    return min(max(abs(d_by_steps[steps // 2] - quarter) / change, 1.25), 2.0**STEP_ORDER)


def step_error(d_by_steps: dict[int, float], steps: int) -> float:
    """Step error estimate of the displacement at ``steps`` per stroke from the same mesh at
    steps/2 (and steps/4 when solved): |d(M) - d(M/2)| / (q - 1) with q the halving ratio: the
    observed one (:func:`step_ratio`) with three counts, else 2^STEP_ORDER_FLOOR = 3 (half the
    change: exact for that order, conservative above)."""
    q = step_ratio(d_by_steps, steps) or 2.0**STEP_ORDER_FLOOR
    return abs(d_by_steps[steps] - d_by_steps[steps // 2]) / (q - 1.0)


#: The fewest steps per stroke whose solve enters an observed halving ratio (16 -> 32 is
#: pre-asymptotic: ratios 10-36 where the asymptotic one is 8).
STEP_RATIO_MIN_STEPS = 16
#: How much smaller the step estimate can get once the ratio is observed: (3 - 1) / (8 - 1).
_BEST_RATIO_GAIN = (2.0**STEP_ORDER_FLOOR - 1.0) / (2.0**STEP_ORDER - 1.0)


class _Unresolved(Exception):
    """A mesh below the finest found no steady state within COARSE_MAX_PERIODS."""

    def __init__(self, k: int) -> None:
        self.k = k


class _Levels:
    """The nested meshes of one controlled solve, each solved once per step count (memoized).

    Level k has 2^k times the links of level 0, whose zones are packing.resolved_zones for
    segments / 4 links (rounded).
    """

    def __init__(self, robot: Robot, field: Field, settings: SolverSettings,
                 seed: tuple[PaddleSystem, PeriodicOrbit] | None = None) -> None:
        self.robot, self.field, self.settings = robot, field, settings
        self.seed = seed  # the orbit reached from rest that every mesh starts from (orbit rule)
        self.extra: list[PaddleSystem] = []  # systems solved outside the levels (from rest), for the cost
        n0 = max(2, round(settings.accuracy_segments / 4))
        if settings.mesh == "zoned":
            self.b0, self.m0 = packing.resolved_zones(robot, field.frequency_Hz, field.amplitude_T, n0)
        else:
            self.b0, self.m0 = n0, 0
        self.solved: dict[tuple[int, int], tuple[PaddleSystem, PeriodicOrbit]] = {}
        self.unresolved: set[tuple[int, int]] = set()

    def segments(self, k: int) -> int:
        return (self.b0 + self.m0) * 2**k

    def get(self, k: int, steps: int, coarse: bool = False) -> tuple[PaddleSystem, PeriodicOrbit]:
        """Level k at ``steps`` per stroke; ``coarse``: at most COARSE_MAX_PERIODS (else _Unresolved)."""
        key = (k, steps)
        if key in self.unresolved:
            raise _Unresolved(k)
        if key not in self.solved:
            s = self.settings
            update = {"accuracy": "fixed", "segments": self.segments(k), "steps_per_stroke": steps}
            coarse = coarse and s.method == "shooting"  # (marching is what was asked for: no cap)
            if coarse:
                update["max_periods"] = min(s.max_periods, COARSE_MAX_PERIODS)
            s = s.model_copy(update=update)
            try:
                system, orbit = self._solve(k, s)
            except DivergenceError:
                raise
            except SimulationError:
                if not coarse:
                    raise
                self.unresolved.add(key)
                raise _Unresolved(k) from None
            self.solved[key] = (system, orbit)
        return self.solved[key]

    def _solve(self, k: int, s: SolverSettings) -> tuple[PaddleSystem, PeriodicOrbit]:
        """Level k with settings s, warm from the nearest solved level (cold if that diverges)."""
        src = self._nearest(k, s.steps_per_stroke)
        if self.seed is not None and not any(kk == k for kk, _ in self.solved):
            src = self.seed  # (a re-solve by the orbit rule: each mesh starts on the orbit reached from rest)
        system = self._system(k, s)
        if src is not None:
            try:
                return system, periodic_orbit(system, *warm_start(src, system))
            except DivergenceError:
                system = self._system(k, s)
        return system, periodic_orbit(system)

    def _system(self, k: int, s: SolverSettings) -> PaddleSystem:
        # each level's speed is converged to 1 % of the absolute tolerance (speed_rtol of this floor)
        floor = 0.01 * s.accuracy_atol_m_s / (self.field.frequency_Hz * s.speed_rtol)
        return PaddleSystem(self.robot, self.field, s, magnetized=self.m0 * 2**k, speed_floor_m=floor)

    def _nearest(self, k: int, steps: int) -> tuple[PaddleSystem, PeriodicOrbit] | None:
        """A solved level to start from: the same mesh at the nearest step count, else the closest mesh."""
        same = [m for (kk, m) in self.solved if kk == k]
        if same:
            return self.solved[(k, min(same, key=lambda m: abs(math.log(m / steps))))]
        if self.solved:
            kk, m = min(self.solved, key=lambda km: (abs(km[0] - k), abs(math.log(km[1] / steps))))
            return self.solved[(kk, m)]
        return None

    def resolves(self, k: int, steps: int) -> bool:
        """Solve mesh k at ``steps`` per stroke within COARSE_MAX_PERIODS; False when that finds no
        steady state (a step too coarse for the stroke: seen at 16 steps and 27 Hz, where the march
        fallback would spend 2000 periods to fail)."""
        try:
            self.get(k, steps, coarse=True)
        except _Unresolved:
            return False
        return True

    def by_steps(self, k: int) -> dict[int, float]:
        """Mesh k's displacement per period (m) at each step count solved."""
        return {m: o.displacement_m for (kk, m), (_, o) in self.solved.items() if kk == k}

    def quarter(self, k: int, steps: int) -> bool:
        """Solve mesh k at steps/4 too, when that is >= STEP_RATIO_MIN_STEPS and not yet solved, so
        that its step error uses the observed halving ratio; False when nothing new was solved."""
        quarter = steps // 4
        if steps % 4 or quarter < STEP_RATIO_MIN_STEPS or (k, quarter) in self.solved:
            return False
        try:
            self.get(k, quarter, coarse=True)
        except (_Unresolved, DivergenceError):
            return False
        return True

    def march_from_rest(self, k: int, steps: int) -> tuple[PaddleSystem, np.ndarray, tuple[float, float], bool]:
        """Mesh k at ``steps`` per stroke marched from rest (the pre-bent start) until one period moves
        its state by less than REST_MARCH_TOL of the tip swing, or for REST_MARCH_MAX periods: the
        system, the state reached, the tip's (min, max) over the last period (deg) and whether the
        march settled (the former)."""
        s = self.settings.model_copy(update={"accuracy": "fixed", "segments": self.segments(k),
                                             "steps_per_stroke": steps,
                                             "max_periods": min(self.settings.max_periods,
                                                                REST_MARCH_MAX + COARSE_MAX_PERIODS)})
        system = self._system(k, s)
        self.extra.append(system)
        y = system.prebend(system.initial_state())
        tip = np.zeros(1)
        done = False
        for _ in range(REST_MARCH_MAX):
            rec = system.record(y, system.segs)
            system.periods_integrated += 1
            y1 = np.concatenate([rec["theta"][-1], [rec["phi"][-1]]])
            tip = np.degrees(geometry_end_angles(system.P, rec["theta"]))
            done = np.max(np.abs(y1 - y)) <= REST_MARCH_TOL * max(np.radians(tip.max() - tip.min()), 1e-3)
            y = y1
            if done:
                break
        return system, y, (float(tip.min()), float(tip.max())), bool(done)

    def from_rest(self, k: int, steps: int) -> tuple[PaddleSystem, PeriodicOrbit]:
        """The orbit a march from rest reaches on mesh k at ``steps`` per stroke: :meth:`march_from_rest`,
        then shot to its orbit within COARSE_MAX_PERIODS more (Newton from farther can jump to another
        orbit; docs/model.md, *More than one orbit*). SimulationError if none."""
        system, y, _, _ = self.march_from_rest(k, steps)
        return system, periodic_orbit(system, y)

    @property
    def periods(self) -> int:
        return (sum(sys_.periods_integrated for sys_, _ in self.solved.values())
                + sum(sys_.periods_integrated for sys_ in self.extra))

    @property
    def link_steps(self) -> int:
        systems = [sys_ for sys_, _ in self.solved.values()] + self.extra
        return sum(sys_.periods_integrated * sys_.n * 2 * sys_.settings.steps_per_stroke for sys_ in systems)


#: The relative speed tolerance of ``solver.accuracy = "screening"``: the speed a ranking search needs.
#: A looser ``accuracy_rtol`` is kept; a tighter one (the default 1e-3 is the controlled tolerance)
#: is not: screening is never tighter than this.
SCREENING_RTOL = 1e-2
#: Screening's shooting tolerances are ``state_tol`` and ``speed_rtol`` times this (1e-5 and 1e-3 by
#: default): the shooting's own error stays 10x below the tolerance, as controlled's 1e-4 below 1e-3.
SCREENING_SHOOTING_FACTOR = 10.0
#: The factor on the fine mesh's step error in screening's two-mesh estimate: the extrapolant
#: (4 d_n - d_{n/2}) / 3 carries (4 e_n - e_{n/2}) / 3 of the meshes' step errors, 4/3 e_n at most
#: where the coarser mesh's is of the same sign and smaller (the step error grows with the links).
_EXTRAPOLANT_STEP_FACTOR = 4.0 / 3.0


def relative_tolerance(settings: SolverSettings) -> float:
    """The relative speed tolerance ``settings.accuracy`` aims at: ``accuracy_rtol`` (controlled,
    fixed), max(accuracy_rtol, SCREENING_RTOL) (screening)."""
    if settings.accuracy == "screening":
        return max(settings.accuracy_rtol, SCREENING_RTOL)
    return settings.accuracy_rtol


def displacement_tolerance(settings: SolverSettings, frequency_Hz: float, displacement_m: float) -> float:
    """The accuracy a displacement per period ``displacement_m`` (m) must meet: the speed tolerance
    max(accuracy_atol_m_s, rtol |U|) over one period, max(atol / f, rtol |d|) in m, rtol that of
    :func:`relative_tolerance` (accuracy_rtol unless screening)."""
    return max(settings.accuracy_atol_m_s / frequency_Hz, relative_tolerance(settings) * abs(displacement_m))


def estimate_keys(lv: _Levels, ks: list[int], k_step: int, steps: int, quarter_min: int = 1) -> list[tuple[int, int]]:
    """The (mesh, steps) levels whose displacements enter the value and the estimate: meshes ``ks``
    at ``steps``, mesh ``k_step`` at steps/2 and, when solved (>= quarter_min), steps/4."""
    keys = [(k, steps) for k in ks] + [(k_step, steps // 2)]
    if steps % 4 == 0 and steps // 4 >= quarter_min and (k_step, steps // 4) in lv.solved:
        keys.append((k_step, steps // 4))
    return keys


def _accepted(lv: _Levels, top: int, steps: int, r_fine: float, e_space: float, e_step: float,
              keys: list[tuple[int, int]]) -> ControlledOrbit:
    """The result once the estimate meets the tolerance: the finest mesh's orbit, the extrapolant;
    where the levels ``keys`` of the estimate are not on one orbit, a RuntimeWarning says so."""
    system, orbit = lv.get(top, steps)
    levels = [(sys_.n, sys_.settings.steps_per_stroke, o.displacement_m) for sys_, o in lv.solved.values()]
    consistent, note = orbit_check(lv, keys, (top, steps))
    if isinstance(system, PaddleSystem):  # (test doubles of _Levels._solve have no period to record)
        note = orbit_rule(lv, top, steps, consistent, note)
    if not consistent:
        warnings.warn(f"robot {lv.robot.name!r} at {lv.field.frequency_Hz:g} Hz, {lv.field.amplitude_T:g} T: {note}",
                      RuntimeWarning, stacklevel=3)
    return ControlledOrbit(system, orbit, r_fine, e_space + e_step, e_space, e_step, lv.periods, levels,
                           lv.link_steps, consistent, note)


def _displacements(lv: _Levels, ks: list[int], top: int, steps: int,
                   k_step: int) -> tuple[list[float] | None, bool, bool]:
    """Displacements per period (m) of meshes ``ks`` at ``steps``, whether mesh ``k_step`` also
    resolves half the steps (the step estimate's half-step solve), and whether a level diverged
    (then no displacements); raises _Unresolved as :meth:`_Levels.get` does."""
    try:
        d = [lv.get(k, steps, coarse=k < top)[1].displacement_m for k in ks]
        return d, lv.resolves(k_step, steps // 2), False
    except DivergenceError:
        return None, False, True


def _too_fine(where: str, lv: _Levels, s: SolverSettings, k_lo: int, top: int) -> SimulationError:
    """The error when the meshes k_lo..top the speed needs exceed ``max_segments``."""
    return SimulationError(
        f"{where}: the speed needs meshes of {lv.segments(k_lo)}-{lv.segments(top)} links "
        f"(the coarser ones do not resolve the stroke), more than solver.max_segments = {s.max_segments}; "
        f"raise solver.max_segments or use solver.accuracy = 'fixed'"
    )


def _unmet(where: str, lv: _Levels, s: SolverSettings, top: int, steps: int, f: float, r_fine: float,
           e_space: float, e_step: float, tol: float, rtol_name: str) -> SimulationError:
    """The error when the resolution limits are reached before the estimate meets the tolerance."""
    return SimulationError(
        f"{where}: speed error estimate {units.um((e_space + e_step) * f):.3g} um/s "
        f"(mesh {units.um(e_space * f):.3g}, steps {units.um(e_step * f):.3g}) > tolerance {units.um(tol * f):.3g} um/s "
        f"at {lv.segments(top)} links and {steps} steps per stroke (speed {units.um(r_fine * f):.4g} um/s); "
        f"raise solver.max_segments (now {s.max_segments}) or solver.max_steps_per_stroke "
        f"(now {s.max_steps_per_stroke}), or loosen {rtol_name} / solver.accuracy_atol_m_s"
    )


def _with_orbit_rule(solve, robot: Robot, field: Field, settings: SolverSettings) -> ControlledOrbit:
    """``solve(robot, field, settings, seed)`` from rest; where the orbit rule finds the finest mesh
    marched from rest on another orbit (:func:`~.orbits.orbit_rule`), again with every mesh started from that
    orbit (its cost added)."""
    try:
        return solve(robot, field, settings, None)
    except FromRest as first:
        c = solve(robot, field, settings, first.rest)
        c.periods += first.lv.periods
        c.link_steps += first.lv.link_steps
        c.resolved_from_rest = True
        return c


def solve_controlled(robot: Robot, field: Field, settings: SolverSettings) -> ControlledOrbit:
    """The steady state of ``robot`` under ``field`` with its displacement per period extrapolated to
    within :func:`displacement_tolerance` by its own estimate (see the module doc), on the orbit a
    march from rest reaches where that is in doubt (:func:`orbits.orbit_rule`);
    raises SimulationError when ``max_segments`` / ``max_steps_per_stroke`` do not suffice.
    ``settings.accuracy = "screening"``: :func:`solve_screening`."""
    if settings.accuracy == "screening":
        return solve_screening(robot, field, settings)
    return _with_orbit_rule(_solve_controlled, robot, field, settings)


def _solve_controlled(robot: Robot, field: Field, settings: SolverSettings,
                      seed: tuple[PaddleSystem, PeriodicOrbit] | None) -> ControlledOrbit:
    """:func:`solve_controlled` with every mesh started from ``seed`` (None: from rest)."""
    s = settings
    lv = _Levels(robot, field, s, seed)
    f = field.frequency_Hz
    where = f"robot {robot.name!r} at {f:g} Hz, {field.amplitude_T:g} T"
    steps, top = s.steps_per_stroke, 2
    while True:
        if lv.segments(top) > s.max_segments:
            raise _too_fine(where, lv, s, top - 2, top)
        try:
            d, half_resolved, diverged = _displacements(lv, [top - 2, top - 1, top], top, steps, top - 1)
        except _Unresolved as err:
            top = err.k + 3  # the meshes move above the unresolved one
            continue
        if not half_resolved:  # the step is too coarse for the stroke: double it
            if 2 * steps > s.max_steps_per_stroke and diverged:
                raise SimulationError(
                    f"{where}: {DIVERGED} at every step count up to solver.max_steps_per_stroke = "
                    f"{s.max_steps_per_stroke}; reduce field.amplitude_T or cilium.magnetization_A_per_m (the "
                    f"torque that flips the magnetized tip at each switch is too strong for the step), or raise "
                    f"solver.max_steps_per_stroke"
                ) from None
            if 2 * steps > s.max_steps_per_stroke:
                raise SimulationError(
                    f"{where}: no steady state at {steps // 2} steps per stroke on {lv.segments(top - 1)} links "
                    f"(the step estimate's half-step solve) within {COARSE_MAX_PERIODS} periods, and "
                    f"{2 * steps} steps exceed solver.max_steps_per_stroke = {s.max_steps_per_stroke}; raise it"
                )
            steps *= 2
            continue
        r_fine = d[2] + (d[2] - d[1]) / 3.0
        r_coarse = d[1] + (d[1] - d[0]) / 3.0
        e_space, e_step = abs(r_fine - r_coarse), step_error(lv.by_steps(top - 1), steps)
        tol = displacement_tolerance(s, f, r_fine)
        if tol < e_space + e_step and e_space + e_step * _BEST_RATIO_GAIN <= tol and lv.quarter(top - 1, steps):
            # the assumed ratio 3 may be all that stands in the way: observe it (a solve at a quarter
            # of the steps on the middle mesh, ~1/10 of a step doubling) before refining
            e_step = step_error(lv.by_steps(top - 1), steps)
        if e_space + e_step <= tol:
            return _accepted(lv, top, steps, r_fine, e_space, e_step,
                             estimate_keys(lv, [top - 2, top - 1, top], top - 1, steps))
        can_space = lv.segments(top + 1) <= s.max_segments
        can_step = 2 * steps <= s.max_steps_per_stroke
        if can_step and (e_step >= e_space or not can_space):
            steps *= 2
        elif can_space:
            top += 1
        else:
            raise _unmet(where, lv, s, top, steps, f, r_fine, e_space, e_step, tol, "solver.accuracy_rtol")


def _screening_step_error(d_by_steps: dict[int, float], steps: int) -> float:
    """:func:`step_error` at ``steps`` from the solves at steps/2 and, when >= STEP_RATIO_MIN_STEPS,
    steps/4 (screening solves 8 steps per stroke, whose halving ratio is pre-asymptotic: it never
    enters an observed ratio)."""
    used = {m: d for m, d in d_by_steps.items()
            if m in (steps, steps // 2) or (m == steps // 4 and m >= STEP_RATIO_MIN_STEPS)}
    return step_error(used, steps)


def solve_screening(robot: Robot, field: Field, settings: SolverSettings) -> ControlledOrbit:
    """The steady state at the screening accuracy (``solver.accuracy = "screening"``; docs/model.md,
    *Screening*), on the orbit of the orbit rule as :func:`solve_controlled`: :func:`_solve_screening`."""
    return _with_orbit_rule(_solve_screening, robot, field, settings)


def _solve_screening(robot: Robot, field: Field, settings: SolverSettings,
                     seed: tuple[PaddleSystem, PeriodicOrbit] | None) -> ControlledOrbit:
    """The steady state at the screening accuracy (``solver.accuracy = "screening"``): the
    displacement per period within max(atol / f, rtol |d|), rtol = max(accuracy_rtol, SCREENING_RTOL),
    by its own estimate, for searches that only rank designs (docs/model.md, *Screening*).

    It starts at half ``steps_per_stroke`` (16) on the two coarsest meshes of the controlled solve
    (accuracy_segments/4 and /2: 6 and 12 links, zoned as :class:`_Levels`) with the shooting's
    tolerances SCREENING_SHOOTING_FACTOR looser. Two meshes: the value is their Richardson extrapolant
    R = d_n + (d_n - d_{n/2}) / 3 and the estimate |d_n - d_{n/2}| / 3 (R's distance from the finer
    mesh: conservative for R) plus 4/3 of the finer mesh's step error (:func:`step_error` from its
    solve at half the steps). Where that exceeds the tolerance the resolution is refined as
    :func:`solve_controlled` does (steps doubled, or a finer mesh added), and from the third mesh on
    the estimate is the controlled one (two extrapolants, the middle mesh's step error).
    Raises SimulationError as :func:`solve_controlled`.
    """
    grow = SCREENING_SHOOTING_FACTOR
    s = settings.model_copy(update={
        "accuracy_rtol": relative_tolerance(settings),  # the levels' settings carry it (simulation's zero test)
        "state_tol": min(settings.state_tol * grow, 0.1),
        "speed_rtol": min(settings.speed_rtol * grow, 0.1),
    })
    lv = _Levels(robot, field, s, seed)
    f = field.frequency_Hz
    where = f"robot {robot.name!r} at {f:g} Hz, {field.amplitude_T:g} T (screening)"
    steps, top, n_meshes = max(s.steps_per_stroke // 2, 2), 1, 2
    while True:
        if lv.segments(top) > s.max_segments:
            raise _too_fine(where, lv, s, top - n_meshes + 1, top)
        ks = list(range(top - n_meshes + 1, top + 1))
        k_step = top if n_meshes == 2 else top - 1  # the mesh whose step error is measured
        try:
            d, half_resolved, diverged = _displacements(lv, ks, top, steps, k_step)
        except _Unresolved as err:
            top, n_meshes = err.k + 3, 3  # the meshes move above the unresolved one
            continue
        if not half_resolved:  # the step is too coarse for the stroke: double it
            if 2 * steps > s.max_steps_per_stroke:
                raise SimulationError(
                    f"{where}: {DIVERGED if diverged else 'no steady state'} at {steps} steps per stroke "
                    f"(or half that) on {lv.segments(k_step)} links, and {2 * steps} steps exceed "
                    f"solver.max_steps_per_stroke = {s.max_steps_per_stroke}; raise it, or reduce "
                    f"field.amplitude_T or cilium.magnetization_A_per_m"
                ) from None
            steps *= 2
            continue
        if n_meshes == 2:
            r_fine = d[1] + (d[1] - d[0]) / 3.0
            e_space = abs(d[1] - d[0]) / 3.0
            e_step = _EXTRAPOLANT_STEP_FACTOR * _screening_step_error(lv.by_steps(top), steps)
        else:
            r_fine = d[2] + (d[2] - d[1]) / 3.0
            e_space = abs(r_fine - (d[1] + (d[1] - d[0]) / 3.0))
            e_step = _screening_step_error(lv.by_steps(top - 1), steps)
        tol = displacement_tolerance(s, f, r_fine)
        if (n_meshes == 3 and tol < e_space + e_step and e_space + e_step * _BEST_RATIO_GAIN <= tol
                and lv.quarter(top - 1, steps)):
            e_step = _screening_step_error(lv.by_steps(top - 1), steps)  # the observed ratio (as controlled)
        if e_space + e_step <= tol:
            return _accepted(lv, top, steps, r_fine, e_space, e_step,
                             estimate_keys(lv, ks, k_step, steps, STEP_RATIO_MIN_STEPS))
        can_space = lv.segments(top + 1) <= s.max_segments
        can_step = 2 * steps <= s.max_steps_per_stroke
        if can_step and (e_step >= e_space or not can_space):
            steps *= 2
        elif can_space:
            top, n_meshes = top + 1, 3
        else:
            raise _unmet(where, lv, s, top, steps, f, r_fine, e_space, e_step, tol,
                         f"solver.accuracy_rtol (above {SCREENING_RTOL:g})")


def reference_displacement(robot: Robot, field: Field, settings: SolverSettings,
                           controlled: ControlledOrbit | None = None) -> float:
    """A fine reference for checking the control (tests, benchmarks/bench_accuracy.py): the
    Richardson extrapolant of the meshes 2x and 4x finer than the finest the controlled solve used
    (same zoning) at 4x its steps per stroke, displacement per period (m, body x). Its meshes are
    4x finer than those of the controlled extrapolant, so its mesh error is ~1/64 of that one's or
    less (the extrapolants converge as n^-3 or faster), its step error 1/16-1/64; each solve starts
    from the controlled orbit."""
    c = controlled or solve_controlled(robot, field, settings)
    d = []
    for k in (2, 4):
        s = settings.model_copy(update={"accuracy": "fixed", "segments": c.segments * k,
                                        "steps_per_stroke": 4 * c.steps_per_stroke})
        system = PaddleSystem(robot, field, s, magnetized=c.system.magnetized * k)
        d.append(periodic_orbit(system, *warm_start((c.system, c.orbit), system)).displacement_m)
    return d[1] + (d[1] - d[0]) / 3.0
