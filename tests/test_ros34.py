"""The Rosenbrock tableaus (solver.tableau) and the third-order W-method ROS34PW2
(solver.stepper.ros34_step_into, SolverSettings.stepper)."""

import math

import numpy as np
import pytest
from _reference import ros34_step_dense

from paddlebot.drive import period_segments
from paddlebot.params import Field, Robot, SolverSettings, set_dotted
from paddlebot.physics import forces, geometry, packing
from paddlebot.simulation import steady_state
from paddlebot.solver import stepper as S
from paddlebot.solver.tableau import ROS2, ROS34PW2

TAB = ROS34PW2
A, G, B, C = TAB.alpha, TAB.Gamma, TAB.b, TAB.c
DU, DW = TAB.dense_u, TAB.dense_w
GAUSS = (S.GAUSS_S1, S.GAUSS_S2)


def _w_step(f, a, J, t, y, h, tab=TAB):
    """Generic Rosenbrock W-step of ``tab`` with the given W-matrix J, plus the body-displacement
    rule of the kernel: X = int a(y) . dy along the dense output, 2-point Gauss (0 without one)."""
    n = y.size
    M = np.eye(n) - h * tab.gamma * J
    ks = []
    for i in range(tab.stages):
        Y = y + sum((tab.alpha[i, j] * ks[j] for j in range(i)), np.zeros(n))
        rhs = h * f(t + tab.c[i] * h, Y) + h * J @ sum((tab.Gamma[i, j] * ks[j] for j in range(i)), np.zeros(n))
        ks.append(np.linalg.solve(M, rhs))
    K = np.array(ks)
    dX = 0.0
    if tab.dense_u is not None:
        for s in GAUSS:
            dX += 0.5 * a(y + (s * tab.dense_u + s * s * tab.dense_w) @ K) @ ((tab.dense_u + 2 * s * tab.dense_w) @ K)
    return y + tab.b @ K, dX


def _orders(f, a, jac, y0, T, wrong, Ns=(10, 20, 40, 80), tab=TAB):
    def run(N, wrong):
        y, X, h = y0.copy(), 0.0, T / N
        for i in range(N):
            y, dX = _w_step(f, a, jac(i * h, y) + wrong, i * h, y, h, tab)
            X += dX
        return y, X

    yr, Xr = run(4096, 0.0 * wrong)
    ey, eX = [], []
    for N in Ns:
        y, X = run(N, wrong)
        ey.append(np.max(np.abs(y - yr)))
        eX.append(abs(X - Xr))
    ey, eX = np.array(ey), np.array(eX)
    oX = np.log2(eX[:-1] / eX[1:]) if tab.dense_u is not None else None
    return np.log2(ey[:-1] / ey[1:]), oX


def test_coefficients_are_stiffly_accurate_L_stable_and_dense_output_consistent():
    assert np.allclose(B, A[3] + G[3] + np.r_[0, 0, 0, TAB.gamma], atol=1e-15)
    gp = G.sum(axis=1)
    assert abs(B.sum() - 1) < 1e-14 and abs(B @ C - 0.5) < 1e-14 and abs(B @ gp + TAB.gamma) < 1e-14
    # dense output: second order for any W, and the step's b at s = 1
    assert abs(DU.sum() - 1) < 1e-14 and abs(DU @ C) < 1e-14 and abs(DU @ gp + TAB.gamma) < 1e-14
    assert np.allclose(DU + DW, B, atol=1e-15)
    for z in (-1e4, -1e8, -1e12):  # R(z) -> 0
        y, _ = _w_step(lambda t, y: z * y, lambda y: y, np.array([[z]]), 0.0, np.array([1.0]), 1.0)
        assert abs(y[0]) < 10.0 / abs(z)


