"""Robots played chunk by chunk through the simulator, and the nominal twin built on them.

:class:`RobotSet` advances each robot through one phase at a time from the state the previous one
left (:func:`paddlebot.control.openloop.execute.advance`), caching the periodic orbits and the runs, exactly:
a run that starts on an orbit per (orbit, field) (a switch between two settled strokes is the same
whenever it happens, and serves every length once past its transient), any other per the history of
its start state since the last orbit (so a sequence that the controller predicts and then plays, or
predicts again, is simulated once). The simulated plant's true robots are a :class:`RobotSet`; so is
the controller's :class:`NominalTwin` (on a coarser mesh: control.closedloop.controller, ``twin_segments``).

Steady-state speed maps miss what happens at a phase switch: the cilia settle into the new
frequency's stroke over a few to a few hundred cycles and move the robot by up to ~25 um whatever the
phase's length (docs/control.md, Verification). The twin plays the nominal designs through every
commanded chunk and gives each chunk's *transient* (its forward displacement beyond the steady
orbit's, at every frame), and predicts the transients of a planned sequence of phases (what-if,
from its current state), so that the planner can aim past them.
"""

from __future__ import annotations

from concurrent.futures.process import BrokenProcessPool
from typing import Callable, Hashable, Sequence

import numpy as np
import xarray as xr

from ...params import Field, Robot, SolverSettings
from ...simulation import FORWARD
from ...solver.batch import process_map
from ...solver.periodic import (
    REFINEMENTS,
    DivergenceError,
    PeriodicOrbit,
    SimulationError,
    solve_orbit,
)
from ...speedmap_format import read_speed_surface
from ..openloop.execute import PhaseRun, advance, steady_correction
from ..openloop.plan import Phase
from ..openloop.verify import UNSETTLED_MIN_CYCLES

__all__ = ["RobotSet", "NominalTwin", "transient_at", "never_settled"]

_PAIR_CACHE_MAX = 20_000


def never_settled(run: PhaseRun) -> bool:
    """A run of at least UNSETTLED_MIN_CYCLES cycles that never reached a periodic stroke (every cycle
    simulated; the verification's criterion): its speed is not the speed map's."""
    return run.n_cycles >= UNSETTLED_MIN_CYCLES and run.cycles_simulated >= run.n_cycles and not run.extends


def transient_at(run: PhaseRun, cycles: np.ndarray) -> np.ndarray:
    """Forward displacement beyond the steady orbit's (m) after ``cycles`` (real, 0..n) of a phase run
    (linear between whole cycles)."""
    c = np.clip(np.asarray(cycles, dtype=float), 0.0, run.n_cycles)
    lo = np.floor(c).astype(np.int64)
    hi = np.minimum(lo + 1, run.n_cycles)
    w = c - lo
    ex_lo = run.displacement_after(lo) - lo * FORWARD * run.orbit_m
    ex_hi = run.displacement_after(hi) - hi * FORWARD * run.orbit_m
    return (1.0 - w) * ex_lo + w * ex_hi


def _orbit_point(point: tuple[Robot, Field, SolverSettings, bool]) -> tuple | SimulationError:
    """One robot's (system, orbit, steady correction or None) under a field, for RobotSet._prefetch."""
    robot, field, settings, correction = point
    try:
        system, orbit = solve_orbit(robot, field, settings)
        return system, orbit, steady_correction(robot, field, settings, orbit) if correction else None
    except SimulationError as err:
        return err


