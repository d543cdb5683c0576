"""Linearly implicit time stepping for the stiff paddle (compiled).

Methods (``SolverSettings.stepper``): ROS34PW2 (:func:`ros34_step_into`, see there) and the
two-stage Rosenbrock W-method ROS2 of Verwer, Spee, Blom & Hundsdorfer (1999),
gamma = 1 + 1/sqrt(2): L-stable and second order for *any* approximation W of the Jacobian. The
stiffness of the rod lives in the constant bending matrix K (explicit stability would need
dt ~ C_N ds^4 / (8 EI) ~ 1e-7 s), so we use J ~ -R_eff^{-1} (K + K_mag) where K_mag is the
diagonal magnetic stiffness. Each step factors W = R_eff + gamma h (K + K_mag) and R_eff(Y2); both
are a rank-3 symmetric semiseparable matrix plus a tridiagonal one, factored and solved in O(n)
(cilium.sss_factor), so a step costs O(n) with no allocation in the loop. The dense-LU step
(:func:`ros2_step_dense`) is kept as the reference for the tests.

Steps are a fixed mesh graded toward each field switch, t_i = t0 + (t1 - t0) (i / M)^p: after a
switch the fast bending modes relax on ~1e-5 s, then the motion is smooth. A fixed mesh (no
error controller) makes the one-period map a smooth function of the initial state, which the
shooting solver needs for its finite-difference Jacobian products; the step count is set by
accuracy (tests/test_convergence.py).

Body displacement (ROS2) is accumulated as the line integral X += a(y_mid) . (theta_{n+1} - theta_n),
with U = a . theta_dot, which stays exact in the limit of the L-stable damping of fast modes;
ROS34PW2 integrates a . dtheta along its dense output (see :func:`ros34_step_into`).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..field import S_C0, S_C1, S_OMEGA, S_PSI, S_SGN, S_T0, S_T1
from ..physics.cilium import (
    DISK_TORQUE,
    I_DMODE,
    I_SMAX,
    I_SMIN,
    body_speed_dot,
    body_speed_row,
    disk_rate,
    end_angle,
    generalized_forces,
    generalized_forces_banded,
    resistance_generators_into,
    resistance_matrix,
    sss_factor,
    sss_matvec,
    sss_solve,
    stiffness_bands,
)

GAMMA = 1.0 + 1.0 / math.sqrt(2.0)

# Stepper choice passed down to the compiled integrators (SolverSettings.stepper).
METHOD_ROS2, METHOD_ROS34PW2 = 0, 1
METHODS = {"ros2": METHOD_ROS2, "ros34pw2": METHOD_ROS34PW2}

# ROS34PW2 (Rang & Angermann 2005): 4 stages, W-method of order 3, L-stable, stiffly accurate
# (b_i = A34_4i + G34_4i, b_4 = gamma). Standard Rosenbrock form with k_i including h:
#   (I - h gamma J) k_i = h f(Y_i) + h J sum_{j<i} G34_ij k_j,  Y_i = y + sum_{j<i} A34_ij k_j,
#   y_new = y + sum_i B34_i k_i,  stage times t + C34_i h.
G34 = 0.43586652150845900
A34_21 = 0.87173304301691801
A34_31 = 0.84457060015369423
A34_32 = -0.11299064236484185
A34_41 = 0.0
A34_42 = 0.0
A34_43 = 1.0
G34_21 = -0.87173304301691801
G34_31 = -0.90338057013044082
G34_32 = 0.054180672388095326
G34_41 = 0.24212380706095346
G34_42 = -1.2232505839045147
G34_43 = 0.54526025533510214
B34_1 = 0.24212380706095346
B34_2 = -1.2232505839045147
B34_3 = 1.5452602553351020
B34_4 = 0.43586652150845900
C34_2 = A34_21
C34_3 = A34_31 + A34_32
C34_4 = A34_41 + A34_42 + A34_43

# Dense output theta(t + s h) ~ y + sum_i (s DU_i + s^2 DW_i) k_i, second order for any W:
# sum DU = 1, sum DU c_i = 0, sum DU g_i = -gamma (g_i = sum_j gamma_ij), DW = b - DU; DU is the
# minimum-norm solution. Used only for the body displacement (see ros34_step_into).
DU_1 = 0.8142139305225979
DU_2 = 0.288654577784635
DU_3 = 0.5542105721327256
DU_4 = -0.6570790804399589
DW_1 = B34_1 - DU_1
DW_2 = B34_2 - DU_2
DW_3 = B34_3 - DU_3
DW_4 = B34_4 - DU_4
GAUSS_S1 = 0.5 - math.sqrt(3.0) / 6.0
GAUSS_S2 = 0.5 + math.sqrt(3.0) / 6.0


@nb.njit(cache=True, fastmath={"reassoc", "contract", "nsz", "arcp"}, boundscheck=False, error_model="numpy")
def lu_factor(A):
    """In-place LU with partial pivoting; returns (LU, piv)."""
    n = A.shape[0]
    piv = np.arange(n)
    for k in range(n):
        p = k
        big = abs(A[k, k])
        for i in range(k + 1, n):
            if abs(A[i, k]) > big:
                big = abs(A[i, k])
                p = i
        if p != k:
            for j in range(n):
                A[k, j], A[p, j] = A[p, j], A[k, j]
            piv[k], piv[p] = piv[p], piv[k]
        d = A[k, k]
        if d == 0.0:
            continue
        for i in range(k + 1, n):
            A[i, k] /= d
            f = A[i, k]
            if f != 0.0:
                for j in range(k + 1, n):
                    A[i, j] -= f * A[k, j]
    return A, piv


@nb.njit(cache=True, fastmath={"reassoc", "contract", "nsz", "arcp"}, boundscheck=False, error_model="numpy")
def lu_solve(LU, piv, rhs):
    n = LU.shape[0]
    x = np.empty(n)
    for i in range(n):
        x[i] = rhs[piv[i]]
    for i in range(n):
        s = x[i]
        for j in range(i):
            s -= LU[i, j] * x[j]
        x[i] = s
    for i in range(n - 1, -1, -1):
        s = x[i]
        for j in range(i + 1, n):
            s -= LU[i, j] * x[j]
        x[i] = s / LU[i, i]
    return x


@nb.njit(cache=True, error_model="numpy")
def field_at(seg, t):
    """B_x (T) of one segment row of :func:`paddlebot.field.period_segments` at time t (s)."""
    return seg[S_C0] + seg[S_C1] * math.sin(seg[S_OMEGA] * t + seg[S_PSI])


@nb.njit(cache=True, error_model="numpy")
def _disk(P, tip, phi, bx, sgn):
    # lag mode reads only the sign of the field; torque mode its value
    return disk_rate(P, tip, phi, bx if P[I_DMODE] == DISK_TORQUE else sgn)


@nb.njit(cache=True, error_model="numpy")
def ros2_step_dense(P, th, phi, t, h, seg, K, b, ell):
    """One ROS2 step with dense LU (reference path); returns (theta, phi, dX)."""
    n = th.shape[0]
    lo = P[I_SMIN]
    hi = P[I_SMAX]
    sgn = seg[S_SGN]
    bx0 = field_at(seg, t)
    R, _ = resistance_matrix(P, th, phi)
    Q, dmag = generalized_forces(P, th, phi, bx0, K, b, ell)
    A = R + GAMMA * h * K
    for i in range(n):
        A[i, i] += GAMMA * h * dmag[i]
    LU, piv = lu_factor(A)
    k1 = lu_solve(LU, piv, Q)
    r1, d1 = _disk(P, end_angle(th), phi, bx0, sgn)
    k1p = r1 / (1.0 - GAMMA * h * d1)

    th2 = th + h * k1
    phi2 = min(max(phi + h * k1p, lo), hi)
    bx1 = field_at(seg, t + h)
    R2, _ = resistance_matrix(P, th2, phi2)
    Q2, _ = generalized_forces(P, th2, phi2, bx1, K, b, ell)
    LU2, piv2 = lu_factor(R2)
    f2 = lu_solve(LU2, piv2, Q2)
    k2 = lu_solve(LU, piv, R @ (f2 - 2.0 * k1))
    r2, _ = _disk(P, end_angle(th2), phi2, bx1, sgn)
    k2p = (r2 - 2.0 * k1p) / (1.0 - GAMMA * h * d1)

    th_new = th + 1.5 * h * k1 + 0.5 * h * k2
    phi_new = min(max(phi + 1.5 * h * k1p + 0.5 * h * k2p, lo), hi)
    a = body_speed_row(P, 0.5 * (th + th_new), 0.5 * (phi + phi_new))
    dX = a @ (th_new - th)
    return th_new, phi_new, dX


@nb.njit(cache=True, error_model="numpy")
def make_workspace(n):
    """Scratch arrays for :func:`ros2_step_into` and :func:`ros34_step_into`: 3-column (n, 3) x 8
    and vectors (n) x 24 (ROS2 uses the first 19)."""
    return np.empty((8, n, 3)), np.empty((24, n))


@nb.njit(cache=True, fastmath={"contract"}, boundscheck=False, error_model="numpy")
def _factor_w(P, th, phi, bx0, c, kd, kl, ku, b, ell, W3, W1):
    """At y_n: R_n's structured form, Q(y_n) and the factored W = R_n + c (K + K_mag), in the workspace."""
    n = th.shape[0]
    u, v, al, q = W3[0], W3[1], W3[2], W3[3]
    dg, lo, dgA, loA, upA, be, D = W1[0], W1[1], W1[2], W1[3], W1[4], W1[5], W1[6]
    Q, dmag = W1[7], W1[8]
    resistance_generators_into(P, th, phi, u, v, dg, lo)
    generalized_forces_banded(P, th, phi, bx0, kd, kl, ku, b, ell, Q, dmag)
    for i in range(n):
        dgA[i] = dg[i] + c * kd[i] + c * dmag[i]
        loA[i] = lo[i] + c * kl[i]
        upA[i] = c * ku[i]
    sss_factor(u, v, dgA, loA, upA, al, be, D, q)


