"""The periodic-orbit solver: agreement with long marching where the slow mode barely contracts, and
its failures: refinement on divergence, fallback to marching, errors that say what to change."""

import math
import warnings

import numpy as np
import pytest

from paddlebot.params import Field, Robot, SolverSettings
from paddlebot.simulation import SimulationError, steady_state
from paddlebot.solver import periodic
from paddlebot.solver.periodic import DivergenceError, PaddleSystem


@pytest.mark.parametrize("f, max_periods", [(0.7, 10), (25.0, 30)])
def test_shooting_speed_equals_converged_marching(f, max_periods):
    """At 25 Hz the slow mode contracts by ~0.99 per period and the net motion is ~2e-5 of the
    tip travel: a period-to-period check would stop with a 1e-4 speed error. The distance-to-orbit
    estimate and the corrected-state speed check must bring it to ~1e-6. (One resolution: the
    periods are those of one shooting.)"""
    shot = steady_state(Robot(), Field(frequency_Hz=f), SolverSettings(accuracy="fixed"))
    march = steady_state(Robot(), Field(frequency_Hz=f),
                         SolverSettings(accuracy="fixed", method="march", state_tol=1e-10, speed_rtol=1e-9,
                                        max_periods=100000))
    assert shot.method == "shooting" and shot.periods <= max_periods
    assert shot.mean_speed_m_s == pytest.approx(march.mean_speed_m_s, rel=1e-5)


def test_a_diverging_step_is_refined_and_the_result_is_that_of_the_finer_steps():
    """Regression: at 1e-3 Hz the field flips the magnetized tip faster than a coarse step can follow
    (an unstable mode of W). One resolution: the 32 steps per stroke diverge, 64 solve, and it
    says so; the speed is that of 64 steps, within the step error of the converged one (0.6 %).
    Controlled: the step count is refined as part of the control, and the estimate covers it."""
    fixed = SolverSettings(accuracy="fixed")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        st = steady_state(Robot(), Field(frequency_Hz=1e-3), fixed)
        v64 = steady_state(Robot(), Field(frequency_Hz=1e-3), fixed.model_copy(update={"steps_per_stroke": 64}))
        v512 = steady_state(Robot(), Field(frequency_Hz=1e-3), fixed.model_copy(update={"steps_per_stroke": 512}))
    said = [str(w.message) for w in caught if "diverged" in str(w.message)]
    assert len(said) == 1 and "diverged at solver.steps_per_stroke = 32; solved with 64" in said[0]
    assert st.mean_speed_m_s == v64.mean_speed_m_s and st.steps_per_stroke == 64
    assert st.mean_speed_m_s == pytest.approx(v512.mean_speed_m_s, rel=1e-2)
    assert math.isfinite(st.mean_speed_m_s) and st.method == "shooting"
    ctl = steady_state(Robot(), Field(frequency_Hz=1e-3))
    assert ctl.steps_per_stroke >= 64 and 0 < ctl.mean_speed_error_m_s <= max(1e-9, 1e-3 * ctl.mean_speed_m_s)


def test_what_cannot_be_integrated_raises_a_simulation_error_that_says_what_to_change():
    """1 T (allowed by params.Field) winds the cilium round its clamp at every step count tried (one
    resolution from 8 steps per stroke: 8-128; controlled: up to max_steps_per_stroke on some mesh)."""
    with pytest.raises(SimulationError, match=r"reduce field.amplitude_T .* or raise solver.steps_per_stroke above 128"):
        steady_state(Robot(), Field(amplitude_T=1.0), SolverSettings(accuracy="fixed", steps_per_stroke=8))
    with pytest.raises(SimulationError, match=r"up to solver.max_steps_per_stroke = 512; reduce field.amplitude_T"):
        steady_state(Robot(), Field(amplitude_T=1.0))


def test_a_link_turned_a_full_circle_is_a_diverged_step():
    system = PaddleSystem(Robot(), Field(), SolverSettings(accuracy="fixed"))
    y = system.initial_state()
    y[:-1] += 2 * math.pi + 0.1  # wound once round the clamp: finite, but not a cilium's state
    with pytest.raises(DivergenceError, match="360 deg"):
        system.period(y)
    y[:-1] -= 2 * math.pi  # the same shape, unwound: integrates
    system.period(y)


def test_a_singular_newton_picard_system_falls_back_to_marching():
    fixed = SolverSettings(accuracy="fixed")
    ref = periodic.solve_orbit(Robot(), Field(), fixed)[1]
    system = PaddleSystem(Robot(), Field(), fixed)
    # a warm start whose basis has AV = 0: V^T AV is singular at the first Newton-Picard step
    V = np.zeros((system.n + 1, 2))
    V[0, 0] = V[1, 1] = 1.0
    orbit = periodic.periodic_orbit(system, ref.y0 + 1e-3, (V, np.zeros_like(V)))
    assert orbit.method == "march"
    # both are converged to solver.speed_rtol = 1e-4 of the speed
    assert orbit.displacement_m == pytest.approx(ref.displacement_m, rel=3e-4)


def test_a_march_that_runs_out_of_periods_says_how_many_are_needed():
    with pytest.raises(SimulationError, match=r"contracts by 0\.9\d+ per period .* raise solver.max_periods to ~"):
        steady_state(Robot(), Field(frequency_Hz=10.0), SolverSettings(accuracy="fixed", method="march", max_periods=30))
