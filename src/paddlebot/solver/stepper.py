"""Linearly implicit time stepping for the stiff paddle (compiled).

Methods (``SolverSettings.stepper``), both Rosenbrock W-methods whose coefficients are data
(``solver.tableau``): ROS2 (Verwer, Spee, Blom & Hundsdorfer 1999), two stages, L-stable and
second order for *any* approximation W of the Jacobian, and ROS34PW2 (:func:`ros34_step_into`).
The stiffness of the rod lives in the constant bending matrix K (explicit stability would need
dt ~ C_N ds^4 / (8 EI) ~ 1e-7 s), so we use J ~ -R_eff^{-1} (K + K_mag) where K_mag is the
diagonal magnetic stiffness. Each step factors W = R_eff + gamma h (K + K_mag) and R_eff(Y_i); both
are a rank-3 symmetric semiseparable matrix plus a tridiagonal one, factored and solved in O(n)
(physics.semiseparable), so a step costs O(n) with no allocation in the loop. (The dense-LU reference
step the tests compare against is tests/_reference.py.)

Steps are a fixed mesh graded toward each field switch, t_i = t0 + (t1 - t0) (i / M)^p: after a
switch the fast bending modes relax on ~1e-5 s, then the motion is smooth. A fixed mesh (no
error controller) makes the one-period map a smooth function of the initial state, which the
shooting solver needs for its finite-difference Jacobian products; the step count is set by
accuracy (tests/test_convergence.py).

Body displacement (ROS2) is accumulated as the line integral X += a(y_mid) . (theta_{n+1} - theta_n),
with U = a . theta_dot, which stays exact in the limit of the L-stable damping of fast modes;
ROS34PW2 integrates a . dtheta along its dense output (see :func:`ros34_step_into`).

A step whose angles leave alpha0 +- MAX_TURN_RAD, or whose state is not finite, ends the
integration with ok = False: a cilium cannot turn a full circle from its clamp without passing
through the body, so such a state is a diverged step, not physics (contact is not modelled).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..field import (
    MIN_SEGMENT_STEPS,
    S_C0,
    S_C1,
    S_C2,
    S_OMEGA,
    S_PSI,
    S_RATE,
    S_SGN,
    S_T0,
    S_T1,
    S_W,
)
from ..physics.drag import body_speed_dot_into, disk_rate, resistance_generators_into
from ..physics.forces import generalized_forces_banded, stiffness_bands
from ..physics.geometry import end_angle
from ..physics.packing import DISK_TORQUE, I_ALPHA0, I_DMODE, I_SMAX, I_SMIN, I_TIPW
from ..physics.semiseparable import sss_factor, sss_matvec, sss_solve
from .tableau import ROS2, ROS34PW2

# Stepper choice passed down to the compiled integrators (SolverSettings.stepper).
METHOD_ROS2, METHOD_ROS34PW2 = 0, 1
METHODS = {"ros2": METHOD_ROS2, "ros34pw2": METHOD_ROS34PW2}

# The tableaus' arrays as module globals: numba freezes them into the compiled code as constants.
# ROS2 runs in its transformed form (a, C, m) (RosenbrockTableau.transformed: no J products on
# the right-hand side), ROS34PW2 in the standard form with its dense output.
R2_GAMMA = ROS2.gamma
R2_A, R2_C, R2_M = ROS2.transformed()
R34_GAMMA = ROS34PW2.gamma
R34_ALPHA, R34_GAMMAS, R34_B, R34_C = ROS34PW2.alpha, ROS34PW2.Gamma, ROS34PW2.b, ROS34PW2.c
R34_DU, R34_DW = ROS34PW2.dense_u, ROS34PW2.dense_w
GAUSS_S1 = 0.5 - math.sqrt(3.0) / 6.0  # 2-point Gauss nodes on [0, 1] (ROS34PW2's displacement)
GAUSS_S2 = 0.5 + math.sqrt(3.0) / 6.0

#: A link angle farther than this from the clamp angle (rad) marks a diverged step.
MAX_TURN_RAD = 2.0 * math.pi

# Workspace layout (make_workspace): W3 holds (n, 3) generator slots, W1 (n) vector slots; each
# name is one slot, and within one stepper no two names share a slot.
# Shared by both steppers -- written at y_n by _factor_w: R_n's generators and W's factor
M_U, M_V, M_AL, M_Q = 0, 1, 2, 3
#   ... and the factor of R(Y) at a stage state Y
M_U2, M_V2, M_AL2, M_Q2 = 4, 5, 6, 7
N_W3 = 8
# W1, written by _factor_w: R_n's tridiagonal part, W's tridiagonal part and pivots, Q(y_n),
# K_mag(y_n) (ROS2's stage 2 reuses V_Q and V_DMAG for the forces at its stage state)
V_DG, V_LO, V_DGA, V_LOA, V_UPA, V_BE, V_D, V_Q, V_DMAG = range(9)
# W1, the stage factor: a zero super-diagonal (R's tridiagonal part has none), R(Y)'s tridiagonal
# part and pivots
V_ZERO, V_DG2, V_LO2, V_BE2, V_D2 = range(9, 14)
# W1, ROS2's own: stages k1, k2; the stage state, later the midpoint; R_n (f(Y2) + C21 k1), later
# the increment; f(Y2)
R2_K1, R2_K2, R2_TH2, R2_Z, R2_F2 = range(14, 19)
# W1, ROS34PW2's own: f(Y_i); R_n f(Y_i), later the dense-output rate; the stage (and Gauss)
# state Y; sum_j Gamma_ij k_j; K_mag(Y_i); the stages k1..k4 (R34_K + i)
R34_F, R34_Z, R34_Y, R34_S, R34_DMAG2, R34_K = range(14, 20)
N_W1 = R34_K + ROS34PW2.stages


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def make_workspace(n):
    """Scratch arrays for :func:`ros2_step_into` and :func:`ros34_step_into`: W3 (N_W3, n, 3) and
    W1 (N_W1, n), laid out by the slot names above."""
    return np.empty((N_W3, n, 3)), np.empty((N_W1, n))


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def _in_range(P, th):
    """All link angles finite and within MAX_TURN_RAD of the clamp angle."""
    a0 = P[I_ALPHA0]
    for i in range(th.shape[0]):
        if not abs(th[i] - a0) <= MAX_TURN_RAD:  # also False for NaN
            return False
    return True


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def field_at(seg, t):
    """B_x (T) of one segment row of :func:`paddlebot.drive.period_segments` at time t (s)."""
    return (seg[S_C0] + seg[S_C1] * math.sin(seg[S_OMEGA] * t + seg[S_PSI])
            + seg[S_C2] * math.exp(-seg[S_RATE] * (t - seg[S_T0])))


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def seg_steps(seg, steps):
    """Time steps on segment ``seg`` at ``steps`` per stroke (:func:`paddlebot.field.segment_steps`)."""
    w = seg[S_W]
    if w == 1.0:
        return steps
    return max(int(np.rint(steps * w)), min(steps, MIN_SEGMENT_STEPS))


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def _disk(P, tip, phi, bx, sgn):
    # lag mode reads only the sign of the field; torque mode its value
    return disk_rate(P, tip, phi, bx if P[I_DMODE] == DISK_TORQUE else sgn)


@nb.njit(cache=True, fastmath={"contract"}, boundscheck=False, error_model="numpy")
def _factor_w(P, th, phi, bx0, c, kd, kl, ku, b, ell, W3, W1):
    """At y_n: R_n's structured form, Q(y_n) and the factored W = R_n + c (K + K_mag), in the workspace."""
    n = th.shape[0]
    u, v, al, q = W3[M_U], W3[M_V], W3[M_AL], W3[M_Q]
    dg, lo, dgA, loA, upA, be, D = W1[V_DG], W1[V_LO], W1[V_DGA], W1[V_LOA], W1[V_UPA], W1[V_BE], W1[V_D]
    Q, dmag = W1[V_Q], W1[V_DMAG]
    resistance_generators_into(P, th, phi, u, v, dg, lo)
    generalized_forces_banded(P, th, phi, bx0, kd, kl, ku, b, ell, Q, dmag)
    for i in range(n):
        dgA[i] = dg[i] + c * kd[i] + c * dmag[i]
        loA[i] = lo[i] + c * kl[i]
        upA[i] = c * ku[i]
    sss_factor(u, v, dgA, loA, upA, al, be, D, q)


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def ros2_step_into(P, th, phi, t, h, seg, kd, kl, ku, b, ell, W3, W1):
    """One ROS2 step in O(n); th is overwritten with the new angles. Returns (phi, dX).

    Transformed form (k without h): W k1 = Q(y_n), Y2 = y + a21 h k1,
    W k2 = R_n (f(Y2) + C21 k1), y_new = y + h (m1 k1 + m2 k2) with W = R_n + gamma h (K + K_mag).
    K is given by its bands (kd, kl, ku); W3, W1 come from :func:`make_workspace`.
    """
    n = th.shape[0]
    lo_s = P[I_SMIN]
    hi_s = P[I_SMAX]
    sgn = seg[S_SGN]
    c = R2_GAMMA * h
    ha = R2_A[1, 0] * h
    c21 = R2_C[1, 0]
    hm1 = R2_M[0] * h
    hm2 = R2_M[1] * h
    u, v, al, q = W3[M_U], W3[M_V], W3[M_AL], W3[M_Q]
    u2, v2, al2, q2 = W3[M_U2], W3[M_V2], W3[M_AL2], W3[M_Q2]
    dg, lo, upA, be, D = W1[V_DG], W1[V_LO], W1[V_UPA], W1[V_BE], W1[V_D]
    Q, dmag = W1[V_Q], W1[V_DMAG]
    zero, dg2, lo2, be2, D2 = W1[V_ZERO], W1[V_DG2], W1[V_LO2], W1[V_BE2], W1[V_D2]
    k1, k2, th2, z, f2 = W1[R2_K1], W1[R2_K2], W1[R2_TH2], W1[R2_Z], W1[R2_F2]

    bx0 = field_at(seg, t)
    _factor_w(P, th, phi, bx0, c, kd, kl, ku, b, ell, W3, W1)
    zero[:] = 0.0
    sss_solve(u, upA, al, be, D, q, Q, k1)
    r1, d1 = _disk(P, end_angle(th, P[I_TIPW]), phi, bx0, sgn)
    k1p = r1 / (1.0 - c * d1)

    for i in range(n):
        th2[i] = th[i] + ha * k1[i]
    phi2 = min(max(phi + ha * k1p, lo_s), hi_s)
    bx1 = field_at(seg, t + h)
    resistance_generators_into(P, th2, phi2, u2, v2, dg2, lo2)
    generalized_forces_banded(P, th2, phi2, bx1, kd, kl, ku, b, ell, Q, dmag)
    sss_factor(u2, v2, dg2, lo2, zero, al2, be2, D2, q2)
    sss_solve(u2, zero, al2, be2, D2, q2, Q, f2)
    for i in range(n):
        k2[i] = f2[i] + c21 * k1[i]
    sss_matvec(u, v, dg, lo, zero, k2, z)  # z = R_eff(y) (f2 + C21 k1)
    sss_solve(u, upA, al, be, D, q, z, k2)
    r2, _ = _disk(P, end_angle(th2, P[I_TIPW]), phi2, bx1, sgn)
    k2p = (r2 + c21 * k1p) / (1.0 - c * d1)

    phi_new = min(max(phi + hm1 * k1p + hm2 * k2p, lo_s), hi_s)
    # midpoint state in th2, increment in z
    for i in range(n):
        dth = hm1 * k1[i] + hm2 * k2[i]
        th_new = th[i] + dth
        th2[i] = 0.5 * (th[i] + th_new)
        z[i] = th_new - th[i]
        th[i] = th_new
    dX = body_speed_dot_into(P, th2, 0.5 * (phi + phi_new), z, dg2, lo2)  # the stage factor's slots are free
    return phi_new, dX


