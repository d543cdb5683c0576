"""The whole robot in regularized Stokeslets (physics/stokes_robot.py): the symmetry-reduced unit
against part 1's direct dense solve, a lone paddle against the cilium alone, convergence in the
blob size, the wall's far limit, and the coupled periodic solve (solver/stokes_robot.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from paddlebot.params import Field, Robot, SolverSettings
from paddlebot.physics import drag, packing, stokeslet
from paddlebot.physics import stokes_robot as sr

MU = 1e-3


def _bent(n: int) -> np.ndarray:
    return np.full(n, math.pi / 2) + 0.6 * np.linspace(0.0, 1.0, n) ** 2


def _all_units(disc: sr.Discretization, X: np.ndarray, J: np.ndarray, height: float = 0.0):
    """Every paddle's points and point velocities, placed by the group (the full, unreduced robot)."""
    c = np.array([0.0, 0.0, height])
    Xf = np.concatenate([X @ g.T + c for g in disc.group])
    Jp = J.reshape(len(X), 3, -1)
    Vf = np.concatenate([np.einsum("ij,mjq->miq", g, Jp) for g in disc.group]).reshape(3 * len(Xf), -1)
    return Xf, Vf


def test_rigid_translation_matches_part1_rigid_body_resistance():
    """Rigid, non-magnetic limit: the whole robot (body, 4 bent cilia, 4 disks) translating along x
    with its shape frozen. N times the unit's R_UU is the x-x entry of part 1's
    rigid_body_resistance of all the points (dense Cholesky on the unreduced 3mN system). Exact
    algebra, so round-off: 1e-9."""
    robot = Robot(n_paddles=4)
    P = packing.pack(robot, 8)
    disc = sr.discretize(robot, sr.Resolution(body_spacing=0.3, disk_rings=3, cilium_spacing=1 / 20))
    th, phi = _bent(8), 0.8
    X, eps, J = sr.unit_points(P, disc, th, phi)
    Xf, _ = _all_units(disc, X, J)
    R6 = stokeslet.rigid_body_resistance(Xf, np.zeros(3), np.tile(eps, 4), MU)
    Rg = sr.generalized_resistance(P, disc, th, phi)
    assert 4 * Rg[-1, -1] == pytest.approx(R6[0, 0], rel=1e-9)


def test_symmetry_reduction_equals_the_unreduced_solve_and_the_wall_ansatz_is_close():
    """The reduced unit's whole generalized resistance equals (1/N) V^T M^-1 V of the unreduced
    system in free space (exact: 1e-9). Above a wall (h = 2.5 r_m) the mean-force ansatz is an
    approximation; against the unreduced solve with the same kinematics it is within 2 % (measured
    0.8 % at N = 4)."""
    robot = Robot(n_paddles=4)
    P = packing.pack(robot, 8)
    res = sr.Resolution(body_spacing=0.3, disk_rings=3, cilium_spacing=1 / 20)
    th, phi = _bent(8), 0.7
    for height in (0.0, 2.5 * robot.body.radius_m):
        disc = sr.discretize(robot, res, wall_height_m=height or None)
        X, eps, J = sr.unit_points(P, disc, th, phi)
        Xf, Vf = _all_units(disc, X, J, height)
        M = stokeslet.mobility_matrix(Xf, np.tile(eps, 4), MU, wall=height > 0)
        R_full = Vf.T @ np.linalg.solve(M, Vf) / 4
        R_red = sr.generalized_resistance(P, disc, th, phi)
        err = np.abs(R_red - R_full).max() / np.abs(R_full).max()
        assert err < (1e-9 if height == 0 else 0.02)


def test_lone_paddle_far_from_a_small_body_is_the_cilium_alone():
    """A single paddle without a disk on a body 1/100 of its length: its link-rate resistance equals
    that of the cilium's line of blobs alone (part 1's mobility matrix, the same points) to 2 %
    (the body's own drag, 6 pi mu r_m, is 1.6 % of the rod's broadside drag). The ratio RFT /
    Stokeslet of the same rod, rotating rigidly about its base, is printed: 0.89."""
    robot = Robot(n_paddles=1, disk={"radius_m": 0.0}, body={"radius_m": 0.6e-6})
    P = packing.pack(robot, 12)
    Pf = P.copy()
    Pf[packing.I_BFIXED] = 1.0
    disc = sr.discretize(robot, sr.Resolution(body_spacing=0.5, cilium_spacing=1 / 60))
    th = np.full(12, math.pi / 2)
    Rg = sr.generalized_resistance(P, disc, th, 0.1)
    nb_ = len(disc.body)
    X, eps, J = sr.unit_points(P, disc, th, 0.1)
    Xc, ec, Jc = X[nb_:], eps[nb_:], J[3 * nb_:, :12]
    Rc = Jc.T @ np.linalg.solve(stokeslet.mobility_matrix(Xc, ec, MU), Jc)
    w = np.ones(12)  # rigid rotation about the base
    assert w @ Rg[:12, :12] @ w == pytest.approx(w @ Rc @ w, rel=0.02)
    R_rft, _ = drag.resistance_matrix(Pf, th, 0.1)
    ratio = (w @ R_rft @ w) / (w @ Rc @ w)
    print(f"RFT / Stokeslet, rigid rotation of the rod about its base: {ratio:.3f}")
    assert 0.7 < ratio < 1.1