class RobotSet:
    """Robots that keep their state (cilium shape) from phase to phase (module docstring).

    ``field_of(phase)`` is the field the robots feel when ``phase`` is commanded (default: the
    phase's own drive); a caller that gives each robot its own field (a coil system's local
    amplitude) runs it with :meth:`trial` and keeps it with :meth:`commit`.
    """

    def __init__(self, robots: Sequence[Robot], settings: SolverSettings | None = None,
                 field_of: Callable[[Phase], Field] | None = None) -> None:
        self.robots = list(robots)
        self.settings = settings or SolverSettings()
        self.field_of = field_of or (lambda p: p.drive)
        self.y: list[np.ndarray | None] = [None] * len(self.robots)
        # what each state is (_next_state): None a fresh robot, ("orbit", field key) on that field's
        # orbit, else the id of (state before, field key, cycles) of the run that left it
        self.state: list[Hashable] = [None] * len(self.robots)
        self._orbits: dict[tuple, tuple] = {}
        self._pairs: dict[tuple, PhaseRun] = {}
        self._ids: dict[tuple, int] = {}

    @staticmethod
    def _key(field: Field) -> tuple:
        """The whole field: waveform, amplitude, frequency, duty and the coil driver (None: ideal)."""
        return (field.waveform, field.amplitude_T, field.frequency_Hz, field.duty, field.driver)

    def solved(self, i: int, field: Field, settings: SolverSettings | None = None) -> tuple:
        """(system, orbit, steady correction per cycle in m) of robot i under ``field`` (cached)."""
        settings = settings or self.settings
        key = (i, *self._key(field), settings.steps_per_stroke)
        if key not in self._orbits:
            system, orbit = solve_orbit(self.robots[i], field, settings)
            self._orbits[key] = (system, orbit, self._correction(i, field, orbit, settings))
        return self._orbits[key]

    def _correction(self, i: int, field: Field, orbit: PeriodicOrbit, settings: SolverSettings) -> float:
        return steady_correction(self.robots[i], field, settings, orbit)

    def _prefetch(self, field: Field) -> None:
        """Solve the orbits (and the plant's steady corrections) of every robot not yet solved under
        ``field`` as one batch on the process pool (solver.batch); the same numbers as :meth:`solved`."""
        keys = [(i, *self._key(field), self.settings.steps_per_stroke) for i in range(len(self.robots))]
        missing = [i for i, k in enumerate(keys) if k not in self._orbits]
        if len(missing) < 2:
            return
        plant = type(self)._correction is RobotSet._correction
        try:
            out = process_map(_orbit_point, [(self.robots[i], field, self.settings, plant) for i in missing])
        except (BrokenProcessPool, OSError):  # a worker died or none could start: solved() solves them here
            return
        for i, res in zip(missing, out):
            if isinstance(res, tuple):  # a failure is raised (or retried) by solved() when it is asked for
                system, orbit, corr = res
                self._orbits[keys[i]] = (system, orbit, corr if plant else self._correction(i, field, orbit, self.settings))

    def _advance(self, i: int, field: Field, y: np.ndarray | None, n: int) -> PhaseRun:
        """execute.advance; a transient whose integration diverges is redone with more steps per stroke."""
        m = self.settings.steps_per_stroke
        for k in (1, *REFINEMENTS):
            settings = self.settings if k == 1 else self.settings.model_copy(update={"steps_per_stroke": m * k})
            system, orbit, corr = self.solved(i, field, settings)
            try:
                return advance(self.robots[i], field, settings, y, n, solved=(system, orbit), correction_m=corr)
            except DivergenceError:
                continue
        raise SimulationError(f"robot {self.robots[i].name!r} at {field.frequency_Hz:g} Hz: the transient after the "
                              f"switch diverged at every solver.steps_per_stroke up to {m * REFINEMENTS[-1]}")

    def _next_state(self, state: Hashable, field: Field, run: PhaseRun) -> Hashable:
        """What the state after ``run`` (``field`` from ``state``) is: the orbit, or the run's history."""
        if run.ends_on_orbit:
            return ("orbit", self._key(field))
        return self._ids.setdefault((state, self._key(field), run.n_cycles), len(self._ids))

    def _store(self, key: tuple, run: PhaseRun) -> None:
        if len(self._pairs) < _PAIR_CACHE_MAX:
            self._pairs[key] = run

    def _run(self, i: int, field: Field, n: int, y: np.ndarray | None, state: Hashable) -> PhaseRun:
        """Robot i through n cycles of ``field`` from y, whose history is ``state`` (:meth:`_next_state`).

        Cached, exactly (the simulation is deterministic): a run from an orbit is kept per (robot,
        orbit, field) and serves every length once it has reached the new orbit (a switch between two
        settled strokes is the same whenever it happens); any other run, and one from an orbit that
        stops before the new orbit, is kept per (robot, state, field, cycles), so a sequence the
        controller predicted and then plays, or predicts again, is simulated once."""
        fk = self._key(field)
        exact = (i, state, fk, n)
        run = self._pairs.get(exact)
        if run is not None:
            return run
        if not (isinstance(state, tuple) and state[0] == "orbit"):
            run = self._advance(i, field, y, n)
            self._store(exact, run)
            return run
        key = (i, state, fk)
        run = self._pairs.get(key)
        if run is None or (run.n_cycles < n and not run.extends):
            run = self._advance(i, field, y, n)
            self._store(key, run)
        if run.n_cycles == n:
            return run
        if n <= run.cycles_simulated:  # not past the cached transient: its end state is not stored
            run = self._advance(i, field, y, n)
            self._store(exact, run)
            return run
        # the cached run reached the orbit, or summed its tail, within n cycles: the same transient,
        # another length
        return run.resized(n)

    def trial(self, i: int, field: Field, n: int) -> PhaseRun:
        """Robot i through n cycles of ``field`` from its current state (nothing committed)."""
        return self._run(i, field, n, self.y[i], self.state[i])

    def commit(self, i: int, field: Field, run: PhaseRun) -> None:
        """Robot i's state becomes the end of ``run`` (a run of ``field`` from its current state)."""
        self.state[i] = self._next_state(self.state[i], field, run)
        self.y[i] = run.y

    def play(self, phase: Phase) -> list[PhaseRun]:
        """Every robot through ``phase`` (committed): one run each."""
        field = self.field_of(phase)
        self._prefetch(field)
        runs = []
        for i in range(len(self.robots)):
            run = self.trial(i, field, int(phase.n_cycles))
            self.commit(i, field, run)
            runs.append(run)
        return runs

    def predict(self, phases: Sequence[Phase]) -> np.ndarray:
        """(n_phases, n_robots) transient (m, forward) of each phase if ``phases`` were played in order
        from the current states (nothing committed; the runs stay cached for when they are played)."""
        out = np.zeros((len(phases), len(self.robots)))
        for i in range(len(self.robots)):
            y, state = self.y[i], self.state[i]
            for p, phase in enumerate(phases):
                field = self.field_of(phase)
                run = self._run(i, field, int(phase.n_cycles), y, state)
                out[p, i] = transient_at(run, np.array([run.n_cycles]))[0]
                y, state = run.y, self._next_state(state, field, run)
        return out


