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
from scipy.optimize import Bounds, LinearConstraint, linprog, milp

from ..speedmap_format import make_speed_map, read_speed_map
from .plan import Phase, Plan

__all__ = [
    "plan_motion",
    "PlanResult",
    "InfeasiblePlanError",
    "PlannerWarning",
    "heterogeneity_index",
    "speed_matrix",
    "make_speed_map",
    "synthetic_speed_maps",
    "fibonacci_directions",
    "HETEROGENEITY_WARN_BELOW",
]

Directions = Literal["axes", "signed-axes", "any"]
AXES = ("x", "y", "z")

#: ``heterogeneity_index`` below this triggers a warning: the robots' speed maps are so nearly
#: proportional that separating them needs gross travel of order 1/index times the net
#: displacement (and small speed-map errors are amplified by the same factor).
HETEROGENEITY_WARN_BELOW = 0.02

_ZERO_DISP_M = 1e-15  # |e| below this (m) counts as "no motion needed"
_MILP_NEIGHBOURS = 3  # grid neighbours added on each side of an LP-active frequency
_CENTERING = 1e-2  # whole cycles: using the full tolerance band on every robot costs 1 % of plan time
_MIP_GAP = 1e-4  # relative optimality gap of the whole-cycle MILP (and of the rounding shortcut)


class InfeasiblePlanError(ValueError):
    """No plan reaches the targets; the message says which robot(s), which axis, and what to change.

    Attributes: ``robots`` (names involved), ``axis`` (``"x"``/``"y"``/``"z"`` or None),
    ``certificate`` (Farkas weights per robot when one was computed, else None).
    """

    def __init__(self, message: str, robots: Sequence[str] = (), axis: str | None = None,
                 certificate: dict[str, float] | None = None):
        super().__init__(message)
        self.robots = list(robots)
        self.axis = axis
        self.certificate = certificate


class PlannerWarning(UserWarning):
    """Ill-conditioned speed maps, truncated MILP search, sub-cycle phases ..."""


# ---------------------------------------------------------------------------- speed maps
def synthetic_speed_maps(n_robots: int = 3, frequencies_Hz: Sequence[float] | None = None,
                         seed: int = 0, speed_scale_m_s: float = 5e-6) -> list[xr.DataArray]:
    """Smooth, crossing speed maps shaped like the paper's Fig 8 (for tests and benchmarks).

    ``U_i(f) = V_i [ (f/p_i) exp(1 - f/p_i) - c_i (f/f_max)^2 ]``: a rise to a peak near ``p_i``
    and a reversal (negative speed) at high frequency, with ``p_i`` log-spaced in 1.5-8 Hz and
    ``V_i``, ``c_i`` drawn from ``seed``. Deterministic. Units: Hz in, m/s out.
    """
    f = np.geomspace(0.3, 25.0, 200) if frequencies_Hz is None else np.asarray(frequencies_Hz, float)
    rng = np.random.default_rng(seed)
    p = np.geomspace(1.5, 8.0, n_robots) if n_robots > 1 else np.array([4.0])
    V = speed_scale_m_s * rng.uniform(0.6, 1.4, n_robots)
    c = rng.uniform(0.15, 0.6, n_robots)
    fmax = f.max()
    return [
        make_speed_map(f"robot{i + 1}", f, V[i] * ((f / p[i]) * np.exp(1 - f / p[i]) - c[i] * (f / fmax) ** 2))
        for i in range(n_robots)
    ]


def speed_matrix(speed_maps: Sequence[xr.DataArray]) -> tuple[list[str], np.ndarray, np.ndarray, list[str]]:
    """Stack speed maps on one frequency grid.

    Returns ``(names, frequencies_Hz (K,), U (n_robots, K) in m/s, notes)``. Maps on different
    grids are linearly interpolated onto the union of their grid points inside the common range
    (a note says so); no overlap, duplicate names, wrong dims or all-NaN maps raise ValueError.
    Frequencies where any map is NaN are dropped (noted).
    """
    maps = list(speed_maps)
    if not maps:
        raise ValueError("plan_motion needs at least one speed map")
    names, grids, vals, notes = [], [], [], []
    for i, da in enumerate(maps):
        name, g, v = read_speed_map(da, i)
        names.append(name)
        grids.append(g)
        vals.append(v)
    if len(set(names)) != len(names):
        raise ValueError(f"robot names in the speed maps must be unique, got {names}")
    same = all(g.shape == grids[0].shape and np.allclose(g, grids[0], rtol=1e-12, atol=0) for g in grids)
    if same:
        f = grids[0]
        U = np.vstack(vals)
    else:
        lo, hi = max(g[0] for g in grids), min(g[-1] for g in grids)
        if lo > hi:
            raise ValueError(
                "speed maps do not share a frequency range: "
                + ", ".join(f"{n} {g[0]:g}-{g[-1]:g} Hz" for n, g in zip(names, grids))
            )
        f = np.unique(np.concatenate([g[(g >= lo) & (g <= hi)] for g in grids]))
        U = np.vstack([np.interp(f, g, v) for g, v in zip(grids, vals)])
        notes.append(
            f"speed maps were on different frequency grids; interpolated linearly onto {f.size} points "
            f"in their common range {lo:g}-{hi:g} Hz"
        )
    bad = ~np.all(np.isfinite(U), axis=0)
    if bad.any():
        notes.append(f"dropped {int(bad.sum())} frequencies where a speed map is NaN: {np.round(f[bad], 4).tolist()}")
        f, U = f[~bad], U[:, ~bad]
    if f.size == 0:
        raise ValueError("no frequency has a finite speed for every robot")
    return names, f, U, notes


