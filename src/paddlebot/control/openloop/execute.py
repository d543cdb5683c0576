"""Verify a plan by simulation: run every phase of the field program through the simulator.

Each robot keeps its cilium and disk state across phase switches, so the transient after a
frequency change is simulated, not assumed. Plans last hours of robot time (speeds ~1 um/s,
targets in mm), so a phase is executed smartly (design.md 7): the periodic orbit of the phase's
field is found by shooting; cycles are then simulated one by one from the state the previous
phase left until the state is on that orbit (to ``settle_tol`` of the tip swing) or until the
transient is a single slow mode decaying at a steady ratio, whose geometric tail is then summed in
closed form (to ``tail_tol_m``: :func:`_tail_converged`); every remaining whole cycle adds the
orbit's displacement per cycle. ``mode="brute"`` simulates every cycle
(tests compare the two). The body turns to the phase's field axis at each phase switch (the
steering input, design.md 4) keeping its cilium shape; it swims along that axis.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from typing import Callable, Literal, Sequence

import numpy as np
import xarray as xr

from ...params import Field, Robot, SolverSettings
from ...simulation import FORWARD
from ...solver.accuracy import solve_controlled
from ...solver.periodic import PaddleSystem, PeriodicOrbit, SimulationError, solve_orbit
from .plan import Plan

__all__ = ["execute", "Execution", "PhaseRun", "advance", "start_state", "steady_correction"]


@dataclass
class Execution:
    """Simulated execution of a plan: trajectories and final positions (m)."""

    dataset: xr.Dataset

    @property
    def final_positions_m(self) -> np.ndarray:
        return self.dataset.position.isel(point=-1).values

    def diverged(self) -> list[tuple[str, int, str]]:
        """Robots whose integration diverged: (robot, phase index, the solver's message)."""
        ds = self.dataset
        if "diverged_phase" not in ds:
            return []
        return [(str(r), int(k), str(m)) for r, k, m in zip(ds.robot.values, ds.diverged_phase.values,
                                                           ds.divergence.values) if k >= 0]

    def errors_m(self, targets_m: np.ndarray) -> np.ndarray:
        """Euclidean distance of each robot's final position from its target (m)."""
        return np.linalg.norm(self.final_positions_m - np.asarray(targets_m, dtype=float), axis=1)

    def trajectories(self) -> dict[str, np.ndarray]:
        ds = self.dataset
        return {str(r): ds.position.sel(robot=r).values for r in ds.robot.values}


@dataclass
class PhaseRun:
    """One robot through one phase (:func:`advance`): the state after it, its forward displacement (m)
    and how it was reached, enough to give the displacement after any whole number of its cycles."""

    y: np.ndarray  # state after the phase (link angles, disk angle; rad)
    displacement_m: float  # forward displacement over the whole phase (m)
    cycles_simulated: int  # cycles integrated before the orbit (or its geometric tail) took over
    n_cycles: int
    cycle_m: np.ndarray  # body displacement of each simulated cycle (m, body x; not yet forward), steady part
    # corrected to the error-controlled motion (steady_correction)
    orbit_m: float  # the same per cycle on the orbit (m, body x; 0 in brute mode)
    tail_dev_m: float = 0.0  # last simulated cycle's excess over the orbit, when a geometric tail was summed
    tail_ratio: float = 0.0  # its ratio per cycle (0: no tail)
    on_orbit: bool = False  # the phase ended on the periodic orbit (``y`` is then exactly its start state)
    orbit_y0: np.ndarray | None = None  # with a tail: the orbit's start state,
    tail_state: np.ndarray | None = None  # the state's deviation from it after the simulated cycles,
    settle_abs: float = 0.0  # and the deviation (rad) within which a state is on the orbit

    @property
    def ends_on_orbit(self) -> bool:
        """True when the phase ended on the periodic orbit (``y`` is then exactly the orbit's start state)."""
        return self.on_orbit

    @property
    def extends(self) -> bool:
        """True when the run gives any length past its simulated cycles (:meth:`resized`): it reached
        the orbit or summed a geometric tail."""
        return self.on_orbit or self.tail_ratio > 0.0

    def displacement_after(self, cycles: np.ndarray) -> np.ndarray:
        """Forward displacement (m) after each of ``cycles`` (whole cycles, 0..n_cycles) of the phase."""
        k = np.asarray(cycles, dtype=np.int64)
        done = self.cycles_simulated
        sim = np.concatenate([[0.0], np.cumsum(self.cycle_m)])
        extra = np.maximum(k - done, 0)
        x = sim[np.minimum(k, done)] + extra * self.orbit_m
        if self.tail_ratio:
            r = self.tail_ratio
            x = x + self.tail_dev_m * r * (1.0 - r**extra) / (1.0 - r)
        return FORWARD * x

    def resized(self, n: int) -> PhaseRun:
        """The same run as a phase of ``n`` cycles: n >= cycles_simulated, and past n_cycles only a run
        that :attr:`extends`."""
        if n < self.cycles_simulated or (n > self.n_cycles and not self.extends):
            raise ValueError(f"a run of {self.n_cycles} cycles ({self.cycles_simulated} simulated) cannot give {n}")
        y, on = self.y, self.on_orbit
        if self.tail_ratio:
            y, on = _tail_end(self.orbit_y0, self.tail_state, self.tail_ratio, n - self.cycles_simulated,
                              self.settle_abs)
        return replace(self, y=y, displacement_m=float(self.displacement_after(np.array([n]))[0]), n_cycles=n,
                       on_orbit=on)


#: Largest state deviation from the orbit, in tip swings, at which a geometric tail may be summed
#: (the transient's last cycles must be in the linear regime of the period map).
TAIL_LINEAR_DEV = 1.0


#: How far the ratio of successive changes of the tail estimates may move between cycles for the
#: Aitken bound to be trusted (:func:`_tail_converged`; a transient still leaving its nonlinear
#: regime turns the estimates round, and a single ratio there can look small).
TAIL_RHO_STEADY = 0.05


def _tail_converged(est: list[float], tail_tol_m: float) -> bool:
    """Whether the single-mode estimates of a phase's displacement (one per cycle; the last four are
    used) have converged to within ``tail_tol_m`` (m).

    Each estimate sums the geometric tail at the latest ratio. Its error decays like the next mode's
    ratio rho = d2 / d1 of the estimates' successive changes, so what is left is about
    |d2| rho / (1 - rho) (Aitken's delta-squared); |d2| / (1 - rho) bounds it, trusted only when rho
    is steady (:data:`TAIL_RHO_STEADY`) and the changes are already small. On 45 switches of the
    paper's robots (0.3-25 Hz, phases of 60-400 cycles) the error of the sum stayed below 2 tolerances."""
    if len(est) < 4:
        return False
    d0, d1, d2 = est[-3] - est[-4], est[-2] - est[-3], est[-1] - est[-2]
    if d1 == 0.0 or d0 == 0.0:
        return d2 == 0.0 and d1 == 0.0
    rho = d2 / d1
    return (0.0 <= rho < 1.0 and abs(rho - d1 / d0) < TAIL_RHO_STEADY
            and abs(d2) / (1.0 - rho) < tail_tol_m and abs(d1) < 10.0 * tail_tol_m)


def _tail_end(y0: np.ndarray, dev: np.ndarray, r: float, rest: int, settle_abs: float) -> tuple[np.ndarray, bool]:
    """The state ``rest`` cycles after a deviation ``dev`` from an orbit's y0 that decays at ratio r per
    cycle, and whether it is on the orbit (to ``settle_abs``; then exactly y0)."""
    left = r**rest * dev
    if np.max(np.abs(left)) <= settle_abs:
        return y0.copy(), True
    return y0 + left, False


def start_state(robot: Robot, field: Field, settings: SolverSettings) -> np.ndarray:
    """A robot's state before its first phase: pre-bent by half a period of -B0 of ``field``."""
    system = PaddleSystem(robot, field, settings)
    return system.prebend(system.initial_state())


def advance(robot: Robot, field: Field, settings: SolverSettings, y: np.ndarray | None, n_cycles: int,
            mode: str = "smart", settle_tol: float = 1e-5,
            solved: tuple[PaddleSystem, PeriodicOrbit] | None = None,
            correction_m: float | None = None, tail_tol_m: float = 1e-9) -> PhaseRun:
    """Advance one robot through ``n_cycles`` of ``field`` from state ``y`` (None: a fresh robot, pre-bent).

    ``solved``: the (system, orbit) of :func:`solve_orbit` for this robot and field, and
    ``correction_m`` its :func:`steady_correction`, when the caller keeps them (else computed here).
    Smart mode: see the module docstring; ``tail_tol_m`` bounds the error of a summed tail (m). After
    a tail the end state is the orbit's plus the last simulated deviation decayed at the tail's ratio.
    """
    if y is None:
        y = start_state(robot, field, settings)
    total = 0.0
    cycle: list[float] = []
    # solve_orbit refines the steps if the integration diverges
    system, orbit = solved if solved is not None else solve_orbit(robot, field, settings)
    corr = steady_correction(robot, field, settings, orbit) if correction_m is None else correction_m
    if mode == "brute":
        system = PaddleSystem(robot, field, settings)
        for _ in range(n_cycles):
            y, d = system.period(y)
            total += d + corr
            cycle.append(d + corr)
        return PhaseRun(y, FORWARD * total, n_cycles, n_cycles, np.array(cycle), 0.0)
    tol = settle_tol * orbit.swing_rad
    d_star = orbit.displacement_m
    done = 0
    prev_dev = 0.0
    est: list[float] = []  # the phase's displacement, estimated after each cycle with a single-mode tail
    tail = (0.0, 0.0)
    on_orbit = False
    while done < n_cycles:
        if np.max(np.abs(y - orbit.y0)) <= tol:
            on_orbit = True
            break
        y, d = system.period(y)
        total += d
        cycle.append(d)
        done += 1
        dev = d - d_star
        r = dev / prev_dev if prev_dev != 0.0 else 0.0
        prev_dev = dev
        rest = n_cycles - done
        if not 0.0 < r < 1.0 or rest == 0:
            est.clear()
            continue
        # once the transient is a single slow mode (the per-cycle excess displacement decays
        # geometrically at a steady ratio), sum its geometric tail instead of marching it out
        tail_m = dev * r * (1.0 - r**rest) / (1.0 - r)
        est.append(total + tail_m + rest * d_star)
        if (_tail_converged(est, tail_tol_m)
                and np.max(np.abs(y - orbit.y0)) < TAIL_LINEAR_DEV * orbit.swing_rad):
            total += tail_m
            tail = (dev, r)
            break
    rest = n_cycles - done
    extra = {}
    if tail[1]:
        extra = dict(orbit_y0=orbit.y0, tail_state=y - orbit.y0, settle_abs=tol)
        y, on_orbit = _tail_end(orbit.y0, y - orbit.y0, tail[1], rest, tol)
        total += rest * d_star
    elif rest:
        total += rest * d_star
        y = orbit.y0.copy()
    total += n_cycles * corr
    return PhaseRun(y, FORWARD * total, done, n_cycles, np.array(cycle) + corr, d_star + corr, *tail,
                    on_orbit=on_orbit, **extra)


def steady_correction(robot: Robot, field: Field, settings: SolverSettings, orbit: PeriodicOrbit) -> float:
    """Body displacement per cycle (m, body x) that turns the marched mesh's steady motion into the
    error-controlled one (``solver.accuracy = "controlled"``; 0 when ``"fixed"``).

    The plan's robots are marched on one mesh (``settings.segments``), whose steady speed can be far
    from the extrapolated speed maps the plan was made with (robot 1 at 25 Hz: 40 % at 48 links). The
    switch transients are the mesh's own; every cycle's steady part is corrected by the difference
    between the controlled displacement per period and the mesh's orbit.
    """
    if settings.accuracy == "fixed":
        return 0.0
    return solve_controlled(robot, field, settings).displacement_m - orbit.displacement_m


def _run_phase(robot: Robot, field: Field, settings: SolverSettings, y: np.ndarray, n_cycles: int,
               mode: str, settle_tol: float) -> tuple[np.ndarray, float, int]:
    """Advance one robot through ``n_cycles`` of ``field`` from state y.

    Returns (state after the phase, forward displacement in m, cycles actually simulated).
    """
    run = advance(robot, field, settings, y, n_cycles, mode, settle_tol)
    return run.y, run.displacement_m, run.cycles_simulated


#: With a ``field_fn``, a phase is rerun at the field of its path's midpoint when that amplitude
#: differs from the start's by more than this fraction.
MIDPOINT_RTOL = 1e-5


def _execute_robot(robot: Robot, plan: Plan, settings: SolverSettings, mode: str,
                   settle_tol: float, start_m: np.ndarray | None = None,
                   field_fn: Callable | None = None) -> tuple[list[float], list[int], tuple[int, str]]:
    """One robot through every phase: forward displacement and cycles simulated per phase, and
    (phase, message) where its integration diverged ((-1, "") when it did not; NaN from there on).

    ``field_fn(phase, position_m)`` (e.g. coils.planning.CoilDrive) gives the field the robot feels
    in a phase: first at its start position; when the amplitude at the midpoint of the path it then
    swam differs by more than MIDPOINT_RTOL, the phase is rerun at the midpoint's field."""
    y = None
    pos = np.zeros(3) if start_m is None else np.asarray(start_m, dtype=float)
    disp, simulated = [], []
    for k, phase in enumerate(plan.phases):
        try:
            field = phase.drive if field_fn is None else field_fn(phase, pos)
            if y is None:
                y = start_state(robot, field, settings)
            y_in = y
            y, d, done = _run_phase(robot, field, settings, y, int(phase.n_cycles), mode, settle_tol)
            if field_fn is not None:
                mid = field_fn(phase, pos + 0.5 * d * phase.axis_vector)
                if abs(mid.amplitude_T - field.amplitude_T) > MIDPOINT_RTOL * field.amplitude_T:
                    y, d, done = _run_phase(robot, mid, settings, y_in, int(phase.n_cycles), mode, settle_tol)
        except SimulationError as e:  # the robot's position is unknown from here on: a result, not a crash
            n_left = plan.n_phases - k
            return disp + [float("nan")] * n_left, simulated + [0] * n_left, (k, str(e))
        pos = pos + d * phase.axis_vector
        disp.append(d)
        simulated.append(done)
    return disp, simulated, (-1, "")


def execute(
    plan: Plan,
    robots: Sequence[Robot],
    starts_m: np.ndarray,
    settings: SolverSettings | None = None,
    mode: Literal["smart", "brute"] = "smart",
    settle_tol: float = 1e-5,
    client=None,
    field_fn: Callable | None = None,
) -> Execution:
    """Simulate ``plan`` for ``robots`` (in ``plan.robots`` order) starting at ``starts_m`` (n, 3).

    Every phase must have whole cycles. Before the first phase each robot is pre-bent by half a
    period of -B0 (as in a single simulation). Returns positions at every phase boundary.
    With a ``dask.distributed.Client`` the robots run in parallel, one task each. ``field_fn``
    (picklable): the field each robot feels in a phase at its position (see :func:`_execute_robot`;
    None: the phase's ideal drive everywhere).
    """
    settings = settings or SolverSettings()
    starts = np.asarray(starts_m, dtype=float).reshape(len(robots), 3)
    if [r.name for r in robots] != list(plan.robots):
        raise ValueError(f"robots {[r.name for r in robots]} do not match the plan's {plan.robots}")
    if not plan.is_whole_cycle:
        raise ValueError("execute needs a whole-cycle plan (plan with whole_cycles=True)")
    if client is not None:  # robots are independent: one task each
        futures = [client.submit(_execute_robot, r, plan, settings, mode, settle_tol, starts[i], field_fn, pure=False)
                   for i, r in enumerate(robots)]
        per_robot = client.gather(futures)
    else:
        per_robot = [_execute_robot(r, plan, settings, mode, settle_tol, starts[i], field_fn) for i, r in enumerate(robots)]
    disp = np.array([d for d, _, _ in per_robot]).reshape(len(robots), plan.n_phases)
    simulated = np.array([c for _, c, _ in per_robot], dtype=int).reshape(len(robots), plan.n_phases)
    failed = [f for _, _, f in per_robot]
    axes = np.array([p.axis_vector for p in plan.phases]).reshape(plan.n_phases, 3)
    steps = disp[:, :, None] * axes[None, :, :]
    pos = np.concatenate([starts[:, None, :], starts[:, None, :] + np.cumsum(steps, axis=1)], axis=1)
    t = np.concatenate([[0.0], np.cumsum(plan.durations_s)])
    ds = xr.Dataset(
        {
            "position": (("robot", "point", "xyz"), pos, {"units": "m", "long_name": "robot position at phase boundaries"}),
            "phase_displacement": (("robot", "phase"), disp, {"units": "m", "long_name": "forward displacement in each phase"}),
            "cycles_simulated": (("robot", "phase"), simulated,
                                 {"long_name": "cycles simulated before the periodic orbit took over"}),
            "diverged_phase": (("robot",), np.array([k for k, _ in failed], dtype=int),
                               {"long_name": "phase in which the robot's integration diverged (-1: none; "
                                             "positions from that phase on are NaN)"}),
            "divergence": (("robot",), np.array([m for _, m in failed], dtype=str),
                           {"long_name": "the solver's message where the integration diverged"}),
        },
        coords={
            "robot": list(plan.robots),
            "time": ("point", t, {"units": "s"}),
            "xyz": ["x", "y", "z"],
            "phase": np.arange(plan.n_phases),
        },
        attrs={"mode": mode, "settle_tol": settle_tol, "solver": json.dumps(settings.model_dump())},
    )
    return Execution(ds)
