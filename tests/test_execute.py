"""Plan execution by simulation: the smart (periodic-orbit) executor equals brute-force marching."""

from pathlib import Path

import numpy as np
import pytest

from paddlebot.configfiles import load_robot
from paddlebot.control.openloop.execute import execute
from paddlebot.control.openloop.plan import Phase, Plan

ROBOTS = Path(__file__).resolve().parents[1] / "examples" / "robots"


def test_smart_execution_equals_brute_force_marching():
    robots = [load_robot(ROBOTS / "robot1.toml"), load_robot(ROBOTS / "robot3.toml")]
    plan = Plan(robots=[r.name for r in robots], phases=[
        Phase(axis="x", frequency_Hz=0.7, n_cycles=20),
        Phase(axis="y", frequency_Hz=10.0, n_cycles=250),
        Phase(axis="x", frequency_Hz=3.0, n_cycles=60),
    ])
    starts = np.array([[0.0, 1e-3, 0.0], [1e-3, 3e-3, 0.0]])
    smart = execute(plan, robots, starts, mode="smart")
    brute = execute(plan, robots, starts, mode="brute")
    travel = np.abs(brute.dataset.phase_displacement.values)
    diff = np.abs(smart.dataset.phase_displacement.values - brute.dataset.phase_displacement.values)
    # the orbit takes over once the state is within 1e-5 of the swing (the neglected transient is
    # below 1e-4 of the phase's travel), or a geometric tail is summed to tail_tol_m = 1 nm (measured
    # within 2 tolerances: execute._tail_converged)
    assert np.all(diff <= 1e-4 * travel + 2e-9)
    np.testing.assert_allclose(smart.final_positions_m, brute.final_positions_m, rtol=0, atol=3e-9)
    # it is smart: some phases were mostly advanced along the orbit
    assert (smart.dataset.cycles_simulated.values < np.array([20, 250, 60])).all()
    # positions move along the phase axes only
    d = np.diff(brute.dataset.position.values, axis=1)
    assert np.all(d[:, 0, 1:] == 0) and np.all(d[:, 1, [0, 2]] == 0)


def test_execute_rejects_mismatched_robots_and_continuous_plans():
    r1 = load_robot(ROBOTS / "robot1.toml")
    plan = Plan(robots=["robot1"], phases=[Phase(axis="x", frequency_Hz=1.0, duration_s=2.5)])
    with pytest.raises(ValueError, match="whole-cycle"):
        execute(plan, [r1], np.zeros((1, 3)))
    with pytest.raises(ValueError, match="do not match"):
        execute(Plan(robots=["other"], phases=[]), [r1], np.zeros((1, 3)))


def test_summed_tail_and_its_end_state_match_marching():
    """A switch to 25 Hz decays over ~100 cycles (ratio 0.96 per cycle): the smart run sums the tail
    well before the orbit is reached, to its tolerance, and extrapolates the state it ends in; a run
    resized to another length agrees with a fresh one."""
    from paddlebot.control.openloop.execute import advance
    from paddlebot.params import Field, SolverSettings
    from paddlebot.solver.periodic import solve_orbit

    robot, s = load_robot(ROBOTS / "robot1.toml"), SolverSettings()
    y0 = solve_orbit(robot, Field(frequency_Hz=3.0), s)[1].y0
    solved = solve_orbit(robot, Field(frequency_Hz=25.0), s)
    field = Field(frequency_Hz=25.0)
    for n in (90, 300):
        smart = advance(robot, field, s, y0, n, solved=solved, correction_m=0.0)
        brute = advance(robot, field, s, y0, n, mode="brute", solved=solved, correction_m=0.0)
        assert smart.tail_ratio > 0 and smart.cycles_simulated < n / 2  # the tail was summed early
        assert abs(smart.displacement_m - brute.displacement_m) < 2e-9  # tail_tol_m = 1 nm (2 allowed)
        # the state it ends in: the orbit's plus the decayed deviation, as marching gives it
        swing = solved[1].swing_rad
        assert np.max(np.abs(smart.y - brute.y)) < 1e-3 * swing
        assert smart.ends_on_orbit == (np.max(np.abs(brute.y - solved[1].y0)) < 1e-5 * swing) or n == 90
    resized = advance(robot, field, s, y0, 90, solved=solved, correction_m=0.0).resized(300)
    fresh = advance(robot, field, s, y0, 300, solved=solved, correction_m=0.0)
    assert abs(resized.displacement_m - fresh.displacement_m) < 2e-9
    assert np.max(np.abs(resized.y - fresh.y)) < 1e-3 * solved[1].swing_rad


