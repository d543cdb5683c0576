"""The rod alone against beam theory and the elastica (disk off, body held)."""

import math

import numpy as np
import pytest
import scipy.linalg
from scipy.optimize import root

from paddlebot.physics import drag, forces, geometry, packing
from paddlebot.physics.resistance import rft_coefficients

N = 50


def _kernels(robot, n=N, magnetized=0):
    P = packing.pack(robot, n, magnetized)
    K, b = forces.stiffness_matrix(P)
    ell = geometry.magnetized_lengths(P)
    return P, K, b, ell


def test_slowest_relaxation_time_matches_beam_theory(bare_rod):
    robot = bare_rod()
    P, K, b, ell = _kernels(robot)
    th0 = np.full(N, P[packing.I_ALPHA0])
    R, _ = drag.resistance_matrix(P, th0, 0.0)
    lam = scipy.linalg.eigvals(K, R).real
    tau_model = 1.0 / lam.min()
    c = robot.cilium
    _, c_n = rft_coefficients(robot.fluid.viscosity_Pa_s, c.q_m, c.diameter_m)
    tau_beam = c_n * c.length_m**4 / (12.3624 * c.bending_stiffness_N_m2)
    # Euler-Bernoulli with normal drag only: C_N y_t = -EI y_ssss; 2 % covers the O(ds^2) mesh error
    assert tau_model == pytest.approx(tau_beam, rel=0.02)
    assert 0.3 < tau_beam < 0.5  # the default cilium's slow mode, ~0.4 s without the disk


def _static(P, K, b, ell, load, bx=0.0):
    """Equilibrium angles under an extra generalized-force function load(theta)."""
    th0 = np.full(K.shape[0], P[packing.I_ALPHA0])

    def resid(th):
        Q, _ = forces.generalized_forces(P, th, 0.0, bx, K, b, ell)
        return (Q + load(th)) / (P[packing.I_EI] / P[packing.I_DS])  # the mean link sets the scale

    sol = root(resid, th0, method="hybr", tol=1e-13)
    # hybr may stop "not making good progress" at rounding level: the residual (rad) is the criterion
    assert np.max(np.abs(resid(sol.x))) < 1e-12, sol.message
    return sol.x


# the zoned mesh: 48 links of 1.198 um below the magnetized 2.5 um, 1 link of 2.5 um on it (a 2x jump)
@pytest.mark.parametrize("magnetized", [0, 1])
def test_tip_force_deflection_is_FL3_over_3EI(bare_rod, magnetized):
    robot = bare_rod(magnetization_A_per_m=0.0)
    P, K, b, ell = _kernels(robot, magnetized=magnetized)
    c = robot.cilium
    EI, L, ds = c.bending_stiffness_N_m2, c.length_m, P[packing.N_PARAMS:]
    F = 1e-6 * EI / L**2  # deflection ~ 3e-7 L: linear theory
    th = _static(P, K, b, ell, lambda th: ds * F * (-np.sin(th)))  # force F along +x at the tip
    tip_x = np.sum(ds * np.cos(th))
    assert tip_x == pytest.approx(F * L**3 / (3 * EI), rel=0.01)


@pytest.mark.parametrize("magnetized", [0, 1])
def test_tip_couple_deflection_is_ML2_over_2EI(bare_rod, magnetized):
    """Exact on any mesh for the angles (a constant moment gives a linear alpha(s), which the
    midpoint differences of the bending energy reproduce exactly); the shape's midpoint rule
    leaves O(ds^2)."""
    robot = bare_rod(magnetization_A_per_m=0.0)
    P, K, b, ell = _kernels(robot, magnetized=magnetized)
    c = robot.cilium
    EI, L, ds = c.bending_stiffness_N_m2, c.length_m, P[packing.N_PARAMS:]
    M = -1e-6 * EI / L  # clockwise couple bends the tip toward +x
    load = lambda th: np.where(np.arange(th.size) == th.size - 1, M, 0.0)
    th = _static(P, K, b, ell, load)
    tip_x = np.sum(ds * np.cos(th))
    assert tip_x == pytest.approx(-M * L**2 / (2 * EI), rel=0.01)
    mid = geometry.joint_positions(P)[:-1] + ds / 2
    np.testing.assert_allclose(th - P[packing.I_ALPHA0], M / EI * mid, rtol=1e-6)


def test_elastica_under_uniform_magnetic_torque(bare_rod):
    """Fully magnetized along the tangent, Cm = m B L^2 / EI = 1: EI a'' = m B sin a, a(0) = 90 deg."""
    robot = bare_rod(magnetized_length_m=60e-6, magnetization_angle_deg=0.0)
    P, K, b, ell = _kernels(robot)
    c = robot.cilium
    bx = c.bending_stiffness_N_m2 / (c.moment_per_length_A_m * c.length_m**2)
    th = _static(P, K, b, ell, lambda th: 0.0 * th, bx=bx)
    assert math.degrees(geometry.end_angle(th)) == pytest.approx(63.57, abs=0.5)


# Inextensibility in the angle formulation: positions are integrals of the unit tangent, so no
# length can change by construction (a check of link lengths cannot fail). What can be wrong is
# (a) the shape built from the angles (midpoint angles, ds) and (b) whether the velocities the
# drag sees are the time derivative of those positions, with no tangential stretching: a wrong
# lever arm, a missing half link or body velocity would break the two tests below.


def _arc_angles(n, alpha0, kappa, L):
    """Link (midpoint) angles of the constant-curvature arc alpha(s) = alpha0 + kappa s."""
    return alpha0 + kappa * (np.arange(n) + 0.5) * L / n


