"""Swimming: scallop symmetry, the self-consistent force balance, the paper's mechanism, errors."""

import math

import numpy as np
import pytest

from paddlebot.params import Field, Robot, SolverSettings, set_dotted
from paddlebot.physics import drag, geometry, packing
from paddlebot.simulation import SimulationError, simulate, steady_state


def test_reciprocal_stroke_gives_no_net_motion():
    """Disk locked, magnetization along the tangent: the +B and -B strokes are mirror images
    about the clamp axis, so the net displacement per cycle vanishes (Purcell's scallop)."""
    r = set_dotted(Robot(), {"disk.mode": "locked", "disk.locked_angle_deg": 45.0,
                             "cilium.magnetization_angle_deg": 0.0})
    res = simulate(r, Field())
    st = res.steady
    tip_stroke = r.cilium.length_m * math.radians(st.tip_swing_deg)
    assert st.tip_swing_deg > 60.0  # a large stroke...
    # ...and no net motion: the symmetric orbit is found to state_tol = 1e-6 of the swing
    assert abs(res.orbit.displacement_m) < 1e-7 * tip_stroke
    assert st.tip_angle_min_deg + st.tip_angle_max_deg == pytest.approx(180.0, abs=1e-4)
    # below the solver's resolution (1e-6 of the tip travel) the report says exactly no motion
    assert st.mean_speed_m_s == 0.0 and st.displacement_per_cycle_m == 0.0 and st.direction == "none"


@pytest.mark.parametrize("change", [{"cilium.magnetization_A_per_m": 0.0}, "zero field"])
def test_no_magnetic_torque_gives_exactly_zero_speed_while_the_lag_disk_still_swings(change):
    """Regression: zero field or zero magnetization printed 2.4e-14 um/s (forward), rounding noise of
    a cilium that does not move. The speed is now exactly 0 and the direction 'none'. The lag-mode
    disk follows the drive's sign (its definition, docs/model.md), so it still feathers about a
    motionless shaft, which moves no fluid."""
    robot, field = Robot(), Field()
    if change == "zero field":
        field = Field(amplitude_T=0.0)
    else:
        robot = set_dotted(robot, change)
    res = simulate(robot, field)
    st = res.steady
    assert st.mean_speed_m_s == 0.0 and st.displacement_per_cycle_m == 0.0 and st.direction == "none"
    assert res.dataset.attrs["direction"] == "none"
    assert st.tip_swing_deg < 1e-9  # the cilium stays straight at the clamp angle
    assert abs(res.orbit.displacement_m) < 1e-15  # rounding noise, below the 6e-14 m resolution
    assert st.disk_angle_max_deg - st.disk_angle_min_deg > 70.0  # the lag law still swings the disk


def test_a_resolved_speed_is_reported_unchanged():
    """One resolution: the orbit's displacement x f exactly. Controlled (MODEL_REVISION m6, meshes
    of 6/12/24 links, 64 steps per stroke): the default robot swims 0.63328 um/s, estimated error
    0.0003 um/s (m5, 12/24/48 links and 32 steps: 0.63354; m4, 50 uniform links and 48 ROS2 steps:
    0.63394); the reference of solver.accuracy.reference_displacement is 0.63323."""
    res = simulate(Robot(), Field(), SolverSettings(accuracy="fixed"))
    assert abs(res.orbit.displacement_m) > 1e3 * res.orbit.resolution_m
    assert res.steady.mean_speed_m_s == -res.orbit.displacement_m * 0.7
    assert math.isnan(res.steady.mean_speed_error_m_s)
    st = steady_state(Robot(), Field())
    assert st.mean_speed_m_s == pytest.approx(0.633283e-6, rel=1e-5)
    assert st.mean_speed_error_m_s == pytest.approx(2.89e-10, rel=0.05)
    assert st.displacement_per_cycle_m == st.mean_speed_m_s / 0.7


def test_offset_magnetization_breaks_symmetry_only_slightly():
    """With the disk locked but the default -55 deg magnetization the strokes differ in shape:
    a small net motion is real physics (design.md 5), far below the feathering robot's."""
    locked = set_dotted(Robot(), {"disk.mode": "locked", "disk.locked_angle_deg": 45.0})
    st_locked = steady_state(locked, Field())
    st_paddle = steady_state(Robot(), Field())
    assert abs(st_locked.mean_speed_m_s) < 0.2 * st_paddle.mean_speed_m_s


