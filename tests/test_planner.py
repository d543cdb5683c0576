"""Tests of the control planner (paddlebot.control.openloop.planner) on synthetic speed maps.

The simulator is not needed: speed maps are smooth analytic curves that cross and reverse
(``synthetic_speed_maps``), so optima can be checked against brute-force enumeration.
"""

from __future__ import annotations

import itertools
import math
import warnings

import numpy as np
import pytest

from paddlebot.control import (
    HETEROGENEITY_WARN_BELOW,
    InfeasiblePlanError,
    PlannerWarning,
    heterogeneity_index,
    make_speed_map,
    plan_motion,
)
from paddlebot.testing import synthetic_speed_maps

F40 = np.geomspace(0.3, 25.0, 40)  # small grid: brute force over all triples is 9880 solves


def _U(maps):
    return np.vstack([m.values for m in maps])


def _feasible_targets(U, rng, n_cols=3, scale_s=400.0):
    """(n, 3) displacements inside the axes-mode cone: a random nonnegative combination of
    ``n_cols`` speed columns per axis (durations ~ scale_s)."""
    n, K = U.shape
    e = np.zeros((n, 3))
    for a in range(3):
        cols = rng.choice(K, size=n_cols, replace=False)
        e[:, a] = U[:, cols] @ rng.uniform(0.5, 1.5, n_cols) * scale_s
    return e


def _brute_force_axis(U, b):
    """Min total time over all bases of <= 3 columns with nonnegative durations (the LP optimum is
    attained at a basic solution, so this enumerates every candidate optimum)."""
    n, K = U.shape
    best = math.inf
    for r in range(1, n + 1):
        for cols in itertools.combinations(range(K), r):
            M = U[:, cols]
            t, *_ = np.linalg.lstsq(M, b, rcond=None)
            if np.all(t >= -1e-12 * np.abs(t).max()) and np.linalg.norm(M @ t - b) <= 1e-10 * np.linalg.norm(b):
                best = min(best, float(t.sum()))
    return best


@pytest.fixture(scope="module")
def case3():
    maps = synthetic_speed_maps(3, F40, seed=0)
    rng = np.random.default_rng(7)
    e = _feasible_targets(_U(maps), rng)
    starts = rng.uniform(-1e-3, 1e-3, (3, 3))
    return maps, starts, starts + e


def test_lp_equals_brute_force(case3):
    maps, starts, targets = case3
    U = _U(maps)
    res = plan_motion(maps, starts, targets)
    e = targets - starts
    for a, ax in enumerate("xyz"):
        bf = _brute_force_axis(U, e[:, a])
        # both are exact vertex solutions (the LP's basis is polished by a direct solve): 1e-9 rel
        assert res.per_axis[ax]["time_s"] == pytest.approx(bf, rel=1e-9)
        assert res.per_axis[ax]["n_phases"] <= 3  # a basic solution: <= n_robots active phases
    assert res.total_time_s == pytest.approx(sum(res.per_axis[a]["time_s"] for a in "xyz"), rel=1e-12)
    # displacements meet the targets to 1e-9 of the largest displacement (they are exact up to roundoff)
    assert np.abs(res.predicted_final_m - targets).max() <= 1e-9 * np.abs(e).max()
    assert all(p.axis in [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)] for p in res.plan.phases)
    assert not res.plan.is_whole_cycle


