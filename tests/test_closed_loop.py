"""Closed-loop control on the paper's Sec 2.5 request with a coarse model.

The simulator runs at 16 links x 16 steps per stroke, one mesh (``accuracy = "fixed"``): ~6x cheaper
periods than the defaults, the same physics; maps, twin and plants all use it, so the tests check the
loop, not the mesh. Targets are the paper's (10-15 mm, ~76 h plans).
"""

from pathlib import Path

import numpy as np
import pytest

from paddlebot.cluster import dask_client
from paddlebot.control.closedloop.controller import ControllerSettings, run_closed_loop
from paddlebot.control.closedloop.estimator import Estimator
from paddlebot.control.closedloop.montecarlo import (
    Case,
    Problem,
    run_montecarlo,
    summarize,
    trial_plant,
    trial_seed,
)
from paddlebot.control.closedloop.plant import (
    ReplayMismatchError,
    ReplayPlant,
    SimulatedPlant,
    SystematicFactor,
    draw_true_robots,
)
from paddlebot.control.closedloop.twin import NominalTwin, transient_at
from paddlebot.control.openloop.plan import Phase
from paddlebot.control.openloop.request import load_plan_request, request_robots
from paddlebot.params import SolverSettings
from paddlebot.studies.speedmap import speed_map

ROOT = Path(__file__).resolve().parents[1]
COARSE = SolverSettings(accuracy="fixed", segments=16, steps_per_stroke=16)
TOL = 10e-6


@pytest.fixture(scope="module")
def problem(tmp_path_factory):
    req, configs = load_plan_request(ROOT / "examples" / "plans" / "paper_sec25_signed.toml")
    robots = request_robots(req, configs)
    f = np.geomspace(0.3, 25.0, 40)
    cache = tmp_path_factory.mktemp("cache")
    maps = [speed_map(r, f, settings=COARSE, client="serial", cache_dir=cache) for r in robots]
    pb = Problem(robots, maps, req.starts_m(), req.targets_m(), ControllerSettings(tolerance_m=TOL), solver=COARSE,
                 oracle_frequencies_Hz=f)
    pb.nominal_plan = pb.plan(maps)
    return pb


@pytest.fixture(scope="module")
def records(tmp_path_factory):
    return tmp_path_factory.mktemp("trials")


@pytest.fixture(scope="module")
def montecarlo(problem, records):
    with dask_client(workers=1) as client:
        return run_montecarlo(problem, [Case("scatter 20 %", 0.2)], trials=2, seed=0, client=client,
                              record_dir=records)


def test_an_interrupted_montecarlo_resumes_from_its_records(problem, montecarlo, records, monkeypatch):
    import dataclasses

    import paddlebot.control.closedloop.montecarlo as mc

    assert len(list(records.glob("trial_*.json"))) == 2
    monkeypatch.setattr(mc, "run_trial", lambda *a, **k: pytest.fail("a recorded trial was run again"))
    again = run_montecarlo(problem, [Case("scatter 20 %", 0.2)], trials=2, seed=0, record_dir=records)
    for name in ("closed_error", "open_error", "closed_time", "oracle_time", "status", "steps"):
        np.testing.assert_array_equal(again[name].values, montecarlo[name].values)
    # another problem (targets moved 1 um) reads none of them: its trial runs (here: the stub above)
    other = dataclasses.replace(problem, targets_m=problem.targets_m + 1e-6)
    with pytest.raises(pytest.fail.Exception, match="run again"):
        run_montecarlo(other, [Case("scatter 20 %", 0.2)], trials=1, seed=0, record_dir=records)


def test_zero_scatter_and_noise_reproduce_the_open_loop_plan(problem):
    plant = SimulatedPlant(problem.robots, problem.starts_m, noise_m=0.0, settings=COARSE)
    res = run_closed_loop(plant, problem.robots, problem.maps, problem.targets_m,
                          ControllerSettings(tolerance_m=TOL, noise_m=1e-9), solver=COARSE)
    # the first plan is the open-loop plan, and the loop starts by playing (a probe of) its first phase
    assert res.first_plan.plan.phases == problem.nominal_plan.plan.phases
    first, ref = res.executed.phases[0], problem.nominal_plan.plan.phases[0]
    assert (first.axis, first.frequency_Hz) == (ref.axis, ref.frequency_Hz) and first.n_cycles <= ref.n_cycles
    assert res.converged
    # the model's own robots: the open-loop plan misses by the switch transients (~55-65 um), the loop
    # ends within half the tolerance (its stop rule) and spends at most 5 % more time
    assert np.all(res.true_errors_m() <= 0.5 * TOL)
    assert res.total_time_s <= 1.05 * problem.nominal_plan.total_time_s
    # noiseless frames: the estimate is the truth to a nanometre
    np.testing.assert_allclose(res.estimated_final_m, res.dataset.true_position.isel(point=-1).values, atol=1e-9)


