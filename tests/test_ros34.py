"""The third-order W-method ROS34PW2 (solver.stepper.ros34_step_into, SolverSettings.stepper)."""

import math

import numpy as np
import pytest

from paddlebot.field import period_segments
from paddlebot.params import Field, Robot, SolverSettings, set_dotted
from paddlebot.physics import cilium as kern
from paddlebot.simulate import steady_state
from paddlebot.solver import stepper as S

A = np.zeros((4, 4))
G = np.zeros((4, 4))
A[1, 0] = S.A34_21
A[2, :2] = S.A34_31, S.A34_32
A[3, :3] = S.A34_41, S.A34_42, S.A34_43
G[1, 0] = S.G34_21
G[2, :2] = S.G34_31, S.G34_32
G[3, :3] = S.G34_41, S.G34_42, S.G34_43
B = np.array([S.B34_1, S.B34_2, S.B34_3, S.B34_4])
C = A.sum(axis=1)
DU = np.array([S.DU_1, S.DU_2, S.DU_3, S.DU_4])
DW = np.array([S.DW_1, S.DW_2, S.DW_3, S.DW_4])
GAUSS = (S.GAUSS_S1, S.GAUSS_S2)


def _w_step(f, a, J, t, y, h):
    """Generic ROS34PW2 step with the given W-matrix J, plus the body-displacement rule of the
    kernel: X = int a(y) . dy along the dense output, 2-point Gauss."""
    n = y.size
    M = np.eye(n) - h * S.G34 * J
    ks = []
    for i in range(4):
        Y = y + sum((A[i, j] * ks[j] for j in range(i)), np.zeros(n))
        rhs = h * f(t + C[i] * h, Y) + h * J @ sum((G[i, j] * ks[j] for j in range(i)), np.zeros(n))
        ks.append(np.linalg.solve(M, rhs))
    K = np.array(ks)
    dX = 0.0
    for s in GAUSS:
        dX += 0.5 * a(y + (s * DU + s * s * DW) @ K) @ ((DU + 2 * s * DW) @ K)
    return y + B @ K, dX


def _orders(f, a, jac, y0, T, wrong, Ns=(10, 20, 40, 80)):
    def run(N, wrong):
        y, X, h = y0.copy(), 0.0, T / N
        for i in range(N):
            y, dX = _w_step(f, a, jac(i * h, y) + wrong, i * h, y, h)
            X += dX
        return y, X

    yr, Xr = run(4096, 0.0 * wrong)
    ey, eX = [], []
    for N in Ns:
        y, X = run(N, wrong)
        ey.append(np.max(np.abs(y - yr)))
        eX.append(abs(X - Xr))
    ey, eX = np.array(ey), np.array(eX)
    return np.log2(ey[:-1] / ey[1:]), np.log2(eX[:-1] / eX[1:])


def test_coefficients_are_stiffly_accurate_L_stable_and_dense_output_consistent():
    assert np.allclose(B, A[3] + G[3] + np.r_[0, 0, 0, S.G34], atol=1e-15)
    gp = G.sum(axis=1)
    assert abs(B.sum() - 1) < 1e-14 and abs(B @ C - 0.5) < 1e-14 and abs(B @ gp + S.G34) < 1e-14
    # dense output: second order for any W, and the step's b at s = 1
    assert abs(DU.sum() - 1) < 1e-14 and abs(DU @ C) < 1e-14 and abs(DU @ gp + S.G34) < 1e-14
    assert np.allclose(DU + DW, B, atol=1e-15)
    for z in (-1e4, -1e8, -1e12):  # R(z) -> 0
        y, _ = _w_step(lambda t, y: z * y, lambda y: y, np.array([[z]]), 0.0, np.array([1.0]), 1.0)
        assert abs(y[0]) < 10.0 / abs(z)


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