def test_milp_whole_cycles(case3):
    maps, starts, targets = case3
    tol = 10e-6
    lp = plan_motion(maps, starts, targets)
    wc = plan_motion(maps, starts, targets, whole_cycles=True, position_tol_m=tol)
    assert wc.plan.is_whole_cycle and all(p.n_cycles >= 1 for p in wc.plan.phases)
    # each phase lasts exactly n/f
    assert all(p.duration_s == p.n_cycles / p.frequency_Hz for p in wc.plan.phases)
    # Euclidean error <= tol (per-coordinate band tol/sqrt(3)); 1e-12 m slack for float sums
    assert wc.error_norms_m.max() <= tol + 1e-12
    U = _U(maps)
    f = maps[0].frequency.values
    for ax in "xyz":
        info, lpi = wc.per_axis[ax], lp.per_axis[ax]
        assert (info["solver"], info["status"][:7]) in (("milp", "optimal"), ("rounded lp", "rounded"))
        # lower bound: the LP with the same tolerance band relaxes the MILP, and the exact LP is
        # feasible for it, so LB <= T_lp; no whole-cycle plan beats LB
        assert info["lower_bound_s"] <= lpi["time_s"] * (1 + 1e-9)
        assert info["time_s"] >= info["lower_bound_s"] * (1 - 1e-9)
        # upper bound: rounding each LP phase up to whole cycles is a feasible plan here (checked),
        # so the MILP (rel. gap 1e-4) is at most that long
        a = "xyz".index(ax)
        t_lp = np.zeros(f.size)
        for fr, d in zip(lpi["frequencies_Hz"], lpi["durations_s"]):
            t_lp[np.argmin(abs(f - fr))] = d
        t_up = np.ceil(t_lp * f) / f
        assert np.abs(U @ t_up - (targets - starts)[:, a]).max() <= tol / math.sqrt(3)
        assert info["time_s"] <= t_up.sum() * (1 + 1e-4) + 1e-9
    # so the whole-cycle plan is within a few cycles of the LP: a small margin
    assert abs(wc.total_time_s - lp.total_time_s) <= 0.01 * lp.total_time_s


def test_milp_on_200_frequencies_is_solved_not_cut_off():
    # The plan must be proven (optimal MILP, or the LP rounded within the MILP gap), not the best
    # found when the time limit struck: a plan that only passes on its own limit would pass anyway.
    # Its speed is a benchmark (benchmarks/bench_planner.py), not a test.
    maps = synthetic_speed_maps(3, np.geomspace(0.3, 25, 200), seed=0, speed_scale_m_s=2e-6)
    rng = np.random.default_rng(3)
    e = _feasible_targets(_U(maps), rng, scale_s=3000.0)
    res = plan_motion(maps, np.zeros((3, 3)), e, whole_cycles=True, time_limit_s=60.0)
    for ax in "xyz":
        info = res.per_axis[ax]
        assert info["status"] == "optimal" or info["status"].startswith("rounded lp"), info["status"]
    assert res.error_norms_m.max() <= 10e-6 + 1e-12


def test_max_phases_cap(case3):
    maps, starts, targets = case3
    res = plan_motion(maps, starts, targets, whole_cycles=True, max_phases=3)
    for ax in "xyz":
        assert res.per_axis[ax]["n_phases"] <= 3
    assert res.error_norms_m.max() <= 10e-6 + 1e-12
    with pytest.raises(InfeasiblePlanError, match="max_phases"):
        plan_motion(maps, starts, targets, max_phases=1)  # one phase cannot hit 3 independent targets


def test_infeasible_names_robot_and_axis():
    f = np.geomspace(0.3, 25, 50)
    maps = [make_speed_map(f"robot{i + 1}", f, (1 + i) * 1e-6 * f / (1 + (f / (2 + 3 * i)) ** 2)) for i in range(3)]
    starts = np.zeros((3, 3))
    targets = np.array([[1, 0, 0], [-2, 0, 0], [1, 0, 0]]) * 1e-3  # robot2 must move back along x
    with pytest.raises(InfeasiblePlanError) as ei:
        plan_motion(maps, starts, targets)
    msg = str(ei.value)
    assert "robot2 must move -2 mm along x" in msg and ">= 0 at every frequency" in msg
    assert "signed axes" in msg  # says what would make it feasible
    assert ei.value.robots == ["robot2"] and ei.value.axis == "x"
    # turning the robots round makes it feasible
    res = plan_motion(maps, starts, targets, directions="signed-axes")
    assert np.abs(res.errors_m).max() <= 1e-9 * 2e-3
    assert any(p.axis == (-1.0, 0.0, 0.0) for p in res.plan.phases)


