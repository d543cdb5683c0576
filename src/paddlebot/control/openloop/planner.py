"""Plan field programs that steer several robots at once (paper Sec 2.5, Eqs 30-32).

Every robot sees the same field. In a phase of duration ``t_k`` at frequency ``f_k`` with the
robots' bodies aligned with unit direction ``d`` robot ``i`` moves by ``U_i(f_k) t_k d`` (m), where
``U_i`` is its speed map (m/s, signed). Reaching displacements ``e_i`` (m) is then linear in the
durations, and the shortest plan is a linear program; whole cycles make it a mixed-integer one.

Direction modes (design.md sec 4: a reversed square wave does *not* reverse a robot):

``"axes"`` (default)
    Phases along +x, +y, +z only. Per axis ``a``: ``min sum_k t_k`` s.t.
    ``sum_k U_i(f_k) t_k = e_{i,a}`` for every robot, ``t_k >= 0``. A basic optimal solution has
    at most ``n_robots`` active phases per axis.
``"signed-axes"``
    The robots may be turned round: columns ``+U(f_k)`` and ``-U(f_k)`` on each axis.
``"any"``
    One shared body direction per phase, anywhere on the sphere. LP over (direction, frequency)
    columns for all 3 coordinates of all robots at once; solved exactly by column generation
    (the pricing problem over the continuous sphere has a closed form, see
    :func:`_plan_any`), starting from ``n_directions`` Fibonacci-sphere directions plus the six
    signed axes, so it is never slower than the axes plan.

``whole_cycles=True`` replaces the durations by integer cycle counts ``n_k`` (``t_k = n_k/f_k``)
and the equalities by ``|sum_k U_i(f_k) n_k/f_k - e_i| <= position_tol_m/sqrt(3)`` per coordinate
(so the Euclidean error of each robot is <= ``position_tol_m``), solved with HiGHS MILP over the
LP's active frequencies and their grid neighbours (see ``docs/control.md``).

Internally every constraint row is scaled by the robot's largest |U| and the right-hand side by
its largest entry, so the solver works with O(1) numbers (speeds are ~1e-6 m/s, targets ~1e-3 m);
continuous solutions are then polished by solving the active square system exactly.
"""

from __future__ import annotations

import math
import time
import warnings as _warnings
from dataclasses import dataclass, field
from typing import Any, Literal, Sequence

import numpy as np
import xarray as xr

from ... import units
from ...speedmap_format import make_speed_map
from .block import bound_text, lower_bound, solve_block
from .directions import any_columns, fibonacci_directions, plan_any
from .feasibility import ZERO_DISP_M, InfeasiblePlanError, diagnose_axis
from .lp import solve_lp
from .plan import Phase, Plan, phase_displacements
from .speeds import (
    HETEROGENEITY_WARN_BELOW,
    condition,
    heterogeneity_index,
    speed_matrix,
    stack_speed_maps,
)

__all__ = [
    "plan_motion",
    "PlanResult",
    "InfeasiblePlanError",
    "PlannerWarning",
    "heterogeneity_index",
    "speed_matrix",
    "make_speed_map",
    "fibonacci_directions",
    "HETEROGENEITY_WARN_BELOW",
]

Directions = Literal["axes", "signed-axes", "any"]
AXES = ("x", "y", "z")



class PlannerWarning(UserWarning):
    """Ill-conditioned speed maps, truncated MILP search, sub-cycle phases ..."""