def test_a_constant_speed_scale_per_robot_is_learned(problem):
    scale = np.array([0.7, 1.3, 1.8])
    plant = SimulatedPlant(problem.robots, problem.starts_m, noise_m=2e-6, settings=COARSE, seed=3)
    plant.factors = [SystematicFactor(c=np.log(k), a=0.0, period=1.0, phase=0.0, f_lo_Hz=0.3, f_hi_Hz=25.0)
                     for k in scale]
    est = Estimator(problem.maps, 2e-6)
    twin = NominalTwin(problem.robots, COARSE, problem.maps)
    est.initial(plant.initial().position_m)
    f = problem.maps[0].frequency.values
    visited = f[[3, 12, 20, 27, 35]]  # 0.42 ... 16.6 Hz
    t = 0.0
    for fk, axis in zip(visited, ("x", "-y", "z", "-x", "y")):
        ph = Phase(axis=axis, frequency_Hz=float(fk), n_cycles=int(round(3600 * fk)))
        obs = plant.apply(ph)
        at, total = twin.advance(ph, (obs.time_s - t) * fk)
        est.update(ph.axis_vector, fk, t, ph.duration_s, obs.time_s, obs.position_m, at, total)
        t += ph.duration_s
    for i, k in enumerate(scale):
        m = est.speed[i]
        # at the visited frequencies: an hour of frames at 0.1 Hz, 2 um noise -> the speed to ~0.1 nm/s
        # (0.5 % of robot 2's slowest, 0.02 um/s at 16.6 Hz)
        np.testing.assert_allclose(m.posterior(visited)[0], k * m.nominal(visited), rtol=5e-3, atol=0.3e-9)
        # between them the scale/shift basis carries it (a constant is in its span): within 2 % of the
        # robot's top speed (the prior allowed 50 %)
        between = f[[8, 16, 24, 31]]
        top = k * np.max(np.abs(m.u_nom))
        np.testing.assert_allclose(m.posterior(between)[0], k * m.nominal(between), rtol=0, atol=0.02 * top)
    # the position estimate follows the truth to a few um
    assert np.max(np.abs(est.positions_m - plant.true_positions_m)) < 3e-6


def test_montecarlo_case_meets_the_target(problem, montecarlo):
    ds = montecarlo
    row = next(r for r in summarize(ds) if r["loop"] == "closed" and r["robot"] == "all")
    # 20 % scatter in stiffness, magnetization and disk friction, 2 um noise: every robot within 10 um
    assert row["all_within_tol"] == 1.0 and np.all(ds.status.values == "converged")
    # ... in at most 1.3 x the time of the plan made on the true robots' own speed maps (the time
    # against the nominal plan is the true robots' business: their best plans take 0.5-1.9 x it; the
    # loop's own cost, probes, extra switches and the end game, was 2-19 % over 8 seeds)
    assert np.all(ds.closed_time.values <= 1.3 * ds.oracle_time.values)
    # open loop on the same robots misses by a hundred um or more (mm, mostly)
    assert np.all(ds.open_error.max("robot").values > 100e-6)
    assert np.all(ds.closed_error.values < ds.open_error.values)


def test_replay_gives_the_same_decisions(problem, montecarlo, tmp_path):
    plant = trial_plant(problem, Case("scatter 20 %", 0.2), trial_seed(0, 0, 0))
    first = run_closed_loop(plant, problem.robots, problem.maps, problem.targets_m, problem.controller, solver=COARSE)
    # the trial ran on a dask worker in the Monte Carlo gives the same numbers here
    np.testing.assert_array_equal(first.true_errors_m(), montecarlo.closed_error.isel(case=0, trial=0).values)
    files = plant.write_log(tmp_path)
    replay = ReplayPlant(files["phase_table"], files["positions"])
    again = run_closed_loop(replay, problem.robots, problem.maps, problem.targets_m, problem.controller, solver=COARSE)
    assert again.executed.phases == first.executed.phases and again.status == first.status
    np.testing.assert_array_equal(again.dataset.estimate.values, first.dataset.estimate.values)
    with pytest.raises(ReplayMismatchError, match="phase 0"):
        ReplayPlant(files["phase_table"], files["positions"]).apply(Phase(axis="x", frequency_Hz=1.0, n_cycles=3))


def test_the_workspace_box_is_respected(problem):
    lo = np.array([-1e-3, -1e-3, -1e-3])
    hi = np.array([8e-3, 16e-3, 16e-3])  # the nominal plan runs to y = 39 mm: the box forbids it
    plant = SimulatedPlant(problem.robots, problem.starts_m, noise_m=2e-6, scatter=0.2, settings=COARSE, seed=0)
    res = run_closed_loop(plant, problem.robots, problem.maps, problem.targets_m,
                          ControllerSettings(tolerance_m=TOL, workspace_m=(tuple(lo), tuple(hi))), solver=COARSE)
    true = res.dataset.true_position.values
    assert np.all(true >= lo) and np.all(true <= hi)  # never outside, true positions included
    # the phases are played in an order (and cut) that keeps inside, and the loop still gets there
    assert res.converged and np.all(res.true_errors_m() <= TOL)
    assert true[:, :, 1].max() > 15e-3  # the box did bind