def heterogeneity_index(speed_maps: Sequence[xr.DataArray] | np.ndarray) -> float:
    """How different the robots' speed maps are, in [0, 1]; 0 means they cannot be separated.

    Let ``W`` be the (n_robots, K) speed matrix with each row divided by that robot's largest
    ``|U_i(f)|`` (so all robots count equally whatever their speed). The index is the smallest
    singular value of ``W / sqrt(K)``: the ``1/sqrt(K)`` makes it independent of how finely the
    grid samples the same curves (it is the smallest singular value of the RMS-normalised
    matrix), and it is at most 1. It is 0 when some combination of robots' speeds vanishes at
    every frequency (e.g. two robots with proportional speed maps), in which case some relative
    displacement can never be produced. A small index means separating the robots needs gross
    travel ~ 1/index times the net displacement and amplifies speed-map errors by the same factor;
    :data:`HETEROGENEITY_WARN_BELOW` is the warning threshold. For ``n_robots > K`` it is 0.

    Accepts a list of speed maps or a ready (n_robots, K) array (m/s).
    """
    U = speed_matrix(speed_maps)[2] if not isinstance(speed_maps, np.ndarray) else np.asarray(speed_maps, float)
    n, K = U.shape
    if n > K:
        return 0.0
    m = np.abs(U).max(axis=1, keepdims=True)
    W = np.divide(U, m, out=np.zeros_like(U), where=m > 0)
    return float(np.linalg.svd(W / math.sqrt(K), compute_uv=False)[-1])


def _condition(U: np.ndarray) -> float:
    """sigma_max / sigma_min of the row-normalised speed matrix (inf when singular)."""
    m = np.abs(U).max(axis=1, keepdims=True)
    W = np.divide(U, m, out=np.zeros_like(U), where=m > 0)
    s = np.linalg.svd(W, compute_uv=False)
    if U.shape[0] > U.shape[1] or s[-1] <= s[0] * 1e-15:
        return math.inf
    return float(s[0] / s[-1])


def fibonacci_directions(n: int) -> np.ndarray:
    """(n, 3) near-uniform unit vectors on the sphere (Fibonacci lattice)."""
    if n <= 0:
        return np.zeros((0, 3))
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    r = np.sqrt(np.clip(1 - z * z, 0, None))
    phi = math.pi * (3 - math.sqrt(5)) * i
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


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

    @property
    def error_norms_m(self) -> np.ndarray:
        return np.linalg.norm(self.errors_m, axis=1)

    @property
    def max_error_m(self) -> float:
        return float(self.error_norms_m.max()) if self.error_norms_m.size else 0.0

    def summary_markdown(self) -> str:
        """A markdown table of predicted final positions (mm) and errors (um), plus totals."""
        rows = [
            "| robot | start (mm) | target (mm) | predicted final (mm) | error (um) | gross travel (mm) |",
            "|---|---|---|---|---|---|",
        ]
        fmt = lambda v: "(" + ", ".join(f"{x * 1e3:.4f}" for x in v) + ")"  # noqa: E731
        for i, r in enumerate(self.robots):
            rows.append(
                f"| {r} | {fmt(self.starts_m[i])} | {fmt(self.targets_m[i])} | {fmt(self.predicted_final_m[i])} "
                f"| {self.error_norms_m[i] * 1e6:.3g} | {self.gross_travel_m[i] * 1e3:.4g} |"
            )
        m = self.plan.meta
        rows += [
            "",
            f"- mode: {m.get('directions')}, whole cycles: {m.get('whole_cycles')}, phases: {self.plan.n_phases}",
            f"- total time: {self.total_time_s:.6g} s ({self.total_time_s / 3600:.4g} h)",
            f"- heterogeneity index: {self.heterogeneity_index:.4g} (warning below {HETEROGENEITY_WARN_BELOW}),"
            f" condition: {self.condition:.4g}",
        ]
        if self.time_saved_s is not None:
            rows.append(f"- time saved vs {self.baseline_mode} plan ({self.baseline_time_s:.6g} s):"
                        f" {self.time_saved_s:.6g} s")
        rows += [f"- warning: {w}" for w in self.warnings]
        return "\n".join(rows) + "\n"