# ---------------------------------------------------------------------------- result
@dataclass
class PlanResult:
    """What :func:`plan_motion` returns.

    Attributes
    ----------
    plan : the :class:`Plan` (phases in execution order).
    robots : robot names (order of all (n_robots, ...) arrays).
    starts_m, targets_m : (n_robots, 3) start and target positions (m).
    predicted_final_m : (n_robots, 3) final positions predicted from the speed maps (m).
    errors_m : (n_robots, 3) predicted_final_m - targets_m (m).
    error_norms_m : (n_robots,) Euclidean error (m).
    total_time_s : plan duration (s).
    gross_travel_m : (n_robots,) path length each robot swims, sum_p |U_i(f_p)| t_p (m).
    per_axis : one dict per solve block, keyed ``"x"``, ``"y"``, ``"z"`` (axes modes) or ``"xyz"``
        (``"any"``): time_s, n_phases, frequencies_Hz, durations_s, lp_time_s (continuous optimum),
        lower_bound_s (whole cycles: LP with the same tolerance, a bound on any whole-cycle plan),
        condition (of the active phases' speed matrix), solver, status, solve_time_s.
    heterogeneity_index : see :func:`heterogeneity_index`.
    condition : sigma_max / sigma_min of the row-normalised speed matrix.
    warnings : human-readable warnings (also emitted with ``warnings.warn``).
    baseline_time_s : ``"any"`` mode: the axes plan's time (signed-axes if axes is infeasible).
    time_saved_s : ``"any"`` mode: baseline_time_s - total_time_s (>= 0).
    position_error_bound_m : (n_robots,) how far each robot may end from the prediction because
        its speed map is only known to its error estimate: ``sum_p t_p err_i(f_p)`` (m); NaN when
        the maps carry no estimate.
    """

    plan: Plan
    robots: list[str]
    starts_m: np.ndarray
    targets_m: np.ndarray
    predicted_final_m: np.ndarray
    errors_m: np.ndarray
    total_time_s: float
    gross_travel_m: np.ndarray
    per_axis: dict[str, dict[str, Any]]
    heterogeneity_index: float
    condition: float
    warnings: list[str] = field(default_factory=list)
    baseline_time_s: float | None = None
    baseline_mode: str | None = None
    time_saved_s: float | None = None
    position_error_bound_m: np.ndarray | None = None

    @property
    def error_norms_m(self) -> np.ndarray:
        return np.linalg.norm(self.errors_m, axis=1)

    @property
    def lower_bound_s(self) -> float | None:
        """A time no plan of these columns beats (s): :func:`block.lower_bound`."""
        return lower_bound(self.per_axis)

    @property
    def max_error_m(self) -> float:
        return float(self.error_norms_m.max()) if self.error_norms_m.size else 0.0

    def summary_markdown(self) -> str:
        """A markdown table of predicted final positions (mm) and errors (um), plus totals."""
        m = self.plan.meta
        tol = m.get("position_tol_m")
        rows = [
            "| robot | start (mm) | target (mm) | predicted final (mm) | error (um) | speed-map error bound (um) "
            "| gross travel (mm) |",
            "|---|---|---|---|---|---|---|",
        ]
        fmt = lambda v: "(" + ", ".join(f"{units.mm(x):.4f}" for x in v) + ")"  # noqa: E731
        bound = self.position_error_bound_m if self.position_error_bound_m is not None else np.full(len(self.robots), np.nan)
        for i, r in enumerate(self.robots):
            b = "not estimated" if not np.isfinite(bound[i]) else f"{units.um(bound[i]):.3g}"
            rows.append(
                f"| {r} | {fmt(self.starts_m[i])} | {fmt(self.targets_m[i])} | {fmt(self.predicted_final_m[i])} "
                f"| {units.um(self.error_norms_m[i]):.3g} | {b} | {units.mm(self.gross_travel_m[i]):.4g} |"
            )
        exceeds = ""
        if tol is not None and np.all(np.isfinite(bound)) and bound.size:
            worst = float(bound.max())
            rows += ["", f"Speed-map error bound sum_k t_k err_k(f_k): at most {units.um(worst):.3g} um against the "
                         f"tolerance of {units.um(tol):.3g} um ({'within' if worst <= tol else '**exceeds**'}). "
                         "It covers only the speed maps' own numerical error (the solver's error estimate of each "
                         "speed, times the phase's duration), not the transients at phase switches, a real robot's "
                         "scatter from its model or tracker noise: a simulation of the "
                         "plan (`paddlebot plan --verify`) shows the transients, a closed loop corrects all three."]
            if worst > tol:
                exceeds = (f"the speed maps' error bound ({units.um(worst):.3g} um) exceeds the tolerance "
                           f"({units.um(tol):.3g} um): the maps are not accurate enough to promise it; tighten "
                           "solver.accuracy_rtol in the robot configs or set planner.max_speed_rel_error")
        rows += [
            "",
            f"- mode: {m.get('directions')}, whole cycles: {m.get('whole_cycles')}, phases: {self.plan.n_phases}",
            f"- total time: {self.total_time_s:.6g} s ({self.total_time_s / 3600:.4g} h)" + bound_text(self.total_time_s, self.per_axis),
            f"- heterogeneity index: {self.heterogeneity_index:.4g} (warning below {HETEROGENEITY_WARN_BELOW}),"
            f" condition: {self.condition:.4g}",
        ]
        if self.time_saved_s is not None:
            rows.append(f"- time saved vs {self.baseline_mode} plan ({self.baseline_time_s:.6g} s):"
                        f" {self.time_saved_s:.6g} s")
        rows += [f"- warning: {w}" for w in self.warnings + ([exceeds] if exceeds else [])]
        return "\n".join(rows) + "\n"


