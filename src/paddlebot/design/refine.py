"""Local refinement of a robot set: each member in turn, in a box around it, the others fixed."""

from __future__ import annotations

import itertools
from collections.abc import Callable
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from scipy.optimize import differential_evolution

from .coset import INFEASIBLE_WEIGHT, TargetSet, set_objective, space_box
from .evaluate import evaluate_designs
from .scatter import SCATTER_WEIGHT, SEARCH_MIXES, combo_risk, corner_rows, risk_objective, scatter_combos
from .single import BatchMap
from .space import DesignSpace

__all__ = ["refine_set"]

#: With the worst combination's time in the objective nearly every candidate's nominal objective beats
#: the best's total, so only this many of each generation (the best nominal ones) get their corners:
#: on the error-controlled maps each candidate's 2^3 corners cost 8x its own simulation.
_RISK_PER_GENERATION = 2


def refine_set(space: DesignSpace, values: list[dict[str, float]], U: np.ndarray, sets: Sequence[TargetSet], *,
               client: Any = None, cache_dir: str | Path | None = None, point_fn: Callable[..., Any] | None = None,
               progress: bool = False, history: list | None = None,
               log: Callable[[str], None] = lambda m: None,
               states: list | None = None, mixes: int = SEARCH_MIXES) -> tuple[list[dict[str, float]], np.ndarray, float]:
    """Refine each member in turn: differential evolution in a box of half-width ``search.refine_box``
    (unit cube) around it, the others fixed, on the set objective (with the exact box constraint
    when ``targets.exact``; with ``search.refine_scatter``, plus 1e7 s per scatter combination, of
    the 2^n corners for all robots and ``mixes`` seeded mixes, that loses a set or the box, and with
    ``scatter.objective = "worst"`` the weighted plan time at the worst of them: :func:`risk_objective`). Returns
    (values, U, objective); ``states`` (a list) receives each improved set as (values, U, objective),
    in order."""
    S = space.search
    box = space_box(space)
    hist = history if history is not None else []
    values, U = list(values), U.copy()
    ev_kw = dict(client=client, cache_dir=cache_dir, point_fn=point_fn, progress=progress)
    robust = S.refine_scatter and space.scatter.relative > 0
    nc = 2 ** len(space.scatter.parameters)
    combos = scatter_combos(nc, len(values), S.seed, mixes)
    corners = corner_rows(space, values, **ev_kw) if robust else None
    bestJ = set_objective(U, sets, space.objective, box)[2]
    base = space.drive.base_columns()

    def risk(rows: np.ndarray) -> float:
        return risk_objective(space, *combo_risk(rows, combos, sets, box, base, space.objective))

    if robust:
        bestJ += risk(corners)
    if S.refine_maxiter == 0:
        return values, U, bestJ
    for rnd, i in itertools.product(range(S.refine_rounds), range(len(values))):  # rounds over the members
        u0 = space.encode(values[i])
        lo, hi = np.clip(u0 - S.refine_box, 0, 1), np.clip(u0 + S.refine_box, 0, 1)
        found: dict[str, Any] = {"J": bestJ}
        gen = [0]

        def batch(us: list[np.ndarray], i: int = i, found: dict = found, gen: list = gen) -> list[float]:
            designs = [space.decode(u) for u in us]
            label = f"refine robot {i + 1}: generation {gen[0]}"
            ev = evaluate_designs(space, designs, label=label, **ev_kw)
            J = np.full(len(us), 10 * INFEASIBLE_WEIGHT * len(sets))
            for j in np.flatnonzero(ev.valid):
                Ui = U.copy()
                Ui[i] = ev.U[j]
                J[j] = set_objective(Ui, sets, space.objective, box)[2]
            rows: dict[int, np.ndarray] = {}
            if robust:  # the corners of the candidates that beat the best so far (the risk only adds)
                better = [int(j) for j in np.flatnonzero(ev.valid & (J < found["J"]))]
                if space.scatter.objective == "worst":  # the risk can reorder them: the best few by the nominal
                    better = sorted(better, key=lambda j: J[j])[:_RISK_PER_GENERATION]
                cor = corner_rows(space, [designs[j] for j in better], label=label + " (scatter)", **ev_kw)
                for n, j in enumerate(better):
                    rows[j] = corners.copy()
                    rows[j][i] = cor[n]
                    J[j] += risk(rows[j])
                J[ev.valid & ~np.isin(np.arange(len(us)), better)] += SCATTER_WEIGHT  # not checked: no better
            for j, u in enumerate(us):
                if ev.valid[j]:
                    hist.append({"stage": f"refine {i + 1}", "evaluation": len(hist), "objective_s": float(J[j])})
                if J[j] < found["J"]:
                    found.update(J=float(J[j]), u=u.copy(), row=ev.U[j].copy(), corners=rows.get(j))
            gen[0] += 1
            return [float(x) for x in J]

        differential_evolution(lambda u: 0.0, list(zip(lo, hi)), workers=BatchMap(batch), updating="deferred",
                               popsize=S.refine_popsize, maxiter=S.refine_maxiter, seed=S.seed + i + 1000 * rnd, x0=u0,
                               polish=False, tol=0.0)
        if "u" in found and found["J"] < bestJ:
            values[i], U[i], bestJ = space.decode(found["u"]), found["row"], found["J"]
            if robust:
                corners = found["corners"]
            if states is not None:
                states.append((list(values), U.copy(), bestJ))
        log(f"co-design: refined robot {i + 1}" + (f" (round {rnd + 1})" if S.refine_rounds > 1 else "")
            + f": objective {bestJ:.4g}")
    return values, U, bestJ