# ---------------------------------------------------------------------------- LP / MILP kernels
@dataclass
class _LPSol:
    x: np.ndarray | None  # (m,) physical variable values (s)
    y: np.ndarray | None  # duals of the *scaled* equality rows
    status: int
    message: str
    r: np.ndarray  # row scale
    bscale: float


def _row_scale(A: np.ndarray, robot_of_row: np.ndarray) -> np.ndarray:
    """1 / max |A| over each robot's rows (robots with no motion at all get 1)."""
    n = int(robot_of_row.max()) + 1
    m = np.zeros(n)
    np.maximum.at(m, robot_of_row, np.abs(A).max(axis=1))
    m[m == 0] = 1.0
    return 1.0 / m[robot_of_row]


def _solve_lp(A: np.ndarray, b: np.ndarray, c: np.ndarray, robot_of_row: np.ndarray,
              polish: bool = True) -> _LPSol:
    """min c.x s.t. A x = b, x >= 0, on a scaled copy; polish the active basis exactly."""
    r = _row_scale(A, robot_of_row)
    As, bs = A * r[:, None], b * r
    bscale = float(np.abs(bs).max()) or 1.0
    res = linprog(c, A_eq=As, b_eq=bs / bscale, bounds=(0, None), method="highs",
                  options={"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10})
    if res.status != 0:
        return _LPSol(None, None, res.status, res.message, r, bscale)
    x = np.clip(res.x, 0, None) * bscale
    if polish:
        x = _polish(As, bs, c, x)
    return _LPSol(x, np.asarray(res.eqlin.marginals), 0, res.message, r, bscale)


def _polish(As: np.ndarray, bs: np.ndarray, c: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Re-solve the active columns' system exactly (lstsq); keep it if feasible and no worse."""
    if not np.any(x > 0):
        return x
    S = np.flatnonzero(x > 1e-12 * x.max())
    xs, *_ = np.linalg.lstsq(As[:, S], bs, rcond=None)
    resid = np.linalg.norm(As[:, S] @ xs - bs)
    if (np.all(xs >= -1e-12 * np.abs(xs).max()) and resid <= 1e-11 * max(np.linalg.norm(bs), 1e-300)
            and c[S] @ xs <= c @ x * (1 + 1e-9) + 1e-300):
        out = np.zeros_like(x)
        out[S] = np.clip(xs, 0, None)
        return out
    return x


def _lp_band(A: np.ndarray, b: np.ndarray, c: np.ndarray, tol: float, robot_of_row: np.ndarray) -> float | None:
    """Optimal value of min c.x s.t. |A x - b| <= tol (per row), x >= 0; None if infeasible."""
    r = _row_scale(A, robot_of_row)
    As = A * r[:, None]
    scale = float(np.abs(b * r).max()) or 1.0
    A_ub = np.vstack([As, -As])  # variables x' = x / scale
    b_ub = np.concatenate([(b + tol) * r, -(b - tol) * r]) / scale
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, bounds=(0, None), method="highs")
    return float(res.fun) * scale if res.status == 0 else None


def _solve_milp(D: np.ndarray, b: np.ndarray, cost: np.ndarray, tol: float | None, integer: bool,
                ub: np.ndarray, max_phases: int | None, time_limit: float,
                obj_scale: float = 1.0, mip_rel_gap: float = _MIP_GAP,
                centering: float = 0.0) -> tuple[np.ndarray | None, int, str]:
    """min cost.x s.t. |D x - b| <= tol per row (equality if tol is None), 0 <= x <= ub,
    x integer if ``integer``, and at most ``max_phases`` nonzero x (binary indicators, big-M = ub).

    ``centering`` > 0 adds error variables ``s_i >= |D x - b|_i`` (``s_i <= tol``) with objective
    weight ``centering * obj_scale / (rows * tol)`` each: using the whole band on every row costs
    ``centering`` of the plan time, so the solver stops undershooting the targets to save a few
    cycles when aiming at the centre is almost free.

    Rows are scaled by 1/tol (or by the row's largest |D| for equalities) so HiGHS sees O(1)
    feasibility margins; returns (x, status, message) with x None when no solution was found.
    """
    m, K = D.shape
    if tol is not None:
        rs = np.full(m, 1.0 / tol)
    else:
        mx = np.abs(D).max(axis=1)
        mx[mx == 0] = 1.0
        rs = 1.0 / mx
    Ds, bs = D * rs[:, None], b * rs
    use_z = max_phases is not None and max_phases < K
    use_s = tol is not None and centering > 0
    nz, ns = (K if use_z else 0), (m if use_s else 0)
    nv = K + nz + ns
    c = np.zeros(nv)
    c[:K] = cost / (obj_scale or 1.0)
    lb, vub = np.zeros(nv), np.concatenate([ub, np.ones(nz), np.ones(ns)])  # s in units of tol
    integrality = np.concatenate([np.full(K, 1 if integer else 0), np.ones(nz), np.zeros(ns)])
    cons = []

    def row(block_x, block_z=None, block_s=None):
        r = np.zeros((block_x.shape[0], nv))
        r[:, :K] = block_x
        if block_z is not None:
            r[:, K:K + nz] = block_z
        if block_s is not None:
            r[:, K + nz:] = block_s
        return r

    if use_s:
        c[K + nz:] = centering / m
        I = np.eye(m)
        cons.append(LinearConstraint(row(Ds, block_s=-I), -np.inf, bs))  # D x - s <= b
        cons.append(LinearConstraint(row(Ds, block_s=I), bs, np.inf))  # D x + s >= b
    elif tol is not None:
        cons.append(LinearConstraint(row(Ds), bs - 1.0, bs + 1.0))
    else:
        cons.append(LinearConstraint(row(Ds), bs, bs))
    if use_z:
        cons.append(LinearConstraint(row(np.eye(K), block_z=-np.diag(ub)), -np.inf, 0.0))  # x_k <= ub_k z_k
        cons.append(LinearConstraint(row(np.zeros((1, K)), block_z=np.ones((1, K))), 0, max_phases))
    res = milp(c, constraints=cons, integrality=integrality, bounds=Bounds(lb, vub),
               options={"time_limit": max(time_limit, 0.05), "mip_rel_gap": mip_rel_gap, "disp": False})
    if res.x is None:
        return None, res.status, res.message
    x = res.x[:K]
    if integer:
        x = np.round(x)
    x[np.abs(x) < 1e-12 * max(np.abs(x).max(), 1e-300)] = 0.0
    return np.clip(x, 0, None), res.status, res.message


# ---------------------------------------------------------------------------- diagnostics
def _fmt_mm(v_m: float) -> str:
    return f"{v_m * 1e3:+.4g} mm"


def _diagnose_axis(names: list[str], f: np.ndarray, A: np.ndarray, b: np.ndarray, axis: str,
                   signed: bool) -> InfeasiblePlanError:
    """Explain why ``A t = b, t >= 0`` (one axis, rows = robots) has no solution.

    First a per-robot check (a robot that must move one way while its speed never has that sign);
    otherwise a Farkas certificate ``w`` with ``A^T w >= 0`` and ``b.w < 0``: the weighted
    coordinate ``sum_i w_i x_i`` can never decrease but the targets need it to.
    """
    grid = f"{f.min():g}-{f.max():g} Hz ({f.size} frequencies)"
    fix_axes = "allow signed axes (directions='signed-axes' or 'any'), " if not signed else ""
    for i, n in enumerate(names):
        if abs(b[i]) <= _ZERO_DISP_M:
            continue
        if np.all(A[i] * np.sign(b[i]) <= 0):
            sign = ">= 0" if b[i] < 0 else "<= 0"
            if np.all(A[i] == 0):
                why = f"{n}'s speed is 0 at every frequency on the grid {grid}"
            elif signed:
                why = f"{n} cannot move at all along {axis}"
            else:
                why = f"{n}'s speed is {sign} at every frequency on the grid {grid}"
            return InfeasiblePlanError(
                f"{n} must move {_fmt_mm(b[i])} along {axis} but {why}: {fix_axes}widen the frequency grid, "
                f"or change the target", robots=[n], axis=axis)
    # Farkas: min b.y s.t. A^T y >= 0, |y| <= 1 (scaled rows)
    r = _row_scale(A, np.arange(len(names)))
    As, bs = A * r[:, None], b * r
    bs = bs / (np.abs(bs).max() or 1.0)
    res = linprog(bs, A_ub=-As.T, b_ub=np.zeros(As.shape[1]), bounds=(-1, 1), method="highs")
    if res.status != 0 or res.fun > -1e-9:
        return InfeasiblePlanError(
            f"along {axis}: the LP found no plan (solver: {res.message}); check the targets and speed maps",
            robots=list(names), axis=axis)
    w = res.x * r
    w = w / np.abs(w).max()
    inv = [i for i in range(len(names)) if abs(w[i]) > 1e-6]
    combo = " ".join(f"{w[i]:+.3g}*{names[i]}.{axis}" for i in inv)
    rate = w @ A  # change of the combination per second, per column
    need = float(w @ b)
    never = "never changes" if np.all(np.abs(rate) <= 1e-9 * np.abs(A).max()) else "can only increase"
    if signed or never == "never changes":
        advice = ("these robots' speed maps are (nearly) proportional on this grid, so their relative position "
                  f"cannot be steered: pick robots whose speed ratios differ, {fix_axes}widen the frequency grid, "
                  "or change the targets")
    else:
        advice = f"{fix_axes}widen the frequency grid (the cone of speed columns is too narrow), or change the targets"
    if abs(need) <= 1e-6 * np.abs(b).max():
        advice += ("; the violation is tiny compared with the displacements, so it may be round-off: the speed maps "
                   "are nearly linearly dependent (see heterogeneity_index)")
    return InfeasiblePlanError(
        f"along {axis}, no combination of phases reaches the targets of {', '.join(names[i] for i in inv)}: "
        f"the weighted position {combo} {never} at every frequency on the grid {grid}, but the targets need it "
        f"to change by {need * 1e3:+.4g} mm: {advice}",
        robots=[names[i] for i in inv], axis=axis, certificate={names[i]: float(w[i]) for i in inv})


# ---------------------------------------------------------------------------- per-block solve
def _neighbour_candidates(active: np.ndarray, group: np.ndarray, fidx: np.ndarray, nb: int) -> np.ndarray:
    """Columns in the same group (direction/sign) as an active column, within nb grid steps of it."""
    keep = np.zeros(group.size, dtype=bool)
    for j in active:
        keep |= (group == group[j]) & (np.abs(fidx - fidx[j]) <= nb)
    return np.flatnonzero(keep)


def _solve_block(label: str, names: list[str], f: np.ndarray, A: np.ndarray, b: np.ndarray, cost: np.ndarray,
                 colfreq: np.ndarray, group: np.ndarray, robot_of_row: np.ndarray, *, whole_cycles: bool,
                 tol_row: float, max_phases: int | None, deadline: float, notes: list[str]) -> tuple[np.ndarray, dict]:
    """Solve one block (an axis, or all coordinates in "any" mode) given its columns.

    A : (rows, m) displacement per second of each column (m/s); b : (rows,) targets (m);
    cost : (m,) objective per second; colfreq : (m,) frequency index of each column;
    group : (m,) direction/sign id of each column. Returns (durations (m,), info).
    """
    t0 = time.perf_counter()
    info: dict[str, Any] = {"block": label}
    lp = _solve_lp(A, b, cost, robot_of_row)
    if lp.x is None:
        raise RuntimeError(f"LP failed on {label}: {lp.message}")  # infeasibility is diagnosed before
    t = lp.x
    info["lp_time_s"] = float(np.sum(t))
    info["lp_objective"] = float(cost @ t)
    info["solver"] = "lp"
    info["status"] = "optimal"
    freqs = f[colfreq]
    if whole_cycles or (max_phases is not None and np.count_nonzero(t) > max_phases):
        integer = whole_cycles
        T_lp = float(np.sum(t))
        active = np.flatnonzero(t > 0)
        if integer and np.all(cost == 1.0):  # LP with the same tolerance band: no whole-cycle plan is faster
            info["lower_bound_s"] = _lp_band(A, b, cost, tol_row, robot_of_row)
        tries = []
        rounded = None
        if integer and active.size and (max_phases is None or active.size <= max_phases):
            # Rounding the LP's phases to whole cycles moves each robot by at most half a cycle per
            # phase (~0.1 um at these speeds). When that stays inside the tolerance band and costs
            # at most the MILP's relative gap over the exact-target LP, the plan aims at the targets
            # themselves and needs no branch and bound (10 robots: ms instead of the time limit).
            # A plan that lands robots near the edge of their tolerance band can be up to
            # (time - lower_bound_s) shorter (~0.1-0.3 %); the MILP's centering term already
            # prices such plans, so the shortcut is the behaviour users want for open-loop steering.
            per_a = 1.0 / freqs[active]
            n_r = np.round(t[active] / per_a)
            t_r = n_r * per_a
            if (np.all(np.abs(A[:, active] @ t_r - b) <= tol_row) and np.all(n_r[t[active] > 0] >= 1)
                    and float(cost[active] @ t_r) - info["lp_objective"] <= _MIP_GAP * info["lp_objective"]):
                rounded = t_r
        if rounded is not None:
            t = np.zeros(A.shape[1])
            t[active] = rounded
            info["solver"] = "rounded lp"
            info["status"] = "rounded lp (within the MILP gap of the exact-target LP)"
            info["cycles"] = {int(k): int(round(v * freqs[k])) for k, v in zip(active, rounded) if v > 0}
        elif max_phases is None or not integer:
            cand = np.arange(A.shape[1]) if not integer else _neighbour_candidates(active, group, colfreq, _MILP_NEIGHBOURS)
            tries.append((cand, 2.0))
        else:
            tries.append((_neighbour_candidates(active, group, colfreq, _MILP_NEIGHBOURS), 2.0))
        tries.append((np.arange(A.shape[1]), 8.0))
        x = None if rounded is None else rounded
        for cand, factor in ([] if rounded is not None else tries):
            T_cap = factor * T_lp + 4.0 / freqs[cand].min()
            per = 1.0 / freqs[cand] if integer else np.ones(cand.size)  # seconds per unit of x
            ub = np.ceil(T_cap / per) + (1 if integer else 0)
            D = A[:, cand] * per
            remaining = deadline - time.perf_counter()
            x, status, msg = _solve_milp(D, b, cost[cand] * per, tol_row if integer else None, integer,
                                         ub, max_phases, remaining, obj_scale=info["lp_objective"],
                                         centering=_CENTERING if integer else 0.0)
            if x is not None:
                info["solver"] = "milp"
                info["candidates"] = int(cand.size)
                info["status"] = "optimal" if status == 0 else "time limit (best found)"
                if status != 0:
                    notes.append(f"{label}: MILP stopped at its time limit; the plan is the best found, not "
                                 f"proven optimal ({msg})")
                t = np.zeros(A.shape[1])
                t[cand] = x * per
                if integer:
                    info["cycles"] = {int(k): int(v) for k, v in zip(cand, x) if v > 0}
                break
            if deadline - time.perf_counter() <= 0:
                break
        if x is None:
            what = (f"within position_tol_m (per-coordinate band {tol_row * 1e6:.3g} um)" if integer
                    else f"with at most {max_phases} phases")
            fix = ("loosen position_tol_m, allow continuous durations (whole_cycles=False), widen the frequency grid"
                   if integer else "raise max_phases (a basic LP solution needs up to n_robots phases per axis)")
            raise InfeasiblePlanError(f"along {label}: no plan of whole cycles {what} was found "
                                      f"(MILP: {msg}): {fix}", robots=names, axis=label)
    S = np.flatnonzero(t > 0)
    if S.size:
        W = A[:, S]
        info["condition"] = float(np.linalg.cond(W * _row_scale(A, robot_of_row)[:, None]))
    else:
        info["condition"] = 1.0
    info["time_s"] = float(np.sum(t))
    info["n_phases"] = int(S.size)
    info["frequencies_Hz"] = freqs[S].tolist()
    info["durations_s"] = t[S].tolist()
    info["solve_time_s"] = time.perf_counter() - t0
    return t, info


# ---------------------------------------------------------------------------- "any" directions
def _any_columns(U: np.ndarray, dirs: np.ndarray, ks: np.ndarray) -> np.ndarray:
    """(3n, len(dirs)) columns for (direction d_j, frequency index ks_j): rows (robot i, coord c)."""
    return (U[:, ks][:, None, :] * dirs.T[None, :, :]).reshape(3 * U.shape[0], len(ks))


def _plan_any(U: np.ndarray, e: np.ndarray, cost_k: np.ndarray, n_directions: int,
              max_iter: int = 200) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Exact continuous-direction LP by column generation.

    Columns are (d, f_k). With duals ``y_i`` (3-vectors, scaled rows ``r_i``) the reduced cost of
    column (d, f_k) is ``c_k - d . g_k`` with ``g_k = sum_i r_i U_i(f_k) y_i``; its minimum over the
    unit sphere is ``c_k - |g_k|`` at ``d = g_k/|g_k|``. Add those columns while any is negative;
    at the end no direction on the sphere improves the LP, so the optimum is the continuous one.
    Returns (durations, dirs, freq index, iterations) of the final column set.
    """
    n = U.shape[0]
    base = np.vstack([np.eye(3), -np.eye(3), fibonacci_directions(n_directions)])
    K = U.shape[1]
    dirs = np.repeat(base, K, axis=0)
    ks = np.tile(np.arange(K), len(base))
    b = e.reshape(-1)
    rows = np.repeat(np.arange(n), 3)
    it = 0
    while True:
        A = _any_columns(U, dirs, ks)
        lp = _solve_lp(A, b, cost_k[ks], rows, polish=False)
        if lp.x is None:
            raise RuntimeError(f"'any' LP failed: {lp.message}")
        y = lp.y.reshape(n, 3)
        g = np.einsum("i,ik,ic->kc", lp.r[::3], U, y)  # (K, 3)
        gn = np.linalg.norm(g, axis=1)
        red = cost_k - gn
        new = np.flatnonzero(red < -1e-9 * cost_k.max())
        it += 1
        if new.size == 0 or it >= max_iter:
            break
        dirs = np.vstack([dirs, g[new] / gn[new, None]])
        ks = np.concatenate([ks, new])
    x = _polish(A * lp.r[:, None], b * lp.r, cost_k[ks], lp.x)
    return x, dirs, ks, it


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

    Raises
    ------
    InfeasiblePlanError : the targets are outside what the speed maps can produce (message names
        the robot(s), the axis and what to change) or no whole-cycle plan fits the tolerance.
    """
    if directions not in ("axes", "signed-axes", "any"):
        raise ValueError(f"directions = {directions!r}; allowed: 'axes', 'signed-axes', 'any'")
    if not (position_tol_m > 0):
        raise ValueError(f"position_tol_m = {position_tol_m!r} must be > 0 (m)")
    if max_phases is not None and int(max_phases) < 1:
        raise ValueError(f"max_phases = {max_phases!r} must be >= 1 or None")
    if travel_penalty < 0:
        raise ValueError(f"travel_penalty = {travel_penalty!r} must be >= 0 (s/m)")
    t_start = time.perf_counter()
    deadline = t_start + time_limit_s
    names, f, U, notes = speed_matrix(speed_maps)
    n, K = U.shape
    starts = np.asarray(starts_m, dtype=float).reshape(-1, 3) if np.size(starts_m) else np.zeros((0, 3))
    targets = np.asarray(targets_m, dtype=float).reshape(-1, 3) if np.size(targets_m) else np.zeros((0, 3))
    if starts.shape != (n, 3) or targets.shape != (n, 3):
        raise ValueError(f"starts_m and targets_m must be ({n}, 3) arrays (one row per speed map, m); "
                         f"got {np.shape(starts_m)} and {np.shape(targets_m)}")
    e = targets - starts
    big = np.abs(e).max() if e.size else 0.0
    if big > 1.0:
        notes.append(f"largest displacement is {big:g} m; positions are in metres (did you pass mm?)")
    hidx = heterogeneity_index(U)
    cond = _condition(U)
    if n > 1 and hidx < HETEROGENEITY_WARN_BELOW:
        notes.append(
            f"speed maps are nearly proportional (heterogeneity index {hidx:.3g} < {HETEROGENEITY_WARN_BELOW}, "
            f"condition {cond:.3g}): separating the robots needs long plans and amplifies speed-map errors"
        )
    travel_k = np.abs(U).sum(axis=0)  # (K,) gross travel rate of all robots at f_k (m/s)
    cost_k = 1.0 + travel_penalty * travel_k
    tol_row = position_tol_m / math.sqrt(3.0)
    per_axis: dict[str, dict] = {}
    phases: list[Phase] = []
    signed = directions != "axes"

    def mk_phase(d: np.ndarray, fk: float, t: float, cycles: int | None) -> Phase:
        if cycles is not None:
            return Phase(axis=tuple(d), waveform=waveform, frequency_Hz=float(fk), n_cycles=int(cycles),
                         amplitude_T=amplitude_T)
        return Phase(axis=tuple(d), waveform=waveform, frequency_Hz=float(fk), duration_s=float(t),
                     amplitude_T=amplitude_T)

    # ---- feasibility, axis by axis (exact for every mode: see docs/control.md)
    errors = []
    for a, ax in enumerate(AXES):
        b = e[:, a]
        if np.all(np.abs(b) <= _ZERO_DISP_M):
            continue
        A = np.hstack([U, -U]) if signed else U
        lp = _solve_lp(A, b, np.ones(A.shape[1]), np.arange(n), polish=False)
        if lp.x is None:
            errors.append(_diagnose_axis(names, f, A, b, ax, signed))
    if errors:
        if len(errors) == 1:
            raise errors[0]
        raise InfeasiblePlanError("; ".join(str(x) for x in errors),
                                  robots=sorted({r for x in errors for r in x.robots}),
                                  axis=",".join(x.axis for x in errors if x.axis))

    if directions in ("axes", "signed-axes"):
        for a, ax in enumerate(AXES):
            b = e[:, a]
            if np.all(np.abs(b) <= _ZERO_DISP_M):
                per_axis[ax] = {"block": ax, "time_s": 0.0, "n_phases": 0, "frequencies_Hz": [], "durations_s": [],
                                "lp_time_s": 0.0, "solver": "none", "status": "no motion", "condition": 1.0}
                continue
            if signed:
                A = np.hstack([U, -U])
                colfreq = np.tile(np.arange(K), 2)
                group = np.repeat([0, 1], K)
            else:
                A, colfreq, group = U, np.arange(K), np.zeros(K, dtype=int)
            left = sum(1 for aa in range(a, 3) if np.any(np.abs(e[:, aa]) > _ZERO_DISP_M))
            block_deadline = time.perf_counter() + (deadline - time.perf_counter()) / left
            t, info = _solve_block(ax, names, f, A, b, cost_k[colfreq], colfreq, group, np.arange(n),
                                   whole_cycles=whole_cycles, tol_row=tol_row, max_phases=max_phases,
                                   deadline=block_deadline, notes=notes)
            per_axis[ax] = info
            unit = np.eye(3)[a]
            for j in np.flatnonzero(t > 0)[np.argsort(f[colfreq[t > 0]], kind="stable")]:
                d = unit * (1.0 if group[j] == 0 else -1.0)
                cyc = info.get("cycles", {}).get(int(j)) if whole_cycles else None
                phases.append(mk_phase(d, f[colfreq[j]], t[j], cyc))
    else:  # any
        t_any, dirs, ks, iters = _plan_any(U, e, cost_k, n_directions)
        rows = np.repeat(np.arange(n), 3)
        A = _any_columns(U, dirs, ks)
        # direction groups: identical directions share a group id (for MILP neighbours)
        _, group = np.unique(np.round(dirs, 12), axis=0, return_inverse=True)
        group = group.reshape(-1)
        if whole_cycles or (max_phases is not None and np.count_nonzero(t_any) > max_phases):
            # MILP candidates: every active direction at every grid frequency (the block solver then
            # keeps the LP-active frequencies and their neighbours, and falls back to all columns)
            adirs = np.unique(np.round(dirs[t_any > 0], 12), axis=0)
            dirs = np.vstack([np.repeat(adirs, K, axis=0), dirs])
            ks = np.concatenate([np.tile(np.arange(K), len(adirs)), ks])
            A = _any_columns(U, dirs, ks)
            _, group = np.unique(np.round(dirs, 12), axis=0, return_inverse=True)
            group = group.reshape(-1)
        t, info = _solve_block("xyz", names, f, A, e.reshape(-1), cost_k[ks], ks, group, rows,
                               whole_cycles=whole_cycles, tol_row=tol_row, max_phases=max_phases,
                               deadline=deadline, notes=notes)
        info["column_generation_iterations"] = iters
        info["n_columns"] = int(A.shape[1])
        per_axis["xyz"] = info
        act = np.flatnonzero(t > 0)
        order = sorted(act, key=lambda j: (tuple(-np.round(dirs[j], 9)), f[ks[j]]))
        for j in order:
            cyc = info.get("cycles", {}).get(int(j)) if whole_cycles else None
            phases.append(mk_phase(dirs[j], f[ks[j]], t[j], cyc))

    meta = {
        "directions": directions,
        "whole_cycles": bool(whole_cycles),
        "position_tol_m": float(position_tol_m),
        "max_phases": max_phases,
        "travel_penalty_s_per_m": float(travel_penalty),
        "waveform": waveform,
        "amplitude_T": float(amplitude_T),
        "starts_m": starts.tolist(),
        "targets_m": targets.tolist(),
        "frequency_grid_Hz": {"min": float(f.min()), "max": float(f.max()), "count": int(K)},
        "heterogeneity_index": hidx,
        "condition": cond,
        "planner": "paddlebot.control.planner.plan_motion",
    }
    plan = Plan(phases=phases, robots=names, meta=meta)
    maps_for_plan = [make_speed_map(nm, f, U[i]) for i, nm in enumerate(names)]
    disp = plan.predicted_displacements(maps_for_plan)
    final = starts + disp
    Up = plan.speed_matrix(maps_for_plan)
    gross = (np.abs(Up) * plan.durations_s[None, :]).sum(axis=1)
    if not whole_cycles:
        short = [p for p in phases if p.cycles < 1.0]
        if short:
            notes.append(f"{len(short)} phase(s) are shorter than one period of their frequency; use "
                         f"whole_cycles=True for a plan a coil driver can play")
    result = PlanResult(
        plan=plan, robots=names, starts_m=starts, targets_m=targets, predicted_final_m=final,
        errors_m=final - targets, total_time_s=plan.total_duration_s, gross_travel_m=gross,
        per_axis=per_axis, heterogeneity_index=hidx, condition=cond, warnings=list(notes),
    )
    if directions == "any" and compare_with_axes:
        for base in ("axes", "signed-axes"):
            try:
                with _warnings.catch_warnings():
                    _warnings.simplefilter("ignore", PlannerWarning)
                    ref = plan_motion(speed_maps, starts, targets, directions=base, whole_cycles=whole_cycles,
                                      position_tol_m=position_tol_m, max_phases=max_phases,
                                      travel_penalty=travel_penalty, waveform=waveform, amplitude_T=amplitude_T,
                                      time_limit_s=max(deadline - time.perf_counter(), 0.5),
                                      compare_with_axes=False)
            except InfeasiblePlanError:
                continue
            result.baseline_time_s = ref.total_time_s
            result.baseline_mode = base
            result.time_saved_s = ref.total_time_s - result.total_time_s
            break
    for w in notes:
        _warnings.warn(w, PlannerWarning, stacklevel=2)
    return result
