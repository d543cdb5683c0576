"""Why a plan request is infeasible: per-robot sign checks and Farkas certificates, in words."""

from __future__ import annotations

from typing import Sequence

import numpy as np
from scipy.optimize import linprog

from ... import units
from .lp import row_scale

__all__ = ["InfeasiblePlanError", "diagnose_axis", "ZERO_DISP_M"]

ZERO_DISP_M = 1e-15  # |e| below this (m) counts as "no motion needed"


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


def _fmt_mm(v_m: float) -> str:
    return f"{units.mm(v_m):+.4g} mm"


def diagnose_axis(names: list[str], f: np.ndarray, A: np.ndarray, b: np.ndarray, axis: str,
                   signed: bool) -> InfeasiblePlanError:
    """Explain why ``A t = b, t >= 0`` (one axis, rows = robots) has no solution.

    First a per-robot check (a robot that must move one way while its speed never has that sign);
    otherwise a Farkas certificate ``w`` with ``A^T w >= 0`` and ``b.w < 0``: the weighted
    coordinate ``sum_i w_i x_i`` can never decrease but the targets need it to.
    """
    grid = f"{f.min():g}-{f.max():g} Hz ({f.size} frequencies)"
    fix_axes = "allow signed axes (directions='signed-axes' or 'any'), " if not signed else ""
    for i, n in enumerate(names):
        if abs(b[i]) <= ZERO_DISP_M:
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
    # Farkas: the sparsest certificate, min |y|_1 s.t. A^T y >= 0, b.y = -1 (scaled rows; y = p - q,
    # p, q >= 0): a vertex, so it names only the robots that cannot be separated (2 of 10 when two
    # robots' maps are proportional), not every robot of the set
    r = row_scale(A, np.arange(len(names)))
    As, bs = A * r[:, None], b * r
    bs = bs / (np.abs(bs).max() or 1.0)
    n = len(names)
    res = linprog(np.ones(2 * n), A_ub=-np.hstack([As.T, -As.T]), b_ub=np.zeros(As.shape[1]),
                  A_eq=np.concatenate([bs, -bs])[None, :], b_eq=[-1.0], bounds=(0, None), method="highs")
    if res.status != 0:
        return InfeasiblePlanError(
            f"along {axis}: the LP found no plan (solver: {res.message}); check the targets and speed maps",
            robots=list(names), axis=axis)
    w = (res.x[:n] - res.x[n:]) * r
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
        f"to change by {units.mm(need):+.4g} mm: {advice}",
        robots=[names[i] for i in inv], axis=axis, certificate={names[i]: float(w[i]) for i in inv})