def test_infeasible_farkas_combination():
    """Each robot alone can move forward, but robot1 can never gain on robot2 along y."""
    f = np.geomspace(0.3, 25, 50)
    u = 1e-6 * f / (1 + (f / 3) ** 2)
    maps = [make_speed_map("robot1", f, u), make_speed_map("robot2", f, 2 * u)]
    targets = np.array([[0, 2, 0], [0, 1, 0]]) * 1e-3  # robot1 would have to outrun robot2 (2x faster)
    with pytest.raises(InfeasiblePlanError) as ei:
        plan_motion(maps, np.zeros((2, 3)), targets)
    assert ei.value.axis == "y" and set(ei.value.robots) == {"robot1", "robot2"}
    assert "along y" in str(ei.value)
    # proportional maps: even turning round cannot change their relative position
    with pytest.raises(InfeasiblePlanError, match="proportional"):
        plan_motion(maps, np.zeros((2, 3)), targets, directions="signed-axes")


def test_single_robot_one_phase_per_axis():
    f = np.geomspace(0.3, 25, 80)
    u = 3e-6 * (f / 2) * np.exp(1 - f / 2) - 0.5e-6
    maps = [make_speed_map("solo", f, u)]
    e = np.array([[2e-3, 1e-3, 3e-3]])
    res = plan_motion(maps, np.zeros((1, 3)), e)
    assert res.plan.n_phases == 3
    k = int(np.argmax(u))
    for a, ax in enumerate("xyz"):
        assert res.per_axis[ax]["n_phases"] == 1
        assert res.per_axis[ax]["frequencies_Hz"] == [pytest.approx(f[k], rel=1e-12)]
        assert res.per_axis[ax]["time_s"] == pytest.approx(e[0, a] / u[k], rel=1e-12)
    # negative target along y: only reachable backwards (negative speed at high frequency), signed or not
    e2 = np.array([[2e-3, -1e-3, 0.0]])
    res2 = plan_motion(maps, np.zeros((1, 3)), e2)
    assert res2.per_axis["y"]["frequencies_Hz"] == [pytest.approx(f[np.argmin(u)], rel=1e-12)]
    assert res2.per_axis["z"]["n_phases"] == 0  # no motion needed: no phase
    assert np.abs(res2.errors_m).max() <= 1e-15


def test_six_robots():
    maps = synthetic_speed_maps(6, np.geomspace(0.3, 25, 120), seed=2)
    rng = np.random.default_rng(11)
    e = _feasible_targets(_U(maps), rng, n_cols=6)
    starts = rng.uniform(0, 1e-3, (6, 3))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PlannerWarning)  # 6 similar curves are ill-conditioned
        res = plan_motion(maps, starts, starts + e)
        wc = plan_motion(maps, starts, starts + e, whole_cycles=True, position_tol_m=20e-6)
    assert np.abs(res.errors_m).max() <= 1e-9 * np.abs(e).max()
    assert all(res.per_axis[a]["n_phases"] <= 6 for a in "xyz")
    assert wc.error_norms_m.max() <= 20e-6 + 1e-12
    assert len(res.robots) == 6 and res.predicted_final_m.shape == (6, 3)


def test_any_direction_never_slower_and_exact(case3):
    maps, starts, targets = case3
    axes = plan_motion(maps, starts, targets)
    signed = plan_motion(maps, starts, targets, directions="signed-axes")
    anyd = plan_motion(maps, starts, targets, directions="any")
    # column sets are nested (axes subset of signed subset of any), so the LP optima are ordered
    assert signed.total_time_s <= axes.total_time_s * (1 + 1e-9)
    assert anyd.total_time_s <= signed.total_time_s * (1 + 1e-9)
    assert anyd.baseline_mode == "axes"
    assert anyd.time_saved_s == pytest.approx(axes.total_time_s - anyd.total_time_s, rel=1e-9, abs=1e-9)
    assert anyd.time_saved_s >= -1e-9 * axes.total_time_s
    # all three coordinates of all robots hit (polished vertex: 1e-9 relative)
    assert np.abs(anyd.errors_m).max() <= 1e-9 * np.abs(targets - starts).max()
    assert anyd.per_axis["xyz"]["n_phases"] <= 9  # basic solution: <= 3 n_robots phases
    for p in anyd.plan.phases:
        assert np.linalg.norm(p.axis) == pytest.approx(1.0, abs=1e-12)
    # the paper-like targets (infeasible on the axes for these maps) are reachable in any direction
    s = np.array([[0, 1, 0], [1, 0, 3], [1, 3, 0]]) * 1e-3
    t = np.array([[7, 11, 15], [3, 10, 13], [1, 5, 10]]) * 1e-3
    with pytest.raises(InfeasiblePlanError):
        plan_motion(maps, s, t)
    r = plan_motion(maps, s, t, directions="any")
    assert r.baseline_mode == "signed-axes" and r.time_saved_s > 0
    assert np.abs(r.errors_m).max() <= 1e-9 * 15e-3