def test_fabrication_scatter_is_lognormal_around_the_nominal(problem):
    robots = draw_true_robots([problem.robots[0]] * 4000, 0.2, np.random.default_rng(0))
    E = np.array([r.cilium.youngs_modulus_Pa for r in robots]) / problem.robots[0].cilium.youngs_modulus_Pa
    # median 1 and coefficient of variation 0.2: standard errors ~0.004 and ~0.003 for 4000 draws
    assert abs(np.median(E) - 1.0) < 0.015
    assert abs(np.std(E) / np.mean(E) - 0.2) < 0.012
    assert np.all(np.array([r.disk.radius_m for r in robots]) == problem.robots[0].disk.radius_m)


def test_systematic_factor_stays_in_its_range():
    rng = np.random.default_rng(1)
    f = np.geomspace(0.01, 1000.0, 2001)
    for _ in range(50):
        k = SystematicFactor.draw(rng, 0.6, 2.0)(f)
        assert k.min() >= 0.6 - 1e-12 and k.max() <= 2.0 + 1e-12
        assert np.max(np.abs(np.diff(np.log(k)))) < 0.01  # smooth: < 1 % between neighbours 0.005 decades apart


def test_the_twin_caches_runs_exactly_by_the_state_they_start_from(problem):
    # a sequence with runs too short to reach their orbit (2 and 5 cycles): predicted, predicted again in
    # part, then played, it gives bit for bit what a set that only plays it gives, and every played run
    # comes from the cache (the twin predicts an end-game plan, then plays it)
    robots = problem.robots[:2]
    grid = problem.maps[0].frequency.values
    seq = [Phase(axis="x", frequency_Hz=float(grid[k]), n_cycles=n) for k, n in ((10, 60), (30, 2), (20, 5), (36, 40))]
    cached, fresh = NominalTwin(robots, COARSE, problem.maps[:2]), NominalTwin(robots, COARSE, problem.maps[:2])
    predicted = cached.predict(seq)
    np.testing.assert_array_equal(cached.predict(seq[:2]), predicted[:2])
    calls = []
    advance = cached._advance
    cached._advance = lambda *a: calls.append(a) or advance(*a)
    off_orbit = 0
    for p, ph in enumerate(seq):
        a, b = cached.play(ph), fresh.play(ph)
        for i in range(len(robots)):
            assert np.array_equal(a[i].y, b[i].y) and a[i].displacement_m == b[i].displacement_m
            assert predicted[p, i] == transient_at(b[i], np.array([b[i].n_cycles]))[0]
            off_orbit += not b[i].ends_on_orbit
    assert not calls  # nothing simulated twice
    assert off_orbit >= 2  # the short runs did stop off their orbit (their successors start off it)


def test_the_twin_marches_on_the_coarser_mesh_the_controller_asks_for():
    from paddlebot.control.closedloop.controller import _twin_settings

    s = _twin_settings(SolverSettings(), 32, 16)
    assert (s.segments, s.steps_per_stroke) == (32, 16)
    assert _twin_settings(COARSE, 32, 16) == COARSE  # never finer than the solver's own
    assert _twin_settings(None, None, None) == SolverSettings()


@pytest.mark.long  # five robots' probes and end game on the coarse model: ~25 s of CPU (beyond CI's budget)
def test_five_robots_reach_their_targets_in_closed_loop(tmp_path):
    """The five robots of examples/plans/five_robots_live.toml, 0.3-0.45 mm moves (seeded) on 8 frequencies,
    10 % scatter and 2 um noise: every robot within the tolerance (the phase cap five per axis; the end
    game's 3 Hz floor gives way where its plan cannot promise the tolerance: ControllerSettings.end_game_floor_check)."""
    req, configs = load_plan_request(ROOT / "examples" / "plans" / "five_robots_live.toml")
    robots = request_robots(req, configs)
    f = np.geomspace(0.3, 25.0, 8)
    maps = [speed_map(r, f, settings=COARSE, client="serial", cache_dir=tmp_path) for r in robots]
    rng = np.random.default_rng(0)
    moves = rng.normal(size=(5, 3))
    moves *= rng.uniform(0.3e-3, 0.45e-3, (5, 1)) / np.linalg.norm(moves, axis=1, keepdims=True)
    starts = req.starts_m()
    plant = SimulatedPlant(robots, starts, scatter=0.1, noise_m=2e-6, settings=COARSE, seed=0)
    res = run_closed_loop(plant, robots, maps, starts + moves, ControllerSettings(tolerance_m=TOL, max_phases=5),
                          solver=COARSE)
    assert res.converged and np.all(res.true_errors_m() <= TOL), (res.status, res.true_errors_m())