def test_shape_is_the_integral_of_the_unit_tangent(bare_rod):
    """The tip of geometry.shape for the arc alpha(s) = alpha0 + kappa s (kappa L = 2 rad) equals
    int_0^L (cos alpha, sin alpha) ds, with the midpoint rule's second-order error L (kappa ds)^2 / 24."""
    robot = bare_rod()
    L = robot.cilium.length_m
    a0, kappa = math.pi / 2, 2.0 / L
    exact = np.array([math.sin(a0 + kappa * L) - math.sin(a0), math.cos(a0) - math.cos(a0 + kappa * L)]) / kappa
    errs = []
    for n in (100, 200, 400):
        xy = geometry.shape(packing.pack(robot, n), _arc_angles(n, a0, kappa, L))
        assert xy[0].tolist() == [0.0, 0.0]
        errs.append(np.linalg.norm(xy[-1] - exact))
        assert errs[-1] < 1.2 * L * (kappa * L / n) ** 2 / 24
    assert errs[0] / errs[1] == pytest.approx(4.0, rel=0.01) and errs[1] / errs[2] == pytest.approx(4.0, rel=0.01)


def _node_velocity_fields(P, th, eps=1e-6):
    """d(node positions)/d(theta_j) by central differences of geometry.shape: (n, n + 1, 2)."""
    n = th.size
    out = np.empty((n, n + 1, 2))
    for j in range(n):
        e = np.zeros(n)
        e[j] = eps
        out[j] = (geometry.shape(P, th + e) - geometry.shape(P, th - e)) / (2 * eps)
    return out


@pytest.mark.parametrize("body, magnetized", [("fixed", 0), ("paper", 0), ("paper", 1)])
def test_drag_matrix_is_the_rft_dissipation_of_the_shapes_motion(body, magnetized):
    """R_eff from the kernel equals the resistance built from the shape's own motion: the velocity
    field of a unit rate of link j is d(shape)/d(theta_j), linear along each link; RFT drag
    C = C_T t t + C_N p p integrated exactly (2-point Gauss), the disk's mu K at the tip, the
    rotational couple -zeta_r alpha_L' on the tip link, and (free body) U eliminated from zero
    total force with N paddles. Also on a zoned mesh (19 links of 3.03 um, one of 2.5 um)."""
    from paddlebot.params import Robot, set_dotted
    from paddlebot.physics.resistance import (
        disk_rotational_drag,
        disk_translational_tensor,
    )

    robot = set_dotted(Robot(), "body.drag_law", body)
    n = 20
    P = packing.pack(robot, n, magnetized)
    rng = np.random.default_rng(5)
    L, mu = robot.cilium.length_m, robot.fluid.viscosity_Pa_s
    ds = P[packing.N_PARAMS:]
    c_t, c_n = rft_coefficients(mu, robot.cilium.q_m, robot.cilium.diameter_m)
    th = _arc_angles(n, 1.9, -1.5 / L, L) + 0.05 * rng.standard_normal(n)
    phi = 0.7
    Wn = _node_velocity_fields(P, th)  # (link j, node, xy)
    gauss = (0.5 - math.sqrt(3) / 6, 0.5 + math.sqrt(3) / 6)
    R = np.zeros((n, n))
    r_ux = np.zeros(n)  # x-force of one paddle per unit link rate (N s / m x m / rad)
    r_uu = 0.0
    ex = np.array([1.0, 0.0])
    for k in range(n):
        t, p = np.array([math.cos(th[k]), math.sin(th[k])]), np.array([-math.sin(th[k]), math.cos(th[k])])
        C = c_t * np.outer(t, t) + c_n * np.outer(p, p)
        for g in gauss:
            w = (1 - g) * Wn[:, k] + g * Wn[:, k + 1]  # (n, 2): field of each unit rate at this point
            R += 0.5 * ds[k] * w @ C @ w.T
            r_ux += 0.5 * ds[k] * w @ C @ ex
            r_uu += 0.5 * ds[k] * ex @ C @ ex
    wt = ds[-1] / (ds[-2] + ds[-1])  # the end angle extrapolated linearly from the last two midpoints
    assert P[packing.I_TIPW] == pytest.approx(wt, rel=1e-15) and (wt == 0.5) == (magnetized == 0)
    aL = (1 + wt) * th[-1] - wt * th[-2]
    Kd = mu * disk_translational_tensor(robot.disk.radius_m, aL, phi)
    w_tip = Wn[:, -1]
    R += w_tip @ Kd @ w_tip.T
    r_ux += w_tip @ Kd @ ex
    r_uu += ex @ Kd @ ex
    zr = disk_rotational_drag(mu, robot.disk.radius_m)
    R[-1, -1] += (1 + wt) * zr
    R[-1, -2] -= wt * zr
    if body != "fixed":
        N, zeta = robot.n_paddles, 8.5 * mu * robot.body.radius_m
        a = -N * r_ux / (zeta + N * r_uu)
        R += np.outer(r_ux, a)
    R_kernel, a_kernel = drag.resistance_matrix(P, th, phi)
    # central differences with eps = 1e-6 rad: error ~eps^2 of the entries
    np.testing.assert_allclose(R_kernel, R, rtol=0, atol=1e-8 * np.abs(R).max())
    if body != "fixed":
        np.testing.assert_allclose(a_kernel, a, rtol=0, atol=1e-8 * np.abs(a).max())
