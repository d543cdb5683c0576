"""The closed loop's problem: what every run of a plan request shares (`paddlebot control`, `paddlebot lab`).

:func:`problem_from_request` reads a PLAN_REQUEST once into a :class:`Problem`: its robots (request names),
their speed maps as ``paddlebot plan`` computes them (control.openloop.request.request_speed_maps: a speed
surface over frequency x amplitude x duty when ``[planner]`` has ``amplitudes_T`` or ``duties``, the
``exclude`` points unknown), starts, targets, the controller's settings from the request's rules, the
nominal plan (equal to ``paddlebot plan``'s, phase for phase) and a workspace box around its path.
:func:`load_closed_loop_request` refuses, in one line, what the closed loop cannot play.
:func:`trial_plant` is the simulated plant of a problem (a Monte Carlo trial's, a simulated lab rig's).
"""

from __future__ import annotations

import hashlib
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import xarray as xr

from ..._version import VERSION_STAMP
from ...coils.planning import load_request_coils
from ...params import Robot, SolverSettings
from ...speedmap_format import SpeedMapFn, is_surface, make_speed_map, read_speed_map, read_speed_surface
from ...studies.spec import json_sha256
from ..openloop.figures import piecewise_linear_trajectories
from ..openloop.planner import PlannerWarning, plan_motion
from ..openloop.request import (
    PlanRequest,
    load_plan_request,
    request_frequencies,
    request_robots,
    request_speed_maps,
)
from .coil_loop import LoopCoils
from .controller import ControllerSettings
from .plant import SimulatedPlant
from .tracks import FaultyTracks, TrackFaults

__all__ = ["Problem", "ControlRequestError", "load_closed_loop_request", "problem_from_request", "problem_key",
           "Case", "trial_plant"]


@dataclass(frozen=True)
class Case:
    """One kind of plant (SI units; ``scatter``: coefficient(s) of variation, see :class:`SimulatedPlant`)."""

    name: str
    scatter: float | Mapping[str, float] = 0.0
    noise_m: float = 2e-6
    factor_range: tuple[float, float] | None = None
    amplitude_factor: float = 1.0
    frame_rate_Hz: float = 0.1
    time_target: float = 1.3  # the closed loop should finish within this x the nominal plan's time
    faults: TrackFaults | None = None  # a real tracker's outliers, lost frames and common drift (None: clean)


