"""Coil systems: config validation, magpylib fields against closed forms, inductance,
the R-L driver against its closed form, and realized waveforms in the simulator."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from paddlebot.coils import geometry as geo
from paddlebot.coils.config import coils_from_dict, load_coils
from paddlebot.coils.field import field_per_amp, uniformity
from paddlebot.drive import (
    current_pieces,
    max_amplitude_T,
    period_segments,
    realized_segments,
    rise_time_s,
    segment_voltage,
)
from paddlebot.field import S_C2, S_SGN, S_T0, S_T1, S_W, segment_steps, value_at_phase
from paddlebot.params import CoilDriver, ConfigError, Field, Robot
from paddlebot.solver import stepper

EX = Path(__file__).resolve().parents[1] / "examples" / "coils"


def _axis(**kw):
    base = {"kind": "helmholtz", "radius_m": 0.1, "turns": 200, "resistance_ohm": 5.0, "inductance_H": 0.03}
    return {**base, **kw}


def _system(**axis_kw):
    return coils_from_dict({"axes": {a: _axis(**axis_kw) for a in "xyz"}})


@pytest.mark.parametrize("radius,turns", [(0.05, 100), (0.1, 222), (0.3, 17)])
def test_magpylib_helmholtz_centre_field_matches_the_closed_form(radius, turns):
    s = _system(radius_m=radius, turns=turns)
    exact = 8 * geo.MU0 * turns / (5**1.5 * radius)
    for i, a in enumerate("xyz"):
        B = field_per_amp(s, a, np.zeros((1, 3)))[0]
        assert B[i] == pytest.approx(exact, rel=1e-3)
        assert abs(B[i] / exact - 1) < 1e-6  # in fact to magpylib's mu0
        assert np.linalg.norm(np.delete(B, i)) < 1e-12 * exact


def test_helmholtz_is_uniform_to_fourth_order_and_maxwell_better():
    h = _system()
    m = _system(kind="maxwell")
    half = np.full(3, 0.01)
    uh, um = uniformity(h, "z", half), uniformity(m, "z", half)
    # on the axis: the two loops' closed form, and B(z)/B(0) - 1 = -(144/125)(z/R)^4 + O(z^6)
    R, N = 0.1, 200
    z = np.linspace(-0.02, 0.02, 9)
    pts = np.c_[np.zeros_like(z), np.zeros_like(z), z]
    exact = geo.MU0 * N * R**2 / 2 * ((R**2 + (z - R / 2) ** 2) ** -1.5 + (R**2 + (z + R / 2) ** 2) ** -1.5)
    np.testing.assert_allclose(field_per_amp(h, "z", pts)[:, 2], exact, rtol=1e-6)
    assert exact[-1] / exact[4] - 1 == pytest.approx(-144 / 125 * 0.2**4, rel=0.05)
    assert 1e-4 < uh["max_deviation"] < 1e-3  # the corners of a +-10 mm box, R = 10 cm
    assert um["max_deviation"] < 0.2 * uh["max_deviation"]
    # the 3-coil Maxwell centre field: mu0 N/(2R) (1 + 2 (49/64)(4/7)) = 1.875 mu0 N / (2R)
    assert m.centre_T_per_A["z"] == pytest.approx(1.875 * geo.MU0 * 200 / 0.2, rel=2e-3)


def test_mutual_inductance_tends_to_the_dipole_limit_and_self_inductance_formula():
    a = 0.01
    d = 1.0
    assert geo.mutual_inductance(a, a, d) == pytest.approx(geo.MU0 * math.pi * a**4 / (2 * d**3), rel=1e-3)
    # two coincident-ish loops: M approaches L of a thin ring
    L = geo.self_inductance(1, 0.1, 1e-3)
    assert L == pytest.approx(geo.MU0 * 0.1 * (math.log(800) - 1.75))
    # the 10 cm example: ~38 mH and ~6 ohm (the estimate)
    s = load_coils(EX / "helmholtz_10cm.toml")
    assert s.axis("x").inductance == pytest.approx(0.038, rel=0.05)
    assert s.axis("x").resistance == pytest.approx(6.0, rel=0.05)


def test_voltage_mode_response_is_the_closed_form_rl_step():
    """i(t) = I + (i0 - I) exp(-t R/L) on each half, periodic: i0 = -I tanh(T/(4 tau))."""
    d = CoilDriver(mode="voltage", resistance_ohm=6.0, inductance_H=0.03, voltage_limit_V=100.0,
                   current_limit_A=10.0, tesla_per_amp=2e-3)
    tau = 0.005
    for f in (2.0, 20.0, 80.0):
        T = 1 / f
        field = Field(amplitude_T=8e-3, frequency_Hz=f, driver=d)
        segs = period_segments(field)
        I = 4.0
        a = I * math.tanh(T / (4 * tau))
        t = np.linspace(0, T, 401)[:-1]
        closed = np.where(t < T / 2, I + (-a - I) * np.exp(-t / tau), -I + (a + I) * np.exp(-(t - T / 2) / tau))
        np.testing.assert_allclose(value_at_phase(segs, t * f) / 2e-3, closed, rtol=0, atol=1e-9 * I)
        # voltage: the commanded +-R I exactly
        v = segment_voltage(segs, t, d)
        np.testing.assert_allclose(v, np.where(t < T / 2, 6.0 * I, -6.0 * I), rtol=1e-9)


def test_current_mode_saturates_then_follows_the_loop():
    d = CoilDriver(mode="current", resistance_ohm=6.0, inductance_H=0.038, voltage_limit_V=48.0,
                   current_limit_A=10.0, tesla_per_amp=2e-3, bandwidth_Hz=1000.0)
    pieces = current_pieces(d, 5.0, 5.0)
    sat = [p for p in pieces if p[5]]
    assert sat and all(p[3] == pytest.approx(math.copysign(8.0, p[3])) for p in sat)  # toward +-V/R
    # the slew from -5 A to the loop's take-over: tau_L ln((8 + 5)/(8 - i*))
    wb = 2 * math.pi * 1000
    i_star = (48 - 0.038 * wb * 5) / (6 - 0.038 * wb)
    assert pieces[0][1] == pytest.approx(0.038 / 6 * math.log(13 / (8 - i_star)), rel=1e-9)
    segs = realized_segments(Field(amplitude_T=10e-3, frequency_Hz=5.0, driver=d))
    # split at the zero crossing; the sign column follows the field; contiguous; steps as weighted
    t_mid = 0.5 * (segs[:, S_T0] + segs[:, S_T1])
    b_mid = value_at_phase(segs, t_mid * 5.0)
    assert np.all(np.sign(b_mid) == segs[:, S_SGN])
    np.testing.assert_array_equal(segs[1:, S_T0], segs[:-1, S_T1])
    v = segment_voltage(segs, np.linspace(0, 0.2, 500), d)
    assert np.all(np.abs(v) <= 48.0 + 1e-9)
    assert np.max(np.abs(v)) == pytest.approx(48.0)
    ms = segment_steps(segs, 32)
    assert [stepper.seg_steps(r, 32) for r in segs] == ms.tolist()
    assert 32 <= ms[:len(ms) // 2].sum() <= 64  # a realized stroke costs <= 2 ideal ones
    # rise time and envelope: the 48 V driver reverses 5 A in ~9 ms (the estimate: ~8 ms)
    assert rise_time_s(d, 5.0, 1.0) == pytest.approx(0.0088, abs=5e-4)
    bmax, why = max_amplitude_T(d, 30.0)
    assert why == "rise time" and 0 < bmax < 10e-3
    assert rise_time_s(d, bmax / 2e-3, 30.0) == pytest.approx(0.25 * 0.5 / 30.0, rel=1e-6)


def test_ideal_waves_are_unchanged_by_the_new_columns():
    segs = period_segments(Field(frequency_Hz=2.0))
    assert np.all(segs[:, S_C2] == 0.0) and np.all(segs[:, S_W] == 1.0)
    assert Field().model_dump() == {"waveform": "square", "amplitude_T": 7e-3, "frequency_Hz": 0.7, "duty": 0.5}


def test_a_fast_driver_realizes_the_ideal_square_wave_in_the_simulator():
    from paddlebot.simulation import steady_state

    fast = CoilDriver(mode="current", resistance_ohm=1.0, inductance_H=1e-6, voltage_limit_V=1e3,
                      current_limit_A=10.0, tesla_per_amp=2e-3, bandwidth_Hz=1e7)
    ideal = steady_state(Robot(), Field(frequency_Hz=2.0))
    real = steady_state(Robot(), Field(frequency_Hz=2.0, driver=fast))
    assert real.mean_speed_m_s == pytest.approx(ideal.mean_speed_m_s, rel=2e-3)


def test_driver_limits_are_one_line_errors():
    d = CoilDriver(mode="current", resistance_ohm=6.0, inductance_H=0.038, voltage_limit_V=48.0,
                   current_limit_A=5.0, tesla_per_amp=2e-3)
    with pytest.raises(ValueError, match="current_limit_A"):
        Field(amplitude_T=12e-3, driver=d)
    with pytest.raises(ValueError, match="square"):
        Field(waveform="sine", driver=d)


@pytest.mark.parametrize("change,match", [
    ({"radius_m": -1.0}, "radius_m"),
    ({"spacing_m": 0.1}, "spacing_m"),
    ({"kind": "custom"}, "spacing_m is required"),
    ({"resistance_ohm": None}, "resistance_ohm"),
    ({"winding_radius_m": 0.01}, "inductance_H"),
    ({"turns": "200"}, "turns"),
])
def test_coil_config_mistakes_name_the_key(change, match):
    kw = {k: v for k, v in change.items() if v is not None}
    axis = _axis(**kw)
    for k, v in change.items():
        if v is None:
            axis.pop(k)
    with pytest.raises(ConfigError, match=match):
        coils_from_dict({"axes": {"x": axis, "y": _axis(), "z": _axis()}}, "c.toml")
    with pytest.raises(ConfigError, match="axes.z"):
        coils_from_dict({"axes": {"x": _axis(), "y": _axis()}}, "c.toml")


def test_examples_load():
    for p in EX.glob("*.toml"):
        s = load_coils(p)
        assert all(1.5e-3 < s.centre_T_per_A[a] < 2.5e-3 for a in "xyz")


def test_coil_program_is_the_realized_current_and_voltage_within_limits(tmp_path):
    from paddlebot.coils.speeds import realized_field
    from paddlebot.control.openloop.coil_export import (
        coil_phase_table,
        write_coil_program,
    )
    from paddlebot.control.openloop.plan import Phase, Plan

    s = load_coils(EX / "helmholtz_10cm.toml")
    plan = Plan(phases=[Phase(axis="x", frequency_Hz=5.0, n_cycles=2), Phase(axis="-z", frequency_Hz=2.0, n_cycles=1)],
                robots=["a"])
    files = write_coil_program(plan, s, tmp_path, 2000.0)
    z = np.load(files["coil_program_npz"])
    t, Ix, Iz, Vx, Vz = z["time"], z["Ix"], z["Iz"], z["Vx"], z["Vz"]
    first = t < 0.4
    f = realized_field(s, "x", 5.0, 7e-3)
    np.testing.assert_allclose(Ix[first], value_at_phase(period_segments(f), t[first] * 5.0) / f.driver.tesla_per_amp,
                               rtol=0, atol=1e-12)
    assert np.all(Iz[first] == 0) and np.all(Ix[~first] == 0) and np.all(z["Iy"] == 0)
    assert np.max(np.abs(Vx)) == pytest.approx(48.0) and np.max(np.abs(Vz)) <= 48.0 + 1e-9
    # a -z phase: the z coil carries the negated wave (the field points along -z in the first half cycle,
    # once the edge from the previous half's level has passed)
    q = np.argmin(np.abs(t - (0.4 + 0.125)))
    assert Iz[q] == pytest.approx(-7e-3 / s.centre_T_per_A["z"], rel=1e-9) and z["Bz"][q] < 0
    rows = coil_phase_table(plan, s)
    assert [r["axis"] for r in rows] == ["x", "z"] and rows[1]["sign"] == -1
    header = files["coil_program_csv"].read_text().splitlines()[0]
    assert header.startswith("time_s,Ix_A,Vx_V,Bx_T") and header.endswith("phase")
