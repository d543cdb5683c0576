"""The drag of one paddle, compiled: the effective resistance R_eff of its N-link cilium and disk
with the body speed eliminated (dense, and as the generators of its semiseparable form), the body
speed row a (U = a . theta_dot), and the disk's angular rate.

Hydrodynamics is RFT (Eqs 4-7) integrated exactly along each link (the velocity is linear along a
link), plus the disk at the tip (Eqs 16-19, the laws of :mod:`.resistance`) and the body (Eq 27).
Velocities are lab-frame: every point moves with the body velocity U e_x plus its motion relative
to the body. With N identical paddles whose transverse forces cancel, zero total x-force gives
    (zeta + N R_UU) U + N R_U . theta_dot = 0,
which is eliminated (Schur complement) to an effective n x n resistance matrix for one paddle,
R_eff theta_dot = Q (:mod:`.forces`). Units: R_eff in N m s, a in m/s per rad/s, rates in rad/s.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .geometry import end_angle
from .packing import (
    DISK_LAG,
    DISK_LOCKED,
    I_BFIXED,
    I_CN,
    I_CT,
    I_DLAW,
    I_DMODE,
    I_MD,
    I_MU,
    I_NPAD,
    I_RD,
    I_ROT,
    I_SMAX,
    I_SMIN,
    I_TAUD,
    I_TIPW,
    I_ZETA,
    I_ZFEATHER,
    N_PARAMS,
)
from .resistance import disk_drag
from .trig import sincos_into


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def disk_components(P, tip_angle, phi):
    """(xx, xy, yy) of :func:`disk_tensor`, without allocating (N s/m): resistance.disk_drag, 0 without a disk."""
    r = P[I_RD]
    if r <= 0.0:
        return 0.0, 0.0, 0.0
    return disk_drag(P[I_DLAW], P[I_MU], r, tip_angle, phi)


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def disk_tensor(P, tip_angle, phi):
    """In-plane disk resistance mu K (2x2, N s/m); see resistance.disk_translational_tensor."""
    xx, xy, yy = disk_components(P, tip_angle, phi)
    K = np.empty((2, 2))
    K[0, 0], K[0, 1], K[1, 0], K[1, 1] = xx, xy, xy, yy
    return K


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def disk_rate(P, tip_angle, phi, bx):
    """d phi / dt (rad/s) and d(rate)/d phi, with the stops enforced (design.md 3)."""
    mode = P[I_DMODE]
    if mode == DISK_LOCKED or P[I_RD] <= 0.0:
        return 0.0, 0.0
    lo = P[I_SMIN]
    hi = P[I_SMAX]
    if mode == DISK_LAG:
        tau = P[I_TAUD]
        if bx > 0.0:
            target = hi
        elif bx < 0.0:
            target = lo
        else:
            return 0.0, 0.0
        rate = (target - phi) / tau
        drate = -1.0 / tau
    else:
        zf = P[I_ZFEATHER]
        rate = P[I_MD] * bx * math.sin(tip_angle) * math.cos(phi) / zf
        drate = -P[I_MD] * bx * math.sin(tip_angle) * math.sin(phi) / zf
    if (phi >= hi and rate > 0.0) or (phi <= lo and rate < 0.0):
        return 0.0, 0.0
    return rate, drate


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def _tail_sums(P, th, phi):
    """W_j = S_j + ds_j/2 C_j and S_j (2x2 each, flattened) with S_j = mu K_disk + sum_{k>j} ds_k C_k."""
    n = th.shape[0]
    ct = P[I_CT]
    cn = P[I_CN]
    S = np.zeros((n, 3))  # xx, xy, yy
    W = np.zeros((n, 3))
    sxx, sxy, syy = disk_components(P, end_angle(th, P[I_TIPW]), phi)
    for j in range(n - 1, -1, -1):
        ds = P[N_PARAMS + j]
        c = math.cos(th[j])
        s = math.sin(th[j])
        # C = ct t t^T + cn p p^T with t = (c, s), p = (-s, c)
        cxx = ct * c * c + cn * s * s
        cxy = (ct - cn) * c * s
        cyy = ct * s * s + cn * c * c
        S[j, 0], S[j, 1], S[j, 2] = sxx, sxy, syy
        W[j, 0] = sxx + 0.5 * ds * cxx
        W[j, 1] = sxy + 0.5 * ds * cxy
        W[j, 2] = syy + 0.5 * ds * cyy
        sxx += ds * cxx
        sxy += ds * cxy
        syy += ds * cyy
    return S, W, sxx  # sxx is now R_UU (total x-x resistance of one paddle)


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def resistance_matrix(P, th, phi):
    """Effective resistance of one paddle with U eliminated (n x n, N m s) and the body-speed row a.

    Returns (R_eff, a) with U = a . theta_dot (m/s per rad/s).
    """
    n = th.shape[0]
    S, W, ruu = _tail_sums(P, th, phi)
    px = np.empty(n)
    py = np.empty(n)
    wx = np.empty(n)
    wy = np.empty(n)
    for j in range(n):
        px[j] = -math.sin(th[j])
        py[j] = math.cos(th[j])
        wx[j] = W[j, 0] * px[j] + W[j, 1] * py[j]
        wy[j] = W[j, 1] * px[j] + W[j, 2] * py[j]
    R = np.empty((n, n))
    for j in range(n):
        sj = S[j]
        dj = P[N_PARAMS + j]
        R[j, j] = dj * dj * (px[j] * (sj[0] * px[j] + sj[1] * py[j]) + py[j] * (sj[1] * px[j] + sj[2] * py[j])) \
            + dj * dj * dj / 3.0 * P[I_CN]
        for m in range(j):
            v = P[N_PARAMS + m] * dj * (px[m] * wx[j] + py[m] * wy[j])
            R[m, j] = v
            R[j, m] = v
    a = np.zeros(n)
    if P[I_BFIXED] == 0.0:
        npad = P[I_NPAD]
        denom = P[I_ZETA] + npad * ruu
        for j in range(n):
            a[j] = -npad * P[N_PARAMS + j] * wx[j] / denom
        # Schur complement: R_eff = R - R_thU R_Uth * N / denom, with R_Uth_j = ds_j wx_j
        for j in range(n):
            for m in range(n):
                R[m, j] += P[N_PARAMS + m] * wx[m] * a[j]
    # Disk rotational drag: a couple -zeta_r * d(alpha_L)/dt on the tip link. The tip rate is
    # extrapolated (second order); using the last link's own rate would make the boundary
    # condition EI alpha_s(L) = -zeta_r alpha_t(L) only first order in ds.
    if n >= 2:
        w = P[I_TIPW]
        R[n - 1, n - 1] += (1.0 + w) * P[I_ROT]
        R[n - 1, n - 2] -= w * P[I_ROT]
    else:
        R[0, 0] += P[I_ROT]
    return R, a


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def body_speed_row(P, th, phi):
    """Only the row a of :func:`resistance_matrix` (U = a . theta_dot), O(n)."""
    n = th.shape[0]
    a = np.zeros(n)
    if P[I_BFIXED] != 0.0:
        return a
    S, W, ruu = _tail_sums(P, th, phi)
    npad = P[I_NPAD]
    denom = P[I_ZETA] + npad * ruu
    for j in range(n):
        wx = W[j, 0] * (-math.sin(th[j])) + W[j, 1] * math.cos(th[j])
        a[j] = -npad * P[N_PARAMS + j] * wx / denom
    return a


# The structured form of R_eff, for the O(n) algebra of semiseparable.py: R_eff = SSS(u, v) +
# tridiag(lo, dg, 0), SSS the symmetric semiseparable matrix of generator rank 3,
# SSS[m, j] = u_m . v_j for m <= j and u_j . v_m for m > j, with
#   u_m = ds_m (px_m, py_m, wx_m),  v_j = (ds_j wx_j, ds_j wy_j, a_j)
# (the first two columns are the link-link drag ds_m ds_j p_m . W_j p_j, the third the body-speed
# Schur complement ds_m wx_m a_j), dg_j = -ds_j^3 C_N / 6 is the difference between the true
# diagonal ds_j^2 p.S p + ds_j^3 C_N / 3 and u_j . v_j (W_j = S_j + ds_j/2 C_j, p.C p = C_N), and the
# disk's rotational drag puts (1 + w) zeta_r on dg_{n-1} and -w zeta_r on lo_{n-1}.


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def resistance_generators_into(P, th, phi, u, v, dg, lo):
    """Fill the structured form of :func:`resistance_matrix` (see above); returns R_UU, the
    x-x resistance of one paddle (a_j = v_j[2] for a free body, 0 for a fixed one)."""
    n = th.shape[0]
    ct = P[I_CT]
    cn = P[I_CN]
    sxx, sxy, syy = disk_components(P, end_angle(th, P[I_TIPW]), phi)
    sincos_into(th, dg, lo)  # cos, sin of the angles, in dg and lo until row j of them is written
    for j in range(n - 1, -1, -1):
        ds = P[N_PARAMS + j]
        c = dg[j]
        s = lo[j]
        cxx = ct * c * c + cn * s * s
        cxy = (ct - cn) * c * s
        cyy = ct * s * s + cn * c * c
        w0 = sxx + 0.5 * ds * cxx
        w1 = sxy + 0.5 * ds * cxy
        w2 = syy + 0.5 * ds * cyy
        px = -s
        py = c
        wx = w0 * px + w1 * py
        wy = w1 * px + w2 * py
        u[j, 0] = ds * px
        u[j, 1] = ds * py
        u[j, 2] = ds * wx
        v[j, 0] = ds * wx
        v[j, 1] = ds * wy
        dg[j] = -ds * ds * ds * cn / 6.0
        lo[j] = 0.0
        sxx += ds * cxx
        sxy += ds * cxy
        syy += ds * cyy
    if P[I_BFIXED] == 0.0:
        npad = P[I_NPAD]
        denom = P[I_ZETA] + npad * sxx
        for j in range(n):
            v[j, 2] = -npad * u[j, 2] / denom
    else:
        for j in range(n):
            v[j, 2] = 0.0
    if n >= 2:
        w = P[I_TIPW]
        dg[n - 1] += (1.0 + w) * P[I_ROT]
        lo[n - 1] = -w * P[I_ROT]
    else:
        dg[0] += P[I_ROT]
    return sxx


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def resistance_generators(P, th, phi):
    """(u, v, dg, lo, a): R_eff = SSS(u, v) + tridiag(lo, dg, 0) and U = a . theta_dot, O(n)."""
    n = th.shape[0]
    u = np.empty((n, 3))
    v = np.empty((n, 3))
    dg = np.empty(n)
    lo = np.empty(n)
    resistance_generators_into(P, th, phi, u, v, dg, lo)
    a = np.zeros(n)
    if P[I_BFIXED] == 0.0:
        for j in range(n):
            a[j] = v[j, 2]
    return u, v, dg, lo, a


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def body_speed_dot(P, th, phi, dth):
    """a(theta, phi) . dth without forming a (one backward pass)."""
    n = th.shape[0]
    return body_speed_dot_into(P, th, phi, dth, np.empty(n), np.empty(n))


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def body_speed_dot_into(P, th, phi, dth, cw, sw):
    """:func:`body_speed_dot` without allocating: cw, sw (length n) are scratch for cos and sin."""
    if P[I_BFIXED] != 0.0:
        return 0.0
    n = th.shape[0]
    ct = P[I_CT]
    cn = P[I_CN]
    sxx, sxy, syy = disk_components(P, end_angle(th, P[I_TIPW]), phi)
    sincos_into(th, cw, sw)
    acc = 0.0
    for j in range(n - 1, -1, -1):
        ds = P[N_PARAMS + j]
        c = cw[j]
        s = sw[j]
        cxx = ct * c * c + cn * s * s
        cxy = (ct - cn) * c * s
        wx = (sxx + 0.5 * ds * cxx) * (-s) + (sxy + 0.5 * ds * cxy) * c
        acc += ds * wx * dth[j]
        sxx += ds * cxx
        sxy += ds * cxy
    npad = P[I_NPAD]
    denom = P[I_ZETA] + npad * sxx
    return -npad * acc / denom
