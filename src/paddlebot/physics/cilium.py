"""Compiled kernels for one paddle: an N-link discretization of the RFT cilium with a disk at the tip.

Discretization (design.md 5, the tangent-angle "coarse-graining" of Moreau, Giraldi & Gadelha
2018): the cilium is ``n`` rigid links of length ds = L / n; the state is the link angles
theta_k (tangent angle at the link midpoint, from +x) and the disk angle phi. The clamp is a
spring of stiffness EI / (ds / 2) between alpha0 and theta_0, interior joints EI / ds: this is
the second-order finite-difference bending energy of the continuum rod (EI / 2) int alpha_s^2 ds.

Hydrodynamics is RFT (Eqs 4-7) integrated exactly along each link (the velocity is linear along a
link), plus the disk at the tip (Eqs 16-19) and the body (Eq 27). Velocities are lab-frame: every
point moves with the body velocity U e_x plus its motion relative to the body. With N identical
paddles whose transverse forces cancel, zero total x-force gives
    (zeta + N R_UU) U + N R_U . theta_dot = 0,
which is eliminated (Schur complement) to an effective n x n resistance matrix for one paddle:
    R_eff theta_dot = Q(theta, phi, t).
Q holds elastic, magnetic (distributed m x B, Eq 3) and, in torque mode, the disk's in-plane
magnetic torque at the tip.

The parameter vector ``P`` (float64) is built by :func:`pack`; its layout is the ``I_*`` indices.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..params import Robot
from . import resistance

# Parameter vector layout.
I_N, I_DS, I_CT, I_CN, I_EI, I_ALPHA0, I_MLINE, I_SMAG, I_GAMMA, I_NPAD = range(10)
I_ZETA, I_MU, I_RD, I_DLAW, I_ROT, I_TAUD, I_SMIN, I_SMAX, I_DMODE, I_MD = range(10, 20)
I_ZFEATHER, I_BFIXED, I_LOCKED = range(20, 23)
N_PARAMS = 23

DISK_MODES = {"lag": 0.0, "torque": 1.0, "locked": 2.0}
DRAG_LAWS = {"stokes": 0.0, "projected": 1.0}


def pack(robot: Robot, segments: int) -> np.ndarray:
    """Parameter vector of one paddle of ``robot`` with ``segments`` links (SI, angles in rad)."""
    c, d, b = robot.cilium, robot.disk, robot.body
    mu = robot.fluid.viscosity_Pa_s
    c_t, c_n = resistance.rft_coefficients(mu, c.q_m, c.diameter_m)
    zeta = resistance.body_drag(mu, b.radius_m, b.drag_law)
    P = np.zeros(N_PARAMS)
    P[I_N] = segments
    P[I_DS] = c.length_m / segments
    P[I_CT], P[I_CN] = c_t, c_n
    P[I_EI] = c.bending_stiffness_N_m2
    P[I_ALPHA0] = math.radians(c.clamp_angle_deg)
    P[I_MLINE] = c.moment_per_length_A_m
    P[I_SMAG] = c.length_m - c.magnetized_length_m
    P[I_GAMMA] = math.radians(c.magnetization_angle_deg)
    P[I_NPAD] = robot.n_paddles
    P[I_BFIXED] = 1.0 if math.isinf(zeta) else 0.0
    P[I_ZETA] = 0.0 if math.isinf(zeta) else zeta
    P[I_MU] = mu
    P[I_RD] = d.radius_m
    P[I_DLAW] = DRAG_LAWS[d.drag_law]
    P[I_ROT] = resistance.disk_rotational_drag(mu, d.radius_m)
    P[I_TAUD] = d.time_constant_s
    P[I_SMIN] = math.radians(d.stop_min_deg)
    P[I_SMAX] = math.radians(d.stop_max_deg)
    P[I_DMODE] = DISK_MODES[d.mode]
    P[I_MD] = d.moment_A_m2
    P[I_ZFEATHER] = resistance.disk_rotational_drag(mu, d.radius_m) + d.joint_friction_N_m_s
    P[I_LOCKED] = math.radians(d.locked_angle_deg)
    return P


@nb.njit(cache=True, error_model="numpy")
def stiffness_matrix(P):
    """Bending stiffness K (n x n) and clamp load b: elastic generalized force = b - K theta (N m)."""
    n = int(P[I_N])
    kap = P[I_EI] / P[I_DS]
    K = np.zeros((n, n))
    b = np.zeros(n)
    K[0, 0] = 2.0 * kap
    b[0] = 2.0 * kap * P[I_ALPHA0]
    for j in range(1, n):
        K[j, j] += kap
        K[j - 1, j - 1] += kap
        K[j, j - 1] -= kap
        K[j - 1, j] -= kap
    return K, b


@nb.njit(cache=True, error_model="numpy")
def magnetized_lengths(P):
    """Length of each link inside the magnetized region [L - L_m, L] (m)."""
    n = int(P[I_N])
    ds = P[I_DS]
    ell = np.zeros(n)
    for k in range(n):
        lo = max(k * ds, P[I_SMAG])
        hi = (k + 1) * ds
        if hi > lo:
            ell[k] = hi - lo
    return ell


@nb.njit(cache=True, error_model="numpy")
def disk_tensor(P, tip_angle, phi):
    """In-plane disk resistance mu K (2x2, N s/m); see resistance.disk_translational_tensor."""
    r = P[I_RD]
    mu = P[I_MU]
    px = -math.sin(tip_angle)
    py = math.cos(tip_angle)
    K = np.zeros((2, 2))
    if r <= 0.0:
        return K
    s = math.sin(phi)
    if P[I_DLAW] == 0.0:
        a = 16.0 / 3.0 * r * mu
        K[0, 0] = a * (2.0 + s * s * px * px)
        K[1, 1] = a * (2.0 + s * s * py * py)
        K[0, 1] = a * s * s * px * py
    else:
        a = 16.0 * r * mu
        fl = 0.02
        K[0, 0] = a * (s * px * px + fl)
        K[1, 1] = a * (s * py * py + fl)
        K[0, 1] = a * s * px * py
    K[1, 0] = K[0, 1]
    return K


@nb.njit(cache=True, error_model="numpy")
def end_angle(th):
    """Tangent angle at s = L (rad), extrapolated from the last two link midpoints (second order)."""
    n = th.shape[0]
    if n < 2:
        return th[n - 1]
    return 1.5 * th[n - 1] - 0.5 * th[n - 2]


@nb.njit(cache=True, error_model="numpy")
def _tail_sums(P, th, phi):
    """W_j = S_j + ds/2 C_j and S_j (2x2 each, flattened) with S_j = mu K_disk + sum_{k>j} ds C_k."""
    n = th.shape[0]
    ds = P[I_DS]
    ct = P[I_CT]
    cn = P[I_CN]
    S = np.zeros((n, 3))  # xx, xy, yy
    W = np.zeros((n, 3))
    Kd = disk_tensor(P, end_angle(th), phi)
    sxx, sxy, syy = Kd[0, 0], Kd[0, 1], Kd[1, 1]
    for j in range(n - 1, -1, -1):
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


@nb.njit(cache=True, error_model="numpy")
def resistance_matrix(P, th, phi):
    """Effective resistance of one paddle with U eliminated (n x n, N m s) and the body-speed row a.

    Returns (R_eff, a) with U = a . theta_dot (m/s per rad/s).
    """
    n = th.shape[0]
    ds = P[I_DS]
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
    ds2 = ds * ds
    R = np.empty((n, n))
    third = ds * ds * ds / 3.0 * P[I_CN]
    for j in range(n):
        sj = S[j]
        R[j, j] = ds2 * (px[j] * (sj[0] * px[j] + sj[1] * py[j]) + py[j] * (sj[1] * px[j] + sj[2] * py[j])) + third
        for m in range(j):
            v = ds2 * (px[m] * wx[j] + py[m] * wy[j])
            R[m, j] = v
            R[j, m] = v
    a = np.zeros(n)
    if P[I_BFIXED] == 0.0:
        npad = P[I_NPAD]
        denom = P[I_ZETA] + npad * ruu
        for j in range(n):
            a[j] = -npad * ds * wx[j] / denom
        # Schur complement: R_eff = R - R_thU R_Uth * N / denom, with R_Uth_j = ds wx_j
        for j in range(n):
            for m in range(n):
                R[m, j] += ds * wx[m] * a[j]
    # Disk rotational drag: a couple -zeta_r * d(alpha_L)/dt on the tip link. The tip rate is
    # extrapolated (second order); using the last link's own rate would make the boundary
    # condition EI alpha_s(L) = -zeta_r alpha_t(L) only first order in ds.
    if n >= 2:
        R[n - 1, n - 1] += 1.5 * P[I_ROT]
        R[n - 1, n - 2] -= 0.5 * P[I_ROT]
    else:
        R[0, 0] += P[I_ROT]
    return R, a


@nb.njit(cache=True, error_model="numpy")
def body_speed_row(P, th, phi):
    """Only the row a of :func:`resistance_matrix` (U = a . theta_dot), O(n)."""
    n = th.shape[0]
    a = np.zeros(n)
    if P[I_BFIXED] != 0.0:
        return a
    ds = P[I_DS]
    S, W, ruu = _tail_sums(P, th, phi)
    npad = P[I_NPAD]
    denom = P[I_ZETA] + npad * ruu
    for j in range(n):
        wx = W[j, 0] * (-math.sin(th[j])) + W[j, 1] * math.cos(th[j])
        a[j] = -npad * ds * wx / denom
    return a


@nb.njit(cache=True, error_model="numpy")
def magnetic_torques(P, th, bx, ell):
    """Distributed magnetic torque on each link (N m) and its derivative d tau_k / d theta_k."""
    n = th.shape[0]
    tq = np.zeros(n)
    dtq = np.zeros(n)
    m = P[I_MLINE]
    g = P[I_GAMMA]
    for k in range(n):
        if ell[k] > 0.0:
            # (m x B)_z with m along the tangent turned by gamma, B = bx e_x
            tq[k] = -m * ell[k] * bx * math.sin(th[k] + g)
            dtq[k] = -m * ell[k] * bx * math.cos(th[k] + g)
    return tq, dtq


@nb.njit(cache=True, error_model="numpy")
def generalized_forces(P, th, phi, bx, K, b, ell):
    """Q = b - K theta + magnetic torques (+ disk in-plane magnetic torque in torque mode), N m.

    Also returns the diagonal of -dQ/dtheta's magnetic part (for the implicit step's matrix).
    """
    n = th.shape[0]
    tq, dtq = magnetic_torques(P, th, bx, ell)
    Q = b - K @ th + tq
    dmag = -dtq
    if P[I_DMODE] == 1.0 and P[I_RD] > 0.0:
        # disk moment -m_d n: in-plane torque m_d B_x sin(phi) cos(alpha_L) on the tip link
        aL = end_angle(th)
        Q[n - 1] += P[I_MD] * bx * math.sin(phi) * math.cos(aL)
        dmag[n - 1] += 1.5 * P[I_MD] * bx * math.sin(phi) * math.sin(aL)
    return Q, dmag


@nb.njit(cache=True, error_model="numpy")
def disk_rate(P, tip_angle, phi, bx):
    """d phi / dt (rad/s) and d(rate)/d phi, with the stops enforced (design.md 3)."""
    mode = P[I_DMODE]
    if mode == 2.0 or P[I_RD] <= 0.0:
        return 0.0, 0.0
    lo = P[I_SMIN]
    hi = P[I_SMAX]
    if mode == 0.0:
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


@nb.njit(cache=True, error_model="numpy")
def rates(P, th, phi, bx, K, b, ell):
    """Full right-hand side: (theta_dot, phi_dot, U) at one state."""
    R, a = resistance_matrix(P, th, phi)
    Q, _ = generalized_forces(P, th, phi, bx, K, b, ell)
    thd = np.linalg.solve(R, Q)
    phd, _ = disk_rate(P, end_angle(th), phi, bx)
    return thd, phd, a @ thd


@nb.njit(cache=True, error_model="numpy")
def tip_velocity(P, th, thd, U):
    """Lab-frame velocity of the tip (m/s), 2-vector."""
    ds = P[I_DS]
    v = np.zeros(2)
    v[0] = U
    for j in range(th.shape[0]):
        v[0] += -ds * thd[j] * math.sin(th[j])
        v[1] += ds * thd[j] * math.cos(th[j])
    return v


def shape(P: np.ndarray, th: np.ndarray) -> np.ndarray:
    """Joint positions (n + 1, 2) relative to the base, in m."""
    ds = P[I_DS]
    xy = np.zeros((th.shape[0] + 1, 2))
    xy[1:, 0] = np.cumsum(ds * np.cos(th))
    xy[1:, 1] = np.cumsum(ds * np.sin(th))
    return xy