@nb.njit(cache=True, fastmath={"contract"}, boundscheck=False, error_model="numpy")
def _ros34_stage(P, t, h, seg, kd, kl, ku, b, ell, W3, W1, Y, phiY, ci, s, sp, d1, k):
    """Stage i >= 2 of :func:`ros34_step_into` at the stage state (Y, phiY), time t + ci h.

    s = sum_{j<i} Gamma_ij k_j (theta), sp the same for phi, d1 the disk's rate derivative at y_n.
    Solves (R_n + gamma h K_tot) k = h R_n f(Y) - h K_tot s into k (R_n, K_tot and the factored W
    are in the workspace) and returns kp, the stage's phi increment.
    """
    n = Y.shape[0]
    c = R34_GAMMA * h
    sgn = seg[S_SGN]
    u, v, al, q = W3[M_U], W3[M_V], W3[M_AL], W3[M_Q]
    u2, v2, al2, q2 = W3[M_U2], W3[M_V2], W3[M_AL2], W3[M_Q2]
    dg, lo, upA, be, D = W1[V_DG], W1[V_LO], W1[V_UPA], W1[V_BE], W1[V_D]
    Q, dmag = W1[V_Q], W1[V_DMAG]
    zero, dg2, lo2, be2, D2 = W1[V_ZERO], W1[V_DG2], W1[V_LO2], W1[V_BE2], W1[V_D2]
    f, z, dmag2 = W1[R34_F], W1[R34_Z], W1[R34_DMAG2]
    bx = field_at(seg, t + ci * h)
    resistance_generators_into(P, Y, phiY, u2, v2, dg2, lo2)
    generalized_forces_banded(P, Y, phiY, bx, kd, kl, ku, b, ell, Q, dmag2)
    sss_factor(u2, v2, dg2, lo2, zero, al2, be2, D2, q2)
    sss_solve(u2, zero, al2, be2, D2, q2, Q, f)  # f = f(Y) = R(Y)^{-1} Q(Y)
    sss_matvec(u, v, dg, lo, zero, f, z)  # z = R_n f(Y)
    # z = h R_n f(Y) - h (K + K_mag) s
    for j in range(n):
        ks = (kd[j] + dmag[j]) * s[j]
        if j > 0:
            ks += kl[j] * s[j - 1]
        if j < n - 1:
            ks += ku[j] * s[j + 1]
        z[j] = h * (z[j] - ks)
    sss_solve(u, upA, al, be, D, q, z, k)
    r, _ = _disk(P, end_angle(Y, P[I_TIPW]), phiY, bx, sgn)
    return h * (r + d1 * sp) / (1.0 - c * d1)