@dataclass
class Problem:
    """What every trial shares: the model (nominal robots and speed maps or surfaces), starts and targets
    (m), the nominal (open-loop) plan and the controller settings."""

    robots: list[Robot]
    maps: list[xr.DataArray]
    starts_m: np.ndarray
    targets_m: np.ndarray
    controller: ControllerSettings = field(default_factory=ControllerSettings)
    oracle_frequencies_Hz: np.ndarray | None = None  # None: no oracle plans
    solver: SolverSettings | None = None  # the simulator's settings (plant and twin)
    nominal_plan: Any = None  # PlanResult; filled by run_montecarlo
    coils: Any = None  # control.closedloop.coil_loop.LoopCoils: realized waves, local amplitudes, the envelope; None: ideal
    notes: list[str] = field(default_factory=list)  # for control.md (e.g. the coil system and its envelope)

    @property
    def names(self) -> list[str]:
        return [r.name for r in self.robots]

    @property
    def drive_grid(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(amplitudes T, duties) of speed surfaces; None for frequency maps."""
        if not is_surface(self.maps[0]):
            return None
        d = read_speed_surface(self.maps[0], allow_nan=True)
        return d.amplitudes_T, d.duties

    def plan(self, maps: Sequence[xr.DataArray]) -> Any:
        """The whole-cycle plan from the starts on ``maps`` (the controller's directions, phase cap,
        tolerance, travel penalty; a surface's columns carry their drive)."""
        c = self.controller
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PlannerWarning)
            return plan_motion(maps, self.starts_m, self.targets_m, directions=c.directions, whole_cycles=True,
                               position_tol_m=c.tolerance_m, max_phases=c.max_phases, travel_penalty=c.travel_penalty,
                               time_limit_s=c.plan_time_limit_s, waveform=c.waveform, amplitude_T=c.amplitude_T)

    def true_maps(self, plant: Any) -> list[xr.DataArray]:
        """The true robots' speed maps (surfaces on the same drive grid) of a simulated plant on the
        oracle's frequencies: what the oracle plans on."""
        c, grid = self.controller, self.drive_grid
        if grid is None:
            return plant.true_speed_maps(self.oracle_frequencies_Hz, c.waveform, c.amplitude_T)
        true = plant.true_speed_surfaces(self.oracle_frequencies_Hz, *grid, c.waveform)
        f = self.maps[0].frequency.values
        if np.array_equal(np.asarray(self.oracle_frequencies_Hz, float), f):  # the request's grid: its exclude too
            true = [t.where(np.isfinite(m.values)) for t, m in zip(true, self.maps)]
        return true


class ControlRequestError(ValueError):
    """A plan request the closed loop cannot play."""


def load_closed_loop_request(request_path: str | Path) -> tuple[PlanRequest, list[Path]]:
    """:func:`load_plan_request` for the closed loop (`paddlebot control`, `paddlebot lab`): also raises
    :class:`ControlRequestError` in one line for what it cannot play as written: directions = "any",
    continuous phases, a sine wave with [coils], or ``max_speed_rel_error`` (the learned maps' error is
    what the loop learns, not the solver's: it would drop every drive point not yet measured)."""
    req, configs = load_plan_request(request_path)
    P = req.planner
    if P.directions == "any":
        raise ControlRequestError(f"{request_path}: planner.directions = 'any': the closed loop plays coordinate axes only "
                                  f"(use 'axes' or 'signed-axes')")
    if not P.whole_cycles:
        raise ControlRequestError(f"{request_path}: planner.whole_cycles = false: the closed loop plays whole cycles")
    if req.coils is not None and P.waveform != "square":
        raise ControlRequestError(f"{request_path}: planner.waveform = {P.waveform!r} with [coils]: a coil driver "
                                  f"plays square waves only")
    if P.max_speed_rel_error is not None:
        raise ControlRequestError(f"{request_path}: planner.max_speed_rel_error = {P.max_speed_rel_error:g}: the closed "
                                  f"loop plans on the speeds it learns, whose error is its own, not the solver's; "
                                  f"remove it to run the closed loop (`paddlebot plan` uses it)")
    return req, configs


def problem_from_request(request_path: str | Path, speed_map_fn: SpeedMapFn, workspace_margin_m: float | None = 10e-3,
                         oracle_frequencies: int = 50) -> Problem:
    """The closed-loop problem of a PLAN_REQUEST (module docstring): a workspace box around the nominal
    plan's path (piecewise linear) widened by ``workspace_margin_m`` (None: no box); the oracle on
    ``oracle_frequencies`` log-spaced frequencies of the grid's range (0: none); on a drive grid over its
    amplitudes and duties, on the request's own frequencies (and without its ``exclude`` points) when
    they are no more (each frequency costs one steady state per slice and robot).

    With a ``[coils]`` section (as ``paddlebot plan``): the grid is cut to the frequencies every
    axis's driver plays at the amplitude (the envelope's intersection), the maps are the reference
    axis's realized-wave maps (``speed_map_fn(config, frequencies, field)``), and the plants play the
    realized waves at each robot's local amplitude (``coils.local_amplitude``; control.closedloop.coil_loop).

    Raises ConfigError for a bad request and :class:`ControlRequestError` for one the closed loop
    cannot play (:func:`load_closed_loop_request`, or no frequency every axis plays).
    """
    req, configs = load_closed_loop_request(request_path)
    P = req.planner
    freqs = request_frequencies(req)
    coils, notes = None, []
    if req.coils is None:
        maps = request_speed_maps(req, configs, speed_map_fn)  # the planner's own: surfaces, exclude
    else:
        coils = LoopCoils(load_request_coils(Path(request_path), req.coils.config), req.coils.local_amplitude)
        ok = coils.playable(freqs, P.amplitude_T)
        if not ok.any():
            raise ControlRequestError(f"{request_path}: planner.amplitude_T = {P.amplitude_T:g} T: no grid frequency is "
                                      f"playable on every axis of {coils.system.name} (at {freqs[0]:.4g} Hz "
                                      f"{coils.why_not(float(freqs[0]), P.amplitude_T)})")
        notes.append(coils.describe(freqs, freqs[ok], P.amplitude_T))
        freqs = freqs[ok]
        drive = coils.reference_field(float(freqs[0]), P.amplitude_T)
        maps = []
        for r, cp in zip(req.robots, configs):
            d = read_speed_map(speed_map_fn(cp, freqs, drive))
            maps.append(make_speed_map(r.name, d.frequencies_Hz, d.speeds_m_s,
                                       d.errors_m_s if np.isfinite(d.errors_m_s).any() else None, config=str(cp)))
    controller = ControllerSettings(tolerance_m=P.position_tol_m, directions=P.directions, max_phases=P.max_phases,
                                    waveform=P.waveform, amplitude_T=P.amplitude_T, travel_penalty=P.travel_penalty)
    if P.drive_grid is not None:  # the twin's coarser mesh is validated on frequency maps only (docs/closed_loop.md)
        controller = replace(controller, twin_segments=None, twin_steps_per_stroke=None)
    oracle = np.geomspace(freqs.min(), freqs.max(), oracle_frequencies) if oracle_frequencies else None
    if oracle is not None and req.planner.drive_grid is not None and freqs.size <= oracle_frequencies:
        oracle = freqs  # a surface: the request's own columns (x its slices), not more frequencies than the plan had
    if oracle is not None and coils is not None:
        oracle = oracle[coils.playable(oracle, P.amplitude_T)]
    pb = Problem(request_robots(req, configs), maps, req.starts_m(), req.targets_m(), controller,
                 oracle_frequencies_Hz=oracle, coils=coils, notes=notes)
    pb.nominal_plan = pb.plan(maps)
    if workspace_margin_m is not None:
        path = np.vstack(list(piecewise_linear_trajectories(pb.nominal_plan.plan, maps, pb.starts_m).values()))
        box = (tuple(path.min(axis=0) - workspace_margin_m), tuple(path.max(axis=0) + workspace_margin_m))
        pb.controller = replace(controller, workspace_m=box)
    return pb


def trial_plant(problem: Problem, case: Case, seed: int) -> SimulatedPlant | FaultyTracks:
    """The simulated plant of one trial (its true robots and noise follow from ``seed``; seen through
    :class:`FaultyTracks` when the case has ``faults``, seeded from ``seed`` too)."""
    plant = SimulatedPlant(problem.robots, problem.starts_m, scatter=case.scatter, noise_m=case.noise_m,
                          frame_rate_Hz=case.frame_rate_Hz, amplitude_factor=case.amplitude_factor,
                          factor_range=case.factor_range, seed=seed, settings=problem.solver,
                          frequency_range_Hz=(float(problem.maps[0].frequency.min()),
                                              float(problem.maps[0].frequency.max())), coils=problem.coils)
    return plant if case.faults is None else FaultyTracks(plant, case.faults, seed)


def problem_key(problem: Problem) -> str:
    """SHA-256 of everything a trial's result depends on besides its case and seed: the model
    revision, the robots, maps, starts, targets, nominal plan, controller and simulator settings."""
    plan = problem.nominal_plan.plan
    surface = problem.drive_grid is not None

    def drive(m: xr.DataArray) -> bytes:  # a surface's amplitudes and duties too (frequency maps keep their keys)
        return b"" if not surface else (np.ascontiguousarray(m.amplitude.values, dtype=float).tobytes()
                                         + np.ascontiguousarray(m.duty.values, dtype=float).tobytes())
    return json_sha256({
        "version": VERSION_STAMP,
        "robots": [r.model_dump(mode="json") for r in problem.robots],
        "maps": [hashlib.sha256(np.ascontiguousarray(m.values, dtype=float).tobytes()
                                + np.ascontiguousarray(m.frequency.values, dtype=float).tobytes() + drive(m)).hexdigest()
                 for m in problem.maps],
        "starts": problem.starts_m.tolist(), "targets": problem.targets_m.tolist(),
        "plan": [[p.label, p.frequency_Hz, p.n_cycles] + ([p.amplitude_T, p.duty] if surface else [])
                 for p in plan.phases],
        "controller": repr(problem.controller),
        "oracle": None if problem.oracle_frequencies_Hz is None else np.asarray(problem.oracle_frequencies_Hz).tolist(),
        "solver": None if problem.solver is None else problem.solver.model_dump(mode="json"),
        **({} if problem.coils is None else {"coils": problem.coils.key()}),  # ideal problems keep their keys
    })