class NominalTwin(RobotSet):
    """The model's robots (nominal designs, commanded field) played through every commanded chunk.

    With ``speed_maps`` (the nominal maps or surfaces, same drive as the phases) the steady motion at a
    grid drive point is the map's (the error-controlled speed the maps already hold, not solved again);
    the transient is the nominal robot's at each phase's own drive (frequency, amplitude, duty).
    ``field_of``: the field the twin plays for a phase (under coils: the phase axis's realized wave
    at the centre, control.closedloop.coil_loop; default: the phase's ideal drive).
    """

    def __init__(self, robots: Sequence[Robot], settings: SolverSettings | None = None,
                 speed_maps: Sequence[xr.DataArray] | None = None,
                 field_of: Callable[[Phase], Field] | None = None) -> None:
        super().__init__(robots, settings, field_of)
        self._maps = [self._table(read_speed_surface(m, k, allow_nan=True)) for k, m in enumerate(speed_maps or [])]
        self.unsettled = np.zeros(len(self.robots), dtype=bool)  # per robot: the last played phase never settled

    @staticmethod
    def _table(d) -> dict:
        """{(f, amplitude, duty): U}; a frequency map's unstated drive is None (any)."""
        F, B, D, U, _ = d.columns()
        key = lambda v: float(v) if np.isfinite(v) else None  # noqa: E731
        return {(float(f), key(b), key(du)): float(u) for f, b, du, u in zip(F, B, D, U)}

    def _correction(self, i: int, field: Field, orbit: PeriodicOrbit, settings: SolverSettings) -> float:
        u = None
        if self._maps:
            t = self._maps[i]
            u = t.get((field.frequency_Hz, field.amplitude_T, field.duty), t.get((field.frequency_Hz, None, None)))
        if u is None or not np.isfinite(u):
            return super()._correction(i, field, orbit, settings)
        return FORWARD * u / field.frequency_Hz - orbit.displacement_m

    def advance(self, phase: Phase, frame_cycles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Play ``phase`` on the twin. Returns the transient (m, forward) at each frame ((n_robots, N),
        frames given as cycles since the phase started) and over the whole phase (n_robots,)."""
        runs = self.play(phase)
        self.unsettled = np.array([never_settled(r) for r in runs])
        at = np.array([transient_at(r, frame_cycles) for r in runs]).reshape(len(runs), np.size(frame_cycles))
        total = np.array([transient_at(r, np.array([r.n_cycles]))[0] for r in runs])
        return at, total
