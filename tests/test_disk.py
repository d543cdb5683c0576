"""Disk drag (Eqs 16-19) and the torque-mode feathering law (Eq 20)."""

import math

import numpy as np
import pytest

from paddlebot.drive import period_segments
from paddlebot.params import Field, Robot, set_dotted
from paddlebot.physics import drag, forces, geometry, packing
from paddlebot.physics.resistance import (
    DRAG_PROJECTED,
    PROJECTED_FLOOR,
    disk_normal,
    disk_rotational_drag,
    disk_translational_tensor,
)
from paddlebot.solver import stepper

R_D = 15e-6


@pytest.mark.parametrize("tip_deg", [90.0, 120.0, 37.0])
def test_broadside_and_edgewise_drag_are_exact(tip_deg):
    a = math.radians(tip_deg)
    p = np.array([-math.sin(a), math.cos(a)])
    t = np.array([math.cos(a), math.sin(a)])
    square = disk_translational_tensor(R_D, a, math.pi / 2)
    edge = disk_translational_tensor(R_D, a, 0.0)
    assert p @ square @ p == pytest.approx(16 * R_D, rel=1e-14)  # broadside
    assert p @ edge @ p == pytest.approx(32 / 3 * R_D, rel=1e-14)  # edgewise
    assert t @ square @ t == pytest.approx(32 / 3 * R_D, rel=1e-14)  # motion in the blade plane
    assert abs(p @ square @ t) < 1e-15 * 16 * R_D


def test_disk_normal_contains_shaft_and_compiled_tensor_matches():
    a, phi = 1.1, 0.4
    n = disk_normal(a, phi)
    assert n @ np.array([math.cos(a), math.sin(a), 0.0]) == pytest.approx(0.0, abs=1e-15)
    P = packing.pack(Robot(), 10)
    np.testing.assert_allclose(drag.disk_tensor(P, a, phi), 1e-3 * disk_translational_tensor(R_D, a, phi), rtol=1e-13)
    assert P[packing.I_ROT] == pytest.approx(1e-3 * 32 / 3 * R_D**3, rel=1e-14)
    assert disk_rotational_drag(1e-3, R_D) == P[packing.I_ROT]


def test_projected_law_is_normal_area_plus_floor():
    a, phi = math.radians(90.0), math.radians(30.0)
    p = np.array([-math.sin(a), math.cos(a)])
    t = np.array([math.cos(a), math.sin(a)])
    K = disk_translational_tensor(R_D, a, phi, law="projected")
    assert p @ K @ p == pytest.approx(16 * R_D * (math.sin(phi) + PROJECTED_FLOOR), rel=1e-14)
    assert t @ K @ t == pytest.approx(16 * R_D * PROJECTED_FLOOR, rel=1e-14)


@pytest.mark.parametrize("tip_deg, phi_deg", [(90.0, 85.0), (120.0, 30.0), (37.0, 5.0), (160.0, 60.0)])
def test_compiled_projected_law_is_normal_force_on_the_projected_area_plus_floor(tip_deg, phi_deg):
    """design.md 3: the heuristic law resists only motion normal to the blade, 16 mu r_d sin(phi)
    along the in-plane tip normal e_perp, plus an isotropic floor of 2 % of 16 mu r_d."""
    assert PROJECTED_FLOOR == 0.02  # the value design.md 3 prescribes
    mu = 1e-3
    a, phi = math.radians(tip_deg), math.radians(phi_deg)
    p = np.array([-math.sin(a), math.cos(a)])  # e_perp
    t = np.array([math.cos(a), math.sin(a)])  # the shaft, in the blade
    P = packing.pack(set_dotted(Robot(), "disk.drag_law", "projected"), 10)
    assert P[packing.I_DLAW] == DRAG_PROJECTED
    K = drag.disk_tensor(P, a, phi)
    assert p @ K @ p == pytest.approx(16 * mu * R_D * (math.sin(phi) + PROJECTED_FLOOR), rel=1e-13)
    assert t @ K @ t == pytest.approx(16 * mu * R_D * PROJECTED_FLOOR, rel=1e-13)
    assert abs(p @ K @ t) < 1e-13 * 16 * mu * R_D
    np.testing.assert_allclose(K, mu * disk_translational_tensor(R_D, a, phi, law="projected"), rtol=1e-13)


def test_torque_mode_disk_angle_follows_tan_half_angle_law():
    """A stiff, unmagnetized cilium stays at 90 deg; the disk then obeys
    zeta_r phi' = m_d B cos(phi), i.e. tan(D/2) = tan(D0/2) exp(-t/tau) with D = 90 deg - phi
    and tau = zeta_r / (m_d B), until it meets the 85 deg stop."""
    r = Robot()
    r = set_dotted(r, "cilium.magnetization_A_per_m", 0.0)
    r = set_dotted(r, "cilium.youngs_modulus_Pa", 1e11)
    r = set_dotted(r, "body.drag_law", "fixed")
    m_d, B0 = 1e-13, 7e-3
    r = set_dotted(r, {"disk.mode": "torque", "disk.moment_A_m2": m_d})
    zeta_r = 1e-3 * 32 / 3 * R_D**3
    tau = zeta_r / (m_d * B0)
    field = Field(frequency_Hz=1.0 / (8 * tau))  # half period = 4 tau: reaches the stop
    n = 20
    P = packing.pack(r, n)
    K, b = forces.stiffness_matrix(P)
    ell = geometry.magnetized_lengths(P)
    seg = period_segments(field)[0]
    steps = 400
    rows = steps + 1
    t = np.zeros(rows); th = np.zeros((rows, n)); phi = np.zeros(rows); X = np.zeros(rows)
    th[0] = math.pi / 2
    phi[0] = math.radians(5.0)
    stepper.integrate_segment(P, th[0].copy(), phi[0], 0.0, seg, steps, 1.0, K, b, ell, t, th, phi, X, 0)
    D0 = math.pi / 2 - phi[0]
    D = 2 * np.arctan(math.tan(D0 / 2) * np.exp(-t / tau))
    expected = np.minimum(math.pi / 2 - D, math.radians(85.0))
    # second-order steps of tau / 100: error ~1e-4 rad; 0.01 deg leaves margin
    np.testing.assert_allclose(np.degrees(phi), np.degrees(expected), atol=0.01)
    assert abs(np.degrees(th[:, -1]) - 90.0).max() < 1e-6
    assert phi[-1] == pytest.approx(math.radians(85.0))
