"""The fastest-design search: restarts with growing populations on a multimodal landscape, the
evaluation budget, resume from the sweep stores, today's single run as the default, and the
finalists re-ranked on the final maps."""

from __future__ import annotations

import json
import math
import os
import sys
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from paddlebot.design import single
from paddlebot.design.evaluate import Evaluated, evaluate_designs
from paddlebot.design.single import fastest_design
from paddlebot.design.space import DesignSpace, Drive, Search
from paddlebot.params import SolverSettings, get_dotted, set_dotted
from paddlebot.testing import SyntheticPoint

VARY = {"disk.radius_m": (5e-6, 30e-6), "disk.time_constant_s": (0.01, 1.0), "cilium.magnetized_length_m": (2.5e-6, 20e-6)}
PEAK_U = np.array([0.62, 0.37, 0.71])  # the global maximum, in unit-cube coordinates
PEAK_M_S = 10e-6
SCALE = 3.0  # x = SCALE (u - PEAK_U): 3 Rastrigin wells per coordinate, 27 local maxima in the cube


def rastrigin_speed(u: np.ndarray) -> float:
    """10 um/s / (1 + R(x)), R the Rastrigin function (0 at x = 0). Its local maxima lie near the
    integer points x; every one but the global has R >= 0.99 (<= 5.03 um/s), and a speed within 1 %
    of the peak (R <= 0.0101) lies within 0.0024 of PEAK_U in every coordinate."""
    x = SCALE * (np.asarray(u, float) - PEAK_U)
    R = float(np.sum(x ** 2 + 10.0 * (1.0 - np.cos(2.0 * np.pi * x))))
    return PEAK_M_S / (1.0 + R)


@dataclass
class RastriginPoint:
    """A point function (like :class:`~paddlebot.testing.SyntheticPoint`) whose speed is
    :func:`rastrigin_speed` of the design's unit-cube point, the same at every frequency and solver
    setting, the tip always within the margin. ``marker_dir``: one file per call (counts them);
    ``stop_after``: raise KeyboardInterrupt once that many markers exist (a killed run);
    ``dip``: final maps only — designs within 0.03 of PEAK_U run at ``dip`` times the speed."""

    space: DesignSpace
    marker_dir: str | None = None
    stop_after: int | None = None
    dip: float | None = None

    def __call__(self, robot: Any, field: Any, settings: Any) -> dict[str, Any]:
        if self.marker_dir:
            if self.stop_after is not None and len(list(Path(self.marker_dir).glob("*.json"))) >= self.stop_after:
                raise KeyboardInterrupt
            (Path(self.marker_dir) / f"{uuid.uuid4().hex}.json").write_text(json.dumps({"pid": os.getpid()}))
        u = self.space.encode({k: max(float(get_dotted(robot, k)), lo) for k, (lo, _) in self.space.vary.items()})
        speed = rastrigin_speed(u)
        if self.dip is not None and np.max(np.abs(u - PEAK_U)) < 0.03:
            speed *= self.dip
        return {"mean_speed_m_s": speed, "tip_swing_deg": 60.0, "tip_angle_min_deg": 60.0, "tip_angle_max_deg": 120.0,
                "disk_angle_min_deg": robot.disk.stop_min_deg, "disk_angle_max_deg": robot.disk.stop_max_deg,
                "residual": 1e-9, "speed_change": 1e-7, "periods": 3, "method": "synthetic"}


def direct_evaluate(space: DesignSpace, designs: list[dict[str, float]], *, point_fn: Any = None,
                    **kw: Any) -> Evaluated:
    """:func:`evaluate_designs` without the sweep stores (the same point calls, input limits and tip
    check): each store costs ~0.25 s to write, and the convergence runs take ~100 generations each.
    ``test_an_interrupted_restarted_search_resumes_from_the_stores`` checks it against the stores."""
    f = space.drive.frequencies()
    n = len(designs)
    U, tmin, tmax = (np.full((n, f.size), np.nan) for _ in range(3))
    reasons = [space.input_violation(d) for d in designs]
    for i, d in enumerate(designs):
        if reasons[i] is None:
            robot = set_dotted(space.robot, d)
            for j, fj in enumerate(f):
                r = point_fn(robot, space.drive.field().model_copy(update={"frequency_Hz": float(fj)}), space.solver)
                U[i, j], tmin[i, j], tmax[i, j] = r["mean_speed_m_s"], r["tip_angle_min_deg"], r["tip_angle_max_deg"]
            if not space.tip_ok(tmin[i], tmax[i]).all():
                reasons[i] = "tip leaves the margin"
    return Evaluated(list(designs), f, U, np.zeros_like(U), tmin, tmax, reasons)


