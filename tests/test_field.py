"""Drive waveforms, field programs, and the mechanism under the other drive and disk modes."""


import numpy as np
import pytest

from paddlebot.field import FieldPhase, FieldProgram, field_value, period_segments
from paddlebot.params import Field, Robot, set_dotted
from paddlebot.simulate import steady_state


def test_square_wave_segments_follow_the_duty_cycle():
    f = Field(frequency_Hz=2.0, duty=0.3, amplitude_T=5e-3)
    segs = period_segments(f)
    assert segs[0, :3].tolist() == [0.0, pytest.approx(0.15), 5e-3]
    assert segs[1, :3].tolist() == [pytest.approx(0.15), 0.5, -5e-3]
    t = np.array([0.1, 0.2, 0.6, 0.7])
    np.testing.assert_array_equal(field_value(f, t), [5e-3, -5e-3, 5e-3, -5e-3])


def test_sine_segments_split_at_zero_crossings():
    f = Field(waveform="sine", frequency_Hz=4.0)
    segs = period_segments(f)
    t = np.linspace(0, 0.25, 9)
    b = segs[0, 2] + segs[0, 3] * np.sin(segs[0, 4] * t + segs[0, 5])
    np.testing.assert_allclose(b, field_value(f, t), atol=1e-15)
    assert segs[0, 6] == 1.0 and segs[1, 6] == -1.0


def test_program_is_phase_continuous_across_frequency_changes():
    prog = FieldProgram((FieldPhase(Field(frequency_Hz=1.0), 2), FieldPhase(Field(frequency_Hz=4.0), 3)))
    assert prog.duration_s == pytest.approx(2.75)
    # each phase starts at the start of its cycle: +B0 just after the switch, as after a cycle end
    assert prog.value(np.array([1.999, 2.0001, 2.2, 2.7499]))[1:].tolist() == [7e-3, -7e-3, -7e-3]


def test_sine_drive_and_torque_mode_disk_also_swim_forward():
    assert steady_state(Robot(), Field(waveform="sine")).mean_speed_m_s > 0
    # torque mode with the disk moment that gives tau_d = zeta_r / (m_d B0) = 0.2 s
    zeta_r = 1e-3 * 32 / 3 * (15e-6) ** 3
    r = set_dotted(Robot(), {"disk.mode": "torque", "disk.moment_A_m2": zeta_r / (0.2 * 7e-3)})
    st = steady_state(r, Field())
    assert st.mean_speed_m_s > 0
    assert st.disk_angle_max_deg == pytest.approx(85.0)  # it reaches the stop on the +B stroke
    assert st.disk_angle_min_deg < 45.0