def test_ros2_tableau_is_verwers_method_and_the_kernel_reads_its_transformed_form():
    """Order-2 conditions (any W: sum b = 1, sum b_i (c_i + g_i) = 1/2 - gamma), L-stability
    (gamma = 1 + 1/sqrt(2)), and the transformed coefficients the kernel uses are exactly
    Verwer et al.'s: Y2 = y + h k1, k2 solves f(Y2) - 2 k1, y_new = y + h (3/2 k1 + 1/2 k2)."""
    g = ROS2.gamma
    assert g == 1 + 1 / math.sqrt(2)
    gp = ROS2.Gamma.sum(axis=1)
    assert ROS2.b.sum() == 1.0 and abs(ROS2.b @ (ROS2.c + gp) - (0.5 - g)) < 1e-15
    a, Cc, m = ROS2.transformed()
    assert (a[1, 0], Cc[1, 0], m[0], m[1]) == (1.0, -2.0, 1.5, 0.5)
    assert np.array_equal(S.R2_A, a) and np.array_equal(S.R2_C, Cc) and np.array_equal(S.R2_M, m)
    assert S.R34_ALPHA is ROS34PW2.alpha and S.R34_GAMMA == ROS34PW2.gamma
    for z in (-1e4, -1e8):  # R(z) -> 0
        y, _ = _w_step(lambda t, y: z * y, lambda y: y, np.array([[z]]), 0.0, np.array([1.0]), 1.0, ROS2)
        assert abs(y[0]) < 10.0 / abs(z)
    # the transformed form is the same method: one step agrees with the standard form
    f = lambda t, y: np.array([-y[1] + np.cos(t), y[0] - 0.5 * y[1] ** 2])
    J, y0, h = np.array([[0.3, -1.0], [1.2, -0.4]]), np.array([0.5, 0.2]), 0.1
    ys, _ = _w_step(f, None, J, 0.0, y0, h, ROS2)
    Mi = np.linalg.inv(np.eye(2) - g * h * J)
    u1 = Mi @ (h * f(0.0, y0))
    u2 = Mi @ (h * f(h, y0 + a[1, 0] * u1) + Cc[1, 0] * u1)
    np.testing.assert_allclose(y0 + m[0] * u1 + m[1] * u2, ys, rtol=1e-14)


@pytest.mark.parametrize("wrong", [np.zeros((2, 2)), np.array([[0.7, -0.3], [2.0, 1.1]])])
def test_ros2_tableau_is_second_order_with_exact_and_wrong_jacobian(wrong):
    oy, _ = _orders(_f, _a, _jac, np.array([0.5, 0.2]), 1.0, wrong, tab=ROS2)
    assert np.all((oy > 1.8) & (oy < 2.3)), oy


def _f(t, y):
    return np.array([-y[1] + 0.3 * np.sin(y[0]) * y[1] + np.cos(t), y[0] - 0.5 * y[1] ** 2 + 0.2 * t * y[0]])


def _jac(t, y):
    return np.array([[0.3 * np.cos(y[0]) * y[1], -1 + 0.3 * np.sin(y[0])], [1 + 0.2 * t, -y[1]]])


def _a(y):
    return np.array([1 + 0.5 * np.sin(y[1]) + 0.3 * y[0] ** 2, 0.7 * np.cos(y[0]) + 0.4 * y[1]])


@pytest.mark.parametrize("wrong", [np.zeros((2, 2)), np.array([[0.7, -0.3], [2.0, 1.1]]), "zero"])
def test_order_three_with_exact_and_wrong_jacobian(wrong):
    """A non-autonomous nonlinear ODE and its line integral X = int a(y) . dy: order 3 with the
    exact Jacobian, a perturbed one and W = I (J = 0): a W-method."""
    y0 = np.array([0.5, 0.2])
    if isinstance(wrong, str):
        jac, wrong = (lambda t, y: np.zeros((2, 2))), np.zeros((2, 2))
    else:
        jac = _jac
    oy, oX = _orders(_f, _a, jac, y0, 1.0, wrong)
    assert np.all((oy > 2.7) & (oy < 3.4)), oy
    assert np.all((oX > 2.7) & (oX < 3.6)), oX


def test_order_three_on_the_scalar_linear_test_equation():
    lam = -2.0
    for wrong in (0.0, 2.5, -5.0):
        e = []
        for N in (10, 20, 40, 80):
            y, h = np.array([1.0]), 1.0 / N
            for _ in range(N):
                y, _ = _w_step(lambda t, y: lam * y, lambda y: y, np.array([[lam + wrong]]), 0.0, y, h)
            e.append(abs(y[0] - math.exp(lam)))
        o = np.log2(np.array(e[:-1]) / np.array(e[1:]))
        assert np.all(o > 2.4) and np.all(o < 3.3), (wrong, o)