@nb.njit(cache=True, fastmath={"contract"}, boundscheck=False, error_model="numpy")
def ros34_step_into(P, th, phi, t, h, seg, kd, kl, ku, b, ell, W3, W1):
    """One ROS34PW2 step in O(n); th is overwritten with the new angles. Returns (phi, dX).

    Mass-matrix form with J ~ -R_n^{-1} (K + K_mag): (R_n + gamma h K_tot) k_i =
    h R_n f(Y_i) - h K_tot sum_{j<i} Gamma_ij k_j, where R_n f(Y_1) = Q(y_n) needs no solve and
    f(Y_i) = R(Y_i)^{-1} Q(Y_i) one O(n) factor + solve per stage. W is factored once per step.
    The non-autonomous W-term (h gamma_i df/dt) is dropped: with t as a component whose W-row is
    zero this is still a W-method of order 3. phi is a scalar component with its own derivative
    d1 in W, clamped to the stops at the stage values and at the end.

    Body displacement: dX = int a . dtheta along the second-order dense output
    theta(s) = y + sum_i (s du_i + s^2 dw_i) k_i, by 2-point Gauss in s. Its error is O(h^4) per
    step (dense error O(h^3), endpoint error O(h^4)), so X is third order; it is exactly
    a . dtheta for a constant a, and in the stiff limit the path is the chord (all stiff modes
    move as one fixed polynomial of s), so through a transient after a field switch it behaves
    like ROS2's chord rule. (Treating X as a W-method component with W-row a_n^T J instead,
    dX = a_n . dtheta + sum_{i>=2} b_i (a(Y_i) - a_n) . h f(Y_i), is third order too but its error
    grows like h |lambda| for the stiff modes, because h f(Y_i) is O(h lambda) off the slow
    manifold: tests/test_ros34.py.) Same arguments as :func:`ros2_step_into`.
    """
    n = th.shape[0]
    lo_s = P[I_SMIN]
    hi_s = P[I_SMAX]
    sgn = seg[S_SGN]
    c = R34_GAMMA * h
    A, G, B, C = R34_ALPHA, R34_GAMMAS, R34_B, R34_C
    DU, DW = R34_DU, R34_DW
    u, al, q = W3[M_U], W3[M_AL], W3[M_Q]
    upA, be, D = W1[V_UPA], W1[V_BE], W1[V_D]
    Q, zero = W1[V_Q], W1[V_ZERO]
    Y, s = W1[R34_Y], W1[R34_S]
    k1, k2, k3, k4 = W1[R34_K], W1[R34_K + 1], W1[R34_K + 2], W1[R34_K + 3]

    bx0 = field_at(seg, t)
    _factor_w(P, th, phi, bx0, c, kd, kl, ku, b, ell, W3, W1)
    zero[:] = 0.0
    Q *= h
    sss_solve(u, upA, al, be, D, q, Q, k1)  # stage 1: W k1 = h Q(y_n)
    r1, d1 = _disk(P, end_angle(th, P[I_TIPW]), phi, bx0, sgn)
    kp1 = h * r1 / (1.0 - c * d1)

    # stage 2
    for i in range(n):
        Y[i] = th[i] + A[1, 0] * k1[i]
        s[i] = G[1, 0] * k1[i]
    phiY = min(max(phi + A[1, 0] * kp1, lo_s), hi_s)
    kp2 = _ros34_stage(P, t, h, seg, kd, kl, ku, b, ell, W3, W1, Y, phiY, C[1],
                       s, G[1, 0] * kp1, d1, k2)
    # stage 3
    for i in range(n):
        Y[i] = th[i] + A[2, 0] * k1[i] + A[2, 1] * k2[i]
        s[i] = G[2, 0] * k1[i] + G[2, 1] * k2[i]
    phiY = min(max(phi + A[2, 0] * kp1 + A[2, 1] * kp2, lo_s), hi_s)
    kp3 = _ros34_stage(P, t, h, seg, kd, kl, ku, b, ell, W3, W1, Y, phiY, C[2],
                       s, G[2, 0] * kp1 + G[2, 1] * kp2, d1, k3)
    # stage 4
    for i in range(n):
        Y[i] = th[i] + A[3, 0] * k1[i] + A[3, 1] * k2[i] + A[3, 2] * k3[i]
        s[i] = G[3, 0] * k1[i] + G[3, 1] * k2[i] + G[3, 2] * k3[i]
    phiY = min(max(phi + A[3, 0] * kp1 + A[3, 1] * kp2 + A[3, 2] * kp3, lo_s), hi_s)
    kp4 = _ros34_stage(P, t, h, seg, kd, kl, ku, b, ell, W3, W1, Y, phiY, C[3],
                       s, G[3, 0] * kp1 + G[3, 1] * kp2 + G[3, 2] * kp3, d1, k4)

    phi_new = min(max(phi + B[0] * kp1 + B[1] * kp2 + B[2] * kp3 + B[3] * kp4, lo_s), hi_s)
    # body displacement: the line integral of a . dtheta along the dense-output path, 2-point Gauss
    z = W1[R34_Z]
    dX = 0.0
    for gq in range(2):
        sg = GAUSS_S1 if gq == 0 else GAUSS_S2
        s2 = sg * sg
        d1_ = DU[0] * sg + DW[0] * s2
        d2_ = DU[1] * sg + DW[1] * s2
        d3_ = DU[2] * sg + DW[2] * s2
        d4_ = DU[3] * sg + DW[3] * s2
        e1 = DU[0] + 2.0 * DW[0] * sg
        e2 = DU[1] + 2.0 * DW[1] * sg
        e3 = DU[2] + 2.0 * DW[2] * sg
        e4 = DU[3] + 2.0 * DW[3] * sg
        for i in range(n):
            Y[i] = th[i] + d1_ * k1[i] + d2_ * k2[i] + d3_ * k3[i] + d4_ * k4[i]
            z[i] = e1 * k1[i] + e2 * k2[i] + e3 * k3[i] + e4 * k4[i]
        phg = min(max(phi + d1_ * kp1 + d2_ * kp2 + d3_ * kp3 + d4_ * kp4, lo_s), hi_s)
        dX += 0.5 * body_speed_dot_into(P, Y, phg, z, W1[V_DG2], W1[V_LO2])  # the stage factor's slots are free
    for i in range(n):
        th[i] += B[0] * k1[i] + B[1] * k2[i] + B[2] * k3[i] + B[3] * k4[i]
    return phi_new, dX


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def ros2_step(P, th, phi, t, h, seg, K, b, ell):
    """One ROS2 step (O(n) solves); returns (theta, phi, dX). K must be tridiagonal."""
    kd, kl, ku = stiffness_bands(K)
    W3, W1 = make_workspace(th.shape[0])
    th_new = th.copy()
    phi_new, dX = ros2_step_into(P, th_new, phi, t, h, seg, kd, kl, ku, b, ell, W3, W1)
    return th_new, phi_new, dX


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def integrate_segment(P, th, phi, X, seg, steps, grading, K, b, ell, rec_t, rec_th, rec_phi, rec_X, rec_i,
                      method=METHOD_ROS2):
    """Integrate over one smooth field segment with a graded mesh.

    If ``rec_i >= 0`` the states after each step are written to the rec_* arrays from row rec_i
    on (the initial state must already be there). ``method`` is METHOD_ROS2 or METHOD_ROS34PW2
    (see :data:`METHODS`). Returns (theta, phi, X, ok).
    """
    kd, kl, ku = stiffness_bands(K)
    W3, W1 = make_workspace(th.shape[0])
    th = th.copy()
    return _integrate_segment_ws(P, th, phi, X, seg, steps, grading, kd, kl, ku, b, ell, W3, W1,
                                 rec_t, rec_th, rec_phi, rec_X, rec_i, method)


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def _integrate_segment_ws(P, th, phi, X, seg, steps, grading, kd, kl, ku, b, ell, W3, W1,
                          rec_t, rec_th, rec_phi, rec_X, rec_i, method):
    """:func:`integrate_segment` with K's bands and the workspace given; th is updated in place."""
    t0 = seg[S_T0]
    dur = seg[S_T1] - t0
    t_prev = t0
    for i in range(1, steps + 1):
        t_next = t0 + dur * (i / steps) ** grading
        if method == METHOD_ROS34PW2:
            phi, dX = ros34_step_into(P, th, phi, t_prev, t_next - t_prev, seg, kd, kl, ku, b, ell, W3, W1)
        else:
            phi, dX = ros2_step_into(P, th, phi, t_prev, t_next - t_prev, seg, kd, kl, ku, b, ell, W3, W1)
        X += dX
        if not (_in_range(P, th) and math.isfinite(phi) and math.isfinite(X)):
            return th, phi, X, False
        if rec_i >= 0:
            r = rec_i + i
            rec_t[r] = t_next
            rec_th[r, :] = th
            rec_phi[r] = phi
            rec_X[r] = X
        t_prev = t_next
    return th, phi, X, True


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def integrate_segments(P, th, phi, X, segs, steps, grading, K, b, ell, method=METHOD_ROS2):
    """Integrate through consecutive segments without recording; returns (theta, phi, X, ok)."""
    dummy1 = np.zeros(1)
    dummy2 = np.zeros((1, 1))
    kd, kl, ku = stiffness_bands(K)
    W3, W1 = make_workspace(th.shape[0])
    th = th.copy()
    ok = True
    for k in range(segs.shape[0]):
        th, phi, X, ok = _integrate_segment_ws(
            P, th, phi, X, segs[k], seg_steps(segs[k], steps), grading, kd, kl, ku, b, ell, W3, W1,
            dummy1, dummy2, dummy1, dummy1, -1, method,
        )
        if not ok:
            break
    return th, phi, X, ok