@nb.njit(cache=True, error_model="numpy")
def ros2_step_into(P, th, phi, t, h, seg, kd, kl, ku, b, ell, W3, W1):
    """One ROS2 step in O(n); th is overwritten with the new angles. Returns (phi, dX).

    K is given by its bands (kd, kl, ku); W3, W1 come from :func:`make_workspace`.
    """
    n = th.shape[0]
    lo_s = P[I_SMIN]
    hi_s = P[I_SMAX]
    sgn = seg[S_SGN]
    c = GAMMA * h
    u, v, al, q, u2, v2, al2, q2 = W3[0], W3[1], W3[2], W3[3], W3[4], W3[5], W3[6], W3[7]
    dg, lo, upA, be, D = W1[0], W1[1], W1[4], W1[5], W1[6]
    Q, dmag, k1, th2, z, k2 = W1[7], W1[8], W1[9], W1[10], W1[11], W1[12]
    dg2, lo2, zero, be2, D2, f2 = W1[13], W1[14], W1[15], W1[16], W1[17], W1[18]

    bx0 = field_at(seg, t)
    _factor_w(P, th, phi, bx0, c, kd, kl, ku, b, ell, W3, W1)
    zero[:] = 0.0
    sss_solve(u, upA, al, be, D, q, Q, k1)
    r1, d1 = _disk(P, end_angle(th), phi, bx0, sgn)
    k1p = r1 / (1.0 - c * d1)

    for i in range(n):
        th2[i] = th[i] + h * k1[i]
    phi2 = min(max(phi + h * k1p, lo_s), hi_s)
    bx1 = field_at(seg, t + h)
    resistance_generators_into(P, th2, phi2, u2, v2, dg2, lo2)
    generalized_forces_banded(P, th2, phi2, bx1, kd, kl, ku, b, ell, Q, dmag)
    sss_factor(u2, v2, dg2, lo2, zero, al2, be2, D2, q2)
    sss_solve(u2, zero, al2, be2, D2, q2, Q, f2)
    for i in range(n):
        k2[i] = f2[i] - 2.0 * k1[i]
    sss_matvec(u, v, dg, lo, zero, k2, z)  # z = R_eff(y) (f2 - 2 k1)
    sss_solve(u, upA, al, be, D, q, z, k2)
    r2, _ = _disk(P, end_angle(th2), phi2, bx1, sgn)
    k2p = (r2 - 2.0 * k1p) / (1.0 - c * d1)

    phi_new = min(max(phi + 1.5 * h * k1p + 0.5 * h * k2p, lo_s), hi_s)
    # midpoint state in th2, increment in z
    for i in range(n):
        dth = 1.5 * h * k1[i] + 0.5 * h * k2[i]
        th_new = th[i] + dth
        th2[i] = 0.5 * (th[i] + th_new)
        z[i] = th_new - th[i]
        th[i] = th_new
    dX = body_speed_dot(P, th2, 0.5 * (phi + phi_new), z)
    return phi_new, dX