@pytest.mark.parametrize("n,fixed,mode,wave", [(7, False, "lag", "square"), (50, False, "lag", "sine"),
                                               (50, False, "torque", "square"), (7, True, "torque", "sine")])
def test_ros34_step_matches_the_dense_w_method(n, fixed, mode, wave):
    rng = np.random.default_rng(3)
    r = set_dotted(Robot(), {"disk.mode": mode, "disk.moment_A_m2": 1e-13 if mode == "torque" else 0.0})
    if fixed:
        r = set_dotted(r, "body.drag_law", "fixed")
    P = packing.pack(r, n)
    K, b = forces.stiffness_matrix(P)
    ell = geometry.magnetized_lengths(P)
    seg = period_segments(Field(waveform=wave))[0]
    kd, kl, ku = forces.stiffness_bands(K)
    W3, W1 = S.make_workspace(n)
    for h in (1e-4, 1e-2):
        # a bent cilium (a random state would move by ~1e5 rad in a 1e-2 s step)
        th = P[packing.I_ALPHA0] - 0.8 * np.linspace(0, 1, n) ** 2 + 0.02 * rng.standard_normal(n).cumsum() / math.sqrt(n)
        phi = float(rng.uniform(0.2, 1.3))
        t1 = th.copy()
        p1, x1 = S.ros34_step_into(P, t1, phi, 0.05, h, seg, kd, kl, ku, b, ell, W3, W1)
        t0, p0, x0 = ros34_step_dense(P, th, phi, 0.05, h, seg, K, b, ell)
        assert np.max(np.abs(t1 - t0)) <= 1e-8 * np.max(np.abs(t0 - th))
        assert abs(p1 - p0) <= 1e-9
        assert abs(x1 - x0) <= 1e-8 * abs(x0) + 1e-30


def test_constant_body_speed_row_gives_exactly_a_dot_dtheta():
    """A fixed body (a = 0) never moves, even in a stiff step after a switch (h = 1e-2 s, fast
    modes ~1e-5 s). (Exactness for any constant a: Gauss integrates the linear dtheta/ds exactly.)"""
    P = packing.pack(set_dotted(Robot(), "body.drag_law", "fixed"), 20)
    K, b = forces.stiffness_matrix(P)
    ell = geometry.magnetized_lengths(P)
    kd, kl, ku = forces.stiffness_bands(K)
    W3, W1 = S.make_workspace(20)
    th = np.full(20, P[packing.I_ALPHA0])
    _, dX = S.ros34_step_into(P, th, 0.1, 0.0, 1e-2, period_segments(Field())[0], kd, kl, ku, b, ell, W3, W1)
    assert dX == 0.0


def _speeds(stepper, ms, field=None, segments=48):
    return np.array([steady_state(Robot(), field or Field(),
                                  SolverSettings(accuracy="fixed", stepper=stepper, segments=segments,
                                                 steps_per_stroke=m)).mean_speed_m_s
                     for m in ms])


def test_real_model_time_convergence_is_third_order():
    """Default robot, 48 links, steps graded with p = 3 (the defaults): the change of the mean speed
    per halving of the step falls ~8x (5.0, 9.4 seen)."""
    v = _speeds("ros34pw2", (16, 32, 64, 128))
    d = np.abs(np.diff(v))
    ratios = d[:-1] / d[1:]
    assert np.all((ratios > 5) & (ratios < 12)) or np.all(d[1:] < 1e-10 * abs(v[-1])), ratios


def test_ros34_and_ros2_agree_on_the_converged_speed():
    v34 = _speeds("ros34pw2", (192,))[0]
    v2 = _speeds("ros2", (768,))[0]
    assert abs(v34 - v2) < 1e-4 * abs(v34)


def test_stepper_setting_reaches_the_integrator():
    v2 = _speeds("ros2", (12,))[0]
    v34 = _speeds("ros34pw2", (12,))[0]
    assert v2 != v34
    assert SolverSettings().stepper in ("ros2", "ros34pw2")
