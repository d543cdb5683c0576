"""O(n) algebra of symmetric semiseparable plus tridiagonal matrices (compiled): the solves of
the paddle's resistance matrix, R_eff and the stepper's W = R_eff + c (K + K_mag).

A = SSS(u, v) + tridiag(lo, dg, up), SSS the symmetric semiseparable matrix of generator rank 3,
SSS[m, j] = u_m . v_j for m <= j and u_j . v_m for m > j (drag.resistance_generators_into gives
R_eff's generators; the stiffness K, forces.stiffness_bands, is tridiagonal). Such a matrix is
factored in O(n) by eliminating the unknowns from the tip backwards (a structured UL
factorization: the pivots D_m are those of Gaussian elimination in reverse order, which for the SPD
resistance matrix need no pivoting), carrying the 3x3 tail response M: g_m = sum_{j>=m} v_j x_j =
M_m f_m + b_m x_{m-1} + c_m with f_m = sum_{j<m} u_j x_j. Unit-free: the units are those of A.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def sss_dense(u, v, dg, lo, up):
    """The dense matrix SSS(u, v) + tridiag(lo, dg, up) (for tests)."""
    n = u.shape[0]
    A = np.empty((n, n))
    for m in range(n):
        for j in range(m, n):
            x = u[m, 0] * v[j, 0] + u[m, 1] * v[j, 1] + u[m, 2] * v[j, 2]
            A[m, j] = x
            A[j, m] = x
        A[m, m] += dg[m]
        if m > 0:
            A[m, m - 1] += lo[m]
        if m < n - 1:
            A[m, m + 1] += up[m]
    return A


@nb.njit(cache=True, fastmath={"contract"}, boundscheck=False, error_model="numpy")
def sss_factor(u, v, dg, lo, up, al, be, D, q):
    """O(n) factorization of SSS(u, v) + tridiag(lo, dg, up) into al (n,3), be, D, q (n,3).

    D holds the reciprocals of the pivots.
    up[n-1] and lo[0] are ignored. Returns the smallest |pivot| relative to the largest.
    """
    n = u.shape[0]
    m00 = m01 = m02 = m10 = m11 = m12 = m20 = m21 = m22 = 0.0
    b0 = b1 = b2 = 0.0
    a0 = a1 = a2 = 0.0
    bep = 0.0
    dmin = math.inf
    dmax = 0.0
    for m in range(n - 1, -1, -1):
        u0 = u[m, 0]
        u1 = u[m, 1]
        u2 = u[m, 2]
        e = up[m] if m < n - 1 else 0.0
        # coefficient of f_m in row m (after substituting the tail), and of x_m in g_m
        t0 = m00 * u0 + m10 * u1 + m20 * u2 + v[m, 0] + e * a0
        t1 = m01 * u0 + m11 * u1 + m21 * u2 + v[m, 1] + e * a1
        t2 = m02 * u0 + m12 * u1 + m22 * u2 + v[m, 2] + e * a2
        q0 = m00 * u0 + m01 * u1 + m02 * u2 + b0 + v[m, 0]
        q1 = m10 * u0 + m11 * u1 + m12 * u2 + b1 + v[m, 1]
        q2 = m20 * u0 + m21 * u1 + m22 * u2 + b2 + v[m, 2]
        Dm = u0 * q0 + u1 * q1 + u2 * q2 + dg[m] + e * (a0 * u0 + a1 * u1 + a2 * u2 + bep)
        di = 1.0 / Dm
        a0 = -t0 * di
        a1 = -t1 * di
        a2 = -t2 * di
        bep = -lo[m] * di if m > 0 else 0.0
        m00 += q0 * a0
        m01 += q0 * a1
        m02 += q0 * a2
        m10 += q1 * a0
        m11 += q1 * a1
        m12 += q1 * a2
        m20 += q2 * a0
        m21 += q2 * a1
        m22 += q2 * a2
        b0 = q0 * bep
        b1 = q1 * bep
        b2 = q2 * bep
        al[m, 0] = a0
        al[m, 1] = a1
        al[m, 2] = a2
        be[m] = bep
        D[m] = di
        q[m, 0] = q0
        q[m, 1] = q1
        q[m, 2] = q2
        ad = abs(Dm)
        dmin = min(dmin, ad)
        dmax = max(dmax, ad)
    return dmin / dmax if dmax > 0.0 else 0.0


@nb.njit(cache=True, fastmath={"contract"}, boundscheck=False, error_model="numpy")
def sss_solve(u, up, al, be, D, q, r, x):
    """Solve with a :func:`sss_factor` factorization: x = A^{-1} r (x must not alias r)."""
    n = u.shape[0]
    c0 = c1 = c2 = 0.0
    gp = 0.0
    for m in range(n - 1, -1, -1):
        e = up[m] if m < n - 1 else 0.0
        g = (r[m] - (u[m, 0] * c0 + u[m, 1] * c1 + u[m, 2] * c2) - e * gp) * D[m]
        c0 += q[m, 0] * g
        c1 += q[m, 1] * g
        c2 += q[m, 2] * g
        x[m] = g
        gp = g
    f0 = f1 = f2 = 0.0
    xp = 0.0
    for m in range(n):
        xm = al[m, 0] * f0 + al[m, 1] * f1 + al[m, 2] * f2 + be[m] * xp + x[m]
        x[m] = xm
        f0 += u[m, 0] * xm
        f1 += u[m, 1] * xm
        f2 += u[m, 2] * xm
        xp = xm
    return x


@nb.njit(cache=True, fastmath={"contract"}, boundscheck=False, error_model="numpy")
def sss_matvec(u, v, dg, lo, up, x, y):
    """y = (SSS(u, v) + tridiag(lo, dg, up)) x in O(n)."""
    n = u.shape[0]
    f0 = f1 = f2 = 0.0
    for m in range(n):
        s = v[m, 0] * f0 + v[m, 1] * f1 + v[m, 2] * f2 + dg[m] * x[m]
        if m > 0:
            s += lo[m] * x[m - 1]
        if m < n - 1:
            s += up[m] * x[m + 1]
        y[m] = s
        f0 += u[m, 0] * x[m]
        f1 += u[m, 1] * x[m]
        f2 += u[m, 2] * x[m]
    g0 = g1 = g2 = 0.0
    for m in range(n - 1, -1, -1):
        g0 += v[m, 0] * x[m]
        g1 += v[m, 1] * x[m]
        g2 += v[m, 2] * x[m]
        y[m] += u[m, 0] * g0 + u[m, 1] * g1 + u[m, 2] * g2
    return y


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def sss_factor_solve(u, v, dg, lo, up, r):
    """Factor and solve once (allocating): x = (SSS(u, v) + tridiag(lo, dg, up))^{-1} r."""
    n = u.shape[0]
    al = np.empty((n, 3))
    q = np.empty((n, 3))
    be = np.empty(n)
    D = np.empty(n)
    sss_factor(u, v, dg, lo, up, al, be, D, q)
    x = np.empty(n)
    return sss_solve(u, up, al, be, D, q, r, x)