# ---------------------------------------------------------------------------- plan_motion's steps
_METRES_SUSPECT_M = 1.0  # a displacement above this (m) is probably in mm: say so
_DIR_DECIMALS = 12  # directions equal to this many decimals share a group (MILP neighbours)
_ORDER_DECIMALS = 9  # "any" mode: phases ordered by direction rounded to this many decimals
_MIN_COMPARE_TIME_S = 0.5  # MILP budget left for the axes plan that "any" mode compares with


@dataclass
class _Problem:
    """A validated planning problem: speed matrix, positions, derived diagnostics."""

    names: list[str]
    f: np.ndarray  # (K,) Hz of each column
    B: np.ndarray  # (K,) amplitude T of each column (the planner's amplitude_T for frequency maps)
    D: np.ndarray  # (K,) duty of each column (0.5 for frequency maps)
    U: np.ndarray  # (n, K) m/s
    E: np.ndarray  # (n, K) error estimates of U, m/s (NaN: unknown)
    starts: np.ndarray  # (n, 3) m
    targets: np.ndarray  # (n, 3) m
    signed: bool
    cost_k: np.ndarray  # (K,) objective per second of a phase at f_k
    hidx: float
    cond: float
    notes: list[str]

    @property
    def e(self) -> np.ndarray:
        return self.targets - self.starts


