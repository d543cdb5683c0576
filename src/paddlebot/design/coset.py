"""Robot-set co-design: K designs one field can steer independently along +x/+y/+z.

The objective is the planner's own: for a set of speed maps U (K robots x band frequencies) and a
target set (starts, targets), the plan time is the sum over the axes of the LP
``min sum_k t_k  s.t.  sum_k U_i(f_k) t_k = e_{i,a}, t_k >= 0`` (docs/control.md, "Axes (LP)", with the whole-cycle tolerance band),
infinite when a target is outside the cone of the speed columns. Over the target sets (the paper's
Sec 2.5 targets when K = 3, plus seeded random sets: starts and targets uniform in a box) the score
is (number of infeasible sets, worst or mean time of the rest), compared lexicographically.

Route: a library of single designs (one evaluated batch) -> (all K-subsets when there are at most
200) screen K-subsets of its valid designs by
a cheap separability proxy (smallest singular value of the row-normalised speed matrix times the
slowest robot's top speed) -> the best ``candidates`` by the LP objective on the search sets ->
swap search from the best three (replace one member by any library design while that improves) -> local refinement of
each member in a box around it (differential evolution, batches on the sweep engine) -> fabrication
scatter: every robot at the corners of +-rel in E, M and tau_d (same corner for all robots, and
seeded random mixes), all target sets re-planned.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from scipy.optimize import differential_evolution, linprog

from .evaluate import Evaluated, evaluate_designs
from .single import BatchMap
from .space import DesignSpace

__all__ = ["TargetSet", "target_sets", "axis_time", "set_times", "score", "choose_subset", "refine_set",
           "scatter_check", "ScatterReport", "set_objective", "PAPER_STARTS_MM", "PAPER_TARGETS_MM", "separability", "BAND_M"]

PAPER_STARTS_MM = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 3.0], [1.0, 3.0, 0.0]])
PAPER_TARGETS_MM = np.array([[7.0, 11.0, 15.0], [3.0, 10.0, 13.0], [1.0, 5.0, 10.0]])
BAND_M = 10e-6 / math.sqrt(3)  # the planner's whole-cycle band for the default 10 um tolerance (m)
_INFEASIBLE_WEIGHT = 1e9  # s per infeasible target set in the scalar objective
_SCREEN_MAX = 20000  # subsets screened by the proxy (all of them when there are fewer)
_SWAP_STARTS = 3  # swap searches, from the best screened subsets
_EXHAUSTIVE = 200  # at most this many K-subsets: plan every one


@dataclass(frozen=True)
class TargetSet:
    name: str
    starts_m: np.ndarray
    targets_m: np.ndarray

    @property
    def displacements_m(self) -> np.ndarray:
        return self.targets_m - self.starts_m


def target_sets(space: DesignSpace, n_random: int | None = None) -> list[TargetSet]:
    """The paper's Sec 2.5 targets (when K = 3 and ``targets.paper``) and the first ``n_random``
    (default all ``targets.random_sets``) seeded random sets: starts uniform in the box, targets
    uniform in the box ahead of the start (``mode = "forward"``: every displacement in [0, box], as
    in the paper's example) or anywhere in the box (``"box"``: robots must also move backward)."""
    T, K = space.targets, space.n_robots
    out = []
    if T.paper and K == 3:
        out.append(TargetSet("paper Sec 2.5", PAPER_STARTS_MM * 1e-3, PAPER_TARGETS_MM * 1e-3))
    rng = np.random.default_rng(T.seed)
    n = T.random_sets if n_random is None else n_random
    for j in range(T.random_sets):
        s = rng.uniform(0, T.box_mm, (K, 3)) * 1e-3
        if T.mode == "forward":  # the target in the box ahead of the start (every displacement >= 0)
            t = s + rng.uniform(0, T.box_mm, (K, 3)) * 1e-3
        else:  # start and target anywhere in the box
            t = rng.uniform(0, T.box_mm, (K, 3)) * 1e-3
        if j < n:
            out.append(TargetSet(f"random {j}", s, t))
    return out


def axis_time(U: np.ndarray, e: np.ndarray, band_m: float | None = None) -> tuple[float, float]:
    """Shortest continuous plan time (s) moving robot i by e_i along one axis to within the planner's
    whole-cycle band (min sum t s.t. |U t - e|_i <= band_m, t >= 0, row-scaled; default band: the
    default 10 um tolerance / sqrt(3), as the planner's lower bound ``lp_band``) and 0; or, when
    that is infeasible, (inf, shortfall): the least sum |U t - e|_i / max_i |e_i| over t >= 0
    (scaled rows), how far the target is outside the cone. The band keeps a target that needs
    exactly zero net motion of one robot (the paper's robot 3 along x) from flipping between
    feasible and infeasible on round-off."""
    e = np.asarray(e, float)
    if not np.any(np.abs(e) > 0):
        return 0.0, 0.0
    band = BAND_M if band_m is None else band_m
    r = 1.0 / np.maximum(np.abs(U).max(axis=1), 1e-300)
    A, b = U * r[:, None], e * r
    bs = float(np.abs(b).max())
    tol = band * r / bs
    res = linprog(np.ones(U.shape[1]), A_ub=np.vstack([A, -A]), b_ub=np.concatenate([b / bs + tol, tol - b / bs]),
                  bounds=(0, None), method="highs")
    if res.status == 0:
        return float(res.x.sum() * bs), 0.0
    n, m = A.shape
    c = np.concatenate([np.zeros(m), np.ones(2 * n)])
    Aeq = np.hstack([A, np.eye(n), -np.eye(n)])
    res = linprog(c, A_eq=Aeq, b_eq=b / bs, bounds=(0, None), method="highs")
    return math.inf, float(res.fun) if res.status == 0 else float(n)


def set_times(U: np.ndarray, sets: Sequence[TargetSet]) -> np.ndarray:
    """Plan time (s, sum over x, y, z; inf if infeasible) of each target set for speed maps U (K, F)."""
    return _set_times(U, sets)[0]


def _set_times(U: np.ndarray, sets: Sequence[TargetSet]) -> tuple[np.ndarray, np.ndarray]:
    out, short = np.empty(len(sets)), np.zeros(len(sets))
    for j, ts in enumerate(sets):
        tot = 0.0
        for a in range(3):
            t, sh = axis_time(U, ts.displacements_m[:, a])
            tot += t
            short[j] += sh
        out[j] = tot
    return out, short


def score(times: np.ndarray, objective: str, shortfall: np.ndarray | None = None) -> tuple[int, float, float]:
    """(infeasible sets, worst or mean time of the feasible ones, or the first set's time (s),
    scalar objective to minimise).

    The scalar counts each infeasible set as ``1e9 s x (1 + its shortfall)`` (so the search is
    pulled toward feasibility) and adds the worst or mean time of the feasible ones."""
    ok = np.isfinite(times)
    n_inf = int((~ok).sum())
    if objective == "first":  # the first set's time (the paper's targets), the others only feasible
        agg = float(times[0]) if ok[0] else math.inf
    else:
        agg = float(times[ok].max() if objective == "worst" else times[ok].mean()) if ok.any() else math.inf
    sh = np.zeros(times.size) if shortfall is None else np.asarray(shortfall)
    penalty = float(np.sum(_INFEASIBLE_WEIGHT * (1.0 + sh[~ok])))
    return n_inf, agg, penalty + (agg if ok.any() else 0.0)


def set_objective(U: np.ndarray, sets: Sequence[TargetSet], objective: str) -> tuple[int, float, float]:
    """:func:`score` of the speed maps U (K, F) over the target sets."""
    t, sh = _set_times(U, sets)
    return score(t, objective, sh)


def separability(U: np.ndarray) -> float:
    """Smallest singular value of the row-normalised speed matrix / sqrt(F): the heterogeneity index."""
    R = U / np.maximum(np.abs(U).max(axis=1, keepdims=True), 1e-300)
    return float(np.linalg.svd(R / math.sqrt(U.shape[1]), compute_uv=False)[-1])


def _proxy(U: np.ndarray, subsets: np.ndarray) -> np.ndarray:
    top = np.abs(U).max(axis=1)
    R = U / np.maximum(top[:, None], 1e-300) / math.sqrt(U.shape[1])
    sv = np.linalg.svd(R[subsets], compute_uv=False)[:, -1]
    return sv * top[subsets].min(axis=1)


def choose_subset(U: np.ndarray, candidates: Sequence[int], k: int, sets: Sequence[TargetSet], objective: str,
                  n_screen: int, seed: int = 0, history: list | None = None,
                  log: Callable[[str], None] = lambda m: None, ranked: list | None = None) -> tuple[list[int], float]:
    """The K-subset of ``candidates`` (rows of U) with the best planner objective (see module doc),
    in the order that assigns design j to robot j of the sets with fixed robots (the paper's):
    the best of the K! assignments on those sets (K <= 4). ``ranked`` (a list) receives every
    planned subset as (objective, ordered subset), best first."""
    cand = list(candidates)
    if len(cand) < k:
        raise ValueError(f"only {len(cand)} valid designs in the library, {k} needed: enlarge search.library_size "
                         "or widen the limits")
    hist = history if history is not None else []
    cache: dict[tuple[int, ...], float] = {}

    assigned: dict[tuple[int, ...], list[int]] = {}
    fixed = [i for i, ts in enumerate(sets) if not ts.name.startswith("random")]  # sets with robot identities

    def J(S: Sequence[int]) -> float:
        key = tuple(sorted(int(i) for i in S))
        if key not in cache:
            perm = list(key)
            if fixed and k <= 4:  # which design takes which robot's targets: the best assignment on those sets
                best_t = math.inf
                for p in itertools.permutations(key):
                    t = float(np.sum(_set_times(U[list(p)], [sets[i] for i in fixed])[0]))
                    if t < best_t:
                        best_t, perm = t, list(p)
            assigned[key] = perm
            n_inf, agg, cache[key] = set_objective(U[perm], sets, objective)
            hist.append({"stage": "subset", "evaluation": len(hist), "objective_s": cache[key],
                         "infeasible": n_inf, "time_s": agg})
        return cache[key]

    n_all = math.comb(len(cand), k)
    rng = np.random.default_rng(seed)
    if n_all <= _SCREEN_MAX:
        subs = np.array(list(itertools.combinations(cand, k)), dtype=int).reshape(-1, k)
    else:
        subs = np.array([rng.choice(cand, size=k, replace=False) for _ in range(_SCREEN_MAX)], dtype=int)
    order = np.argsort(-_proxy(U, subs))
    if n_all <= _EXHAUSTIVE:  # few enough to plan them all: the exact optimum
        n_screen = n_all
    screened = sorted(((J(sub), list(sub)) for sub in subs[order[:n_screen]]), key=lambda x: x[0])
    log(f"co-design: screened {len(subs)} subsets, {min(n_screen, len(subs))} planned; best objective "
        f"{screened[0][0]:.4g}")
    best, bestJ = screened[0][1], screened[0][0]
    for J0, start in screened[:_SWAP_STARTS]:  # swap search from the best few screened subsets
        cur, curJ, improved = start, J0, True
        while improved:
            improved = False
            for pos in range(k):
                for c in cand:
                    if c in cur:
                        continue
                    S = cur.copy()
                    S[pos] = c
                    j = J(S)
                    if j < curJ * (1 - 1e-9):
                        cur, curJ, improved = S, j, True
        if curJ < bestJ:
            best, bestJ = cur, curJ
    log(f"co-design: swap search done, objective {bestJ:.4g} ({len(cache)} subsets planned)")
    if ranked is not None:  # every planned subset, best first (ordered as assigned)
        ranked.extend((Jv, assigned[key]) for key, Jv in sorted(cache.items(), key=lambda kv: kv[1]))
    return assigned[tuple(sorted(int(i) for i in best))], bestJ


def refine_set(space: DesignSpace, values: list[dict[str, float]], U: np.ndarray, sets: Sequence[TargetSet], *,
               client: Any = None, cache_dir: str | Path | None = None, point_fn: Callable[..., Any] | None = None,
               progress: bool = False, history: list | None = None,
               log: Callable[[str], None] = lambda m: None) -> tuple[list[dict[str, float]], np.ndarray, float]:
    """Refine each member in turn: differential evolution in a box of half-width ``search.refine_box``
    (unit cube) around it, the others fixed, on the set objective. Returns (values, U, objective)."""
    S = space.search
    hist = history if history is not None else []
    values, U = list(values), U.copy()
    bestJ = set_objective(U, sets, space.objective)[2]
    if S.refine_maxiter == 0:
        return values, U, bestJ
    for i in range(len(values)):
        u0 = space.encode(values[i])
        lo, hi = np.clip(u0 - S.refine_box, 0, 1), np.clip(u0 + S.refine_box, 0, 1)
        found: dict[str, Any] = {"J": bestJ}
        gen = [0]

        def batch(us: list[np.ndarray], i: int = i, found: dict = found, gen: list = gen) -> list[float]:
            ev = evaluate_designs(space, [space.decode(u) for u in us], client=client, cache_dir=cache_dir,
                                  point_fn=point_fn, progress=progress, label=f"refine robot {i + 1}: generation {gen[0]}")
            out = []
            for j, u in enumerate(us):
                if ev.reasons[j] is not None:
                    out.append(10 * _INFEASIBLE_WEIGHT * len(sets))
                    continue
                Ui = U.copy()
                Ui[i] = ev.U[j]
                Jv = set_objective(Ui, sets, space.objective)[2]
                hist.append({"stage": f"refine {i + 1}", "evaluation": len(hist), "objective_s": Jv})
                if Jv < found["J"]:
                    found.update(J=Jv, u=u.copy(), row=ev.U[j].copy())
                out.append(Jv)
            gen[0] += 1
            return out

        differential_evolution(lambda u: 0.0, list(zip(lo, hi)), workers=BatchMap(batch), updating="deferred",
                               popsize=S.refine_popsize, maxiter=S.refine_maxiter, seed=S.seed + i, x0=u0,
                               polish=False, tol=0.0)
        if "u" in found and found["J"] < bestJ:
            values[i], U[i], bestJ = space.decode(found["u"]), found["row"], found["J"]
        log(f"co-design: refined robot {i + 1}: objective {bestJ:.4g}")
    return values, U, bestJ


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

    @property
    def holds(self) -> bool:
        """Every set feasible at nominal stays feasible at every combination (perturbed designs that
        break a constraint are reported in ``invalid_designs``, not counted here)."""
        return self.infeasible == 0


def _corners(space: DesignSpace, values: dict[str, float]) -> list[dict[str, float]]:
    rel = space.scatter.relative
    params = list(space.scatter.parameters)
    base = {p: values.get(p, _get(space.robot, p)) for p in params}
    out = []
    for signs in itertools.product((-1.0, 1.0), repeat=len(params)):
        out.append({**values, **{p: base[p] * (1 + s * rel) for p, s in zip(params, signs)}})
    return out


def _get(robot: Any, dotted: str) -> float:
    obj = robot
    for part in dotted.split("."):
        obj = getattr(obj, part)
    return float(obj)


def scatter_check(space: DesignSpace, values: list[dict[str, float]], sets: Sequence[TargetSet], *, client: Any = None,
                  cache_dir: str | Path | None = None, point_fn: Callable[..., Any] | None = None,
                  n_random: int = 16, progress: bool = False) -> ScatterReport:
    """Re-plan every target set with each robot at a corner of the scatter box (the same corner for
    all robots, and ``n_random`` seeded mixes), on the search solver's maps."""
    corners = [_corners(space, v) for v in values]
    flat = [c for cs in corners for c in cs]
    ev = evaluate_designs(space, flat, client=client, cache_dir=cache_dir, point_fn=point_fn, progress=progress,
                          label="fabrication scatter")
    nc = len(corners[0])
    Urows = ev.U.reshape(len(values), nc, -1)
    invalid = [f"robot {i + 1} corner {c}: {ev.reasons[i * nc + c]}" for i in range(len(values)) for c in range(nc)
               if ev.reasons[i * nc + c] is not None]
    nominal = evaluate_designs(space, values, client=client, cache_dir=cache_dir, point_fn=point_fn)
    t_nom, sh_nom = _set_times(nominal.U, sets)
    feasible = np.isfinite(t_nom)  # only sets feasible at nominal count as lost to scatter
    nomJ = score(t_nom, space.objective, sh_nom)[1]
    rng = np.random.default_rng(space.search.seed + 1)
    combos = [[c] * len(values) for c in range(nc)] + [list(rng.integers(0, nc, len(values))) for _ in range(n_random)]
    n_inf, worst, first = 0, 0.0, 0.0
    sub = [ts for ts, ok in zip(sets, feasible) if ok]
    for combo in combos:
        Uc = np.vstack([Urows[i, c] for i, c in enumerate(combo)])
        if not np.isfinite(Uc).all():
            n_inf += len(sub)
            continue
        t, sh = _set_times(Uc, sub)
        ni, agg, _ = score(t, space.objective, sh)
        n_inf += ni
        worst = max(worst, agg)
        first = max(first, float(t[0]) if t.size else math.nan)
    return ScatterReport(space.scatter.relative, list(space.scatter.parameters), len(combos), n_inf, len(sub),
                         nomJ, worst, invalid, first_nominal_s=float(t_nom[0]) if feasible[0] else math.inf,
                         first_worst_s=first if feasible[0] else math.inf)
