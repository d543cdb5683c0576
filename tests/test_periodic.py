"""The periodic-orbit solver: agreement with long marching where the slow mode barely contracts."""

import pytest

from paddlebot.params import Field, Robot, SolverSettings
from paddlebot.simulate import steady_state


@pytest.mark.parametrize("f, max_periods", [(0.7, 10), (25.0, 30)])
def test_shooting_speed_equals_converged_marching(f, max_periods):
    """At 25 Hz the slow mode contracts by ~0.99 per period and the net motion is ~2e-5 of the
    tip travel: a period-to-period check would stop with a 1e-4 speed error. The distance-to-orbit
    estimate and the corrected-state speed check must bring it to ~1e-6."""
    shot = steady_state(Robot(), Field(frequency_Hz=f))
    march = steady_state(Robot(), Field(frequency_Hz=f),
                         SolverSettings(method="march", state_tol=1e-10, speed_rtol=1e-9, max_periods=100000))
    assert shot.method == "shooting" and shot.periods <= max_periods
    assert shot.mean_speed_m_s == pytest.approx(march.mean_speed_m_s, rel=1e-5)
