"""Mesh and time-step convergence of the mean speed (design.md 5), at a fixed resolution."""

from paddlebot.configfiles import load_robot
from paddlebot.params import Field, Robot, SolverSettings
from paddlebot.simulation import steady_state


def test_halving_segment_and_step_changes_speed_by_less_than_one_percent():
    base = SolverSettings(accuracy="fixed")
    fine = base.model_copy(update={"segments": 2 * base.segments, "steps_per_stroke": 2 * base.steps_per_stroke,
                                   "state_tol": base.state_tol / 10})
    v0 = steady_state(Robot(), Field(), base).mean_speed_m_s
    v1 = steady_state(Robot(), Field(), fine).mean_speed_m_s
    assert abs(v1 - v0) < 0.01 * abs(v1)


def test_time_step_convergence_is_second_order():
    """ROS2 is second order: the speed error of M steps per stroke falls ~4x from M to 2M."""
    v = [steady_state(Robot(), Field(), SolverSettings(accuracy="fixed", stepper="ros2", grading=2.0, segments=20,
                                                       steps_per_stroke=m)).mean_speed_m_s
         for m in (24, 48, 96, 192)]
    e1, e2 = abs(v[1] - v[0]), abs(v[2] - v[1])
    assert 2.5 < e1 / e2 < 6.0
    assert abs(v[3] - v[2]) < 0.005 * abs(v[3])


def test_link_length_convergence_is_second_order_on_the_zoned_mesh():
    """Robot 1 at 25 Hz, where the mesh error dominates: on the zoned mesh (a joint where the
    magnetization starts; 1/24 of the cilium is magnetized, so 24, 48, 96, 192 links nest) the
    speed's change falls 4x per halving of the link length, as a smooth c / n^2 must (measured
    4.01, 4.00); on the uniform mesh the magnetized part ends inside a link at a fraction that
    changes with n and the ratios drift (4.09, 4.18 from 25 links), so the Richardson extrapolants
    (4 U_2n - U_n) / 3 of the last two pairs differ by 2e-4 um/s, 40x the zoned ones' 5e-6."""
    robot, field = load_robot("examples/robots/robot1.toml"), Field(frequency_Hz=25.0)

    def speeds(mesh, counts):
        return [steady_state(robot, field, SolverSettings(accuracy="fixed", mesh=mesh, segments=n)).mean_speed_m_s
                for n in counts]

    v = speeds("zoned", (24, 48, 96, 192))
    ratios = [(v[i] - v[i + 1]) / (v[i + 1] - v[i + 2]) for i in range(2)]
    assert all(3.8 < r < 4.2 for r in ratios), ratios
    rich = [(4 * v[i + 1] - v[i]) / 3 for i in range(3)]
    assert abs(rich[2] - rich[1]) < 1e-3 * abs(rich[2])  # 4e-4 seen
    u = speeds("uniform", (25, 50, 100, 200))
    rich_u = [(4 * u[i + 1] - u[i]) / 3 for i in range(3)]
    assert abs(rich_u[2] - rich_u[1]) > 5 * abs(rich[2] - rich[1])
