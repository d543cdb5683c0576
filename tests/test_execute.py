"""Plan execution by simulation: the smart (periodic-orbit) executor equals brute-force marching."""

from pathlib import Path

import numpy as np
import pytest

from paddlebot.control.execute import execute
from paddlebot.control.plan import Phase, Plan
from paddlebot.params import load_robot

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
    # the orbit takes over once the state is within 1e-5 of the swing; the neglected transient tail
    # is below 1e-4 of the phase's travel (a few nm here)
    assert np.all(diff <= 1e-4 * travel + 1e-10)
    np.testing.assert_allclose(smart.final_positions_m, brute.final_positions_m, rtol=0, atol=1e-9)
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
