"""Linearly implicit time stepping for the stiff paddle (compiled).

Method: the two-stage Rosenbrock W-method ROS2 of Verwer, Spee, Blom & Hundsdorfer (1999),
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

Body displacement is accumulated as the line integral X += a(y_mid) . (theta_{n+1} - theta_n),
with U = a . theta_dot, which stays exact in the limit of the L-stable damping of fast modes.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..physics.cilium import (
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

# Segment descriptor: bx(t) = C0 + C1 sin(OMEGA t + PSI) on [T0, T1]; SGN = sign of the field for
# the disk's lag target on the whole segment (segments end at field zero crossings).
S_T0, S_T1, S_C0, S_C1, S_OMEGA, S_PSI, S_SGN = range(7)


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
    return seg[S_C0] + seg[S_C1] * math.sin(seg[S_OMEGA] * t + seg[S_PSI])


@nb.njit(cache=True, error_model="numpy")
def _disk(P, tip, phi, bx, sgn):
    # lag mode reads only the sign of the field; torque mode its value
    return disk_rate(P, tip, phi, bx if P[I_DMODE] == 1.0 else sgn)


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
    """Scratch arrays for :func:`ros2_step_into`: 3-column (n, 3) x 8 and vectors (n) x 19."""
    return np.empty((8, n, 3)), np.empty((19, n))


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
    dg, lo, dgA, loA, upA, be, D = W1[0], W1[1], W1[2], W1[3], W1[4], W1[5], W1[6]
    Q, dmag, k1, th2, z, k2 = W1[7], W1[8], W1[9], W1[10], W1[11], W1[12]
    dg2, lo2, zero, be2, D2, f2 = W1[13], W1[14], W1[15], W1[16], W1[17], W1[18]

    bx0 = field_at(seg, t)
    resistance_generators_into(P, th, phi, u, v, dg, lo)
    generalized_forces_banded(P, th, phi, bx0, kd, kl, ku, b, ell, Q, dmag)
    for i in range(n):
        dgA[i] = dg[i] + c * kd[i] + c * dmag[i]
        loA[i] = lo[i] + c * kl[i]
        upA[i] = c * ku[i]
        zero[i] = 0.0
    sss_factor(u, v, dgA, loA, upA, al, be, D, q)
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


@nb.njit(cache=True, error_model="numpy")
def ros2_step(P, th, phi, t, h, seg, K, b, ell):
    """One ROS2 step (O(n) solves); returns (theta, phi, dX). K must be tridiagonal."""
    kd, kl, ku = stiffness_bands(K)
    W3, W1 = make_workspace(th.shape[0])
    th_new = th.copy()
    phi_new, dX = ros2_step_into(P, th_new, phi, t, h, seg, kd, kl, ku, b, ell, W3, W1)
    return th_new, phi_new, dX


@nb.njit(cache=True, error_model="numpy")
def integrate_segment(P, th, phi, X, seg, steps, grading, K, b, ell, rec_t, rec_th, rec_phi, rec_X, rec_i):
    """Integrate over one smooth field segment with a graded mesh.

    If ``rec_i >= 0`` the states after each step are written to the rec_* arrays from row rec_i
    on (the initial state must already be there). Returns (theta, phi, X, ok).
    """
    kd, kl, ku = stiffness_bands(K)
    W3, W1 = make_workspace(th.shape[0])
    th = th.copy()
    return _integrate_segment_ws(P, th, phi, X, seg, steps, grading, kd, kl, ku, b, ell, W3, W1,
                                 rec_t, rec_th, rec_phi, rec_X, rec_i)


@nb.njit(cache=True, error_model="numpy")
def _integrate_segment_ws(P, th, phi, X, seg, steps, grading, kd, kl, ku, b, ell, W3, W1,
                          rec_t, rec_th, rec_phi, rec_X, rec_i):
    """:func:`integrate_segment` with K's bands and the workspace given; th is updated in place."""
    t0 = seg[S_T0]
    dur = seg[S_T1] - t0
    t_prev = t0
    for i in range(1, steps + 1):
        t_next = t0 + dur * (i / steps) ** grading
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
def integrate_segments(P, th, phi, X, segs, steps, grading, K, b, ell):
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
            dummy1, dummy2, dummy1, dummy1, -1,
        )
        if not ok:
            break
    return th, phi, X, ok
