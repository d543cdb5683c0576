"""The design space: which robot parameters vary and within which bounds, the fabrication limits
every design must respect, and the drive the robots share (a ``[design]`` TOML section).

Format (SI units, as everywhere; defaults and their sources in ``docs/design.md``)::

    [design]
    name = "paper_targets"
    base = "../robots/default.toml"     # robot file giving every parameter that does not vary
    n_robots = 3                         # K designs to co-design
    objective = "worst"                  # "worst" | "mean" planned time over the target sets

    [design.vary]                        # dotted robot parameter = [min, max]
    "cilium.youngs_modulus_Pa" = [5e4, 3e6]
    "disk.time_constant_s" = [0.01, 0.5]

    [design.limits]                      # fabrication limits (checked on every design)
    youngs_modulus_Pa = [5e4, 3e6]
    max_magnetization_A_per_m = 1e5
    aspect_ratio = [5.0, 150.0]          # cilium length / diameter
    tip_margin_deg = 10.0                # tip within (margin, 180 - margin) deg at every band frequency

    [design.drive]                       # shared by all robots: one field
    amplitude_T = 7e-3                   # <= max_amplitude_T
    max_amplitude_T = 20e-3
    frequency_min_Hz = 1.0
    frequency_max_Hz = 25.0
    frequency_count = 24
    amplitudes_T = [5e-3, 10e-3, 20e-3]  # optional: the plans' amplitude grid (each phase picks one)
    duties = [0.3, 0.5, 0.7]             # optional: ... and duty grid; every design is simulated at each

    [design.targets]   paper = true, random_sets = 100, box_mm = 10.0, mode = "forward", seed = 0, exact = true
    [design.scatter]   relative = 0.1, parameters = [E, M, tau_d dotted names], objective = "worst" | "feasibility",
                       weight = 1.0 (the worst combination's plan time in the search's objective)
    [design.search]    library_size, seed, single_popsize, single_maxiter, refine_popsize, ...
    [design.planner]   position_tol_m = 10e-6, max_phases = 3, directions = "axes" | "signed-axes"

An optional top-level ``[solver]`` table sets the solver settings of the search (default:
``accuracy = "screening"``, speeds within ~1e-2 with their own estimate, ~3x the cost of the
24-link, 24-step fixed resolution used before, whose ~10-20 % ranked the fast designs wrongly); the
chosen designs are then simulated again with the default, error-controlled settings (those of
``paddlebot plan``) and their constraints re-checked on those maps.

Coordinates: the optimisers work on the unit cube; a parameter whose bounds are positive and span
more than a factor 3 is mapped logarithmically (:meth:`DesignSpace.decode`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, field_validator, model_validator
from pydantic import Field as PField

from ..configfiles import load_robot_tables, load_toml
from ..speedmap_format import drive_columns, drive_grid_shape, drive_problem
from ..params import (
    SEED_MAX,
    ConfigError,
    Field,
    Robot,
    SolverSettings,
    range_of,
    set_dotted,
    validate,
)

__all__ = ["DesignSpace", "Limits", "Drive", "Targets", "Scatter", "Search", "PlannerOptions",
           "load_design_space", "FABRICATION_DEFAULTS", "DEFAULT_VARY"]

#: Fabrication limits shipped as defaults (sources in docs/design.md).
FABRICATION_DEFAULTS = {
    "youngs_modulus_Pa": (5e4, 3e6),       # elastomer composites (Ecoflex ~50-100 kPa .. PDMS/NdFeB ~3 MPa)
    "max_magnetization_A_per_m": 1e5,      # NdFeB-elastomer composites (61 kA/m reported for NdFeB-Ecoflex)
    "max_amplitude_T": 20e-3,              # uniform-field coil systems for microrobots
    "aspect_ratio": (5.0, 150.0),          # moulded / printed cilia: L/d
}

#: The parameters varied when ``[design.vary]`` is not given (bounds: docs/design.md).
DEFAULT_VARY: dict[str, tuple[float, float]] = {
    "cilium.length_m": (40e-6, 200e-6),
    "cilium.magnetized_length_m": (2e-6, 30e-6),
    "cilium.diameter_m": (0.8e-6, 5e-6),
    "cilium.youngs_modulus_Pa": (5e4, 3e6),
    "cilium.magnetization_A_per_m": (1e4, 1e5),
    "disk.radius_m": (5e-6, 50e-6),
    "disk.time_constant_s": (0.01, 0.5),
}

#: Robot parameters the design space may vary (floats; n_paddles is rounded to a whole number).
VARIABLE = (
    "n_paddles", "cilium.length_m", "cilium.magnetized_length_m", "cilium.diameter_m", "cilium.youngs_modulus_Pa",
    "cilium.magnetization_A_per_m", "cilium.magnetization_angle_deg", "cilium.clamp_angle_deg", "disk.radius_m",
    "disk.time_constant_s", "disk.moment_A_m2", "disk.joint_friction_N_m_s", "body.radius_m",
)


class _M(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


def _pair(v: Any) -> Any:
    return tuple(v) if isinstance(v, list) else v


class Limits(_M):
    youngs_modulus_Pa: tuple[float, float] = FABRICATION_DEFAULTS["youngs_modulus_Pa"]
    max_magnetization_A_per_m: float = PField(default=1e5, gt=0, le=2e6)
    aspect_ratio: tuple[float, float] = FABRICATION_DEFAULTS["aspect_ratio"]
    tip_margin_deg: float = PField(default=10.0, ge=0.0, lt=90.0)

    @field_validator("youngs_modulus_Pa", "aspect_ratio", mode="before")
    @classmethod
    def _t(cls, v: Any) -> Any:
        return _pair(v)

    @model_validator(mode="after")
    def _order(self) -> "Limits":
        for k in ("youngs_modulus_Pa", "aspect_ratio"):
            lo, hi = getattr(self, k)
            if not 0 < lo < hi:
                raise ValueError(f"{k} = [{lo:g}, {hi:g}] must be [min, max] with 0 < min < max")
        return self


#: The most values ``drive.amplitudes_T`` or ``drive.duties`` may hold (every design is simulated at each).
MAX_GRID_VALUES = 20


class Drive(_M):
    waveform: Literal["square", "sine"] = "square"
    amplitude_T: float = PField(default=7e-3, gt=0.0, le=1.0)
    max_amplitude_T: float = PField(default=20e-3, gt=0.0, le=1.0)
    frequency_min_Hz: float = PField(default=1.0, ge=1e-3, le=1e4)
    frequency_max_Hz: float = PField(default=25.0, ge=1e-3, le=1e4)
    frequency_count: int = PField(default=24, ge=2, le=2000)
    amplitudes_T: tuple[float, ...] | None = None  # the plan's amplitude grid, 1 to MAX_GRID_VALUES (drive_grid_shape)
    duties: tuple[float, ...] | None = None  # ... and duty grid

    @model_validator(mode="before")
    @classmethod
    def _shapes(cls, data: Any) -> Any:
        data = drive_grid_shape(data, MAX_GRID_VALUES)
        for key in ("amplitudes_T", "duties"):  # ascending (numbers only: a string is the type check's to name)
            g = data.get(key) if isinstance(data, dict) else None
            if g is not None and all(isinstance(x, (int, float)) for x in g):
                data[key] = tuple(sorted(g))
        return data

    @model_validator(mode="after")
    def _check(self) -> "Drive":
        problem = drive_problem(self.waveform, self.amplitude_T, self.max_amplitude_T, self.amplitudes_T, self.duties)
        if problem:
            raise ValueError(problem)
        if not self.frequency_min_Hz < self.frequency_max_Hz:
            raise ValueError(f"frequency_min_Hz = {self.frequency_min_Hz:g} must be < frequency_max_Hz = "
                             f"{self.frequency_max_Hz:g}")
        return self

    def frequencies(self) -> np.ndarray:
        """The band's log-spaced grid (Hz): where constraints are checked and speed maps computed."""
        return np.geomspace(self.frequency_min_Hz, self.frequency_max_Hz, self.frequency_count)

    @property
    def grid(self) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
        """(amplitudes T, duties) when the plans range over a drive grid (speed surfaces); None: one
        amplitude (``amplitude_T``) at 50 % duty, frequency maps."""
        if self.amplitudes_T is None and self.duties is None:
            return None
        return self.amplitudes_T or (self.amplitude_T,), self.duties or (0.5,)

    def base_columns(self) -> np.ndarray:
        """(K,) mask of the base band among :meth:`columns`: the grid's amplitude nearest
        ``amplitude_T`` and duty nearest 0.5 (every column without a grid), where every design
        must solve and keep its tip within the margin."""
        _, B, D = self.columns()
        if self.grid is None:
            return np.ones(B.size, dtype=bool)
        amps, duties = (np.asarray(g, float) for g in self.grid)
        a = amps[np.argmin(np.abs(amps - self.amplitude_T))]
        d = duties[np.argmin(np.abs(duties - 0.5))]
        return (B == a) & (D == d)

    def columns(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The drive points every design is simulated at: (f Hz, B T, duty), each (K,), frequency fastest."""
        amps, duties = self.grid or ((self.amplitude_T,), (0.5,))
        return drive_columns(self.frequencies(), amps, duties)

    def field(self) -> Field:
        return Field(waveform=self.waveform, amplitude_T=self.amplitude_T, frequency_Hz=self.frequency_min_Hz)


class Targets(_M):
    paper: bool = True             # the paper's Sec 2.5 starts/targets (used when n_robots == 3)
    random_sets: int = PField(default=100, ge=0, le=100000)
    box_mm: float = PField(default=10.0, gt=0.0, le=1000.0)
    mode: Literal["forward", "box"] = "forward"  # forward: target in the box ahead of the start; box: anywhere
    seed: int = PField(default=0, ge=0, le=SEED_MAX)
    exact: bool = True             # the search's constraint: every displacement of the box feasible (its vertices)
    # a seeded fixed target set of the paper's scale for any n_robots (the search's first set, the plan
    # request's): each robot moved by a distance uniform in [min, max] mm along a forward direction (coset.scale_set)
    scale_mm: tuple[float, float] | None = None

    @field_validator("scale_mm", mode="before")
    @classmethod
    def _scale(cls, v: Any) -> Any:
        return _pair(v)

    @model_validator(mode="after")
    def _scale_order(self) -> "Targets":
        if self.scale_mm is not None and not 0 < self.scale_mm[0] <= self.scale_mm[1] <= 1000:
            raise ValueError(f"targets.scale_mm = {list(self.scale_mm)} must be [min, max] mm with 0 < min <= max "
                             "<= 1000")
        return self


class Scatter(_M):
    relative: float = PField(default=0.1, ge=0.0, lt=1.0)
    parameters: tuple[str, ...] = ("cilium.youngs_modulus_Pa", "cilium.magnetization_A_per_m", "disk.time_constant_s")
    # what the scatter combinations the search checks add to its objective: "worst", the plan time at the
    # worst combination (x weight) besides the count of those lost; "feasibility", only that count
    objective: Literal["worst", "feasibility"] = "worst"
    weight: float = PField(default=1.0, gt=0.0, le=1000.0)  # s of objective per s of the worst combination's time

    @field_validator("parameters", mode="before")
    @classmethod
    def _t(cls, v: Any) -> Any:
        return _pair(v)


class Search(_M):
    library_size: int = PField(default=64, ge=2, le=100000)
    seed: int = PField(default=0, ge=0, le=SEED_MAX)
    single_popsize: int = PField(default=6, ge=1, le=1000)    # differential_evolution popsize (x n parameters)
    single_maxiter: int = PField(default=8, ge=0, le=10000)   # 0: the fastest library design
    # fastest design, restarted search (docs/design.md): designs evaluated in all (the last restart cut to it);
    # None: one run of single_maxiter generations; with a budget, single_maxiter caps each restart's generations
    single_budget: int | None = PField(default=None, ge=1, le=10_000_000)
    single_pop_growth: float = PField(default=2.0, ge=1.0, le=10.0)  # population factor per restart
    single_stall: int = PField(default=30, ge=1, le=10000)  # generations without a gain >= single_stall_tol end a restart
    single_stall_tol: float = PField(default=1e-3, ge=0.0, le=1.0)   # relative gain of the restart's best
    single_finalists: int = PField(default=3, ge=1, le=100)  # distinct best designs re-ranked on the final maps
    single_restart_with_best: bool = False  # restarts also start from the best design so far (traps them there)
    # the restarted optimiser: "de" (scipy's differential evolution) or "cma" (IPOP-CMA-ES, the cma package)
    single_optimiser: Literal["de", "cma"] = "de"
    # the optimisers move in the unit cube widened by this on every side, a point outside clipped onto the
    # cube's face: a bound is then reached by a slab of points (scipy's DE draws a coordinate that steps
    # out anew at random); 0: the cube itself
    single_margin: float = PField(default=0.0, ge=0.0, le=0.5)
    refine_popsize: int = PField(default=3, ge=1, le=1000)
    refine_maxiter: int = PField(default=2, ge=0, le=10000)   # 0: no local refinement
    refine_box: float = PField(default=0.1, gt=0.0, le=1.0)   # half-width of the refinement box (unit cube)
    refine_rounds: int = PField(default=1, ge=1, le=100)      # passes over the members
    refine_scatter: bool = False  # the refinement's objective counts the scatter combinations that lose the margin
    refine_final: int = PField(default=0, ge=0, le=100)       # more passes on the error-controlled (final) maps
    pool_optimiser: bool = True  # the fastest-design search's simulated designs join the co-design pool
    search_sets: int = PField(default=4, ge=0, le=100000)    # random target sets used while searching
    candidates: int = PField(default=40, ge=1, le=100000)     # subsets screened by the planner's LP
    scatter_candidates: int = PField(default=16, ge=0, le=10000)  # best subsets tried for margin against scatter


class PlannerOptions(_M):
    position_tol_m: float = PField(default=10e-6, ge=1e-9, le=1e-2)
    max_phases: int | None = PField(default=3, ge=1, le=1000)
    directions: Literal["axes", "signed-axes"] = "axes"  # signed: the robots may be turned round (design.md 4)


class DesignSpace(_M):
    """A validated design space (see the module docstring). ``robot`` is the base design."""

    name: str = PField(default="design", pattern=r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$", max_length=80)
    robot: Robot = Robot()
    solver: SolverSettings = SolverSettings(accuracy="screening")  # search settings: ranking accuracy (~1e-2)
    n_robots: int = PField(default=3, ge=1, le=20)
    objective: Literal["worst", "mean", "first"] = "worst"  # first: the paper's targets' time, every set feasible
    vary: dict[str, tuple[float, float]] = PField(default_factory=lambda: dict(DEFAULT_VARY))
    limits: Limits = Limits()
    drive: Drive = Drive()
    targets: Targets = Targets()
    scatter: Scatter = Scatter()
    search: Search = Search()
    planner: PlannerOptions = PlannerOptions()

    @field_validator("vary", mode="before")
    @classmethod
    def _pairs(cls, v: Any) -> Any:
        return {k: _pair(b) for k, b in v.items()} if isinstance(v, dict) else v

    @model_validator(mode="after")
    def _check(self) -> "DesignSpace":
        if not self.vary:
            raise ValueError("vary: give at least one parameter (dotted robot name = [min, max])")
        for name, (lo, hi) in self.vary.items():
            if name not in VARIABLE:
                raise ValueError(f"vary.{name}: not a design parameter; allowed: {', '.join(VARIABLE)}")
            if not lo < hi:
                raise ValueError(f"vary.{name} = [{lo:g}, {hi:g}] must be [min, max] with min < max")
            plo, phi = range_of(Robot, tuple(name.split(".")))
            if lo < plo or hi > phi:
                raise ValueError(f"vary.{name} = [{lo:g}, {hi:g}] lies outside the parameter's allowed range "
                                 f"[{plo:g}, {phi:g}] (values are SI)")
        L = self.limits
        for name, (lo, hi), (llo, lhi) in [("cilium.youngs_modulus_Pa", self.vary.get("cilium.youngs_modulus_Pa", (0, 0)),
                                             L.youngs_modulus_Pa)]:
            if name in self.vary and (lo < llo or hi > lhi):
                raise ValueError(f"vary.{name} = [{lo:g}, {hi:g}] exceeds limits.youngs_modulus_Pa = [{llo:g}, {lhi:g}]")
        m = self.vary.get("cilium.magnetization_A_per_m")
        if m and m[1] > L.max_magnetization_A_per_m:
            raise ValueError(f"vary.cilium.magnetization_A_per_m = [{m[0]:g}, {m[1]:g}] exceeds "
                             f"limits.max_magnetization_A_per_m = {L.max_magnetization_A_per_m:g} A/m")
        for p in self.scatter.parameters:
            if p not in VARIABLE:
                raise ValueError(f"scatter.parameters: {p!r} is not a design parameter; allowed: {', '.join(VARIABLE)}")
        return self

    # ---- coordinates ----------------------------------------------------------------------------
    @property
    def names(self) -> list[str]:
        return list(self.vary)

    @property
    def dim(self) -> int:
        return len(self.vary)

    def _log(self) -> np.ndarray:
        return np.array([lo > 0 and hi / lo > 3.0 for lo, hi in self.vary.values()])

    def decode(self, u: np.ndarray) -> dict[str, float]:
        """Unit-cube coordinates -> {dotted name: SI value} (log-mapped where the range is wide)."""
        u = np.clip(np.asarray(u, float).ravel(), 0.0, 1.0)
        out = {}
        for (name, (lo, hi)), ui, lg in zip(self.vary.items(), u, self._log()):
            v = lo * (hi / lo) ** ui if lg else lo + (hi - lo) * ui
            out[name] = float(round(v)) if name == "n_paddles" else float(v)
        return out

    def encode(self, values: dict[str, float]) -> np.ndarray:
        """{dotted name: SI value} -> unit-cube coordinates (clipped)."""
        u = []
        for (name, (lo, hi)), lg in zip(self.vary.items(), self._log()):
            v = float(values[name])
            u.append(math.log(v / lo) / math.log(hi / lo) if lg else (v - lo) / (hi - lo))
        return np.clip(np.array(u), 0.0, 1.0)

    def input_violation(self, values: dict[str, float]) -> str | None:
        """Why a design breaks a limit that needs no simulation (None: it does not)."""

        try:
            robot = set_dotted(self.robot, {k: (int(v) if k == "n_paddles" else v) for k, v in values.items()})
        except ConfigError as err:
            return str(err)
        c, L = robot.cilium, self.limits
        ar = c.length_m / c.diameter_m
        if not L.aspect_ratio[0] <= ar <= L.aspect_ratio[1]:
            return f"aspect ratio L/d = {ar:.3g} outside limits.aspect_ratio [{L.aspect_ratio[0]:g}, {L.aspect_ratio[1]:g}]"
        if not L.youngs_modulus_Pa[0] * (1 - 1e-12) <= c.youngs_modulus_Pa <= L.youngs_modulus_Pa[1] * (1 + 1e-12):
            return f"E = {c.youngs_modulus_Pa:g} Pa outside limits.youngs_modulus_Pa"
        if c.magnetization_A_per_m > L.max_magnetization_A_per_m * (1 + 1e-12):
            return f"M = {c.magnetization_A_per_m:g} A/m above limits.max_magnetization_A_per_m"
        return None

    def robot_of(self, values: dict[str, float], name: str) -> Robot:
        """The base robot with ``values`` set (validated), named ``name``."""

        return set_dotted(self.robot, {**{k: (int(v) if k == "n_paddles" else v) for k, v in values.items()},
                                       "name": name})

    def tip_ok(self, tip_min_deg: np.ndarray, tip_max_deg: np.ndarray) -> np.ndarray:
        """Per point: the tip stays within (margin, 180 - margin) deg over the whole stroke."""
        m = self.limits.tip_margin_deg
        return (np.asarray(tip_min_deg) > m) & (np.asarray(tip_max_deg) < 180.0 - m)


def load_design_space(path: str | Path) -> DesignSpace:
    """Load and validate a design-space TOML file (``[design]``, optional ``[solver]``).

    Errors raise :class:`ConfigError` in one line naming the file, the key, the value and what is
    allowed. ``design.base`` is a robot file relative to this file (default: the default robot).
    """
    path = Path(path)
    data = load_toml(path)
    unknown = set(data) - {"design", "solver"}
    if unknown:
        raise ConfigError(f"{path}: unknown top-level key(s) {sorted(unknown)}; allowed: design, solver")
    if not isinstance(data.get("design"), dict):
        raise ConfigError(f"{path}: no [design] table (see examples/design/paper_targets.toml)")
    d = dict(data["design"])
    base = d.pop("base", None)
    if base is not None:
        if not isinstance(base, str):
            raise ConfigError(f"{path}: design.base = {base!r} must be a robot file path (string)")
        bp = (path.parent / base).resolve()
        if not bp.is_file():
            raise ConfigError(f"{path}: design.base = {base!r}: no such file {bp} (paths are relative to this file)")
        try:
            d["robot"] = load_robot_tables(bp)["robot"]
        except ConfigError as err:
            raise ConfigError(f"{path}: design.base: {err}") from None
    if "solver" in data:
        d["solver"] = data["solver"]
    try:
        return validate(DesignSpace, d, "design.")
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}") from None
