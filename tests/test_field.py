"""Drive waveforms (paddlebot.field, the one home of the segment table) and the mechanism under the
other drive and disk modes."""


import numpy as np
import pytest

from paddlebot.drive import field_value, period_segments
from paddlebot.field import (
    S_C0,
    S_SGN,
    S_T0,
    S_T1,
    SWITCH_TOL_CYCLES,
    segment_value,
    value_at_phase,
)
from paddlebot.params import Field, Robot, set_dotted
from paddlebot.simulation import simulate, steady_state
from paddlebot.solver import stepper


def test_square_wave_segments_follow_the_duty_cycle():
    f = Field(frequency_Hz=2.0, duty=0.3, amplitude_T=5e-3)
    segs = period_segments(f)
    assert segs[0, [S_T0, S_T1, S_C0]].tolist() == [0.0, pytest.approx(0.15), 5e-3]
    assert segs[1, [S_T0, S_T1, S_C0]].tolist() == [pytest.approx(0.15), 0.5, -5e-3]
    t = np.array([0.1, 0.2, 0.6, 0.7])
    np.testing.assert_array_equal(field_value(f, t), [5e-3, -5e-3, 5e-3, -5e-3])
    # at a switch the value is the right limit, also when the phase lands an ulp short of it
    eps = 1e-3 * SWITCH_TOL_CYCLES
    np.testing.assert_array_equal(value_at_phase(segs, np.array([0.3, 0.3 - eps, 1.0 - eps, 2.0, 0.3 - 1e-6])),
                                  [-5e-3, -5e-3, 5e-3, 5e-3, 5e-3])


def test_sine_segments_split_at_zero_crossings():
    f = Field(waveform="sine", frequency_Hz=4.0)
    segs = period_segments(f)
    t = np.linspace(0, 0.25, 9)
    np.testing.assert_allclose(segment_value(segs[0], t), 7e-3 * np.sin(2 * np.pi * 4.0 * t), rtol=0, atol=1e-17)
    np.testing.assert_allclose(field_value(f, t + 0.25), 7e-3 * np.sin(2 * np.pi * 4.0 * t), rtol=0, atol=1e-17)
    assert segs[0, S_SGN] == 1.0 and segs[1, S_SGN] == -1.0


@pytest.mark.parametrize("field", [Field(duty=0.3), Field(waveform="sine", frequency_Hz=3.0)])
def test_compiled_and_python_evaluators_agree_and_the_series_uses_them(field):
    """stepper.field_at (what the integrator feels) reads the same columns as segment_value, and
    the simulator's field series is the step-start field of each recorded row."""
    segs = period_segments(field)
    for row in segs:
        for t in np.linspace(row[S_T0], row[S_T1], 7):
            assert stepper.field_at(row, t) == pytest.approx(segment_value(row, t), rel=1e-15, abs=1e-18)
    ds = simulate(Robot(), field).dataset
    t = ds.time.values
    T = field.period_s
    inside = (t > 0) & (t < T) & ~np.isclose(t, segs[0, S_T1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(ds.field.values[inside], field_value(field, t[inside]), rtol=0, atol=1e-17)
    # at the switch and the period start: the field of the step that starts there
    assert ds.field.values[0] == segs[0, S_C0]
    assert ds.field.values[np.isclose(t, segs[0, S_T1], rtol=0, atol=1e-12)][0] == pytest.approx(
        segment_value(segs[1], segs[1, S_T0]), abs=1e-18)


def test_sine_drive_and_torque_mode_disk_also_swim_forward():
    assert steady_state(Robot(), Field(waveform="sine")).mean_speed_m_s > 0
    # torque mode with the disk moment that gives tau_d = zeta_r / (m_d B0) = 0.2 s
    zeta_r = 1e-3 * 32 / 3 * (15e-6) ** 3
    r = set_dotted(Robot(), {"disk.mode": "torque", "disk.moment_A_m2": zeta_r / (0.2 * 7e-3)})
    st = steady_state(r, Field())
    assert st.mean_speed_m_s > 0
    assert st.disk_angle_max_deg == pytest.approx(85.0)  # it reaches the stop on the +B stroke
    assert st.disk_angle_min_deg < 45.0