def test_convergence_in_the_blob_size():
    """Refining every spacing (and the blob with it) by sqrt 2 twice: the body-speed row a and the
    link-rate resistance's diagonal change by less each time, and the two first-order extrapolations
    agree to 4 % (measured 2.6 %, the base links' tiny diagonal; N = 2, uncrowded disks)."""
    robot = Robot(n_paddles=2)
    P = packing.pack(robot, 8)
    th, phi = _bent(8), 1.2
    base = sr.Resolution(body_spacing=0.3, disk_rings=3, cilium_spacing=1 / 30)
    vals = []
    for k in (1.0, math.sqrt(2), 2.0):
        R, a = sr.paddle_resistance(P, sr.discretize(robot, base.refined(k)), th, phi)
        vals.append(np.concatenate([np.diag(R), a]))
    d1, d2 = np.abs(vals[1] - vals[0]), np.abs(vals[2] - vals[1])
    assert np.linalg.norm(d2) < np.linalg.norm(d1)
    e1 = stokeslet.richardson_first_order(vals[0], vals[1], math.sqrt(2))
    e2 = stokeslet.richardson_first_order(vals[1], vals[2], math.sqrt(2))
    assert np.max(np.abs(e2 - e1) / np.abs(e2)) < 0.04


def test_wall_far_limit_is_bulk():
    """The wall's effect on the unit's resistance falls like 1/h (the image Stokeslet): at h = 50 r_m
    it is below 3 %, at 500 r_m ten times smaller (within 30 %)."""
    robot = Robot(n_paddles=2)
    P = packing.pack(robot, 6)
    res = sr.Resolution(body_spacing=0.4, disk_rings=3, cilium_spacing=1 / 20)
    th, phi = _bent(6), 1.0
    bulk = sr.generalized_resistance(P, sr.discretize(robot, res), th, phi)
    dev = []
    for k in (50.0, 500.0):
        w = sr.generalized_resistance(P, sr.discretize(robot, res, wall_height_m=k * robot.body.radius_m), th, phi)
        dev.append(np.abs(w - bulk).max() / np.abs(bulk).max())
    assert dev[0] < 0.03
    assert dev[0] / dev[1] == pytest.approx(10.0, rel=0.3)


def test_coupled_periodic_solve_without_correction_is_rft():
    """The dense path with no correction (its first pass) reproduces the package's own RFT solve on
    the same fixed mesh (ROS2, 8 uniform links, 24 steps per stroke) to 1e-5 relative: the same
    equations, the same steps, dense LAPACK instead of the structured solve."""
    from paddlebot.simulation import steady_state
    from paddlebot.solver import stokes_robot as ss

    s = SolverSettings(accuracy="fixed", segments=8, steps_per_stroke=24, stepper="ros2", mesh="uniform")
    robot, field = Robot(), Field()
    u = ss.corrected_rft_speed(robot, field, np.ones(5), s)
    assert u == pytest.approx(steady_state(robot, field, s).mean_speed_m_s, rel=1e-5)


def test_clustered_image_sum_matches_the_exact_one():
    """From 8 paddles on, the wall's N^2 image sum runs on clustered points (~15x faster at N = 40):
    at N = 8 and h = 2 r_m, where the wall changes the resistance by ~30 %, the clustered unit's
    (R_eff, a) are within 0.2 % of the exact sum's (measured 0.03 %)."""
    from dataclasses import replace

    robot = Robot(n_paddles=8)
    P = packing.pack(robot, 8)
    disc = sr.discretize(robot, sr.Resolution(body_spacing=0.3, disk_rings=3, cilium_spacing=1 / 40),
                         wall_height_m=2 * robot.body.radius_m)
    assert disc.clusters is not None and len(np.unique(disc.clusters)) < 0.6 * disc.points
    th, phi = _bent(8), 1.2
    Rc, ac = sr.paddle_resistance(P, disc, th, phi)
    Re, ae = sr.paddle_resistance(P, replace(disc, clusters=None), th, phi)
    assert np.abs(Rc - Re).max() <= 2e-3 * np.abs(Re).max()
    assert np.abs(ac - ae).max() <= 2e-3 * np.abs(ae).max()
