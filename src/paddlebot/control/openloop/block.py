"""One block of the plan (an axis, or all coordinates in "any" mode): the LP, then whole cycles.

Given the block's columns (displacement per second of each candidate phase), :func:`solve_block`
solves the continuous LP and, for whole cycles or a phase cap, either rounds the LP's phases (when
that meets the tolerance within the MILP gap) or runs the MILP over the LP-active frequencies and
their grid neighbours, then over all columns (docs/control.md).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ... import units
from .feasibility import InfeasiblePlanError
from .lp import MIP_GAP, lp_band, row_scale, solve_lp, solve_milp

__all__ = ["solve_block", "neighbour_candidates", "RETRY_GAP", "lower_bound", "bound_text"]

_MILP_NEIGHBOURS = 3  # grid neighbours added on each side of an LP-active frequency
_CENTERING = 1e-2  # whole cycles: using the full tolerance band on every robot costs 1 % of plan time
#: A whole-cycle plan found on the LP's neighbourhood columns whose time exceeds the LP bound by more
#: than this fraction is re-solved on every column with the time left (the better plan kept). Whole
#: cycles alone put a plan 0.3-0.8 % above the bound (a period per phase, and the band); at 0.2 % the
#: retry ran on every MILP block of the planner's tests for 3x the CPU and 0.01 % shorter plans.
RETRY_GAP = 0.05


def neighbour_candidates(active: np.ndarray, group: np.ndarray, fidx: np.ndarray, nb: int) -> np.ndarray:
    """Columns in the same group (direction/sign) as an active column, within nb grid steps of it."""
    keep = np.zeros(group.size, dtype=bool)
    for j in active:
        keep |= (group == group[j]) & (np.abs(fidx - fidx[j]) <= nb)
    return np.flatnonzero(keep)


def solve_block(label: str, names: list[str], f: np.ndarray, A: np.ndarray, b: np.ndarray, cost: np.ndarray,
                 colfreq: np.ndarray, group: np.ndarray, robot_of_row: np.ndarray, *, whole_cycles: bool,
                 tol_row: float, max_phases: int | None, deadline: float, notes: list[str]) -> tuple[np.ndarray, dict]:
    """Solve one block (an axis, or all coordinates in "any" mode) given its columns.

    A : (rows, m) displacement per second of each column (m/s); b : (rows,) targets (m);
    cost : (m,) objective per second; colfreq : (m,) frequency index of each column;
    group : (m,) direction/sign id of each column. Returns (durations (m,), info).
    """
    t0 = time.perf_counter()
    info: dict[str, Any] = {"block": label}
    lp = solve_lp(A, b, cost, robot_of_row)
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
            info["lower_bound_s"] = lp_band(A, b, cost, tol_row, robot_of_row)
        info["mip_rel_gap"] = MIP_GAP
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
                    and float(cost[active] @ t_r) - info["lp_objective"] <= MIP_GAP * info["lp_objective"]):
                rounded = t_r
        if rounded is not None:
            t = np.zeros(A.shape[1])
            t[active] = rounded
            info["solver"] = "rounded lp"
            info["status"] = "rounded lp (within the MILP gap of the exact-target LP)"
            info["cycles"] = {int(k): int(round(v * freqs[k])) for k, v in zip(active, rounded) if v > 0}
        elif max_phases is None or not integer:
            cand = np.arange(A.shape[1]) if not integer else neighbour_candidates(active, group, colfreq, _MILP_NEIGHBOURS)
            tries.append((cand, 2.0))
        else:
            tries.append((neighbour_candidates(active, group, colfreq, _MILP_NEIGHBOURS), 2.0))
        tries.append((np.arange(A.shape[1]), 8.0))
        x = None if rounded is None else rounded
        best = None  # (plan time, durations, cycles, candidates, status)
        for cand, factor in ([] if rounded is not None else tries):
            if best is not None and not (cand.size > best[3] and _gap(best[0], info) > RETRY_GAP):
                break
            T_cap = factor * T_lp + 4.0 / freqs[cand].min()
            per = 1.0 / freqs[cand] if integer else np.ones(cand.size)  # seconds per unit of x
            ub = np.ceil(T_cap / per) + (1 if integer else 0)
            D = A[:, cand] * per
            remaining = deadline - time.perf_counter()
            x, status, msg = solve_milp(D, b, cost[cand] * per, tol_row if integer else None, integer,
                                         ub, max_phases, remaining, obj_scale=info["lp_objective"],
                                         centering=_CENTERING if integer else 0.0)
            if x is not None:
                tt = np.zeros(A.shape[1])
                tt[cand] = x * per
                if best is None or float(np.sum(tt)) < best[0]:
                    cyc = {int(k): int(v) for k, v in zip(cand, x) if v > 0} if integer else None
                    best = (float(np.sum(tt)), tt, cyc, int(cand.size), status, msg)
            if deadline - time.perf_counter() <= 0:
                break
        if best is not None:
            _, t, cyc, ncand, status, msg = best
            x = t
            info["solver"] = "milp"
            info["candidates"] = ncand
            info["status"] = "optimal" if status == 0 else "time limit (best found)"
            if status != 0:
                notes.append(f"{label}: MILP stopped at its time limit; the plan is the best found, not "
                             f"proven optimal ({msg})")
            if integer:
                info["cycles"] = cyc
        if x is None:
            what = (f"within position_tol_m (per-coordinate band {units.um(tol_row):.3g} um)" if integer
                    else f"with at most {max_phases} phases")
            fix = ("loosen position_tol_m, allow continuous durations (whole_cycles=False), widen the frequency grid"
                   if integer else "raise max_phases (a basic LP solution needs up to n_robots phases per axis)")
            raise InfeasiblePlanError(f"along {label}: no plan of whole cycles {what} was found "
                                      f"(MILP: {msg}): {fix}", robots=names, axis=label)
    S = np.flatnonzero(t > 0)
    if S.size:
        W = A[:, S]
        info["condition"] = float(np.linalg.cond(W * row_scale(A, robot_of_row)[:, None]))
    else:
        info["condition"] = 1.0
    info["time_s"] = float(np.sum(t))
    if info.get("lower_bound_s") is not None:
        info["gap_to_lower_bound"] = _gap(info["time_s"], info)
    info["n_phases"] = int(S.size)
    info["frequencies_Hz"] = freqs[S].tolist()
    info["durations_s"] = t[S].tolist()
    info["solve_time_s"] = time.perf_counter() - t0
    return t, info


def _gap(time_s: float, info: dict) -> float:
    """The plan's time above the block's LP bound, as a fraction of the time (0 without a bound)."""
    lb = info.get("lower_bound_s")
    return (time_s - lb) / time_s if lb is not None and time_s > 0 else 0.0


def lower_bound(per_axis: dict[str, dict]) -> float | None:
    """A time no plan of the blocks' columns beats (s): the sum of their LP bounds with the
    whole-cycle tolerance band (a continuous block: its own LP time); None if a block has none."""
    lb = [v.get("lower_bound_s", v.get("lp_time_s") if v.get("solver") in ("lp", "none") else None)
          for v in per_axis.values()]
    return float(sum(lb)) if lb and all(x is not None for x in lb) else None


def bound_text(total_time_s: float, per_axis: dict[str, dict]) -> str:
    """"; LP bound ... s (the plan x % above it; MILP gap ...)" for a plan's summary ("" without a bound)."""
    lb, mip = lower_bound(per_axis), [v["mip_rel_gap"] for v in per_axis.values() if "mip_rel_gap" in v]
    if lb is None:
        return ""
    above = 100 * (total_time_s - lb) / total_time_s if total_time_s > 0 else 0.0
    return (f"; LP bound {lb:.6g} s (the plan {above:.3g} % above it"
            + (f"; MILP relative gap {mip[0]:g} over its candidate columns" if mip else "") + ")")
