"""Fabrication scatter of a robot set: every robot at the corners of +-rel in its scatter parameters.

The corners (the same corner for every robot, and seeded random mixes) are simulated as one batch
and every target set (and the box) is re-planned on them: how many (combination, set) pairs a set
loses, and how long its plans get (:func:`scatter_check`); the same count, and with
``scatter.objective = "worst"`` the plan time at the worst combination, is the search's scatter
objective (:func:`combo_risk`, :func:`risk_objective`: the refinement's with ``search.refine_scatter``
and on the final maps, the subset selection's).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..params import get_dotted
from .coset import Box, BoxCheck, TargetSet, box_check, score, set_times_shortfall, space_box
from .evaluate import evaluate_designs
from .space import DesignSpace

__all__ = ["ScatterReport", "scatter_check", "scatter_corners", "scatter_combos", "corner_rows", "combos_lost",
           "combo_risk", "risk_objective", "SEARCH_MIXES", "REPORT_MIXES", "SCATTER_WEIGHT"]

SEARCH_MIXES = 4  # seeded mixed corners of the search's scatter checks (beside the same-corner combinations)
REPORT_MIXES = 16  # ... and of the final set's scatter report
SCATTER_WEIGHT = 1e7  # s per scatter combination that loses a set or the box (refine_scatter): above any plan time


@dataclass
class ScatterReport:
    """The set re-planned with every robot perturbed (+-rel in the scatter parameters)."""

    relative: float
    parameters: list[str]
    combinations: int
    infeasible: int           # (combination, target set) pairs that became infeasible
    sets: int                 # target sets feasible at nominal (the ones checked)
    nominal_objective_s: float
    worst_objective_s: float  # worst over the combinations of the worst/mean time
    invalid_designs: list[str] = field(default_factory=list)  # perturbed designs breaking a constraint
    first_nominal_s: float = math.nan  # the first set's (the paper's) time, nominal and worst under scatter
    first_worst_s: float = math.nan
    box: Box | None = None             # the whole distribution (targets.exact): checked at every combination
    box_nominal: BoxCheck | None = None
    box_lost: int = 0                  # combinations at which a displacement of the box becomes infeasible
    box_worst_s: float = math.nan      # worst-case time over the box, worst over the combinations that keep it
    combos: list[list[int]] = field(default_factory=list)  # each combination: robot i at corner combos[c][i]
    first_times_s: list[float] = field(default_factory=list)  # the first set's time at each combination (inf: lost)

    @property
    def holds(self) -> bool:
        """Every set feasible at nominal stays feasible at every combination, and so does the whole
        box of displacements when it was at nominal (perturbed designs that break a constraint are
        reported in ``invalid_designs``, not counted here)."""
        return self.infeasible == 0 and self.box_lost == 0


def scatter_corners(space: DesignSpace, values: dict[str, float]) -> list[dict[str, float]]:
    rel = space.scatter.relative
    params = list(space.scatter.parameters)
    base = {p: values.get(p, float(get_dotted(space.robot, p))) for p in params}
    out = []
    for signs in itertools.product((-1.0, 1.0), repeat=len(params)):
        out.append({**values, **{p: base[p] * (1 + s * rel) for p, s in zip(params, signs)}})
    return out


def scatter_combos(nc: int, k: int, seed: int, n_random: int) -> list[list[int]]:
    """Scatter combinations of k robots over nc corners: each corner for all robots, then
    ``n_random`` seeded mixes (one corner per robot)."""
    rng = np.random.default_rng(seed + 1)
    return [[c] * k for c in range(nc)] + [list(rng.integers(0, nc, k)) for _ in range(n_random)]


def corner_rows(space: DesignSpace, values: list[dict[str, float]], label: str = "fabrication scatter",
                 **ev_kw: Any) -> np.ndarray:
    """Speed maps (K, corners, F) of each design at the corners of its scatter box."""
    nc = 2 ** len(space.scatter.parameters)
    if not values:
        return np.empty((0, nc, space.drive.columns()[0].size))
    flat = [c for v in values for c in scatter_corners(space, v)]
    ev = evaluate_designs(space, flat, label=label, **ev_kw)
    return ev.U.reshape(len(values), nc, -1)


def combos_lost(rows: np.ndarray, combos: list[list[int]], sets: Sequence[TargetSet], box: Box | None,
                 base: np.ndarray | None = None) -> int:
    """Scatter combinations (rows: (K, corners, F) speed maps) at which a target set or the box is
    infeasible: the margin as a count (:func:`combo_risk`'s first half)."""
    return combo_risk(rows, combos, sets, box, base)[0]


def combo_risk(rows: np.ndarray, combos: list[list[int]], sets: Sequence[TargetSet], box: Box | None,
               base: np.ndarray | None = None, objective: str = "first") -> tuple[int, float]:
    """(combinations lost, worst time): the scatter combinations (rows: (K, corners, F) speed maps)
    at which a target set or the box is infeasible, and over the others the worst of the set
    objective's time (:func:`~paddlebot.design.coset.score`: ``"first"``, the paper's targets; 0
    when every combination is lost). ``base``: the columns every corner must solve
    (Drive.base_columns; default all)."""
    base = np.ones(rows.shape[-1], dtype=bool) if base is None else base
    lost, worst = 0, 0.0
    for combo in combos:
        Uc = np.vstack([rows[i, c] for i, c in enumerate(combo)])
        if not np.isfinite(Uc[:, base]).all():  # a corner that fails on the base band (off it: unusable points)
            lost += 1
            continue
        bc = box_check(Uc, box, complete=False) if box is not None else None
        if bc is not None and not bc.feasible:
            lost += 1
            continue
        t, sh = set_times_shortfall(Uc, sets)
        if not np.all(np.isfinite(t)):
            lost += 1
            continue
        worst = max(worst, score(t, objective, sh, bc)[1])
    return lost, worst


def risk_objective(space: DesignSpace, lost: int, worst_s: float) -> float:
    """What the scatter combinations add to the search's objective (s): ``SCATTER_WEIGHT`` per lost
    combination (above any plan time: the margin first) and, with ``scatter.objective = "worst"``,
    ``scatter.weight`` x the plan time at the worst combination that keeps every set (the risk
    measure: docs/design.md, *Sets whose hour survives scatter*)."""
    add = SCATTER_WEIGHT * lost
    if space.scatter.objective == "worst" and math.isfinite(worst_s):
        add += space.scatter.weight * worst_s
    return add


def scatter_check(space: DesignSpace, values: list[dict[str, float]], sets: Sequence[TargetSet], *, client: Any = None,
                  cache_dir: str | Path | None = None, point_fn: Callable[..., Any] | None = None,
                  n_random: int = REPORT_MIXES, progress: bool = False) -> ScatterReport:
    """Re-plan every target set with each robot at a corner of the scatter box (the same corner for
    all robots, and ``n_random`` seeded mixes), on the maps of ``space``'s solver (the search's; the final
    report passes the final space, whose solver is the error-controlled default)."""
    corners = [scatter_corners(space, v) for v in values]
    flat = [c for cs in corners for c in cs]
    ev = evaluate_designs(space, flat, client=client, cache_dir=cache_dir, point_fn=point_fn, progress=progress,
                          label="fabrication scatter")
    nc = len(corners[0])
    Urows = ev.U.reshape(len(values), nc, -1)
    invalid = [f"robot {i + 1} corner {c}: {ev.reasons[i * nc + c]}" for i in range(len(values)) for c in range(nc)
               if ev.reasons[i * nc + c] is not None]
    nominal = evaluate_designs(space, values, client=client, cache_dir=cache_dir, point_fn=point_fn)
    box = space_box(space)
    box_nom = box_check(nominal.U, box) if box is not None and np.isfinite(nominal.U[:, space.drive.base_columns()]).all() else None
    t_nom, sh_nom = set_times_shortfall(nominal.U, sets)
    feasible = np.isfinite(t_nom)  # only sets feasible at nominal count as lost to scatter
    nomJ = score(t_nom, space.objective, sh_nom)[1]
    combos = scatter_combos(nc, len(values), space.search.seed, n_random)
    n_inf, worst, first, box_lost, box_worst = 0, 0.0, 0.0, 0, 0.0
    firsts: list[float] = []
    sub = [ts for ts, ok in zip(sets, feasible) if ok]
    check_box = box_nom is not None and box_nom.feasible
    for combo in combos:
        Uc = np.vstack([Urows[i, c] for i, c in enumerate(combo)])
        if not np.isfinite(Uc[:, space.drive.base_columns()]).all():
            n_inf += len(sub)
            box_lost += int(check_box)
            firsts.append(math.inf)
            continue
        if check_box:
            bc = box_check(Uc, box, complete=False)
            box_lost += int(not bc.feasible)
            if bc.feasible:
                box_worst = max(box_worst, bc.worst_s)
        t, sh = set_times_shortfall(Uc, sub)
        ni, agg, _ = score(t, space.objective, sh)
        n_inf += ni
        worst = max(worst, agg)
        first = max(first, float(t[0]) if t.size else math.nan)
        firsts.append(float(t[0]) if t.size else math.nan)
    return ScatterReport(space.scatter.relative, list(space.scatter.parameters), len(combos), n_inf, len(sub),
                         nomJ, worst, invalid, first_nominal_s=float(t_nom[0]) if feasible[0] else math.inf,
                         first_worst_s=first if feasible[0] else math.inf, box=box, box_nominal=box_nom,
                         box_lost=box_lost, box_worst_s=box_worst if check_box else math.nan,
                         combos=[[int(c) for c in cb] for cb in combos], first_times_s=firsts)
