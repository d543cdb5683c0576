"""The O(n) structured resistance solve against the dense matrices (drag.resistance_matrix)."""

import math

import numpy as np
import pytest
from _reference import ros2_step_dense

from paddlebot.drive import period_segments
from paddlebot.field import S_T0, S_T1
from paddlebot.params import Field, Robot, set_dotted
from paddlebot.physics import drag, forces, geometry, packing, semiseparable
from paddlebot.solver import stepper

EPS = np.finfo(float).eps


def _robot(body_fixed: bool, radius: float, mode: str) -> Robot:
    r = set_dotted(Robot(), {"disk.radius_m": radius, "disk.mode": mode,
                             "disk.moment_A_m2": 1e-13 if mode == "torque" else 0.0})
    if body_fixed:
        r = set_dotted(r, "body.drag_law", "fixed")
    return r


def _state(rng, n):
    th = 1.2 + 0.6 * rng.standard_normal(n).cumsum() / math.sqrt(n)
    return th, float(rng.uniform(0.05, 1.45))


def _pack(robot: Robot, n: int, zoned: bool) -> np.ndarray:
    """The kernels' parameters on a uniform mesh or on a zoned one with 1 (n < 7), 2 or 3 links
    on the magnetized 2.5 um (links of unequal length, the tip extrapolation weight w != 1/2)."""
    P = packing.pack(robot, n, (1 if n < 7 else 2 if n < 50 else 3) if zoned else 0)
    assert (P[packing.I_TIPW] < 0.2) if zoned and n < 7 else (P[packing.I_TIPW] == 0.5)  # 2.5 um after 19.2 um
    return P


CASES = [(n, fixed, rd, mode, zoned) for n in (4, 7, 50) for fixed in (False, True)
         for rd in (0.0, 15e-6) for mode in ("lag", "torque") for zoned in (False, True)]


@pytest.mark.parametrize("n,fixed,rd,mode,zoned", CASES)
def test_structured_solve_matches_dense(n, fixed, rd, mode, zoned):
    rng = np.random.default_rng(1000 * n + 100 * fixed + 10 * (rd > 0) + (mode == "torque"))
    P = _pack(_robot(fixed, rd, mode), n, zoned)
    assert P[packing.I_BFIXED] == (1.0 if fixed else 0.0)
    K, b = forces.stiffness_matrix(P)
    kd, kl, ku = forces.stiffness_bands(K)
    ell = geometry.magnetized_lengths(P)
    np.testing.assert_array_equal(np.diag(kd) + np.diag(kl[1:], -1) + np.diag(ku[:-1], 1), K)
    # the magnetized 2.5 um: whole links on a zoned mesh (none of the one below), partial on a uniform one
    assert ell.sum() == pytest.approx(2.5e-6, rel=1e-12)
    if zoned:
        m = int(np.count_nonzero(ell))
        np.testing.assert_allclose(ell[-m:], P[packing.N_PARAMS:][-m:], rtol=1e-12)  # (joints are summed)
        assert np.all(ell[:-m] == 0.0) and geometry.joint_positions(P)[n - m] == P[packing.I_SMAG]
    for _ in range(8):
        th, phi = _state(rng, n)
        bx = float(rng.uniform(-8e-3, 8e-3))
        R, a = drag.resistance_matrix(P, th, phi)
        u, v, dg, lo, a2 = drag.resistance_generators(P, th, phi)
        zero = np.zeros(n)
        # the structured form is the same matrix and body-speed row
        np.testing.assert_allclose(semiseparable.sss_dense(u, v, dg, lo, zero), R, rtol=0, atol=1e-13 * np.abs(R).max())
        np.testing.assert_allclose(a2, a, rtol=1e-13, atol=0)
        np.testing.assert_allclose(drag.body_speed_row(P, th, phi), a, rtol=1e-13, atol=0)
        dth = rng.standard_normal(n)
        assert drag.body_speed_dot(P, th, phi, dth) == pytest.approx(a @ dth, rel=1e-12, abs=1e-14 * np.abs(a) @ np.abs(dth))
        # matvec
        x = rng.standard_normal(n)
        y = semiseparable.sss_matvec(u, v, dg, lo, zero, x, np.empty(n))
        np.testing.assert_allclose(y, R @ x, rtol=0, atol=1e-13 * (np.abs(R) @ np.abs(x)).max())
        # forces with banded K
        Q, dmag = forces.generalized_forces(P, th, phi, bx, K, b, ell)
        Qb, dmb = np.empty(n), np.empty(n)
        forces.generalized_forces_banded(P, th, phi, bx, kd, kl, ku, b, ell, Qb, dmb)
        scale = np.abs(b).max() + np.abs(K).max() * np.abs(th).max() + 1e-300
        np.testing.assert_allclose(Qb, Q, rtol=0, atol=1e-14 * scale)
        np.testing.assert_allclose(dmb, dmag, rtol=1e-14, atol=0)
        # solves: the W matrix R + c (K + K_mag) for step sizes across the graded mesh, and c = 0
        for c in [0.0] + list(10.0 ** rng.uniform(-7, -1, size=3)):
            A = R + c * K + np.diag(c * dmag)
            up = c * ku
            al, qq = np.empty((n, 3)), np.empty((n, 3))
            be, D = np.empty(n), np.empty(n)
            semiseparable.sss_factor(u, v, dg + c * kd + c * dmag, lo + c * kl, up, al, be, D, qq)
            for rhs in (Q, rng.standard_normal(n)):
                x0 = np.linalg.solve(A, rhs)
                x1 = semiseparable.sss_solve(u, up, al, be, D, qq, rhs, np.empty(n))
                tol = max(1e-12, 20 * EPS * np.linalg.cond(A))
                err = np.abs(x1 - x0).max() / np.abs(x0).max()
                assert err < tol, (c, err, tol)


