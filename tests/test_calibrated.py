"""The calibrated hydrodynamic model (physics/calibrated.py) and its stored fit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from paddlebot.params import Field, Robot
from paddlebot.physics import calibrated, drag, packing
from paddlebot.physics.stokes_robot import eliminate_body


def test_rft_generalized_eliminates_to_the_compiled_rft_resistance():
    """The five-term RFT resistance, U eliminated, is drag.resistance_matrix to round-off (1e-12),
    for N = 1 and 40 on a zoned mesh: the calibration scales exactly the terms the solver uses."""
    for n_pad in (1, 40):
        robot = Robot(n_paddles=n_pad)
        P = packing.pack(robot, 12, 2)
        th = np.full(12, math.pi / 2) + np.linspace(0.0, 0.7, 12) ** 2
        R, a = eliminate_body(calibrated.rft_generalized(P, th, 1.1))
        R0, a0 = drag.resistance_matrix(P, th, 1.1)
        assert np.abs(R - R0).max() <= 1e-12 * np.abs(R0).max()
        assert np.abs(a - a0).max() <= 1e-12 * np.abs(a0).max()


def test_calibrate_scales_only_the_five_terms():
    """calibrate() multiplies C_T, C_N, the disk's viscosity and rotational drag by c_p and the body's
    drag by c_b, and leaves every other entry of the packed vector as it was."""
    robot = Robot()
    P = packing.pack(robot, 16)
    Q = calibrated.calibrate(P, robot)
    k = calibrated.factors(robot)
    slots = [slot for _, slot in calibrated.TERMS]
    for (_, slot), f in zip(calibrated.TERMS, k):
        assert Q[slot] == pytest.approx(P[slot] * f, rel=1e-15)
    others = np.setdiff1d(np.arange(P.size), slots)
    assert np.array_equal(Q[others], P[others])
    assert np.all((k > 0.05) & (k < 20.0))


def test_stored_reference_points_are_reproduced():
    """The data file's first bulk point of the default robot: the calibrated speed recomputed here
    (the reference's mesh, physics.calibrated's factors and speed factor) equals the stored one to
    1e-6, and is within max(5 %, 2 x the fit's RMS residual) of the stored Stokeslet reference."""
    from paddlebot.solver.stokes_robot import corrected_rft_speed

    data = calibrated.load()
    pts = [p for p in data["points"] if p["name"] == "default" and p["wall_height_m"] is None]
    if not pts:
        pytest.skip("no stored default-robot point")
    p = pts[0]
    robot, f = Robot(), p["frequency_Hz"]
    u = corrected_rft_speed(robot, Field(frequency_Hz=f), calibrated.factors(robot, None, f)) \
        * calibrated.speed_factor(robot, None, f)
    assert u == pytest.approx(p["calibrated_m_s"], rel=1e-6)
    tol = max(0.05, 2.0 * calibrated.residual(robot))
    assert abs(u - p["reference_m_s"]) <= tol * abs(p["reference_m_s"])


def test_residual_is_the_rms_of_the_stored_residuals():
    """residual() is the RMS of the stored relative residuals of its set (bulk / wall)."""
    r = np.asarray(calibrated.load()["residuals"]["bulk"], dtype=float)
    assert calibrated.residual(Robot()) == pytest.approx(float(np.sqrt(np.mean(r ** 2))), rel=1e-12)
    assert isinstance(calibrated.CALIBRATION_ID, str) and len(calibrated.CALIBRATION_ID) == 12