@pytest.mark.parametrize("r1, r2, a2", [(0.96, 0.8, 0.5), (0.9, 0.6, -2.0), (0.99, 0.95, 0.3), (0.7, 0.69, 1.0)])
def test_tail_rule_stops_within_its_tolerance_on_two_decaying_modes(r1, r2, a2):
    """Per-cycle excess displacements of two modes, dev_k = a1 r1^k + a2 r2^k (m): the single-mode
    estimates of the phase's total are taken only once the Aitken bound says they are within
    tail_tol_m, and then they are (here within 2 tolerances, as on the simulated switches)."""
    from paddlebot.control.openloop.execute import _tail_converged

    n, tol = 2000, 1e-9
    k = np.arange(n)
    dev = 1e-7 * r1**k + a2 * 1e-7 * r2**k
    true = dev.sum()
    est, total, stopped = [], 0.0, None
    for c in range(1, n):
        total += dev[c - 1]
        r, rest = dev[c - 1] / dev[c - 2] if c > 1 else 0.0, n - c
        if not 0.0 < r < 1.0:
            est.clear()
            continue
        est.append(total + dev[c - 1] * r * (1.0 - r**rest) / (1.0 - r))
        if _tail_converged(est, tol):
            stopped = c
            break
    assert stopped is not None and stopped < n // 2
    assert abs(est[-1] - true) < 2 * tol


def test_a_robot_whose_integration_diverges_is_reported_not_raised(monkeypatch, tmp_path):
    """A robot that diverges in phase 1 keeps its phase-0 displacement, NaN from phase 1 on, and the
    verification names it and the phase; the other robot is simulated as before."""
    from paddlebot.control.openloop import execute as ex_mod
    from paddlebot.control.openloop.verify import Verification
    from paddlebot.solver.periodic import DivergenceError

    robots = [load_robot(ROBOTS / "robot1.toml"), load_robot(ROBOTS / "robot3.toml")]
    plan = Plan(robots=[r.name for r in robots], phases=[
        Phase(axis="x", frequency_Hz=3.0, n_cycles=30), Phase(axis="y", frequency_Hz=5.0, n_cycles=30)])
    starts = np.zeros((2, 3))
    ref = execute(plan, robots, starts)
    real = ex_mod._run_phase

    def flaky(robot, field, *a, **k):
        if robot.name == "robot3" and field.frequency_Hz == 5.0:
            raise DivergenceError("integration diverged (test)")
        return real(robot, field, *a, **k)

    monkeypatch.setattr(ex_mod, "_run_phase", flaky)
    got = execute(plan, robots, starts)
    disp, ref_disp = got.dataset.phase_displacement.values, ref.dataset.phase_displacement.values
    np.testing.assert_array_equal(disp[0], ref_disp[0])
    assert disp[1, 0] == ref_disp[1, 0] and np.isnan(disp[1, 1])
    assert got.diverged() == [("robot3", 1, "integration diverged (test)")]
    assert ref.diverged() == []
    v = Verification(robots=list(plan.robots), targets_m=ref.final_positions_m, predicted_m=ref.final_positions_m,
                     simulated_m=got.final_positions_m, tolerance_m=1e-5, execution=got, plan=plan)
    assert v.met.tolist() == [True, False]
    text = v.markdown(starts)
    assert "| diverged |" in text and "robot3: the simulation diverged in phase 1" in text
    got.dataset.to_netcdf(tmp_path / "execution.nc", engine="h5netcdf")  # the message column is writable
