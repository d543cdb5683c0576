"""Linearly implicit time stepping for the stiff paddle (compiled).

Method: the two-stage Rosenbrock W-method ROS2 of Verwer, Spee, Blom & Hundsdorfer (1999),
gamma = 1 + 1/sqrt(2): L-stable and second order for *any* approximation W of the Jacobian. The
stiffness of the rod lives in the constant bending matrix K (explicit stability would need
dt ~ C_N ds^4 / (8 EI) ~ 1e-7 s), so we use J ~ -R_eff^{-1} (K + K_mag) where K_mag is the
diagonal magnetic stiffness; each step costs two LU factorizations of n x n matrices.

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
    body_speed_row,
    end_angle,
    disk_rate,
    generalized_forces,
    resistance_matrix,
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
def ros2_step(P, th, phi, t, h, seg, K, b, ell):
    """One ROS2 step; returns (theta, phi, dX)."""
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
def integrate_segment(P, th, phi, X, seg, steps, grading, K, b, ell, rec_t, rec_th, rec_phi, rec_X, rec_i):
    """Integrate over one smooth field segment with a graded mesh.

    If ``rec_i >= 0`` the states after each step are written to the rec_* arrays from row rec_i
    on (the initial state must already be there). Returns (theta, phi, X, ok).
    """
    t0 = seg[S_T0]
    dur = seg[S_T1] - t0
    t_prev = t0
    for i in range(1, steps + 1):
        t_next = t0 + dur * (i / steps) ** grading
        th, phi, dX = ros2_step(P, th, phi, t_prev, t_next - t_prev, seg, K, b, ell)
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
    ok = True
    for k in range(segs.shape[0]):
        th, phi, X, ok = integrate_segment(
            P, th, phi, X, segs[k], steps, grading, K, b, ell, dummy1, dummy2, dummy1, dummy1, -1
        )
        if not ok:
            break
    return th, phi, X, ok