def _validate(speed_maps: Sequence[xr.DataArray], starts_m: Any, targets_m: Any, directions: str,
              position_tol_m: float, max_phases: int | None, travel_penalty: float,
              max_speed_rel_error: float | None = None, amplitude_T: float = 7e-3,
              waveform: str = "square") -> _Problem:
    """Check the inputs (ValueError naming the argument), stack the speed maps and drop the
    frequencies whose speed error is too large (``max_speed_rel_error``)."""
    if directions not in ("axes", "signed-axes", "any"):
        raise ValueError(f"directions = {directions!r}; allowed: 'axes', 'signed-axes', 'any'")
    if not (position_tol_m > 0):
        raise ValueError(f"position_tol_m = {position_tol_m!r} must be > 0 (m)")
    if max_phases is not None and int(max_phases) < 1:
        raise ValueError(f"max_phases = {max_phases!r} must be >= 1 or None")
    if not (travel_penalty >= 0):
        raise ValueError(f"travel_penalty = {travel_penalty!r} must be >= 0 (s/m)")
    if max_speed_rel_error is not None and not (max_speed_rel_error > 0):
        raise ValueError(f"max_speed_rel_error = {max_speed_rel_error!r} must be > 0 or None")
    table = stack_speed_maps(speed_maps)
    names, f, U, E, notes = table.names, table.f, table.U, table.E, table.notes
    # a frequency map does not say its drive: it is the planner's (amplitude_T, 50 % duty)
    B = np.where(np.isfinite(table.B), table.B, amplitude_T)
    D = np.where(np.isfinite(table.D), table.D, 0.5)
    if waveform == "sine" and np.any(D != 0.5):
        raise ValueError("waveform = 'sine' has no duty cycle: give speed surfaces without a duty dim (or duty 0.5)")
    if max_speed_rel_error is not None:
        keep = _keep_accurate(names, f, U, E, max_speed_rel_error, notes)
        f, B, D, U, E = f[keep], B[keep], D[keep], U[:, keep], E[:, keep]
    n = U.shape[0]
    starts = np.asarray(starts_m, dtype=float).reshape(-1, 3) if np.size(starts_m) else np.zeros((0, 3))
    targets = np.asarray(targets_m, dtype=float).reshape(-1, 3) if np.size(targets_m) else np.zeros((0, 3))
    if starts.shape != (n, 3) or targets.shape != (n, 3):
        raise ValueError(f"starts_m and targets_m must be ({n}, 3) arrays (one row per speed map, m); "
                         f"got {np.shape(starts_m)} and {np.shape(targets_m)}")
    if not (np.all(np.isfinite(starts)) and np.all(np.isfinite(targets))):
        raise ValueError("starts_m and targets_m must be finite (m); got NaN or inf")
    e = targets - starts
    big = np.abs(e).max() if e.size else 0.0
    if big > _METRES_SUSPECT_M:
        notes.append(f"largest displacement is {big:g} m: plan_motion takes positions in metres (were millimetres "
                     f"passed? a plan request's start_mm/target_mm are converted from mm)")
    hidx = heterogeneity_index(U)
    cond = condition(U)
    if n > 1 and hidx < HETEROGENEITY_WARN_BELOW:
        notes.append(
            f"speed maps are nearly proportional (heterogeneity index {hidx:.3g} < {HETEROGENEITY_WARN_BELOW}, "
            f"condition {cond:.3g}): separating the robots needs long plans and amplifies speed-map errors"
        )
    travel_k = np.abs(U).sum(axis=0)  # (K,) gross travel rate of all robots at f_k (m/s)
    return _Problem(names, f, B, D, U, E, starts, targets, directions != "axes", 1.0 + travel_penalty * travel_k,
                    hidx, cond, notes)