def test_any_direction_whole_cycles(case3):
    maps, starts, targets = case3
    r = plan_motion(maps, starts, targets, directions="any", whole_cycles=True)
    assert r.plan.is_whole_cycle
    assert r.error_norms_m.max() <= 10e-6 + 1e-12


def test_travel_penalty_reduces_gross_travel():
    # paper-like targets with crossing maps: the fastest signed-axes plan swims back and forth
    maps = synthetic_speed_maps(3, F40)
    U = _U(maps)
    starts = np.array([[0, 1, 0], [1, 0, 3], [1, 3, 0]]) * 1e-3
    targets = np.array([[7, 11, 15], [3, 10, 13], [1, 5, 10]]) * 1e-3
    base = plan_motion(maps, starts, targets, directions="signed-axes")
    w = 5.0 / np.abs(U).max()  # s/m: a metre of gross travel costs ~5x the time to swim it
    pen = plan_motion(maps, starts, targets, directions="signed-axes", travel_penalty=w)
    # ~10 % less swimming here (seen: 0.894); 0.95 leaves room without making the test vacuous
    assert pen.gross_travel_m.sum() < 0.95 * base.gross_travel_m.sum()
    assert pen.total_time_s >= base.total_time_s * (1 - 1e-9)  # the unpenalised plan is the fastest
    assert np.abs(pen.errors_m).max() <= 1e-9 * np.abs(targets - starts).max()
    # gross travel can never be below the net distance
    assert np.all(pen.gross_travel_m >= np.abs(targets - starts).sum(axis=1) * (1 - 1e-9))
    # the gross travel reported is sum_p |U_i(f_p)| t_p
    P = pen.plan
    Up = P.speed_matrix(maps)
    np.testing.assert_allclose(pen.gross_travel_m, (np.abs(Up) * P.durations_s).sum(axis=1), rtol=1e-12)


def test_heterogeneity_index_and_warning():
    f = np.geomspace(0.3, 25, 60)
    u = 2e-6 * (f / 3) * np.exp(1 - f / 3)
    # invariant to each robot's overall speed scale (rows are normalised), and 0 for proportional maps
    assert heterogeneity_index([make_speed_map("a", f, u), make_speed_map("b", f, 7 * u)]) == pytest.approx(0, abs=1e-12)
    m3 = synthetic_speed_maps(3, f)
    scaled = [make_speed_map(m.attrs["robot"], f, m.values * s) for m, s in zip(m3, (1, 10, 0.1))]
    assert heterogeneity_index(scaled) == pytest.approx(heterogeneity_index(m3), rel=1e-12)
    assert 0 < heterogeneity_index(m3) <= 1
    # nearly proportional maps: feasible target, but the result warns
    maps = [make_speed_map("a", f, u), make_speed_map("b", f, u * (1 + 1e-3 * (f / 25 - 0.5)))]
    U = _U(maps)
    e = np.zeros((2, 3))
    e[:, 0] = U[:, [5, 50]] @ np.array([100.0, 100.0])
    with pytest.warns(PlannerWarning, match="heterogeneity index"):
        res = plan_motion(maps, np.zeros((2, 3)), e)
    assert res.heterogeneity_index < HETEROGENEITY_WARN_BELOW
    assert any("heterogeneity" in w for w in res.warnings)
    assert res.condition > 1e3


