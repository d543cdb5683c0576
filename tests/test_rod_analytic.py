"""The rod alone against beam theory and the elastica (disk off, body held)."""

import math

import numpy as np
import pytest
import scipy.linalg
from scipy.optimize import root

from paddlebot.physics import cilium as kern
from paddlebot.physics.resistance import rft_coefficients


N = 50


def _kernels(robot, n=N):
    P = kern.pack(robot, n)
    K, b = kern.stiffness_matrix(P)
    ell = kern.magnetized_lengths(P)
    return P, K, b, ell


def test_slowest_relaxation_time_matches_beam_theory(bare_rod):
    robot = bare_rod()
    P, K, b, ell = _kernels(robot)
    th0 = np.full(N, P[kern.I_ALPHA0])
    R, _ = kern.resistance_matrix(P, th0, 0.0)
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
    th0 = np.full(K.shape[0], P[kern.I_ALPHA0])

    def resid(th):
        Q, _ = kern.generalized_forces(P, th, 0.0, bx, K, b, ell)
        return (Q + load(th)) / (P[kern.I_EI] / P[kern.I_DS])

    sol = root(resid, th0, method="hybr", tol=1e-13)
    assert sol.success
    return sol.x


def test_tip_force_deflection_is_FL3_over_3EI(bare_rod):
    robot = bare_rod(magnetization_A_per_m=0.0)
    P, K, b, ell = _kernels(robot)
    c = robot.cilium
    EI, L, ds = c.bending_stiffness_N_m2, c.length_m, P[kern.I_DS]
    F = 1e-6 * EI / L**2  # deflection ~ 3e-7 L: linear theory
    th = _static(P, K, b, ell, lambda th: ds * F * (-np.sin(th)))  # force F along +x at the tip
    tip_x = np.sum(ds * np.cos(th))
    assert tip_x == pytest.approx(F * L**3 / (3 * EI), rel=0.01)


def test_tip_couple_deflection_is_ML2_over_2EI(bare_rod):
    robot = bare_rod(magnetization_A_per_m=0.0)
    P, K, b, ell = _kernels(robot)
    c = robot.cilium
    EI, L, ds = c.bending_stiffness_N_m2, c.length_m, P[kern.I_DS]
    M = -1e-6 * EI / L  # clockwise couple bends the tip toward +x
    load = lambda th: np.where(np.arange(th.size) == th.size - 1, M, 0.0)
    th = _static(P, K, b, ell, load)
    tip_x = np.sum(ds * np.cos(th))
    assert tip_x == pytest.approx(-M * L**2 / (2 * EI), rel=0.01)


def test_elastica_under_uniform_magnetic_torque(bare_rod):
    """Fully magnetized along the tangent, Cm = m B L^2 / EI = 1: EI a'' = m B sin a, a(0) = 90 deg."""
    robot = bare_rod(magnetized_length_m=60e-6, magnetization_angle_deg=0.0)
    P, K, b, ell = _kernels(robot)
    c = robot.cilium
    bx = c.bending_stiffness_N_m2 / (c.moment_per_length_A_m * c.length_m**2)
    th = _static(P, K, b, ell, lambda th: 0.0 * th, bx=bx)
    assert math.degrees(kern.end_angle(th)) == pytest.approx(63.57, abs=0.5)