def _keep_accurate(names: list[str], f: np.ndarray, U: np.ndarray, E: np.ndarray, max_rel: float,
                   notes: list[str]) -> np.ndarray:
    """Mask of the columns where every robot's speed is known to ``max_rel`` of itself."""
    if not np.isfinite(E).any():
        notes.append("max_speed_rel_error is set but the speed maps carry no error estimate: no frequency dropped")
        return np.ones(f.size, dtype=bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(np.isfinite(E), E / np.abs(U), np.inf)  # unknown error: not known to be accurate
    keep = np.all(rel <= max_rel, axis=0)
    if not keep.any():
        raise ValueError(f"max_speed_rel_error = {max_rel:.3g}: no frequency has every robot's "
                         f"speed within it (smallest worst relative error {np.min(rel.max(axis=0)):.3g}); raise it")
    if not keep.all():
        worst = [names[i] for i in np.unique(np.argmax(rel[:, ~keep], axis=0))]
        notes.append(f"dropped {int((~keep).sum())} of {f.size} frequencies where a speed's error estimate exceeds "
                     f"{max_rel:.3g} of it (robots {', '.join(worst)}): "
                     f"{np.round(f[~keep], 4).tolist()}")
    return keep



def _moves(b: np.ndarray) -> bool:
    return bool(np.any(np.abs(b) > ZERO_DISP_M))


def _check_feasible(prob: _Problem) -> None:
    """Axis by axis, the exact LP's feasibility (exact for every mode: see docs/control.md);
    raises :class:`InfeasiblePlanError` explaining every infeasible axis."""
    errors = []
    n = len(prob.names)
    for a, ax in enumerate(AXES):
        b = prob.e[:, a]
        if not _moves(b):
            continue
        A = np.hstack([prob.U, -prob.U]) if prob.signed else prob.U
        if solve_lp(A, b, np.ones(A.shape[1]), np.arange(n), polish_basis=False).x is None:
            errors.append(diagnose_axis(prob.names, prob.f, A, b, ax, prob.signed))
    if len(errors) == 1:
        raise errors[0]
    if errors:
        raise InfeasiblePlanError("; ".join(str(x) for x in errors),
                                  robots=sorted({r for x in errors for r in x.robots}),
                                  axis=",".join(x.axis for x in errors if x.axis))


def _phase(prob: _Problem, d: np.ndarray, k: int, t: float, cycles: int | None, waveform: str) -> Phase:
    """The phase of column ``k`` (its frequency, amplitude and duty) along ``d``."""
    drive = dict(axis=tuple(d), waveform=waveform, frequency_Hz=float(prob.f[k]), amplitude_T=float(prob.B[k]),
                 duty=float(prob.D[k]))
    if cycles is not None:
        return Phase(**drive, n_cycles=int(cycles))
    return Phase(**drive, duration_s=float(t))


def _solve_axes(prob: _Problem, *, whole_cycles: bool, tol_row: float, max_phases: int | None, deadline: float,
                notes: list[str], waveform: str) -> tuple[list[Phase], list[int], dict[str, dict]]:
    """Axes modes: one block per axis, phases in column order (frequency, then amplitude and duty)
    within each axis; also returns each phase's column."""
    U, f, K, n = prob.U, prob.f, prob.f.size, len(prob.names)
    per_axis: dict[str, dict] = {}
    phases: list[Phase] = []
    cols: list[int] = []
    if prob.signed:
        A, colfreq, group = np.hstack([U, -U]), np.tile(np.arange(K), 2), np.repeat([0, 1], K)
    else:
        A, colfreq, group = U, np.arange(K), np.zeros(K, dtype=int)
    for a, ax in enumerate(AXES):
        b = prob.e[:, a]
        if not _moves(b):
            per_axis[ax] = {"block": ax, "time_s": 0.0, "n_phases": 0, "frequencies_Hz": [], "durations_s": [],
                            "lp_time_s": 0.0, "solver": "none", "status": "no motion", "condition": 1.0}
            continue
        left = sum(1 for aa in range(a, 3) if _moves(prob.e[:, aa]))  # the remaining budget is shared
        block_deadline = time.perf_counter() + (deadline - time.perf_counter()) / left
        t, info = solve_block(ax, prob.names, f, A, b, prob.cost_k[colfreq], colfreq, group, np.arange(n),
                               whole_cycles=whole_cycles, tol_row=tol_row, max_phases=max_phases,
                               deadline=block_deadline, notes=notes)
        per_axis[ax] = info
        unit = np.eye(3)[a]
        for j in np.flatnonzero(t > 0)[np.argsort(f[colfreq[t > 0]], kind="stable")]:
            d = unit * (1.0 if group[j] == 0 else -1.0)
            cyc = info.get("cycles", {}).get(int(j)) if whole_cycles else None
            phases.append(_phase(prob, d, int(colfreq[j]), t[j], cyc, waveform))
            cols.append(int(colfreq[j]))
    return phases, cols, per_axis


def _direction_groups(dirs: np.ndarray) -> np.ndarray:
    _, group = np.unique(np.round(dirs, _DIR_DECIMALS), axis=0, return_inverse=True)
    return group.reshape(-1)


def _solve_any(prob: _Problem, n_directions: int, *, whole_cycles: bool, tol_row: float, max_phases: int | None,
               deadline: float, notes: list[str], waveform: str) -> tuple[list[Phase], list[int], dict[str, dict]]:
    """"any" mode: the exact continuous-direction LP, then (whole cycles or a phase cap) the MILP."""
    U, f, K, n = prob.U, prob.f, prob.f.size, len(prob.names)
    t_any, dirs, ks, iters = plan_any(U, prob.e, prob.cost_k, n_directions)
    rows = np.repeat(np.arange(n), 3)
    if whole_cycles or (max_phases is not None and np.count_nonzero(t_any) > max_phases):
        # MILP candidates: every active direction at every grid frequency (the block solver then
        # keeps the LP-active frequencies and their neighbours, and falls back to all columns)
        adirs = np.unique(np.round(dirs[t_any > 0], _DIR_DECIMALS), axis=0)
        dirs = np.vstack([np.repeat(adirs, K, axis=0), dirs])
        ks = np.concatenate([np.tile(np.arange(K), len(adirs)), ks])
    A = any_columns(U, dirs, ks)
    t, info = solve_block("xyz", prob.names, f, A, prob.e.reshape(-1), prob.cost_k[ks], ks, _direction_groups(dirs),
                           rows, whole_cycles=whole_cycles, tol_row=tol_row, max_phases=max_phases,
                           deadline=deadline, notes=notes)
    info["column_generation_iterations"] = iters
    info["n_columns"] = int(A.shape[1])
    act = np.flatnonzero(t > 0)
    order = sorted(act, key=lambda j: (tuple(-np.round(dirs[j], _ORDER_DECIMALS)), f[ks[j]]))
    phases = [_phase(prob, dirs[j], int(ks[j]), t[j], info.get("cycles", {}).get(int(j)) if whole_cycles else None,
                     waveform) for j in order]
    return phases, [int(ks[j]) for j in order], {"xyz": info}


def _build_result(prob: _Problem, phases: list[Phase], cols: list[int], per_axis: dict[str, dict],
                  meta: dict[str, Any], whole_cycles: bool) -> PlanResult:
    """The plan and its predictions from the speed maps (final positions, errors, gross travel);
    ``cols``: each phase's column of the speed table."""
    plan = Plan(phases=phases, robots=prob.names, meta=meta)
    Up = prob.U[:, cols].reshape(len(prob.names), len(cols))
    final = prob.starts + phase_displacements(Up, plan).sum(axis=0)
    gross = (np.abs(Up) * plan.durations_s[None, :]).sum(axis=1)
    Ep = prob.E[:, cols].reshape(len(prob.names), len(cols))
    bound = (Ep * plan.durations_s[None, :]).sum(axis=1)  # NaN where an estimate is missing
    if not whole_cycles:
        short = [p for p in phases if p.cycles < 1.0]
        if short:
            prob.notes.append(f"{len(short)} phase(s) are shorter than one period of their frequency; use "
                              f"whole_cycles=True for a plan a coil driver can play")
    return PlanResult(
        plan=plan, robots=prob.names, starts_m=prob.starts, targets_m=prob.targets, predicted_final_m=final,
        errors_m=final - prob.targets, total_time_s=plan.total_duration_s, gross_travel_m=gross,
        per_axis=per_axis, heterogeneity_index=prob.hidx, condition=prob.cond, warnings=list(prob.notes),
        position_error_bound_m=bound,
    )


def _compare_with_axes(result: PlanResult, speed_maps: Sequence[xr.DataArray], prob: _Problem, *,
                       deadline: float, **options: Any) -> None:
    """"any" mode: the axes plan's time (signed axes if axes is infeasible) and the time saved."""
    for base in ("axes", "signed-axes"):
        try:
            with _warnings.catch_warnings():
                _warnings.simplefilter("ignore", PlannerWarning)
                ref = plan_motion(speed_maps, prob.starts, prob.targets, directions=base,
                                  time_limit_s=max(deadline - time.perf_counter(), _MIN_COMPARE_TIME_S),
                                  compare_with_axes=False, **options)
        except InfeasiblePlanError:
            continue
        result.baseline_time_s = ref.total_time_s
        result.baseline_mode = base
        result.time_saved_s = ref.total_time_s - result.total_time_s
        return


# ---------------------------------------------------------------------------- entry point
def plan_motion(
    speed_maps: Sequence[xr.DataArray],
    starts_m: Any,
    targets_m: Any,
    directions: Directions = "axes",
    whole_cycles: bool = False,
    position_tol_m: float = 10e-6,
    max_phases: int | None = None,
    travel_penalty: float = 0.0,
    n_directions: int = 8,
    *,
    waveform: Literal["square", "sine"] = "square",
    amplitude_T: float = 7e-3,
    time_limit_s: float = 5.0,
    compare_with_axes: bool = True,
    max_speed_rel_error: float | None = None,
) -> PlanResult:
    """Shortest field program moving every robot from its start to its target.

    Parameters
    ----------
    speed_maps : one ``mean_speed`` DataArray per robot (dim ``frequency`` in Hz, values m/s,
        ``attrs["robot"]`` = name), ideally on one grid (else interpolated onto a common one).
    starts_m, targets_m : (n_robots, 3) positions (m), in the order of ``speed_maps``.
    directions : ``"axes"`` (+x, +y, +z only), ``"signed-axes"`` (robots may be turned round) or
        ``"any"`` (one shared unit direction per phase).
    whole_cycles : integer cycle counts (MILP) instead of continuous durations (LP).
    position_tol_m : whole cycles only: each robot's final Euclidean error is <= this (enforced as
        a band of ``position_tol_m/sqrt(3)`` on each coordinate).
    max_phases : cap on the number of phases per axis (axes modes) or in total (``"any"``);
        enforced with binary indicators (big-M = a duration cap of a few times the LP time).
    travel_penalty : w (s/m): minimise ``total time + w * sum_i sum_k |U_i(f_k)| t_k`` (gross
        travel of all robots, m). ``w ~ 1/U_typical`` weighs a metre of swimming like the time to swim it.
    n_directions : ``"any"`` mode: initial Fibonacci directions (column generation then refines
        the direction set to the exact continuous-direction optimum).
    waveform, amplitude_T : written into every phase (the speed maps must be for this drive).
    time_limit_s : wall-clock budget for the MILP solves (all blocks together).
    compare_with_axes : ``"any"`` mode: also solve the axes plan and report the time saved.
    max_speed_rel_error : drop the grid frequencies where some robot's speed-map error estimate
        exceeds this fraction of its speed (e.g. 0.05), so the plan relies only on speeds known to
        that accuracy; None keeps every frequency. Maps without estimates: nothing is dropped (noted).

    Raises
    ------
    InfeasiblePlanError : the targets are outside what the speed maps can produce (message names
        the robot(s), the axis and what to change) or no whole-cycle plan fits the tolerance.
    """
    deadline = time.perf_counter() + time_limit_s
    prob = _validate(speed_maps, starts_m, targets_m, directions, position_tol_m, max_phases, travel_penalty,
                     max_speed_rel_error, amplitude_T, waveform)
    _check_feasible(prob)
    common = dict(whole_cycles=whole_cycles, tol_row=position_tol_m / math.sqrt(3.0), max_phases=max_phases,
                  deadline=deadline, notes=prob.notes, waveform=waveform)
    if directions == "any":
        phases, cols, per_axis = _solve_any(prob, n_directions, **common)
    else:
        phases, cols, per_axis = _solve_axes(prob, **common)
    meta = {
        "directions": directions,
        "whole_cycles": bool(whole_cycles),
        "position_tol_m": float(position_tol_m),
        "max_phases": max_phases,
        "travel_penalty_s_per_m": float(travel_penalty),
        "waveform": waveform,
        "amplitude_T": float(amplitude_T),
        "starts_m": prob.starts.tolist(),
        "targets_m": prob.targets.tolist(),
        "frequency_grid_Hz": {"min": float(prob.f.min()), "max": float(prob.f.max()), "count": int(prob.f.size)},
        "heterogeneity_index": prob.hidx,
        "condition": prob.cond,
        "max_speed_rel_error": max_speed_rel_error,
        "planner": "paddlebot.control.openloop.planner.plan_motion",
    }
    if prob.B.size and (np.ptp(prob.B) > 0 or np.ptp(prob.D) > 0):
        meta["drive_grid"] = {"amplitudes_T": np.unique(prob.B).tolist(), "duties": np.unique(prob.D).tolist()}
    result = _build_result(prob, phases, cols, per_axis, meta, whole_cycles)
    if directions == "any" and compare_with_axes:
        _compare_with_axes(result, speed_maps, prob, whole_cycles=whole_cycles, position_tol_m=position_tol_m,
                           max_phases=max_phases, travel_penalty=travel_penalty, waveform=waveform,
                           amplitude_T=amplitude_T, max_speed_rel_error=max_speed_rel_error, deadline=deadline)
    for w in prob.notes:
        _warnings.warn(w, PlannerWarning, stacklevel=2)
    return result