def _dense_step(P, th, phi, t, h, seg, K, b, ell):
    """The kernel's step written densely: theta and phi as one system with
    W = I + gamma h diag(R_n^{-1} (K + K_mag), -d1)."""
    n = th.size
    lo, hi = P[kern.I_SMIN], P[kern.I_SMAX]
    Rn, _ = kern.resistance_matrix(P, th, phi)
    _, dmag = kern.generalized_forces(P, th, phi, S.field_at(seg, t), K, b, ell)
    _, d1 = S._disk(P, kern.end_angle(th), phi, S.field_at(seg, t), seg[S.S_SGN])
    J = np.zeros((n + 1, n + 1))
    J[:n, :n] = -np.linalg.solve(Rn, K + np.diag(dmag))
    J[n, n] = d1

    def F(tt, z):
        R, _ = kern.resistance_matrix(P, z[:n], z[n])
        bx = S.field_at(seg, tt)
        Q, _ = kern.generalized_forces(P, z[:n], z[n], bx, K, b, ell)
        r, _ = S._disk(P, kern.end_angle(z[:n]), z[n], bx, seg[S.S_SGN])
        return np.r_[np.linalg.solve(R, Q), r]

    z = np.r_[th, phi]
    M = np.eye(n + 1) - h * S.G34 * J
    ks = []
    for i in range(4):
        Y = z + sum((A[i, j] * ks[j] for j in range(i)), np.zeros(n + 1))
        Y[n] = min(max(Y[n], lo), hi)
        rhs = h * F(t + C[i] * h, Y) + h * J @ sum((G[i, j] * ks[j] for j in range(i)), np.zeros(n + 1))
        ks.append(np.linalg.solve(M, rhs))
    Kk = np.array(ks)
    dX = 0.0
    for s in GAUSS:
        p = z + (s * DU + s * s * DW) @ Kk
        _, a = kern.resistance_matrix(P, p[:n], min(max(p[n], lo), hi))
        dX += 0.5 * a @ ((DU + 2 * s * DW) @ Kk)[:n]
    zn = z + B @ Kk
    return zn[:n], min(max(zn[n], lo), hi), dX


@pytest.mark.parametrize("n,fixed,mode,wave", [(7, False, "lag", "square"), (50, False, "lag", "sine"),
                                               (50, False, "torque", "square"), (7, True, "torque", "sine")])
def test_ros34_step_matches_the_dense_w_method(n, fixed, mode, wave):
    rng = np.random.default_rng(3)
    r = set_dotted(Robot(), {"disk.mode": mode, "disk.moment_A_m2": 1e-13 if mode == "torque" else 0.0})
    if fixed:
        r = set_dotted(r, "body.drag_law", "fixed")
    P = kern.pack(r, n)
    K, b = kern.stiffness_matrix(P)
    ell = kern.magnetized_lengths(P)
    seg = period_segments(Field(waveform=wave))[0]
    kd, kl, ku = kern.stiffness_bands(K)
    W3, W1 = S.make_workspace(n)
    for h in (1e-4, 1e-2):
        # a bent cilium (a random state would move by ~1e5 rad in a 1e-2 s step)
        th = P[kern.I_ALPHA0] - 0.8 * np.linspace(0, 1, n) ** 2 + 0.02 * rng.standard_normal(n).cumsum() / math.sqrt(n)
        phi = float(rng.uniform(0.2, 1.3))
        t1 = th.copy()
        p1, x1 = S.ros34_step_into(P, t1, phi, 0.05, h, seg, kd, kl, ku, b, ell, W3, W1)
        t0, p0, x0 = _dense_step(P, th, phi, 0.05, h, seg, K, b, ell)
        assert np.max(np.abs(t1 - t0)) <= 1e-8 * np.max(np.abs(t0 - th))
        assert abs(p1 - p0) <= 1e-9
        assert abs(x1 - x0) <= 1e-8 * abs(x0) + 1e-30


def test_constant_body_speed_row_gives_exactly_a_dot_dtheta():
    """A fixed body (a = 0) never moves, even in a stiff step after a switch (h = 1e-2 s, fast
    modes ~1e-5 s). (Exactness for any constant a: Gauss integrates the linear dtheta/ds exactly.)"""
    P = kern.pack(set_dotted(Robot(), "body.drag_law", "fixed"), 20)
    K, b = kern.stiffness_matrix(P)
    ell = kern.magnetized_lengths(P)
    kd, kl, ku = kern.stiffness_bands(K)
    W3, W1 = S.make_workspace(20)
    th = np.full(20, P[kern.I_ALPHA0])
    _, dX = S.ros34_step_into(P, th, 0.1, 0.0, 1e-2, period_segments(Field())[0], kd, kl, ku, b, ell, W3, W1)
    assert dX == 0.0


def _speeds(stepper, ms, field=None, segments=20):
    return np.array([steady_state(Robot(), field or Field(),
                                  SolverSettings(stepper=stepper, segments=segments, steps_per_stroke=m)).mean_speed_m_s
                     for m in ms])


def test_real_model_time_convergence_is_third_order():
    """Default robot, 20 links: the change of the mean speed per halving of the step falls ~8x."""
    v = _speeds("ros34pw2", (12, 24, 48, 96))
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
