"""PLAN_REQUEST files: which robots go where, planner options, export options (TOML).

Format (all keys optional except ``robots``; positions in mm, everything else SI)::

    [[robots]]
    name = "robot1"
    config = "../robots/robot1.toml"   # robot TOML, relative to this file
    start_mm = [0.0, 1.0, 0.0]
    target_mm = [7.0, 11.0, 15.0]

    [planner]
    directions = "axes"          # "axes" | "signed-axes" | "any"
    whole_cycles = true
    position_tol_m = 10e-6
    max_phases = 3               # per axis (axes modes) / in total ("any"); omit for no cap
    travel_penalty = 0.0         # s/m
    n_directions = 8             # "any" mode: initial sphere grid
    waveform = "square"
    amplitude_T = 7e-3
    amplitudes_T = [3.5e-3, 7e-3, 14e-3]   # optional: each phase picks its amplitude from this grid
    duties = [0.3, 0.5, 0.7]     # optional: ... and its square wave's duty (fraction of the period at +B0)
    max_amplitude_T = 20e-3      # the coil system's limit: amplitude_T and every amplitudes_T entry respect it
    exclude = [[25.0, 20e-3, 0.3]]   # optional: drive points [frequency_Hz, amplitude_T, duty] of the grid never to use
    time_limit_s = 5.0           # MILP budget
    max_speed_rel_error = 0.05   # drop frequencies whose speed error estimate exceeds 5 %; omit to keep all
    [planner.frequencies_Hz]
    min = 0.3
    max = 25.0
    count = 200
    spacing = "log"              # "log" | "linear"

    [export]
    sample_rate_Hz = 1000.0
    calibration_T_per_A = [1e-3, 1e-3, 1e-3]   # omit for no currents
    write_samples = true
    max_samples = 20000000

    [coils]                      # optional: plan for a real coil system (docs/coils.md)
    config = "../coils/helmholtz_10cm.toml"   # relative to this file
    local_amplitude = true       # verification: each robot feels the amplitude at its position

:func:`run_plan_request` plans it with speed maps from an injected ``speed_map_fn`` and writes
plan.toml/json, the field program, figures and a summary table. With ``amplitudes_T`` or ``duties``
the speed maps are speed surfaces over (frequency, amplitude, duty) (speedmap_format), one
frequency map per (amplitude, duty) from ``speed_map_fn``, and the planner's columns range over the
whole grid; without them every phase has ``amplitude_T`` and 50 % duty, as before.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal

import numpy as np
import xarray as xr
from pydantic import BaseModel, ConfigDict, field_validator, model_validator
from pydantic import Field as PField

from ... import units
from ...coils.planning import load_request_coils
from ...configfiles import load_robot, load_toml
from ...params import ConfigError, Field, Name, Robot, validate
from ...speedmap_format import (
    DRIVE_RTOL,
    SpeedMapFn,
    as_speed_map,
    drive_grid_shape,
    drive_problem,
    stack_drive_maps,
    write_speed_maps_csv,
)
from .coil_export import write_coil_phase_table, write_coil_program
from .coil_plan import plan_with_coils
from .export import (
    DEFAULT_MAX_SAMPLES,
    n_samples,
    write_field_program,
    write_phase_table,
)
from .figures import (
    piecewise_linear_trajectories,
    plot_field_program,
    plot_speed_maps,
    plot_trajectories_3d,
)
from .plan import Plan
from .planner import InfeasiblePlanError, PlanResult, plan_motion

__all__ = ["PlanRequest", "load_plan_request", "run_plan_request", "request_frequencies", "request_field", "request_robots",
           "request_speed_maps", "without_drive_points", "UNVERIFIED_LINE"]

#: The line summary.md carries until the plan is verified by simulation (control.verify replaces it).
UNVERIFIED_LINE = "Predicted from the speed maps only (not verified by simulation)."

def _rng(lo: float, hi: float, unit: str, **kw: Any) -> Any:
    return PField(ge=lo, le=hi, json_schema_extra={"unit": unit}, **kw)


class _M(BaseModel):
    # as the robot models: no numbers as strings, no NaN/inf (e.g. in a target)
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


class FrequencyGrid(_M):
    min: float = _rng(1e-3, 1e4, "Hz", default=0.3)
    max: float = _rng(1e-3, 1e4, "Hz", default=25.0)
    count: int = PField(default=200, ge=2, le=100000)
    spacing: Literal["log", "linear"] = "log"

    @model_validator(mode="after")
    def _order(self) -> "FrequencyGrid":
        if not self.min < self.max:
            raise ValueError(f"min = {self.min:g} Hz must be < max = {self.max:g} Hz")
        return self

    def values(self) -> np.ndarray:
        if self.spacing == "log":
            return np.geomspace(self.min, self.max, self.count)
        return np.linspace(self.min, self.max, self.count)


#: The most values ``amplitudes_T`` or ``duties`` may hold (each multiplies the speed maps to compute).
MAX_GRID_VALUES = 50


def _exclude_shape(v: Any) -> Any:
    """``planner.exclude`` as a tuple of (frequency_Hz, amplitude_T, duty) triples (their numbers are
    checked by the field's type)."""
    if not isinstance(v, (list, tuple)):
        raise ValueError(f"exclude = {_brief(v)} must be a list of drive points [frequency_Hz, amplitude_T, duty], "
                         f"e.g. [[25.0, 0.02, 0.3]]; omit it to use every point of the grid")
    for i, x in enumerate(v):
        if not (isinstance(x, (list, tuple)) and len(x) == 3):
            raise ValueError(f"exclude[{i}] = {_brief(x)} must be a drive point [frequency_Hz, amplitude_T, duty] "
                             f"(three numbers, SI: Hz, T, fraction)")
    return tuple(tuple(x) for x in v)


def _brief(v: Any, n: int = 60) -> str:
    text = repr(list(v) if isinstance(v, tuple) else v)
    return text if len(text) <= n else text[:n - 3] + "..."


def _values(g: Any, n: int = 8) -> str:
    """``g`` as ``[a, b, ...]`` (:g), the middle elided beyond ``n`` values."""
    g = [float(x) for x in g]
    items = [f"{x:g}" for x in g] if len(g) <= n else [f"{x:g}" for x in g[:n // 2]] + ["..."] + [f"{x:g}" for x in g[-2:]]
    return "[" + ", ".join(items) + "]"


def _exclude_problem(P: "PlannerSection") -> str | None:
    """What is wrong with ``P.exclude``, or None: each entry a point of the drive grid (frequencies of
    ``frequencies_Hz`` x amplitudes x duties, matched within DRIVE_RTOL), and some point left over."""
    if not P.exclude:
        return None
    f = P.frequencies_Hz.values()
    amps, duties = P.drive_grid or ((P.amplitude_T,), (0.5,))
    hit = set()
    for i, (fx, b, du) in enumerate(P.exclude):
        k = [np.flatnonzero(np.isclose(g, x, rtol=DRIVE_RTOL, atol=0)) for g, x in ((f, fx), (amps, b), (duties, du))]
        if all(j.size for j in k):
            hit.add(tuple(int(j[0]) for j in k))
            continue
        why = []
        if not k[0].size:
            lo, hi = f[f < fx], f[f > fx]
            near = ", ".join(repr(float(x)) for x in (lo[-1:].tolist() + hi[:1].tolist()))
            spacing = {"log": "log-spaced", "linear": "evenly spaced"}[P.frequencies_Hz.spacing]
            why.append(f"frequency {fx:g} Hz is not one of the {f.size} grid frequencies ({spacing} {f[0]:g}-{f[-1]:g} Hz; "
                       f"nearest {near})")
        if not k[1].size:
            why.append(f"amplitude {b:g} T is not one of {_values(amps)} T"
                       + (" (in T: 7 mT is 7e-3)" if b > P.max_amplitude_T else ""))
        if not k[2].size:
            why.append(f"duty {du:g} is not one of {_values(duties)}")
        return f"exclude[{i}] = [{fx:g}, {b:g}, {du:g}] is not a drive point of the grid: " + "; ".join(why)
    n = f.size * len(amps) * len(duties)
    if len(hit) == n:
        grid = (f"{f.size} frequencies x {len(amps)} amplitude{'s' * (len(amps) > 1)} x {len(duties)} "
                f"dut{'ies' if len(duties) > 1 else 'y'}" if P.drive_grid else
                f"{f.size} frequencies at amplitude_T = {P.amplitude_T:g} T, duty 0.5")
        return f"exclude covers all {n} drive points of the grid ({grid}): nothing is left to plan with"
    return None


class PlannerSection(_M):
    directions: Literal["axes", "signed-axes", "any"] = "axes"
    whole_cycles: bool = True
    position_tol_m: float = _rng(1e-9, 1e-2, "m", default=10e-6)
    max_phases: int | None = PField(default=None, ge=1, le=1000)
    travel_penalty: float = _rng(0.0, 1e12, "s/m", default=0.0)
    n_directions: int = PField(default=8, ge=0, le=2000)
    waveform: Literal["square", "sine"] = "square"
    amplitude_T: float = _rng(1e-6, 1.0, "T", default=7e-3)
    amplitudes_T: tuple[float, ...] | None = None  # 1 to MAX_GRID_VALUES (drive_grid_shape)
    duties: tuple[float, ...] | None = None
    max_amplitude_T: float = _rng(1e-6, 1.0, "T", default=20e-3)
    exclude: tuple[tuple[float, float, float], ...] = ()  # drive points (frequency Hz, amplitude T, duty) not to use
    time_limit_s: float = _rng(0.1, 3600.0, "s", default=5.0)
    max_speed_rel_error: float | None = _rng(1e-6, 10.0, "", default=None)
    frequencies_Hz: FrequencyGrid = FrequencyGrid()

    @model_validator(mode="before")
    @classmethod
    def _shapes(cls, data: Any) -> Any:
        data = drive_grid_shape(data, MAX_GRID_VALUES)
        if isinstance(data, dict) and "exclude" in data:
            data["exclude"] = _exclude_shape(data["exclude"])
        return data

    @model_validator(mode="after")
    def _drive_grid(self) -> "PlannerSection":
        problem = (drive_problem(self.waveform, self.amplitude_T, self.max_amplitude_T, self.amplitudes_T, self.duties)
                   or _exclude_problem(self))
        if problem:
            raise ValueError(problem)
        return self

    @property
    def drive_grid(self) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
        """(amplitudes T, duties), each ascending, when the request plans over a drive grid; else None."""
        if self.amplitudes_T is None and self.duties is None:
            return None
        return tuple(sorted(self.amplitudes_T or (self.amplitude_T,))), tuple(sorted(self.duties or (0.5,)))


class ExportSection(_M):
    sample_rate_Hz: float = _rng(1.0, 1e6, "Hz", default=1000.0)
    calibration_T_per_A: tuple[float, float, float] | None = None

    @field_validator("calibration_T_per_A", mode="before")
    @classmethod
    def _tuple(cls, v: Any) -> Any:
        return tuple(v) if isinstance(v, list) else v
    write_samples: bool = True
    max_samples: int = PField(default=DEFAULT_MAX_SAMPLES, ge=1, le=10**9)

    @model_validator(mode="after")
    def _cal(self) -> "ExportSection":
        if self.calibration_T_per_A is not None and not all(c > 0 and math.isfinite(c) for c in self.calibration_T_per_A):
            raise ValueError(f"calibration_T_per_A = {list(self.calibration_T_per_A)} must be three positive "
                             f"coil constants (T/A)")
        return self


#: Every start and target coordinate lies within +- this (mm) of the origin: the robots swim
#: microns to millimetres, inside a coil system a few to tens of cm across (examples/coils: a 16 mm
#: workspace in 10-12 cm coils); a larger value is a unit mistake (um or m taken for mm).
WORKSPACE_BOUND_MM = 100.0


class RobotEntry(_M):
    name: Name = PField(min_length=1)  # it names output files
    config: str = PField(min_length=1)
    start_mm: tuple[float, float, float]
    target_mm: tuple[float, float, float]

    @field_validator("start_mm", "target_mm", mode="before")
    @classmethod
    def _tuple(cls, v: Any) -> Any:
        return tuple(v) if isinstance(v, list) else v  # TOML arrays are lists

    @model_validator(mode="after")
    def _in_workspace(self) -> "RobotEntry":
        b = WORKSPACE_BOUND_MM
        for key in ("start_mm", "target_mm"):
            v = getattr(self, key)
            if any(abs(c) > b for c in v):
                raise ValueError(f"{key} = [{', '.join(f'{c:g}' for c in v)}] ({self.name}) is outside the workspace: "
                                 f"each coordinate must lie in [{-b:g}, {b:g}] mm (positions are in mm)")
        return self


class CoilsSection(_M):
    config: str = PField(min_length=1)
    local_amplitude: bool = True


class PlanRequest(_M):
    robots: list[RobotEntry] = PField(min_length=1)
    planner: PlannerSection = PlannerSection()
    export: ExportSection = ExportSection()
    coils: CoilsSection | None = None

    @model_validator(mode="after")
    def _check(self) -> "PlanRequest":
        names = [r.name for r in self.robots]
        if len(set(names)) != len(names):
            raise ValueError(f"robots: names must be unique, got {names}")
        if all(r.start_mm == r.target_mm for r in self.robots):
            raise ValueError("robots: every target equals its start: nothing to plan")
        if self.coils is not None and self.planner.drive_grid is not None:
            raise ValueError("planner.amplitudes_T / planner.duties with a [coils] section: not supported (a coil "
                             "plan uses each axis's realized wave at planner.amplitude_T); remove one of them")
        if self.coils is not None and self.planner.exclude:
            raise ValueError("planner.exclude with a [coils] section: not supported (a coil plan uses each axis's "
                             "realized wave, not the request's drive points); remove one of them")
        fmax = self.planner.frequencies_Hz.max
        if self.export.sample_rate_Hz <= 2 * fmax:
            raise ValueError(f"export.sample_rate_Hz = {self.export.sample_rate_Hz:g} must exceed 2 x "
                             f"planner.frequencies_Hz.max = {2 * fmax:g} Hz")
        return self

    def starts_m(self) -> np.ndarray:
        return units.from_mm(np.array([r.start_mm for r in self.robots], dtype=float))

    def targets_m(self) -> np.ndarray:
        return units.from_mm(np.array([r.target_mm for r in self.robots], dtype=float))


def load_plan_request(path: str | Path) -> tuple[PlanRequest, list[Path]]:
    """Load and validate a PLAN_REQUEST; returns (request, resolved robot config paths).

    Raises :class:`paddlebot.params.ConfigError` naming the key, its value and the allowed range,
    or a missing config file.
    """
    path = Path(path)
    try:
        req = validate(PlanRequest, load_toml(path), "")
    except ConfigError as err:
        msg = str(err)
        raise ConfigError(msg if msg.startswith(str(path)) else f"{path}: {msg}") from None
    configs = []
    for i, r in enumerate(req.robots):
        cp = (path.parent / r.config).resolve()
        if not cp.is_file():
            raise ConfigError(f"{path}: robots[{i}].config = {r.config!r} ({r.name}): no such file {cp} "
                              f"(paths are relative to the request file)")
        try:
            load_robot(cp)  # a broken robot file fails here, before any computing
        except ConfigError as err:  # names the robot file; say which request and entry refer to it
            msg = str(err)
            msg = msg if msg.startswith(str(cp)) else f"{cp}: {msg}"
            raise ConfigError(f"{path}: robots[{i}] ({r.name}), config {msg}") from None
        configs.append(cp)
    if req.coils is not None:  # a broken coil file too

        load_request_coils(path, req.coils.config)
    return req, configs


def request_robots(req: PlanRequest, configs: list[Path]) -> list[Robot]:
    """The request's robots, loaded from their configs and named as in the request (two entries
    may share one config; the plan and its verification know each robot by its request name)."""
    return [load_robot(cp).model_copy(update={"name": r.name}) for r, cp in zip(req.robots, configs)]


def request_frequencies(req: PlanRequest) -> np.ndarray:
    """The planner's frequency grid (Hz)."""
    return req.planner.frequencies_Hz.values()


def without_drive_points(fn: SpeedMapFn, excluded: list[tuple[float, float, float]], base: Field) -> SpeedMapFn:
    """``fn`` with the speeds at the ``excluded`` (frequency Hz, amplitude T, duty) points set to NaN
    (the planner drops a column with an unknown speed); ``base``: the drive of a call without a field."""
    if not excluded:
        return fn

    def wrapped(config_path: Path, frequencies_Hz: np.ndarray, fld: Field | None = None):
        m = fn(config_path, frequencies_Hz) if fld is None else fn(config_path, frequencies_Hz, fld)
        d = fld or base
        f = np.asarray(m["frequency"].values, dtype=float)
        drop = np.zeros(f.size, dtype=bool)
        for fx, b, du in excluded:
            if np.isclose(b, d.amplitude_T, rtol=DRIVE_RTOL, atol=0) and np.isclose(du, d.duty, rtol=DRIVE_RTOL, atol=0):
                drop |= np.isclose(f, fx, rtol=DRIVE_RTOL, atol=0)
        return m.where(~drop) if drop.any() else m

    return wrapped


def request_speed_maps(req: PlanRequest, configs: list[Path], speed_map_fn: SpeedMapFn) -> list[xr.DataArray]:
    """Each robot's speed map on the request's grid (a speed surface when it has a drive grid),
    named as in the request, from ``speed_map_fn(config, frequencies_Hz[, field])``; the drive points
    of ``planner.exclude`` are unknown (NaN) on every map, so the planner does not use them."""
    freqs = request_frequencies(req)
    speed_map_fn = without_drive_points(speed_map_fn, [tuple(x) for x in req.planner.exclude], request_field(req))
    grid = req.planner.drive_grid
    if grid is None:
        return [as_speed_map(speed_map_fn(cp, freqs), r.name, cp, freqs) for r, cp in zip(req.robots, configs)]
    amps, duties = grid
    base = request_field(req)
    out = []
    for r, cp in zip(req.robots, configs):
        rows = [[as_speed_map(speed_map_fn(cp, freqs, base.model_copy(update={"amplitude_T": a, "duty": d})), r.name,
                              cp, freqs, allow_nan=True) for a in amps] for d in duties]
        out.append(stack_drive_maps(r.name, amps, duties, rows, config=str(cp)))
    return out


def request_field(req: PlanRequest) -> Field:
    """The drive the request plans for: ``[planner]``'s waveform and amplitude_T (the frequency is
    swept). Speed maps for the plan must be computed in this field (its amplitude is part of the
    speed-map cache key); a ``[coils]`` request passes each axis's realized field instead."""
    return Field(waveform=req.planner.waveform, amplitude_T=req.planner.amplitude_T)


def run_plan_request(request_path: str | Path, out_dir: str | Path, speed_map_fn: SpeedMapFn) -> dict[str, Any]:
    """Plan a PLAN_REQUEST and write everything a user needs into ``out_dir``.

    ``speed_map_fn(robot_config_path, frequencies_Hz)`` returns that robot's ``mean_speed`` map on
    the requested grid (the sweep engine's cached speed maps in production; synthetic maps in tests);
    with a ``[coils]`` section it is called as ``speed_map_fn(config, frequencies_Hz, field)`` with
    each axis's realized field (paddlebot.control.openloop.coil_plan), and the coil exports are written too.

    Writes: plan.toml, plan.json, field_program.csv/.npz (unless too many samples, see
    ``[export]``), phase_table.csv, field_program.png, trajectories.png/.html (predicted from the
    speed maps: piecewise linear), speed_maps.png, speed_maps.csv and summary.md (predicted final
    positions; no simulator verification). On an infeasible request summary.md holds the
    explanation and :class:`InfeasiblePlanError` is re-raised.

    Returns ``{"result": PlanResult, "plan": Plan, "files": {kind: Path}, "summary": str, "notes": [...]}``.
    """
    request_path = Path(request_path)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    req, configs = load_plan_request(request_path)
    freqs = request_frequencies(req)
    files: dict[str, Path] = {}
    P = req.planner
    options = dict(directions=P.directions, whole_cycles=P.whole_cycles, position_tol_m=P.position_tol_m,
                   max_phases=P.max_phases, travel_penalty=P.travel_penalty, n_directions=P.n_directions,
                   waveform=P.waveform, amplitude_T=P.amplitude_T, time_limit_s=P.time_limit_s,
                   max_speed_rel_error=P.max_speed_rel_error)
    coils = None
    try:
        if req.coils is None:
            maps = request_speed_maps(req, configs, speed_map_fn)
            files["speed_maps_csv"] = write_speed_maps_csv(maps, out / "speed_maps.csv")
            result: PlanResult = plan_motion(maps, req.starts_m(), req.targets_m(), **options)
        else:  # per-axis realized speed maps on the playable frequencies (paddlebot.control.openloop.coil_plan)

            coils = load_request_coils(request_path, req.coils.config)
            axis_maps, result, _ = plan_with_coils(coils, configs, [r.name for r in req.robots], req.starts_m(),
                                                   req.targets_m(), freqs, speed_map_fn, options)
            for a, m in axis_maps.items():
                files[f"speed_maps_{a}_csv"] = write_speed_maps_csv(m, out / f"speed_maps_{a}.csv")
            maps = next(iter(axis_maps.values()))
    except InfeasiblePlanError as err:
        (out / "summary.md").write_text(f"# Plan request {request_path.name}: infeasible\n\n{err}\n")
        raise
    plan = Plan(phases=result.plan.phases, robots=result.plan.robots,
                meta={**result.plan.meta, "request": str(request_path),
                      "robot_configs": {r.name: str(cp) for r, cp in zip(req.robots, configs)}})
    result.plan = plan
    files["plan_toml"] = out / "plan.toml"
    plan.to_toml(files["plan_toml"])
    files["plan_json"] = out / "plan.json"
    plan.to_json(files["plan_json"])
    notes = list(result.warnings)
    E = req.export
    N = n_samples(plan, E.sample_rate_Hz)
    if E.write_samples and N <= E.max_samples:
        fp = write_field_program(plan, out, E.sample_rate_Hz, E.calibration_T_per_A, max_samples=E.max_samples)
        files.update({"field_program_csv": fp["csv"], "field_program_npz": fp["npz"], "phase_table": fp["phase_table"]})
    else:
        files["phase_table"] = write_phase_table(plan, out / "phase_table.csv")
        if E.write_samples:
            notes.append(f"sampled field program not written: {N} samples at {E.sample_rate_Hz:g} Hz exceed "
                         f"export.max_samples = {E.max_samples}; phase_table.csv describes the program")
    if coils is not None:

        if E.write_samples and N <= E.max_samples:
            files.update(write_coil_program(plan, coils, out, E.sample_rate_Hz, max_samples=E.max_samples))
        else:
            files["coil_phase_table"] = write_coil_phase_table(plan, coils, out / "coil_phase_table.csv")
        notes.append(f"coil system {coils.name}: per-axis currents and voltages within the drivers' limits in "
                     f"coil_phase_table.csv" + (" and coil_program.csv/.npz" if "coil_program_csv" in files else ""))
    files["field_program_png"] = plot_field_program(plan, out / "field_program.png")
    traj = piecewise_linear_trajectories(plan, maps, result.starts_m)
    tg = {r: result.targets_m[i] for i, r in enumerate(result.robots)}
    png, html = plot_trajectories_3d(traj, out / "trajectories.png", out / "trajectories.html", targets_m=tg,
                                     title="predicted trajectories (speed maps, piecewise linear)")
    files["trajectories_png"], files["trajectories_html"] = png, html
    files["speed_maps_png"] = plot_speed_maps(maps, out / "speed_maps.png", plan)
    lines = [f"# Plan request {request_path.name}", "",
             UNVERIFIED_LINE, "",
             result.summary_markdown().rstrip(), ""]
    lines += [f"- note: {n}" for n in notes if n not in result.warnings]
    lines += ["", "## Phases", "", "| # | axis | frequency (Hz) | amplitude (mT) | duty | cycles | start (s) | duration (s) |",
              "|---|---|---|---|---|---|---|---|"]
    for i, (p, s) in enumerate(zip(plan.phases, plan.start_times_s)):
        cyc = str(p.n_cycles) if p.n_cycles is not None else f"{p.cycles:.4g}"
        lines.append(f"| {i} | {p.label} | {p.frequency_Hz:.4g} | {units.mT(p.amplitude_T):.4g} | {p.duty:.3g} | {cyc} "
                     f"| {s:.6g} | {p.duration_s:.6g} |")
    lines += ["", "## Files", ""] + [f"- {k}: {v.name}" for k, v in files.items()]
    summary = "\n".join(lines) + "\n"
    files["summary"] = out / "summary.md"
    files["summary"].write_text(summary)
    return {"result": result, "plan": plan, "files": files, "summary": summary, "notes": notes}