def test_maps_on_different_grids_are_interpolated():
    f1 = np.geomspace(0.3, 25, 50)
    f2 = np.geomspace(0.5, 20, 37)
    u = lambda f, p: 1e-6 * (f / p) * np.exp(1 - f / p)  # noqa: E731
    maps = [make_speed_map("a", f1, u(f1, 2)), make_speed_map("b", f2, u(f2, 8))]
    e = np.array([[1e-3, 0, 0], [1e-3, 0, 0]])
    with pytest.warns(PlannerWarning, match="different frequency grids"):
        res = plan_motion(maps, np.zeros((2, 3)), e)
    assert all(0.5 <= p.frequency_Hz <= 20 for p in res.plan.phases)
    with pytest.raises(ValueError, match="do not share a frequency range"):
        plan_motion([make_speed_map("a", f1[:5], u(f1[:5], 2)), make_speed_map("b", f1[-5:], u(f1[-5:], 2))],
                    np.zeros((2, 3)), e)


def test_bad_inputs():
    maps = synthetic_speed_maps(2, F40)
    with pytest.raises(ValueError, match=r"\(2, 3\)"):
        plan_motion(maps, np.zeros((3, 3)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="directions"):
        plan_motion(maps, np.zeros((2, 3)), np.zeros((2, 3)), directions="diagonal")
    # nothing to do: empty plan
    res = plan_motion(maps, np.ones((2, 3)) * 1e-3, np.ones((2, 3)) * 1e-3)
    assert res.plan.n_phases == 0 and res.total_time_s == 0


def test_rounding_shortcut_equals_the_milp(case3):
    """Where the LP's phases rounded to whole cycles meet the tolerance, the shortcut's plan is as
    short as the MILP's own (gap 1e-4); a phase cap below the LP's active count still needs the MILP."""
    maps, starts, targets = case3
    wc = plan_motion(maps, starts, targets, whole_cycles=True, position_tol_m=10e-6)
    assert any(info["solver"] == "rounded lp" for info in wc.per_axis.values())
    import paddlebot.control.openloop.block as pl

    orig = pl.MIP_GAP
    try:
        pl.MIP_GAP = -1.0  # disable the shortcut (the block solver's copy; the MILP keeps its gap)
        ref = plan_motion(maps, starts, targets, whole_cycles=True, position_tol_m=10e-6)
    finally:
        pl.MIP_GAP = orig
    assert all(info["solver"] == "milp" for info in ref.per_axis.values())
    assert wc.total_time_s <= ref.total_time_s * (1 + 2e-4)
    assert wc.error_norms_m.max() <= 10e-6


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_positions_are_rejected(case3, bad):
    maps, starts, targets = case3
    t = targets.copy()
    t[1, 2] = bad
    with pytest.raises(ValueError, match="must be finite"):
        plan_motion(maps, starts, t)


def test_speed_map_errors_bound_the_position_error_and_can_exclude_frequencies(case3):
    maps, starts, targets = case3
    f = maps[0].frequency.values
    rel = np.where(f < 8.0, 0.01, 0.5)  # speeds known to 1 % below 8 Hz, to 50 % above
    with_err = [make_speed_map(m.attrs["robot"], f, m.values, np.abs(m.values) * rel) for m in maps]
    plain = plan_motion(maps, starts, targets)
    assert np.all(np.isnan(plain.position_error_bound_m))  # maps without estimates: unknown, not zero
    res = plan_motion(with_err, starts, targets, directions="signed-axes")
    # the bound is sum_p t_p err_i(f_p), phase by phase
    U = res.plan.speed_matrix(with_err)
    relp = np.where(np.array([p.frequency_Hz for p in res.plan.phases]) < 8.0, 0.01, 0.5)
    np.testing.assert_allclose(res.position_error_bound_m, (np.abs(U) * relp * res.plan.durations_s).sum(axis=1),
                               rtol=1e-12)
    assert "speed-map error bound" in res.summary_markdown()
    with pytest.warns(PlannerWarning, match="dropped"):
        strict = plan_motion(with_err, starts, targets, directions="signed-axes", max_speed_rel_error=0.05)
    assert all(p.frequency_Hz < 8.0 for p in strict.plan.phases)
    # only 1 %-accurate speeds are used: the bound is 1 % of each robot's gross travel
    np.testing.assert_allclose(strict.position_error_bound_m, 0.01 * strict.gross_travel_m, rtol=1e-9)
    assert any("dropped" in w and "error estimate exceeds 0.05" in w for w in strict.warnings)
    with pytest.raises(ValueError, match="max_speed_rel_error = 0.001: no frequency"):
        plan_motion(with_err, starts, targets, directions="signed-axes", max_speed_rel_error=1e-3)


def test_the_summary_says_what_the_speed_map_error_bound_covers_and_warns_when_it_exceeds_the_tolerance(case3):
    maps, starts, targets = case3
    f = maps[0].frequency.values
    for rel, exceeds in ((1e-7, False), (0.05, True)):  # gross travel ~ mm: bounds ~0.1 nm and ~50 um against 10 um
        res = plan_motion([make_speed_map(m.attrs["robot"], f, m.values, np.abs(m.values) * rel) for m in maps],
                          starts, targets)
        assert bool(res.position_error_bound_m.max() > 10e-6) is exceeds
        text = res.summary_markdown()
        assert ("not the transients at phase switches, a real robot's scatter from its model or tracker noise"
                in text)
        warned = [ln for ln in text.splitlines() if ln.startswith("- warning: the speed maps' error bound")]
        assert len(warned) == exceeds and ("**exceeds**" in text) is exceeds


def test_lp_memo_returns_the_same_answer_as_a_fresh_solve_and_a_copy():
    """control.lp memoises HiGHS on its exact inputs: a repeat gives what a solve gives, as a copy
    (mutating one answer does not change the next), and other inputs are solved anew."""
    from scipy.optimize import linprog

    from paddlebot.control.openloop import lp

    rng = np.random.default_rng(7)
    A, c = rng.uniform(0.1, 1.0, (3, 8)), rng.uniform(1.0, 2.0, 8)
    b = A @ rng.uniform(0.0, 1.0, 8)
    fresh = linprog(c, A_eq=A, b_eq=b, bounds=(0, None), method="highs")
    first = lp._linprog(c, A_eq=A, b_eq=b, bounds=(0, None), method="highs")
    first.x[:] = -1.0
    again = lp._linprog(c, A_eq=A, b_eq=b, bounds=(0, None), method="highs")
    np.testing.assert_array_equal(again.x, fresh.x)
    assert again.fun == fresh.fun
    other = lp._linprog(c, A_eq=A, b_eq=1.5 * b, bounds=(0, None), method="highs")
    assert other.fun == pytest.approx(1.5 * fresh.fun, rel=1e-9)


def _lattice_optimum(steps: np.ndarray, periods: np.ndarray, lo: int, hi: int, target: float,
                     weight: float) -> float:
    """Exact least ``sum n_k periods_k + weight |p - target|`` over whole cycles n_k >= 0 of signed
    lattice steps (units), ending at p in [lo, hi]: Dijkstra over the positions. Partial sums of an
    optimal multiset can be ordered to stay within [-max step, hi + max step], so that range is exact."""
    import heapq

    M = int(np.abs(steps).max())
    base, size = -M, hi + 2 * M + 1
    dist = np.full(size, np.inf)
    dist[-base] = 0.0
    heap = [(0.0, 0)]
    while heap:
        d, p = heapq.heappop(heap)
        if d > dist[p - base]:
            continue
        for s, c in zip(steps, periods):
            q = p + int(s)
            if base <= q < base + size and d + c < dist[q - base]:
                dist[q - base] = d + c
                heapq.heappush(heap, (d + c, q))
    ends = np.arange(lo, hi + 1)
    return float(np.min(dist[ends - base] + weight * np.abs(ends - target)))


def test_whole_cycle_milp_at_ten_robots_reaches_the_known_optimum():
    """10 robots, 100 drive columns, signed axes: each column moves one robot by a whole number of
    0.5 um lattice steps per cycle, so the whole-cycle problem splits into ten lattice shortest
    paths (exact by Dijkstra). The coarse steps (up to 20 um per cycle) exceed the 11.5 um band,
    so rounding the LP fails and the MILP must combine columns; its objective (time plus the
    centering term) must be within its stated relative gap of the exact optimum, and the LP bound
    printed beside it is the analytic sum of (e_i - band) / fastest speed_i."""
    from paddlebot.control.openloop.block import _CENTERING
    from paddlebot.control.openloop.lp import MIP_GAP

    rng = np.random.default_rng(7)
    n, F, q, tol = 10, 100, 0.5e-6, 10e-6
    band = tol / math.sqrt(3)
    f = np.geomspace(1.0, 25.0, F)
    owner = np.arange(F) % n
    m = rng.integers(3, 41, F)  # lattice steps per cycle of each column
    U = np.zeros((n, F))
    U[owner, np.arange(F)] = m * q * f
    maps = [make_speed_map(f"robot{i + 1}", f, U[i]) for i in range(n)]
    e = rng.uniform(0.5e-3, 1.5e-3, n)
    starts = np.zeros((n, 3))
    targets = np.column_stack([e, np.zeros(n), np.zeros(n)])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PlannerWarning)
        res = plan_motion(maps, starts, targets, directions="signed-axes", whole_cycles=True, position_tol_m=tol,
                          time_limit_s=60.0)
    info = res.per_axis["x"]
    assert info["solver"] == "milp" and info["status"] == "optimal"
    assert res.plan.is_whole_cycle and res.error_norms_m.max() <= tol * (1 + 1e-9)
    lb = float(np.sum((e - band) / U.max(axis=1)))
    assert res.lower_bound_s == pytest.approx(lb, rel=1e-9)
    assert "LP bound" in res.summary_markdown()
    w = _CENTERING * info["lp_objective"] / (n * band)  # the MILP's centering weight, s per m of error
    opt = 0.0
    for i in range(n):
        k = np.flatnonzero(owner == i)
        steps, per = np.concatenate([m[k], -m[k]]), np.tile(1.0 / f[k], 2)
        opt += _lattice_optimum(steps, per, math.ceil((e[i] - band) / q), math.floor((e[i] + band) / q), e[i] / q,
                                w * q)
    got = res.total_time_s + w * float(np.abs(res.errors_m[:, 0]).sum())
    assert opt * (1 - 1e-9) <= got <= opt * (1 + 2 * MIP_GAP)
    assert lb <= res.total_time_s