@pytest.mark.parametrize("fixed,rd,mode", [(False, 15e-6, "lag"), (True, 0.0, "lag"), (False, 15e-6, "torque")])
def test_rates_match_dense(fixed, rd, mode):
    rng = np.random.default_rng(7)
    n = 50
    P = packing.pack(_robot(fixed, rd, mode), n)
    K, b = forces.stiffness_matrix(P)
    ell = geometry.magnetized_lengths(P)
    for _ in range(5):
        th, phi = _state(rng, n)
        bx = float(rng.uniform(-8e-3, 8e-3))
        thd, phd, U = forces.rates(P, th, phi, bx, K, b, ell)
        thd0, phd0, U0 = forces.rates_dense(P, th, phi, bx, K, b, ell)
        np.testing.assert_allclose(thd, thd0, rtol=0, atol=1e-11 * np.abs(thd0).max())
        assert phd == phd0
        assert U == pytest.approx(U0, rel=1e-10, abs=1e-12 * abs(thd0).max() * P[packing.I_DS] * n)


@pytest.mark.parametrize("n,fixed,rd,mode,zoned", [(7, False, 15e-6, "lag", False), (50, False, 15e-6, "lag", False),
                                                   (50, True, 0.0, "lag", False), (50, False, 15e-6, "torque", False),
                                                   (4, False, 15e-6, "torque", True), (50, False, 15e-6, "lag", True)])
def test_ros2_step_matches_dense_step(n, fixed, rd, mode, zoned):
    rng = np.random.default_rng(n)
    P = _pack(_robot(fixed, rd, mode), n, zoned)
    K, b = forces.stiffness_matrix(P)
    ell = geometry.magnetized_lengths(P)
    seg = period_segments(Field())[0]
    for h in (1e-6, 1e-4, 1e-2):
        th, phi = _state(rng, n)
        t1, p1, x1 = stepper.ros2_step(P, th, phi, 0.01, h, seg, K, b, ell)
        t0, p0, x0 = ros2_step_dense(P, th, phi, 0.01, h, seg, K, b, ell)
        np.testing.assert_allclose(t1 - th, t0 - th, rtol=0, atol=1e-11 * np.abs(t0 - th).max())
        assert p1 == pytest.approx(p0, rel=1e-13, abs=1e-15)
        assert x1 == pytest.approx(x0, rel=1e-10, abs=1e-22)


def test_integrate_segment_matches_dense_steps():
    """A whole graded segment with the workspace loop against dense steps, recording included."""
    n, steps, grading = 50, 48, 3.0
    P = packing.pack(Robot(), n)
    K, b = forces.stiffness_matrix(P)
    ell = geometry.magnetized_lengths(P)
    seg = period_segments(Field())[0]
    th0 = np.full(n, P[packing.I_ALPHA0])
    phi0 = float(P[packing.I_SMIN])
    rows = steps + 1
    t = np.zeros(rows); th = np.zeros((rows, n)); phi = np.zeros(rows); X = np.zeros(rows)
    th[0], phi[0] = th0, phi0
    th_in = th0.copy()
    thf, phf, Xf, ok = stepper.integrate_segment(P, th_in, phi0, 0.0, seg, steps, grading, K, b, ell, t, th, phi, X, 0)
    assert ok
    np.testing.assert_array_equal(th_in, th0)  # the input is not modified
    thd, phd, Xd = th0.copy(), phi0, 0.0
    t0, dur = seg[S_T0], seg[S_T1] - seg[S_T0]
    tp = t0
    for i in range(1, steps + 1):
        tn = t0 + dur * (i / steps) ** grading
        thd, phd, dX = ros2_step_dense(P, thd, phd, tp, tn - tp, seg, K, b, ell)
        Xd += dX
        np.testing.assert_allclose(th[i], thd, rtol=1e-11, atol=0)
        assert X[i] == pytest.approx(Xd, rel=1e-9)
        tp = tn
    np.testing.assert_array_equal(thf, th[-1])
    assert phf == phi[-1] and Xf == X[-1]
    segs = period_segments(Field())
    a = stepper.integrate_segments(P, th0, phi0, 0.0, segs, steps, grading, K, b, ell)
    y, Xs = th0.copy(), 0.0
    ph = phi0
    for k in range(segs.shape[0]):
        y, ph, Xs, ok = stepper.integrate_segment(P, y, ph, Xs, segs[k], steps, grading, K, b, ell,
                                                  np.zeros(1), np.zeros((1, 1)), np.zeros(1), np.zeros(1), -1)
    np.testing.assert_array_equal(a[0], y)
    assert a[2] == Xs and a[3]