@pytest.fixture
def in_memory(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(single, "evaluate_designs", direct_evaluate)


def _space(**search: Any) -> DesignSpace:
    """6 members (a small population); restarts end after 10 generations without a 0.1 % gain (the
    default 30 is for the real landscape's longer plateaus, docs/design.md)."""
    s: dict[str, Any] = {"library_size": 12, "single_popsize": 2, "single_maxiter": 1000, "single_stall": 10, **search}
    return DesignSpace(vary=VARY, drive=Drive(frequency_min_Hz=1.0, frequency_max_Hz=10.0, frequency_count=2),
                       search=Search(**s))


def _run(space: DesignSpace, **kw: Any) -> single.SingleDesign:
    p = RastriginPoint(space)
    return fastest_design(space, point_fn=p, final_point_fn=kw.pop("final_point_fn", p), **kw)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_restarted_search_finds_the_global_maximum_of_a_multimodal_landscape(in_memory, seed):
    """Budget 1500, populations 6, 12, 24, ...: within 1 % of the peak (only the global well
    exceeds 5.03 um/s) and within 0.01 of it in every unit-cube coordinate, from every seed."""
    space = _space(seed=seed, single_budget=1500)
    best = _run(space)
    assert best.evaluations == 1500 and len(best.restarts) >= 2
    assert best.speed_m_s >= 0.99 * PEAK_M_S
    assert np.max(np.abs(space.encode(best.values) - PEAK_U)) < 0.01
    assert best.valid_final is None


def test_one_run_with_the_same_small_population_misses_the_peak_on_some_seed(in_memory):
    """The restarts are what find it: one run of 6 members for up to the same 1500 designs (249
    generations) stops short of 1 % of the peak on seeds 2 and 3 (6.3 and 6.2 um/s): its members
    collapse onto one point on the flank of the well, and scipy's convergence test (every member
    alike) ends it there. Deterministic: seeded."""
    speeds = []
    for seed in range(4):
        best = _run(_space(seed=seed, single_maxiter=1500 // 6 - 1))
        assert best.evaluations <= 1500 and len(best.restarts) == 1
        speeds.append(best.speed_m_s)
    assert sum(v < 0.99 * PEAK_M_S for v in speeds) >= 1


@pytest.mark.parametrize("budget", [4, 6, 100, 157])
def test_the_budget_is_respected_exactly(in_memory, budget):
    """Designs evaluated == budget, the last generation (or the first population) cut to it; every
    restart logs its population and the designs used."""
    lines: list[str] = []
    best = _run(_space(single_budget=budget, single_stall=3), log=lines.append)
    assert best.evaluations == budget == len(best.history) == len(best.evaluated.values)
    assert sum(r["designs"] for r in best.restarts) == budget
    assert best.restarts[-1]["ended"] == "budget"
    assert [r["population"] for r in best.restarts] == [6 * 2 ** k for k in range(len(best.restarts))]
    assert lines[-1].startswith("fastest design: final maps") or f"{budget}/{budget} designs" in lines[-1]
    assert any(f"{budget}/{budget} designs" in m for m in lines)
    if budget >= 100:
        assert len(best.restarts) >= 2 and any("restart 1 (population 12), generation 0" in m for m in lines)
        assert all(r["ended"] == "stalled" for r in best.restarts[:-1])


def test_a_restart_can_start_from_the_best_design_so_far(in_memory):
    """single_restart_with_best: each restart's first member is the best design before it (off by
    default: it pulls the restarts back into that design's well, docs/design.md)."""
    for with_best in (False, True):
        best = _run(_space(single_budget=60, single_stall=2, single_restart_with_best=with_best))
        assert len(best.restarts) >= 2
        first = best.restarts[0]["designs"]
        J = [-h["speed_um_s"] for h in best.history[:first]]
        top = best.evaluated.values[int(np.nanargmin(J))]
        assert (best.evaluated.values[first] == top) is with_best


def test_the_finalists_are_re_ranked_on_the_final_maps(in_memory):
    """The search maps' best design is slower on the final maps (a dip there): of the three distinct
    best designs simulated again, the fastest valid one on the final maps is returned."""
    space = _space(seed=0, single_budget=600)
    best = _run(space, final_point_fn=RastriginPoint(space, dip=0.2))
    fin = best.finalists
    assert len(fin) == 3
    us = [space.encode(c["values"]) for c in fin]
    assert all(np.max(np.abs(a - b)) >= 0.05 for i, a in enumerate(us) for b in us[:i])  # distinct
    assert [c["search_speed_m_s"] for c in fin] == sorted((c["search_speed_m_s"] for c in fin), reverse=True)
    assert fin[0]["search_speed_m_s"] > 0.99 * PEAK_M_S and fin[0]["speed_m_s"] < 0.21 * PEAK_M_S
    w = max(range(3), key=lambda j: fin[j]["speed_m_s"])
    assert w > 0 and best.values == fin[w]["values"] and best.speed_m_s == fin[w]["speed_m_s"]
    assert best.search_speed_m_s == fin[w]["search_speed_m_s"] < fin[0]["search_speed_m_s"]
    # one finalist: the search maps' best, as before the re-ranking
    one = _run(space.model_copy(update={"search": space.search.model_copy(update={"single_finalists": 1})}),
               final_point_fn=RastriginPoint(space, dip=0.2))
    assert one.values == fin[0]["values"] and one.speed_m_s == pytest.approx(fin[0]["speed_m_s"])


def test_an_interrupted_restarted_search_resumes_from_the_stores(tmp_path):
    """Each generation is one store: a re-run replays them (no new simulation), and a run killed
    part-way resumes, computing only what the first did not store; the result equals the one
    without stores (:func:`direct_evaluate`)."""
    space = _space(single_budget=40, single_stall=2)
    kw: dict[str, Any] = {"client": "serial", "cache_dir": tmp_path / "c"}
    first, second, third = (tmp_path / n for n in ("m1", "m2", "m3"))
    for p in (first, second, third):
        p.mkdir()
    a = fastest_design(space, point_fn=RastriginPoint(space, str(first)), final_point_fn=RastriginPoint(space), **kw)
    n_clean = len(list(first.glob("*.json")))
    assert a.evaluations == 40 and len(a.restarts) >= 2 and n_clean == 2 * 40  # 2 frequencies per design
    b = fastest_design(space, point_fn=RastriginPoint(space, str(second)),
                       final_point_fn=RastriginPoint(space, str(second)), **kw)
    assert not list(second.glob("*.json"))  # the replay simulates nothing new, final maps included
    assert b.values == a.values and b.speed_m_s == a.speed_m_s and b.restarts == a.restarts
    # killed after 30 points, then resumed on the same stores
    kw["cache_dir"] = tmp_path / "c2"
    with pytest.raises(KeyboardInterrupt):
        fastest_design(space, point_fn=RastriginPoint(space, str(third), stop_after=30),
                       final_point_fn=RastriginPoint(space), **kw)
    done = len(list(third.glob("*.json")))
    resumed = tmp_path / "m4"
    resumed.mkdir()
    c = fastest_design(space, point_fn=RastriginPoint(space, str(resumed)), final_point_fn=RastriginPoint(space), **kw)
    assert len(list(resumed.glob("*.json"))) <= n_clean - done + 2 * 12  # at most one generation in flight lost
    assert c.values == a.values and c.speed_m_s == a.speed_m_s
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(single, "evaluate_designs", direct_evaluate)
        d = _run(space)
    assert d.values == a.values and d.speed_m_s == pytest.approx(a.speed_m_s, rel=1e-12)


def test_without_a_budget_the_search_is_the_single_run_of_before():
    """search.single_budget = None: one differential-evolution run of single_maxiter generations,
    the same designs and speeds as the code before the restarts (numbers recorded from it, on
    SyntheticPoint), with and without a library seeding the population."""
    import tempfile

    space = DesignSpace(vary=VARY, drive=Drive(frequency_min_Hz=1.0, frequency_max_Hz=10.0, frequency_count=3),
                        search=Search(library_size=12, single_popsize=2, single_maxiter=3, seed=1),
                        solver=SolverSettings(accuracy="fixed", segments=24, steps_per_stroke=24))  # the search's then
    before = {
        None: ({"disk.radius_m": 9.565316136051433e-06, "disk.time_constant_s": 0.23554674752893273,
                "cilium.magnetized_length_m": 6.291621591052371e-06}, 5.209032129159571e-07, 3.850949297874674, 20),
        "lib": ({"disk.radius_m": 2.9955746562567534e-05, "disk.time_constant_s": 0.201715013287067,
                 "cilium.magnetized_length_m": 4.071212990737967e-06}, 1.5613353474729925e-06, 11.874221628208499, 19),
    }
    with tempfile.TemporaryDirectory() as d:
        kw: dict[str, Any] = {"client": "serial", "cache_dir": d, "point_fn": SyntheticPoint(),
                              "final_point_fn": SyntheticPoint()}
        lib = evaluate_designs(space, [space.decode(u) for u in np.random.default_rng(5).random((5, 3))], client="serial",
                               cache_dir=d, point_fn=SyntheticPoint())
        for key, library in ((None, None), ("lib", lib)):
            values, speed, history_sum, n_valid = before[key]
            best = fastest_design(space, library=library, **kw)
            assert best.evaluations == 24 and len(best.restarts) == 1 and best.restarts[0]["ended"] == "maxiter"
            for k, v in values.items():
                assert best.values[k] == pytest.approx(v, rel=1e-12, abs=0.0)
            assert best.speed_m_s == pytest.approx(speed, rel=1e-12)
            assert math.fsum(np.nan_to_num([h["speed_um_s"] for h in best.history])) == pytest.approx(history_sum, rel=1e-12)
            assert sum(h["valid"] for h in best.history) == n_valid


def _one_well(u: np.ndarray) -> float:
    """The global well of :func:`rastrigin_speed` alone: 10 um/s / (1 + 9 |u - PEAK_U|^2)."""
    return PEAK_M_S / (1.0 + float(np.sum((SCALE * (np.asarray(u, float) - PEAK_U)) ** 2)))


def test_restarted_cma_es_keeps_the_budget_and_converges_on_one_well(in_memory, monkeypatch):
    """search.single_optimiser = "cma" (IPOP-CMA-ES, the cma package): the same budget accounting
    and growing populations as the differential evolution, each generation one batch; on a
    landscape of one well the first run ends (stalled: no 0.1 % gain in 10 generations) within
    0.01 of its peak in every unit-cube coordinate. (On the 27-well landscape above CMA-ES at these
    populations ends in side wells: docs/design.md, the optimiser's choice.)"""
    monkeypatch.setattr(sys.modules[__name__], "rastrigin_speed", _one_well)
    space = _space(seed=0, single_budget=200, single_optimiser="cma")
    best = _run(space)
    assert best.evaluations == 200 == sum(r["designs"] for r in best.restarts)
    assert [r["population"] for r in best.restarts] == [6 * 2 ** k for k in range(len(best.restarts))]
    assert len(best.restarts) >= 2 and best.restarts[0]["ended"] in ("stalled", "converged (tolx)")
    assert best.restarts[-1]["ended"] == "budget"
    assert np.max(np.abs(space.encode(best.values) - PEAK_U)) < 0.01
    assert best.speed_m_s == pytest.approx(PEAK_M_S, rel=1e-3)


def test_the_search_explores_at_screening_accuracy_and_re_checks_the_finalists_controlled(in_memory):
    """The design space's default solver is the screening accuracy; the finalists (and the best
    one's disk-less twin) are simulated again with the error-controlled settings, nothing else."""
    seen: list[tuple[str, float]] = []

    class Recording(RastriginPoint):
        def __call__(self, robot: Any, field: Any, settings: Any) -> dict[str, Any]:
            seen.append((settings.accuracy, float(robot.disk.radius_m)))
            return super().__call__(robot, field, settings)

    space = _space(seed=0, single_budget=120, single_optimiser="cma")
    assert space.solver.accuracy == "screening" and DesignSpace().solver.accuracy == "screening"
    p = Recording(space)
    best = fastest_design(space, point_fn=p, final_point_fn=p)
    n_f = space.drive.frequencies().size
    search = [a for a, _ in seen[: 120 * n_f]]
    final = seen[120 * n_f:]
    assert set(search) == {"screening"}
    assert {a for a, _ in final} == {"controlled"} and len(final) == (len(best.finalists) + 1) * n_f
    assert sum(r == 0.0 for _, r in final) == n_f  # the disk-less twin of the first finalist


@pytest.mark.parametrize("value, ok", [("cma", True), ("de", True), ("nelder-mead", False), (3, False)])
def test_the_optimiser_key_is_validated(value, ok):
    """search.single_optimiser: "de" or "cma"; anything else is refused with the allowed values."""
    import pydantic

    if ok:
        assert Search(single_optimiser=value).single_optimiser == value
    else:
        with pytest.raises(pydantic.ValidationError, match=r"single_optimiser\n  Input should be 'de' or 'cma'"):
            Search(single_optimiser=value)


def test_with_a_margin_the_search_reaches_the_bounds_exactly(in_memory, monkeypatch):
    """search.single_margin: the optimisers move in the widened cube and a point outside it is
    clipped onto the face, so a speed growing toward a corner is maximised on the bounds themselves
    (their designs evaluated clipped, the budget exact); in the cube itself (margin 0) differential
    evolution's members never land on a bound exactly."""
    monkeypatch.setattr(sys.modules[__name__], "rastrigin_speed", lambda u: PEAK_M_S * float(np.mean(u)))
    on_bound = {}
    for margin in (0.0, 0.1):
        best = _run(_space(seed=0, single_budget=150, single_margin=margin))
        us = np.array([_space().encode(v) for v in best.evaluated.values])
        assert best.evaluations == 150 and np.all((us >= 0.0) & (us <= 1.0))
        on_bound[margin] = int(np.sum((us == 0.0) | (us == 1.0)))
        if margin:
            assert np.allclose(_space().encode(best.values), 1.0, rtol=0.0, atol=1e-12)
    assert on_bound[0.0] == 0 and on_bound[0.1] > 50
