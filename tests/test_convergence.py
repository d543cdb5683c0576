"""Mesh and time-step convergence of the default robot's mean speed (design.md 5)."""


from paddlebot.params import Field, Robot, SolverSettings
from paddlebot.simulation import steady_state


def test_halving_segment_and_step_changes_speed_by_less_than_one_percent():
    base = SolverSettings()
    fine = SolverSettings(segments=2 * base.segments, steps_per_stroke=2 * base.steps_per_stroke,
                          state_tol=base.state_tol / 10)
    v0 = steady_state(Robot(), Field(), base).mean_speed_m_s
    v1 = steady_state(Robot(), Field(), fine).mean_speed_m_s
    assert abs(v1 - v0) < 0.01 * abs(v1)


def test_time_step_convergence_is_second_order():
    """ROS2 is second order: the speed error of M steps per stroke falls ~4x from M to 2M."""
    v = [steady_state(Robot(), Field(), SolverSettings(segments=20, steps_per_stroke=m)).mean_speed_m_s
         for m in (24, 48, 96, 192)]
    e1, e2 = abs(v[1] - v[0]), abs(v[2] - v[1])
    assert 2.5 < e1 / e2 < 6.0
    assert abs(v[3] - v[2]) < 0.005 * abs(v[3])