def test_body_speed_of_a_rigidly_rotating_rod_matches_hand_calculation():
    """Straight vertical rod rotating rigidly at omega about its base, N paddles, disk square:
    zero total force gives U = N (C_N L^2/2 + mu K_xx L) omega / (zeta + N (C_N L + mu K_xx))."""
    for n_pad in (1, 40):
        r = set_dotted(Robot(), "n_paddles", n_pad)
        n = 50
        P = packing.pack(r, n)
        th = np.full(n, math.pi / 2)
        phi = math.radians(85.0)
        a = drag.body_speed_row(P, th, phi)
        omega = 0.7
        U_model = a @ np.full(n, omega)
        mu, L, rd = 1e-3, r.cilium.length_m, r.disk.radius_m
        c_n = P[packing.I_CN]
        kxx = 16 / 3 * rd * (2 + math.sin(phi) ** 2)  # p = -e_x at 90 deg
        zeta = 8.5 * mu * r.body.radius_m
        # rod points move at (U - s omega) e_x, normal to the rod
        U_hand = n_pad * (c_n * L**2 / 2 + mu * kxx * L) * omega / (zeta + n_pad * (c_n * L + mu * kxx))
        assert U_model == pytest.approx(U_hand, rel=1e-12)
        # and the full-matrix route gives the same row
        _, a_full = drag.resistance_matrix(P, th, phi)
        np.testing.assert_allclose(a_full, a, rtol=1e-13)


def test_default_robot_swims_forward_by_the_paddle_mechanism():
    res = simulate(Robot(), Field())
    st = res.steady
    assert st.mean_speed_m_s > 0 and st.direction == "forward"
    assert st.residual <= 1e-6 and st.speed_change <= 1e-4
    # the disk feathers between the stops: square on +B, edge-on on -B (tau_d = 0.2 s < stroke 0.71 s)
    assert st.disk_angle_max_deg > 80 and st.disk_angle_min_deg < 10
    ds = res.dataset
    prop = (ds.field > 0).astype(float)
    # time averages (the step mesh is graded, so weight by time): lag law gives ~64 vs ~26 deg
    mean_prop = float((ds.disk_angle * prop).integrate("time") / prop.integrate("time"))
    mean_rec = float((ds.disk_angle * (1 - prop)).integrate("time") / (1 - prop).integrate("time"))
    assert mean_prop > mean_rec + 30
    # the mean of the speed time series equals net displacement / period; the series are those of
    # the finest mesh solved, whose error (0.2 % here) the reported speed extrapolates away
    T = 1 / 0.7
    assert float(ds.body_position[-1]) / T == pytest.approx(ds.attrs["series_mean_speed_m_s"], rel=1e-12)
    assert ds.attrs["series_mean_speed_m_s"] == pytest.approx(st.mean_speed_m_s, rel=5e-3)
    assert ds.attrs["mean_speed_m_s"] == st.mean_speed_m_s and ds.attrs["mean_speed_error_m_s"] == st.mean_speed_error_m_s
    assert (ds.attrs["segments"], ds.attrs["steps_per_stroke"]) == (st.segments, st.steps_per_stroke) == (24, 64)
    # N counts once: more paddles is faster but far below N times faster (body drag is small)
    one = steady_state(set_dotted(Robot(), "n_paddles", 1), Field()).mean_speed_m_s
    assert one < st.mean_speed_m_s < 5 * one


def test_netcdf_round_trip(tmp_path):
    import xarray as xr

    res = simulate(Robot(), Field(frequency_Hz=5.0))
    path = tmp_path / "run.nc"
    res.to_netcdf(str(path))
    back = xr.open_dataset(path, engine="h5netcdf")
    np.testing.assert_allclose(back.body_position.values, res.dataset.body_position.values)
    assert back.body_speed.attrs["units"] == "m/s"
    assert back.attrs["mean_speed_m_s"] == pytest.approx(res.mean_speed_m_s)
    back.close()


def test_no_steady_state_raises_instead_of_returning_a_number():
    s = SolverSettings(method="march", max_periods=3)
    with pytest.raises(SimulationError, match="no periodic steady state"):
        steady_state(Robot(), Field(frequency_Hz=10.0), s)


def test_non_finite_state_raises():
    """The integrator checks every step: a non-finite state raises SimulationError, never NaN."""
    from paddlebot.solver.periodic import PaddleSystem

    system = PaddleSystem(Robot(), Field(), SolverSettings())
    y = system.initial_state()
    y[3] = np.nan
    with pytest.raises(SimulationError, match="non-finite"):
        system.period(y)


def test_tip_touching_body_warns():
    r = set_dotted(Robot(), {"cilium.magnetized_length_m": 7.5e-6, "disk.radius_m": 25e-6, "cilium.youngs_modulus_Pa": 0.05e6})
    with pytest.warns(RuntimeWarning, match="leaves"):
        steady_state(r, Field(frequency_Hz=0.3))


def test_shapes_at_chosen_instants_are_labelled_by_stroke():
    """(Inextensibility is checked where it can fail: tests/test_rod_analytic.py.)"""
    T = 1 / 0.7
    res = simulate(Robot(), Field(), shape_times_s=[0.0, 0.25 * T, 0.75 * T])
    ds = res.dataset
    assert ds.stroke.values.tolist() == ["propulsive", "propulsive", "recovery"]
    # the shape at the period start is that of the orbit's start state
    np.testing.assert_array_equal(ds.shape_x.values[0], geometry.shape(res.system.P, res.orbit.y0[:-1])[:, 0])
    np.testing.assert_allclose(ds.arc_length.values[[0, -1]], [0.0, Robot().cilium.length_m], rtol=1e-14)
    with pytest.raises(ValueError, match="shape_times_s"):
        simulate(Robot(), Field(), shape_times_s=[2 * T])
