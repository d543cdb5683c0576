"""The periodic-orbit solver: agreement with long marching where the slow mode barely contracts, and
its failures: refinement on divergence, fallback to marching, errors that say what to change."""

import math
import warnings

import numpy as np
import pytest

from paddlebot.params import Field, Robot, SolverSettings, set_dotted
from paddlebot.simulation import SimulationError, steady_state
from paddlebot.solver import periodic
from paddlebot.solver.periodic import DivergenceError, PaddleSystem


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


RANDOM_DESIGN = {"cilium.length_m": 129e-6, "cilium.magnetized_length_m": 6.06e-6, "cilium.diameter_m": 1.74e-6,
                 "cilium.youngs_modulus_Pa": 0.16e6, "cilium.magnetization_A_per_m": 4.75e4,
                 "disk.radius_m": 11e-6, "disk.time_constant_s": 0.279}


def test_a_diverging_step_is_refined_and_the_result_is_that_of_the_finer_steps():
    """Issue 7: this design diverged at 48 steps per stroke (the field flips its strongly magnetized
    tip faster than the coarse step can follow) and let a LinAlgError escape at 1e-3 Hz. Both now
    solve with 96 steps, and say so."""
    r = set_dotted(Robot(), RANDOM_DESIGN)
    f = Field(amplitude_T=15.7e-3, frequency_Hz=0.881)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        st = steady_state(r, f)
        v96 = steady_state(r, f, SolverSettings(steps_per_stroke=96)).mean_speed_m_s
        v384 = steady_state(r, f, SolverSettings(steps_per_stroke=384)).mean_speed_m_s
    said = [str(w.message) for w in caught if "diverged" in str(w.message)]
    assert len(said) == 1 and "diverged at solver.steps_per_stroke = 48; solved with 96" in said[0]
    assert st.mean_speed_m_s == v96
    assert st.mean_speed_m_s == pytest.approx(v384, rel=3e-3)  # the converged speed to the step error (0.1 %)
    with pytest.warns(RuntimeWarning, match="solved with 96"):
        slow = steady_state(Robot(), Field(frequency_Hz=1e-3))
    assert math.isfinite(slow.mean_speed_m_s) and slow.method == "shooting"


def test_what_cannot_be_integrated_raises_a_simulation_error_that_says_what_to_change():
    """1 T (allowed by params.Field) winds the cilium round its clamp at every step count tried."""
    with pytest.raises(SimulationError, match=r"reduce field.amplitude_T .* or raise solver.steps_per_stroke above 768"):
        steady_state(Robot(), Field(amplitude_T=1.0))


def test_a_link_turned_a_full_circle_is_a_diverged_step():
    system = PaddleSystem(Robot(), Field(), SolverSettings())
    y = system.initial_state()
    y[:-1] += 2 * math.pi + 0.1  # wound once round the clamp: finite, but not a cilium's state
    with pytest.raises(DivergenceError, match="360 deg"):
        system.period(y)
    y[:-1] -= 2 * math.pi  # the same shape, unwound: integrates
    system.period(y)


def test_a_singular_newton_picard_system_falls_back_to_marching(monkeypatch):
    ref = steady_state(Robot(), Field())

    def singular(*args):
        raise np.linalg.LinAlgError("Singular matrix")

    monkeypatch.setattr(periodic, "_picard_step", singular)
    st = steady_state(Robot(), Field())
    assert st.method == "march"
    # both are converged to solver.speed_rtol = 1e-4 of the speed
    assert st.mean_speed_m_s == pytest.approx(ref.mean_speed_m_s, rel=3e-4)


def test_a_march_that_runs_out_of_periods_says_how_many_are_needed():
    with pytest.raises(SimulationError, match=r"contracts by 0\.9\d+ per period .* raise solver.max_periods to ~"):
        steady_state(Robot(), Field(frequency_Hz=10.0), SolverSettings(method="march", max_periods=30))
