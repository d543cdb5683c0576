"""Robot-set co-design: K designs one field can steer independently (+x/+y/+z or signed axes).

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
swap search from the best three (replace one member by any library design while that improves);
beyond ``ENUMERATE_MAX_K`` robots greedy construction and swaps instead (:mod:`paddlebot.design.subsets`) ->
local refinement of each member in a box around it (:mod:`paddlebot.design.refine`) -> fabrication
scatter (:mod:`paddlebot.design.scatter`).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy.optimize import linprog

from .. import units
from .space import DesignSpace
from .subsets import greedy_swap

__all__ = ["TargetSet", "target_sets", "scale_set", "VERTEX_MAX_K", "axis_time", "set_times", "set_times_shortfall", "score", "choose_subset",
           "set_objective", "PAPER_STARTS_MM", "PAPER_TARGETS_MM", "separability", "BAND_M", "INFEASIBLE_WEIGHT",
           "Box", "BoxCheck", "box_check", "box_vertices", "cone_contains", "space_box", "plan_columns"]

PAPER_STARTS_MM = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 3.0], [1.0, 3.0, 0.0]])
PAPER_TARGETS_MM = np.array([[7.0, 11.0, 15.0], [3.0, 10.0, 13.0], [1.0, 5.0, 10.0]])
BAND_M = 10e-6 / math.sqrt(3)  # the planner's whole-cycle band for the default 10 um tolerance (m)
INFEASIBLE_WEIGHT = 1e9  # s per infeasible target set in the scalar objective
_SCREEN_MAX = 20000  # subsets screened by the proxy (all of them when there are fewer)
#: Subsets passing the pairwise box screen that are planned, the best by the proxy: along +x/+y/+z
#: the screen leaves a few hundred (the example: 716 of 13,244), with signed axes nearly every pair
#: passes and planning 20,000 subsets (~0.2 s each) would take an hour.
_PLAN_MAX = 1000
_SWAP_STARTS = 3  # swap searches, from the best screened subsets
_EXHAUSTIVE = 200  # at most this many K-subsets: plan every one
#: Robots up to which the box's every vertex is planned (2^K - 1: 63 LPs); beyond, 2K + 1 of them
#: and the band-free cone criterion for feasibility (K or 2K LPs: exact, and sufficient with the band).
VERTEX_MAX_K = 6
ENUMERATE_MAX_K = 3  # subset enumeration up to this many robots; greedy construction and swaps beyond
_GREEDY_STARTS = 2  # greedy constructions, from the best first designs


@dataclass(frozen=True)
class TargetSet:
    name: str
    starts_m: np.ndarray
    targets_m: np.ndarray
    signed: bool = False  # the plan may turn the robots round (signed axes: columns U and -U)

    @property
    def displacements_m(self) -> np.ndarray:
        return self.targets_m - self.starts_m


def target_sets(space: DesignSpace, n_random: int | None = None) -> list[TargetSet]:
    """The paper's Sec 2.5 targets (when K = 3 and ``targets.paper``) and the first ``n_random``
    (default all ``targets.random_sets``) seeded random sets: starts uniform in the box, targets
    uniform in the box ahead of the start (``mode = "forward"``: every displacement in [0, box], as
    in the paper's example) or anywhere in the box (``"box"``: robots must also move backward)."""
    T, K = space.targets, space.n_robots
    signed = space.planner.directions == "signed-axes"
    out = []
    if T.paper and K == 3:
        out.append(TargetSet("paper Sec 2.5", PAPER_STARTS_MM * 1e-3, PAPER_TARGETS_MM * 1e-3, signed))
    if T.scale_mm is not None:
        out.append(scale_set(K, T.scale_mm, T.box_mm, T.seed, signed))
    rng = np.random.default_rng(T.seed)
    n = T.random_sets if n_random is None else n_random
    for j in range(T.random_sets):
        s = units.from_mm(rng.uniform(0, T.box_mm, (K, 3)))
        if T.mode == "forward":  # the target in the box ahead of the start (every displacement >= 0)
            t = s + units.from_mm(rng.uniform(0, T.box_mm, (K, 3)))
        else:  # start and target anywhere in the box
            t = units.from_mm(rng.uniform(0, T.box_mm, (K, 3)))
        if j < n:
            out.append(TargetSet(f"random {j}", s, t, signed))
    return out


def scale_set(k: int, scale_mm: tuple[float, float], box_mm: float, seed: int, signed: bool = False) -> TargetSet:
    """A fixed target set of the paper's scale for ``k`` robots (its Sec 2.5 robots move 10-19 mm):
    starts uniform in the box, each robot moved by a distance uniform in ``scale_mm`` along a
    direction uniform on the forward octant (every component >= 0, as the paper's). Seeded by the
    targets' seed, apart from the random sets' stream (so adding it changes none of them)."""
    rng = np.random.default_rng([seed, k, 0x5CA1E])
    starts = rng.uniform(0.0, box_mm, (k, 3))
    d = np.abs(rng.standard_normal((k, 3)))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    dist = rng.uniform(scale_mm[0], scale_mm[1], k)
    return TargetSet(f"scale {scale_mm[0]:g}-{scale_mm[1]:g} mm", units.from_mm(starts),
                     units.from_mm(starts + d * dist[:, None]), signed)


def axis_time(U: np.ndarray, e: np.ndarray, band_m: float | None = None) -> tuple[float, float]:
    """Shortest continuous plan time (s) moving robot i by e_i along one axis to within the planner's
    whole-cycle band (min sum t s.t. |U t - e|_i <= band_m, t >= 0, row-scaled; default band: the
    default 10 um tolerance / sqrt(3), as the planner's lower bound ``lp_band``) and 0; or, when
    that is infeasible, (inf, shortfall): the least sum |U t - e|_i / max_i |e_i| over t >= 0
    (scaled rows), how far the target is outside the cone. The band keeps a target that needs
    exactly zero net motion of one robot (the paper's robot 3 along x) from flipping between
    feasible and infeasible on round-off. A frequency at which some robot's speed is unknown (NaN:
    no steady state, or the error-controlled solve failed) is not used."""
    e = np.asarray(e, float)
    if not np.any(np.abs(e) > 0):
        return 0.0, 0.0
    U = np.asarray(U, float)
    U = U[:, np.isfinite(U).all(axis=0)]
    if U.shape[1] == 0:
        return math.inf, float(U.shape[0])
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



# ---- exact feasibility and worst case over the whole target distribution --------------------------

@dataclass(frozen=True)
class Box:
    """The target distribution as a box of per-axis displacements: along each of x, y, z, every
    robot's displacement component lies in [0, box_m] (``mode = "forward"``) or [-box_m, box_m]
    (``"box"``: start and target anywhere in a box of side box_m), independently per robot and axis."""

    box_m: float
    mode: str = "forward"
    axes: int = 3
    signed: bool = False  # the plan may turn the robots round (signed axes: columns U and -U)

    def bounds(self) -> tuple[float, float]:
        return (0.0, self.box_m) if self.mode == "forward" else (-self.box_m, self.box_m)


def space_box(space: DesignSpace) -> Box | None:
    """The design space's target distribution as a :class:`Box` (None when ``targets.exact`` is off)."""
    T = space.targets
    return Box(units.from_mm(T.box_mm), T.mode, signed=space.planner.directions == "signed-axes") if T.exact else None


def plan_columns(U: np.ndarray, signed: bool) -> np.ndarray:
    """The planner's columns along one axis: the speeds U (K, F), and with ``signed`` also -U (the
    robots turned round: design.md 4)."""
    return np.concatenate([U, -U], axis=-1) if signed else U


def box_vertices(k: int, box: Box) -> np.ndarray:
    """The vertices of the displacement box [lo, hi]^K but the zero one (it needs no motion), (n, K)
    in m. Forward: the 2^K - 1 vertices b 1_S (S a nonempty subset of the robots), the K
    single-robot ones b e_i first; box: the 2^K vertices (+-b, ..., +-b). Beyond
    :data:`VERTEX_MAX_K` robots a sample of them (:func:`box_check`): forward, the K single-robot
    ones, the K all-but-one and all robots (2K + 1); box, all +b, all -b and each with one sign
    flipped (2K + 2)."""
    lo, hi = box.bounds()
    if k > VERTEX_MAX_K:
        I = np.eye(k, dtype=bool)
        if lo == 0:
            return np.vstack([I, ~I, np.ones((1, k), bool)]).astype(float) * hi
        P = np.where(I, lo, hi)
        return np.vstack([np.full((1, k), hi), np.full((1, k), lo), P, -P]).astype(float)
    V = np.array(list(itertools.product((lo, hi), repeat=k)), float)
    V = V[np.any(V != 0, axis=1)]
    return V[np.argsort(np.count_nonzero(V == hi, axis=1) if lo == 0 else np.zeros(len(V)), kind="stable")]


def cone_contains(U: np.ndarray, signed: bool = False) -> np.ndarray:
    """(K,) or (K, 2): whether +e_i (and -e_i when ``signed``) lies in the cone spanned by the speed
    columns {U(f_j)} (exactly, no tolerance band, rows scaled as the planner's): the band-free
    criterion for every displacement of the forward box [0, b]^K (or of [-b, b]^K) being reachable
    along one axis, at every scale b. Frequencies with a NaN speed are not used (as in :func:`axis_time`)."""
    U = np.asarray(U, float)
    U = U[:, np.isfinite(U).all(axis=0)]
    K = U.shape[0]
    r = 1.0 / np.maximum(np.abs(U).max(axis=1), 1e-300)
    A = U * r[:, None]
    out = np.zeros((K, 2 if signed else 1), bool)
    for i in range(K):
        for j, s in enumerate((1.0, -1.0)[: out.shape[1]]):
            e = np.zeros(K)
            e[i] = s  # the cone is invariant to the target's scale: 1 in row i's scaled units
            res = linprog(np.zeros(U.shape[1]), A_eq=A, b_eq=e, bounds=(0, None), method="highs")
            out[i, j] = res.status == 0
    return out if signed else out[:, 0]


@dataclass(frozen=True)
class BoxCheck:
    """Exact feasibility and worst-case plan time of a set of speed maps over a :class:`Box`.

    ``T(D)``, the least one-axis plan time of displacement D (the planner's LP with its whole-cycle
    band, :func:`axis_time`), is convex in D (the value of an LP whose right-hand side is D), so
    every D in the box is feasible iff every vertex is (the feasible displacements, cone + band, are
    convex), and its maximum over the box is attained at a vertex. With the same speed maps along
    x, y and z and independent axes, the worst-case plan time over the distribution is ``axes`` x
    the worst vertex's. ``times_s`` holds each vertex's T (inf: infeasible); vertices beyond the
    first infeasible single-robot one are not planned (``nan``) when ``complete`` is False."""

    box: Box
    vertices: np.ndarray
    times_s: np.ndarray
    shortfall: np.ndarray
    cone: np.ndarray | None = None  # the band-free criterion per robot (and sign), when computed
    exact: bool = True  # every vertex planned; False beyond VERTEX_MAX_K robots (a sample, feasibility by the cone)

    @property
    def feasible(self) -> bool:
        cone_ok = self.exact or self.cone is None or bool(np.all(self.cone))
        return cone_ok and bool(np.all(np.isfinite(self.times_s)))

    @property
    def n_infeasible(self) -> int:
        return int(np.sum(~np.isfinite(self.times_s) & ~np.isnan(self.times_s)))

    @property
    def worst_axis_s(self) -> float:
        return float(np.max(self.times_s)) if self.feasible else math.inf

    @property
    def worst_s(self) -> float:
        """The worst-case plan time over the distribution (every axis at the worst vertex)."""
        return self.box.axes * self.worst_axis_s

    @property
    def worst_vertex_m(self) -> np.ndarray:
        t = np.where(np.isnan(self.times_s), -np.inf, self.times_s)
        return self.vertices[int(np.argmax(t))]

    @property
    def total_shortfall(self) -> float:
        return float(np.nansum(self.shortfall))


def box_check(U: np.ndarray, box: Box, band_m: float | None = None, complete: bool = True,
              cone: bool = False) -> BoxCheck:
    """Exact check of speed maps U (K, F) over the whole displacement box (see :class:`BoxCheck`):
    the LP at each vertex (2^K - 1 forward, 2^K signed). With ``complete=False`` the single-robot
    vertices come first and, when one of them is infeasible, the others are skipped (the box is
    infeasible anyway: the search's fast path). ``cone``: also the band-free cone criterion."""
    U = plan_columns(np.asarray(U, float), box.signed)
    k = U.shape[0]
    exact = k <= VERTEX_MAX_K
    cc = cone_contains(U, signed=box.mode != "forward") if cone or not exact else None
    V = box_vertices(k, box)
    times, short = np.full(len(V), np.nan), np.full(len(V), np.nan)
    n_single = int(np.sum(np.count_nonzero(V, axis=1) == 1)) if box.mode == "forward" else len(V)
    skip = not exact and not complete and not np.all(cc)  # outside the cone: infeasible, no vertex planned
    for j, v in enumerate([] if skip else V):
        if not complete and j == n_single and not np.all(np.isfinite(times[:n_single])):
            break
        times[j], short[j] = axis_time(U, v, band_m)
    if skip:  # the unit vectors outside the cone as the shortfall (pulls the search toward it)
        short[0] = float(np.sum(~cc))
    return BoxCheck(box, V, times, short, cc, exact)


def set_times(U: np.ndarray, sets: Sequence[TargetSet]) -> np.ndarray:
    """Plan time (s, sum over x, y, z; inf if infeasible) of each target set for speed maps U (K, F)."""
    return set_times_shortfall(U, sets)[0]


def set_times_shortfall(U: np.ndarray, sets: Sequence[TargetSet]) -> tuple[np.ndarray, np.ndarray]:
    out, short = np.empty(len(sets)), np.zeros(len(sets))
    for j, ts in enumerate(sets):
        tot = 0.0
        for a in range(3):
            t, sh = axis_time(plan_columns(U, ts.signed), ts.displacements_m[:, a])
            tot += t
            short[j] += sh
        out[j] = tot
    return out, short


def score(times: np.ndarray, objective: str, shortfall: np.ndarray | None = None,
          box: BoxCheck | None = None) -> tuple[int, float, float]:
    """(infeasible sets, worst or mean time of the feasible ones, or the first set's time (s),
    scalar objective to minimise).

    ``box`` (a :class:`BoxCheck`): the whole target distribution as a constraint, counted as one
    more set when any of its displacements is infeasible; ``"worst"`` then also takes its exact
    worst-case time. The scalar counts each infeasible set (and an infeasible box) as
    ``1e9 s x (1 + its shortfall)`` (so the search is pulled toward feasibility) and adds the worst
    or mean time of the feasible ones."""
    times = np.asarray(times, float)
    ok = np.isfinite(times)
    n_inf = int((~ok).sum())
    box_ok = box is None or box.feasible
    if objective == "first":  # the first set's time (the paper's targets), the others (and the box) only feasible
        agg = float(times[0]) if times.size and ok[0] else (box.worst_s if box is not None and not times.size
                                                            else math.inf)
    else:
        agg = float(times[ok].max() if objective == "worst" else times[ok].mean()) if ok.any() else math.inf
        if objective == "worst" and box is not None and box_ok:  # the exact worst case over the distribution
            agg = box.worst_s if not ok.any() else max(agg, box.worst_s)
    sh = np.zeros(times.size) if shortfall is None else np.asarray(shortfall)
    penalty = float(np.sum(INFEASIBLE_WEIGHT * (1.0 + sh[~ok])))
    if not box_ok:
        n_inf += 1
        penalty += INFEASIBLE_WEIGHT * (1.0 + box.total_shortfall)
    return n_inf, agg, penalty + (agg if math.isfinite(agg) else 0.0)


def set_objective(U: np.ndarray, sets: Sequence[TargetSet], objective: str,
                  box: Box | None = None) -> tuple[int, float, float]:
    """:func:`score` of the speed maps U (K, F) over the target sets, and over the whole box of
    displacements (:func:`box_check`) when ``box`` is given."""
    t, sh = set_times_shortfall(U, sets)
    return score(t, objective, sh, box_check(U, box, complete=False) if box is not None else None)


def separability(U: np.ndarray) -> float:
    """Smallest singular value of the row-normalised speed matrix / sqrt(F): the heterogeneity index."""
    U = np.nan_to_num(U, nan=0.0)  # an unknown speed (a drive point unusable for that design) adds nothing
    R = U / np.maximum(np.abs(U).max(axis=1, keepdims=True), 1e-300)
    return float(np.linalg.svd(R / math.sqrt(U.shape[1]), compute_uv=False)[-1])


def _proxy(U: np.ndarray, subsets: np.ndarray) -> np.ndarray:
    U = np.nan_to_num(U, nan=0.0)  # as in separability
    top = np.abs(U).max(axis=1)
    R = U / np.maximum(top[:, None], 1e-300) / math.sqrt(U.shape[1])
    sv = np.linalg.svd(R[subsets], compute_uv=False)[:, -1]
    return sv * top[subsets].min(axis=1)


def choose_subset(U: np.ndarray, candidates: Sequence[int], k: int, sets: Sequence[TargetSet], objective: str,
                  n_screen: int, seed: int = 0, history: list | None = None,
                  log: Callable[[str], None] = lambda m: None, ranked: list | None = None,
                  box: Box | None = None, method: str = "auto") -> tuple[list[int], float]:
    """The K-subset of ``candidates`` (rows of U) with the best planner objective (see module doc;
    with ``box``, every displacement of the target distribution must be feasible: :func:`box_check`),
    in the order that assigns design j to robot j of the sets with fixed robots (the paper's):
    the best of the K! assignments on those sets (K <= 4). ``ranked`` (a list) receives every
    planned subset as (objective, ordered subset), best first.

    ``method``: ``"enumerate"`` (the subsets above), ``"greedy"`` (:func:`paddlebot.design.subsets.greedy_swap`:
    cost ~K^2 n plans instead of C(n, K)) or ``"auto"``: greedy beyond :data:`ENUMERATE_MAX_K` robots."""
    cand = list(candidates)
    if len(cand) < k:
        raise ValueError(f"only {len(cand)} valid designs in the library, {k} needed: enlarge search.library_size "
                         "or widen the limits")
    hist = history if history is not None else []
    cache: dict[tuple[int, ...], float] = {}

    assigned: dict[tuple[int, ...], list[int]] = {}
    fixed = [i for i, ts in enumerate(sets) if not ts.name.startswith("random")]  # sets with robot identities

    pair_ok: dict[tuple[int, int], bool] = {}

    def pairs_ok(S: Sequence[int]) -> bool:
        """Every pair of S makes its own box feasible: necessary for S's box (each vertex of a pair's
        box is the projection of one of S's, and dropping the other robots' rows relaxes the LP), so
        it screens subsets without planning them."""
        if box is None or k < 3:
            return True
        for pr in itertools.combinations(sorted(int(i) for i in S), 2):
            if pr not in pair_ok:
                pair_ok[pr] = box_check(U[list(pr)], box, complete=False).feasible
            if not pair_ok[pr]:
                return False
        return True

    def J(S: Sequence[int]) -> float:
        key = tuple(sorted(int(i) for i in S))
        if key not in cache:
            bc = box_check(U[list(key)], box, complete=False) if box is not None else None
            perm = list(key)
            if fixed and k <= 4 and (bc is None or bc.feasible):  # which design takes which robot's targets:
                best_t = math.inf                                   # the best assignment on those sets
                for p in itertools.permutations(key):
                    t = float(np.sum(set_times_shortfall(U[list(p)], [sets[i] for i in fixed])[0]))
                    if t < best_t:
                        best_t, perm = t, list(p)
            assigned[key] = perm
            t, sh = set_times_shortfall(U[perm], sets)
            n_inf, agg, cache[key] = score(t, objective, sh, bc)
            hist.append({"stage": "subset", "evaluation": len(hist), "objective_s": cache[key],
                         "infeasible": n_inf, "time_s": agg})
        return cache[key]

    if method == "greedy" or (method == "auto" and k > ENUMERATE_MAX_K):
        return _choose_greedy(U, cand, k, sets, objective, fixed, pairs_ok, hist, log, ranked, box)
    n_all = math.comb(len(cand), k)
    rng = np.random.default_rng(seed)
    cliques = _cliques(cand, k, pairs_ok) if box is not None and k >= 3 else None
    if cliques:  # the subsets whose every pair keeps its box feasible: plan them all (the best _PLAN_MAX by the proxy)
        subs = np.array(cliques, dtype=int).reshape(-1, k)
        n_screen = min(len(subs), _PLAN_MAX)
        what = f"{len(subs)} of {n_all} subsets pass the pairwise box screen"
    elif n_all <= _SCREEN_MAX:
        subs = np.array(list(itertools.combinations(cand, k)), dtype=int).reshape(-1, k)
        what = f"screened {len(subs)} subsets" + (" (none passes the pairwise box screen)" if cliques == [] else "")
    else:
        subs = np.array([rng.choice(cand, size=k, replace=False) for _ in range(_SCREEN_MAX)], dtype=int)
        what = f"screened {len(subs)} random subsets" + (" (none passes the pairwise box screen)" if cliques == [] else "")
    order = np.argsort(-_proxy(U, subs))
    if n_all <= _EXHAUSTIVE:  # few enough to plan them all: the exact optimum
        n_screen = n_all
    screened = sorted(((J(sub), list(sub)) for sub in subs[order[:n_screen]]), key=lambda x: x[0])
    log(f"co-design: {what}, {min(n_screen, len(subs))} planned; best objective {screened[0][0]:.4g}")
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
                    if curJ < INFEASIBLE_WEIGHT and not pairs_ok(S):  # cannot beat a feasible set
                        continue
                    j = J(S)
                    if j < curJ * (1 - 1e-9):
                        cur, curJ, improved = S, j, True
        if curJ < bestJ:
            best, bestJ = cur, curJ
    log(f"co-design: swap search done, objective {bestJ:.4g} ({len(cache)} subsets planned)")
    if ranked is not None:  # every planned subset, best first (ordered as assigned)
        ranked.extend((Jv, assigned[key]) for key, Jv in sorted(cache.items(), key=lambda kv: kv[1]))
    return assigned[tuple(sorted(int(i) for i in best))], bestJ


def _restrict(ts: TargetSet, m: int) -> TargetSet:
    return TargetSet(ts.name, ts.starts_m[:m], ts.targets_m[:m], ts.signed)


def _choose_greedy(U: np.ndarray, cand: list, k: int, sets: Sequence[TargetSet], objective: str, fixed: list[int],
                   pairs_ok: Callable[[Sequence[int]], bool], hist: list, log: Callable[[str], None],
                   ranked: list | None, box: Box | None) -> tuple[list[int], float]:
    """:func:`choose_subset` by greedy construction and swaps (design/subsets.py): a partial list
    of m designs is scored on the target sets' first m robots (and the m-robot box)."""
    cache: dict[tuple[int, ...], float] = {}
    full: dict[tuple[int, ...], float] = {}
    low: dict[tuple[int, ...], tuple] = {}  # the sets' times, and their score: a lower bound on the objective

    def J(S: list[int], cutoff: float) -> float:
        key = tuple(int(i) for i in S) if fixed else tuple(sorted(int(i) for i in S))
        if key in cache:
            return cache[key]
        m = len(key)
        if key not in low:
            t, sh = set_times_shortfall(U[list(key)], sets if m == k else [_restrict(ts, m) for ts in sets])
            low[key] = (t, sh, score(t, objective, sh)[2])
        t, sh, lower = low[key]
        if box is not None and lower >= cutoff:  # the box only adds (a penalty; "worst": a larger worst case)
            return lower
        bc = box_check(U[list(key)], box, complete=False) if box is not None else None
        n_inf, agg, cache[key] = score(t, objective, sh, bc)
        if m == k:
            full[key] = cache[key]
            hist.append({"stage": "subset", "evaluation": len(hist), "objective_s": cache[key],
                         "infeasible": n_inf, "time_s": agg})
        return cache[key]

    best, bestJ, passes = greedy_swap(cand, k, J, ordered=bool(fixed), n_starts=_GREEDY_STARTS,
                                      screen=pairs_ok, feasible_below=INFEASIBLE_WEIGHT)
    log(f"co-design: greedy construction and swaps over {len(cand)} designs: {len(low)} lists planned on the target "
        f"sets, {len(cache)} also on the box ({len(full)} of {k} robots), {passes} swap passes; best objective "
        f"{bestJ:.4g}")
    if ranked is not None:
        ranked.extend((Jv, list(key)) for key, Jv in sorted(full.items(), key=lambda kv: kv[1]))
    return best, bestJ


def _cliques(cand: Sequence[int], k: int, pairs_ok: Callable[[Sequence[int]], bool]) -> list[tuple[int, ...]]:
    """The k-subsets of ``cand`` whose every pair passes ``pairs_ok`` (at most _SCREEN_MAX), grown
    one member at a time so that a failing pair prunes every superset."""
    out: list[tuple[int, ...]] = []
    cand = sorted(int(c) for c in cand)

    def grow(S: tuple[int, ...], start: int) -> None:
        if len(out) >= _SCREEN_MAX:
            return
        if len(S) == k:
            out.append(S)
            return
        for j in range(start, len(cand)):
            c = cand[j]
            if all(pairs_ok((a, c)) for a in S):
                grow(S + (c,), j + 1)

    grow((), 0)
    return out