@nb.njit(cache=True, fastmath={"contract"}, boundscheck=False, error_model="numpy")
def _ros34_stage(P, t, h, seg, kd, kl, ku, b, ell, W3, W1, Y, phiY, ci, s, sp, d1, k):
    """Stage i >= 2 of :func:`ros34_step_into` at the stage state (Y, phiY), time t + ci h.

    s = sum_{j<i} gamma_ij k_j (theta), sp the same for phi, d1 the disk's rate derivative at y_n.
    Solves (R_n + gamma h K_tot) k = h R_n f(Y) - h K_tot s into k (R_n, K_tot and the factored W
    are in the workspace) and returns kp, the stage's phi increment.
    """
    n = Y.shape[0]
    c = G34 * h
    sgn = seg[S_SGN]
    u, v, al, q, u2, v2, al2, q2 = W3[0], W3[1], W3[2], W3[3], W3[4], W3[5], W3[6], W3[7]
    dg, lo, upA, be, D = W1[0], W1[1], W1[4], W1[5], W1[6]
    Q, dmag, zero, dg2, lo2, be2, D2 = W1[7], W1[8], W1[9], W1[10], W1[11], W1[12], W1[13]
    f, z, dmag2 = W1[14], W1[15], W1[23]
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
    r, _ = _disk(P, end_angle(Y), phiY, bx, sgn)
    return h * (r + d1 * sp) / (1.0 - c * d1)


