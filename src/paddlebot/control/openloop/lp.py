"""LP and MILP kernels of the planner (scipy.optimize / HiGHS) on row-scaled problems.

Speeds are ~1e-6 m/s and targets ~1e-3 m, so every constraint row is scaled by its robot's largest
|A| and the right-hand side by its largest entry: the solvers see O(1) numbers. Continuous
solutions are polished by solving the active square system exactly.
"""

from __future__ import annotations

import copy
import hashlib
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
from scipy.optimize import Bounds, LinearConstraint, linprog, milp

__all__ = ["LPSolution", "row_scale", "solve_lp", "polish", "lp_band", "solve_milp", "MIP_GAP"]

MIP_GAP = 1e-4  # relative optimality gap of the whole-cycle MILP (and of the rounding shortcut)
_LP_FEAS_TOL = 1e-10  # HiGHS primal and dual feasibility tolerance on the scaled LP
_ACTIVE_REL = 1e-12  # a duration below this fraction of the largest counts as inactive
_POLISH_RESID = 1e-11  # polished solution kept if its residual is below this fraction of |b|
_POLISH_COST = 1e-9  # ... and it costs at most this fraction more
_LP_MEMO_MAX = 2048  # LP results kept by _linprog
_LP_MEMO: OrderedDict = OrderedDict()


def _linprog(c: np.ndarray, **kwargs):
    """scipy's ``linprog`` (HiGHS), memoised on its exact inputs (a copy of the result each time).

    The receding-horizon controller solves many LPs again that it has solved before (300 of 837 in
    one closed-loop trial); HiGHS is deterministic, so a repeat needs no solve."""
    h = hashlib.blake2b(digest_size=20)
    for name, v in (("c", c), *kwargs.items()):
        h.update(name.encode())
        if isinstance(v, np.ndarray):
            h.update(repr((v.dtype.str, v.shape)).encode())
            h.update(np.ascontiguousarray(v).tobytes())
        else:
            h.update(repr(v).encode())
    key = h.digest()
    res = _LP_MEMO.get(key)
    if res is None:
        res = linprog(c, **kwargs)
        _LP_MEMO[key] = res
        if len(_LP_MEMO) > _LP_MEMO_MAX:
            _LP_MEMO.popitem(last=False)
    else:
        _LP_MEMO.move_to_end(key)
    return copy.deepcopy(res)


@dataclass
class LPSolution:
    x: np.ndarray | None  # (m,) physical variable values (s)
    y: np.ndarray | None  # duals of the *scaled* equality rows
    status: int
    message: str
    r: np.ndarray  # row scale
    bscale: float


def row_scale(A: np.ndarray, robot_of_row: np.ndarray) -> np.ndarray:
    """1 / max |A| over each robot's rows (robots with no motion at all get 1)."""
    n = int(robot_of_row.max()) + 1
    m = np.zeros(n)
    np.maximum.at(m, robot_of_row, np.abs(A).max(axis=1))
    m[m == 0] = 1.0
    return 1.0 / m[robot_of_row]


def solve_lp(A: np.ndarray, b: np.ndarray, c: np.ndarray, robot_of_row: np.ndarray,
              polish_basis: bool = True) -> LPSolution:
    """min c.x s.t. A x = b, x >= 0, on a scaled copy; polish the active basis exactly."""
    r = row_scale(A, robot_of_row)
    As, bs = A * r[:, None], b * r
    bscale = float(np.abs(bs).max()) or 1.0
    res = _linprog(c, A_eq=As, b_eq=bs / bscale, bounds=(0, None), method="highs",
                  options={"primal_feasibility_tolerance": _LP_FEAS_TOL, "dual_feasibility_tolerance": _LP_FEAS_TOL})
    if res.status != 0:
        return LPSolution(None, None, res.status, res.message, r, bscale)
    x = np.clip(res.x, 0, None) * bscale
    if polish_basis:
        x = polish(As, bs, c, x)
    return LPSolution(x, np.asarray(res.eqlin.marginals), 0, res.message, r, bscale)


def polish(As: np.ndarray, bs: np.ndarray, c: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Re-solve the active columns' system exactly (lstsq); keep it if feasible and no worse."""
    if not np.any(x > 0):
        return x
    S = np.flatnonzero(x > _ACTIVE_REL * x.max())
    xs, *_ = np.linalg.lstsq(As[:, S], bs, rcond=None)
    resid = np.linalg.norm(As[:, S] @ xs - bs)
    if (np.all(xs >= -1e-12 * np.abs(xs).max()) and resid <= _POLISH_RESID * max(np.linalg.norm(bs), 1e-300)
            and c[S] @ xs <= c @ x * (1 + _POLISH_COST) + 1e-300):
        out = np.zeros_like(x)
        out[S] = np.clip(xs, 0, None)
        return out
    return x


def lp_band(A: np.ndarray, b: np.ndarray, c: np.ndarray, tol: float, robot_of_row: np.ndarray) -> float | None:
    """Optimal value of min c.x s.t. |A x - b| <= tol (per row), x >= 0; None if infeasible."""
    r = row_scale(A, robot_of_row)
    As = A * r[:, None]
    scale = float(np.abs(b * r).max()) or 1.0
    A_ub = np.vstack([As, -As])  # variables x' = x / scale
    b_ub = np.concatenate([(b + tol) * r, -(b - tol) * r]) / scale
    res = _linprog(c, A_ub=A_ub, b_ub=b_ub, bounds=(0, None), method="highs")
    return float(res.fun) * scale if res.status == 0 else None


def solve_milp(D: np.ndarray, b: np.ndarray, cost: np.ndarray, tol: float | None, integer: bool,
                ub: np.ndarray, max_phases: int | None, time_limit: float,
                obj_scale: float = 1.0, mip_rel_gap: float = MIP_GAP,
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
    x[np.abs(x) < _ACTIVE_REL * max(np.abs(x).max(), 1e-300)] = 0.0
    return np.clip(x, 0, None), res.status, res.message