def test_infeasible_set_of_ten_names_the_two_robots_that_cannot_separate():
    """Ten robots, signed axes, robot7's map twice robot3's at every frequency: their relative
    position x7 - 2 x3 never changes, so targets that need it to change are infeasible, and the
    sparsest Farkas certificate names those two robots and the axis (not all ten), in one line."""
    f = np.geomspace(1.0, 25.0, 60)
    peaks = np.geomspace(1.5, 20.0, 10)
    U = np.array([2e-6 * (np.exp(-np.log(f / p) ** 2 / (2 * 0.35**2)) - 0.05) for p in peaks])
    U[6] = 2.0 * U[2]
    maps = [make_speed_map(f"robot{i + 1}", f, U[i]) for i in range(10)]
    starts = np.zeros((10, 3))
    targets = np.zeros((10, 3))
    targets[:, 1] = np.linspace(1.0, 2.0, 10) * 1e-3  # along y: x7 - 2 x3 must change
    with pytest.raises(InfeasiblePlanError) as ei:
        plan_motion(maps, starts, targets, directions="signed-axes", whole_cycles=True)
    err = ei.value
    assert sorted(err.robots) == ["robot3", "robot7"] and err.axis == "y"
    assert "\n" not in str(err) and "robot3" in str(err) and "robot7" in str(err)
    assert err.certificate["robot7"] / err.certificate["robot3"] == pytest.approx(-0.5, rel=1e-6)