@nb.njit(cache=True, fastmath={"contract"}, boundscheck=False, error_model="numpy")
def ros34_step_into(P, th, phi, t, h, seg, kd, kl, ku, b, ell, W3, W1):
    """One ROS34PW2 step in O(n); th is overwritten with the new angles. Returns (phi, dX).

    Mass-matrix form with J ~ -R_n^{-1} (K + K_mag): (R_n + gamma h K_tot) k_i =
    h R_n f(Y_i) - h K_tot sum_{j<i} gamma_ij k_j, where R_n f(Y_1) = Q(y_n) needs no solve and
    f(Y_i) = R(Y_i)^{-1} Q(Y_i) one O(n) factor + solve per stage. W is factored once per step.
    The non-autonomous W-term (h gamma_i df/dt) is dropped: with t as a component whose W-row is
    zero this is still a W-method of order 3. phi is a scalar component with its own derivative
    d1 in W, clamped to the stops at the stage values and at the end.

    Body displacement: dX = int a . dtheta along the second-order dense output
    theta(s) = y + sum_i (s DU_i + s^2 DW_i) k_i, by 2-point Gauss in s. Its error is O(h^4) per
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
    c = G34 * h
    u, al, q = W3[0], W3[2], W3[3]
    upA, be, D = W1[4], W1[5], W1[6]
    Q, zero = W1[7], W1[9]
    Y, s, k1, k2, k3, k4 = W1[16], W1[17], W1[18], W1[19], W1[20], W1[21]

    bx0 = field_at(seg, t)
    _factor_w(P, th, phi, bx0, c, kd, kl, ku, b, ell, W3, W1)
    zero[:] = 0.0
    Q *= h
    sss_solve(u, upA, al, be, D, q, Q, k1)  # stage 1: W k1 = h Q(y_n)
    r1, d1 = _disk(P, end_angle(th), phi, bx0, sgn)
    kp1 = h * r1 / (1.0 - c * d1)

    # stage 2
    for i in range(n):
        Y[i] = th[i] + A34_21 * k1[i]
        s[i] = G34_21 * k1[i]
    phiY = min(max(phi + A34_21 * kp1, lo_s), hi_s)
    kp2 = _ros34_stage(P, t, h, seg, kd, kl, ku, b, ell, W3, W1, Y, phiY, C34_2,
                       s, G34_21 * kp1, d1, k2)
    # stage 3
    for i in range(n):
        Y[i] = th[i] + A34_31 * k1[i] + A34_32 * k2[i]
        s[i] = G34_31 * k1[i] + G34_32 * k2[i]
    phiY = min(max(phi + A34_31 * kp1 + A34_32 * kp2, lo_s), hi_s)
    kp3 = _ros34_stage(P, t, h, seg, kd, kl, ku, b, ell, W3, W1, Y, phiY, C34_3,
                       s, G34_31 * kp1 + G34_32 * kp2, d1, k3)
    # stage 4 (alpha_4 = (0, 0, 1))
    for i in range(n):
        Y[i] = th[i] + A34_41 * k1[i] + A34_42 * k2[i] + A34_43 * k3[i]
        s[i] = G34_41 * k1[i] + G34_42 * k2[i] + G34_43 * k3[i]
    phiY = min(max(phi + A34_41 * kp1 + A34_42 * kp2 + A34_43 * kp3, lo_s), hi_s)
    kp4 = _ros34_stage(P, t, h, seg, kd, kl, ku, b, ell, W3, W1, Y, phiY, C34_4,
                       s, G34_41 * kp1 + G34_42 * kp2 + G34_43 * kp3, d1, k4)

    phi_new = min(max(phi + B34_1 * kp1 + B34_2 * kp2 + B34_3 * kp3 + B34_4 * kp4, lo_s), hi_s)
    # body displacement: the line integral of a . dtheta along the dense-output path, 2-point Gauss
    z = W1[15]
    dX = 0.0
    for gq in range(2):
        sg = GAUSS_S1 if gq == 0 else GAUSS_S2
        s2 = sg * sg
        d1_ = DU_1 * sg + DW_1 * s2
        d2_ = DU_2 * sg + DW_2 * s2
        d3_ = DU_3 * sg + DW_3 * s2
        d4_ = DU_4 * sg + DW_4 * s2
        e1 = DU_1 + 2.0 * DW_1 * sg
        e2 = DU_2 + 2.0 * DW_2 * sg
        e3 = DU_3 + 2.0 * DW_3 * sg
        e4 = DU_4 + 2.0 * DW_4 * sg
        for i in range(n):
            Y[i] = th[i] + d1_ * k1[i] + d2_ * k2[i] + d3_ * k3[i] + d4_ * k4[i]
            z[i] = e1 * k1[i] + e2 * k2[i] + e3 * k3[i] + e4 * k4[i]
        phg = min(max(phi + d1_ * kp1 + d2_ * kp2 + d3_ * kp3 + d4_ * kp4, lo_s), hi_s)
        dX += 0.5 * body_speed_dot(P, Y, phg, z)
    for i in range(n):
        th[i] += B34_1 * k1[i] + B34_2 * k2[i] + B34_3 * k3[i] + B34_4 * k4[i]
    return phi_new, dX


@nb.njit(cache=True, error_model="numpy")
def ros2_step(P, th, phi, t, h, seg, K, b, ell):
    """One ROS2 step (O(n) solves); returns (theta, phi, dX). K must be tridiagonal."""
    kd, kl, ku = stiffness_bands(K)
    W3, W1 = make_workspace(th.shape[0])
    th_new = th.copy()
    phi_new, dX = ros2_step_into(P, th_new, phi, t, h, seg, kd, kl, ku, b, ell, W3, W1)
    return th_new, phi_new, dX


@nb.njit(cache=True, error_model="numpy")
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


@nb.njit(cache=True, error_model="numpy")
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
        if not (np.all(np.isfinite(th)) and math.isfinite(phi) and math.isfinite(X)):
            return th, phi, X, False
        if rec_i >= 0:
            r = rec_i + i
            rec_t[r] = t_next
            rec_th[r, :] = th
            rec_phi[r] = phi
            rec_X[r] = X
        t_prev = t_next
    return th, phi, X, True


@nb.njit(cache=True, error_model="numpy")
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
            P, th, phi, X, segs[k], steps, grading, kd, kl, ku, b, ell, W3, W1,
            dummy1, dummy2, dummy1, dummy1, -1, method,
        )
        if not ok:
            break
    return th, phi, X, ok
