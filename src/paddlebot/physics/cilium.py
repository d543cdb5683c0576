"""Compiled kernels for one paddle: an N-link discretization of the RFT cilium with a disk at the tip.

Discretization (design.md 5, the tangent-angle "coarse-graining" of Moreau, Giraldi & Gadelha
2018): the cilium is ``n`` rigid links of lengths ds_k; the state is the link angles theta_k
(tangent angle at the link midpoint, from +x) and the disk angle phi. The clamp is a spring of
stiffness EI / (ds_0 / 2) between alpha0 and theta_0, the joint between links k - 1 and k one of
EI / h_k with h_k = (ds_{k-1} + ds_k) / 2 the distance of their midpoints: the finite-difference
bending energy of the continuum rod (EI / 2) int alpha_s^2 ds, second order.

The mesh (:func:`link_lengths`) is uniform, or *zoned*: a joint at the start of the magnetized
part s = L - L_m, uniform links on either side, so that the speed's mesh error is a smooth c / n^2
that Richardson extrapolation can remove (docs/model.md, *Cilium*).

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
from .resistance import PROJECTED_FLOOR
from .trig import sincos_into

# Parameter vector layout: N_PARAMS scalars, then the n link lengths (P[N_PARAMS + k] = ds_k, m).
# I_DS is the mean link length L / n; I_TIPW the weight w of the end-angle extrapolation
# alpha(L) = (1 + w) theta_{n-1} - w theta_{n-2}, w = ds_{n-1} / (ds_{n-2} + ds_{n-1}) (1/2 uniform).
I_N, I_DS, I_CT, I_CN, I_EI, I_ALPHA0, I_MLINE, I_SMAG, I_GAMMA, I_NPAD = range(10)
I_ZETA, I_MU, I_RD, I_DLAW, I_ROT, I_TAUD, I_SMIN, I_SMAX, I_DMODE, I_MD = range(10, 20)
I_ZFEATHER, I_BFIXED, I_LOCKED, I_TIPW = range(20, 24)
N_PARAMS = 24

# Codes stored in P[I_DMODE] and P[I_DLAW] (floats, as the whole parameter vector).
DISK_LAG, DISK_TORQUE, DISK_LOCKED = 0.0, 1.0, 2.0
DISK_MODES = {"lag": DISK_LAG, "torque": DISK_TORQUE, "locked": DISK_LOCKED}
DRAG_STOKES, DRAG_PROJECTED = 0.0, 1.0
DRAG_LAWS = {"stokes": DRAG_STOKES, "projected": DRAG_PROJECTED}


def magnetized_links(robot: Robot, segments: int) -> int:
    """Links of a zoned mesh of ``segments`` links on the magnetized part [L - L_m, L]: its share of
    the length, at least 1 and leaving at least 1 below; 0 when the whole cilium or none of it is
    magnetized (the mesh is then uniform)."""
    c = robot.cilium
    if segments < 2 or not 0.0 < c.magnetized_length_m < c.length_m:
        return 0
    return min(max(1, round(segments * c.magnetized_length_m / c.length_m)), segments - 1)


def resolved_zones(robot: Robot, frequency_Hz: float, amplitude_T: float, segments: int) -> tuple[int, int]:
    """Links (below, on) the magnetized part of a zoned mesh of about ``segments`` links that also
    resolves the model's length scales: the base zone gets at least (L - L_m) / l_w links,
    l_w = (EI / (C_N 2 pi f))^(1/4) the bending boundary layer of the drive; the magnetized zone
    links at most half as long as the base zone's (the torque density jumps there and the disk
    loads the tip: robot 3's mesh error fell 3-10x, its cost 1.5x) and at most l_m / 2,
    l_m = sqrt(EI / (m B0)) the length on which a strong field curls the tip. (Seen without them:
    12-link meshes whose one magnetized link could not bend, 0.0003 um/s where the speed is 4 um/s.)
    (segments, 0) means a uniform mesh (see :func:`magnetized_links`)."""
    c = robot.cilium
    m = magnetized_links(robot, segments)
    if m == 0:
        return segments, 0
    EI = c.bending_stiffness_N_m2
    _, c_n = resistance.rft_coefficients(robot.fluid.viscosity_Pa_s, c.q_m, c.diameter_m)
    l_w = (EI / (c_n * 2.0 * math.pi * frequency_Hz)) ** 0.25
    mB = c.moment_per_length_A_m * amplitude_T
    base = max(segments - m, math.ceil((c.length_m - c.magnetized_length_m) / l_w))
    half = math.ceil(2.0 * base * c.magnetized_length_m / (c.length_m - c.magnetized_length_m) - 1e-9)
    curl = math.ceil(2.0 * c.magnetized_length_m * math.sqrt(mB / EI)) if mB > 0 else 0
    return base, max(m, half, curl)


def link_lengths(robot: Robot, segments: int, magnetized: int = 0) -> np.ndarray:
    """Link lengths (m): uniform for ``magnetized`` = 0, else ``segments - magnetized`` equal links on
    [0, L - L_m] and ``magnetized`` equal links on [L - L_m, L] (a joint where the magnetization starts)."""
    c = robot.cilium
    if magnetized <= 0:
        return np.full(segments, c.length_m / segments)
    if magnetized >= segments or not 0.0 < c.magnetized_length_m < c.length_m:
        raise ValueError(f"a zoned mesh needs 0 < magnetized links ({magnetized}) < segments ({segments}) "
                         f"and 0 < L_m < L")
    base = segments - magnetized
    return np.concatenate([np.full(base, (c.length_m - c.magnetized_length_m) / base),
                           np.full(magnetized, c.magnetized_length_m / magnetized)])


def pack(robot: Robot, segments: int, magnetized: int = 0) -> np.ndarray:
    """Parameter vector of one paddle of ``robot`` with ``segments`` links (SI, angles in rad), on
    the mesh :func:`link_lengths` (uniform by default; ``magnetized`` > 0: zoned)."""
    c, d, b = robot.cilium, robot.disk, robot.body
    mu = robot.fluid.viscosity_Pa_s
    c_t, c_n = resistance.rft_coefficients(mu, c.q_m, c.diameter_m)
    zeta = resistance.body_drag(mu, b.radius_m, b.drag_law)
    ds = link_lengths(robot, segments, magnetized)
    P = np.zeros(N_PARAMS + segments)
    P[I_N] = segments
    P[I_DS] = c.length_m / segments
    P[N_PARAMS:] = ds
    P[I_TIPW] = ds[-1] / (ds[-2] + ds[-1]) if segments >= 2 else 0.0
    P[I_CT], P[I_CN] = c_t, c_n
    P[I_EI] = c.bending_stiffness_N_m2
    P[I_ALPHA0] = math.radians(c.clamp_angle_deg)
    P[I_MLINE] = c.moment_per_length_A_m
    # where the magnetization starts; on a zoned mesh exactly the joint magnetized_lengths sums to
    P[I_SMAG] = _joint_sum(ds, segments - magnetized) if magnetized > 0 else c.length_m - c.magnetized_length_m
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


def _joint_sum(ds: np.ndarray, k: int) -> float:
    """Arc length of joint k, summed left to right as :func:`magnetized_lengths` does."""
    s = 0.0
    for j in range(k):
        s += float(ds[j])
    return s


def joint_positions(P: np.ndarray) -> np.ndarray:
    """Arc length of the n + 1 joints, base to tip (m)."""
    return np.concatenate([[0.0], np.cumsum(P[N_PARAMS:])])


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def stiffness_matrix(P):
    """Bending stiffness K (n x n) and clamp load b: elastic generalized force = b - K theta (N m)."""
    n = int(P[I_N])
    EI = P[I_EI]
    K = np.zeros((n, n))
    b = np.zeros(n)
    k0 = EI / (0.5 * P[N_PARAMS])
    K[0, 0] = k0
    b[0] = k0 * P[I_ALPHA0]
    for j in range(1, n):
        kap = EI / (0.5 * (P[N_PARAMS + j - 1] + P[N_PARAMS + j]))
        K[j, j] += kap
        K[j - 1, j - 1] += kap
        K[j, j - 1] -= kap
        K[j - 1, j] -= kap
    return K, b


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def magnetized_lengths(P):
    """Length of each link inside the magnetized region [L - L_m, L] (m)."""
    n = int(P[I_N])
    ell = np.zeros(n)
    s0 = 0.0
    for k in range(n):
        s1 = s0 + P[N_PARAMS + k]
        lo = max(s0, P[I_SMAG])
        if s1 > lo:
            ell[k] = s1 - lo
        s0 = s1
    return ell


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def disk_components(P, tip_angle, phi):
    """(xx, xy, yy) of :func:`disk_tensor`, without allocating (N s/m)."""
    r = P[I_RD]
    if r <= 0.0:
        return 0.0, 0.0, 0.0
    mu = P[I_MU]
    px = -math.sin(tip_angle)
    py = math.cos(tip_angle)
    s = math.sin(phi)
    if P[I_DLAW] == DRAG_STOKES:
        a = 16.0 / 3.0 * r * mu
        return a * (2.0 + s * s * px * px), a * s * s * px * py, a * (2.0 + s * s * py * py)
    a = 16.0 * r * mu
    fl = PROJECTED_FLOOR
    return a * (s * px * px + fl), a * s * px * py, a * (s * py * py + fl)


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def disk_tensor(P, tip_angle, phi):
    """In-plane disk resistance mu K (2x2, N s/m); see resistance.disk_translational_tensor."""
    xx, xy, yy = disk_components(P, tip_angle, phi)
    K = np.empty((2, 2))
    K[0, 0], K[0, 1], K[1, 0], K[1, 1] = xx, xy, xy, yy
    return K


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def end_angle(th, w=0.5):
    """Tangent angle at s = L (rad), extrapolated linearly from the last two link midpoints (second
    order): (1 + w) theta_{n-1} - w theta_{n-2}, w = P[I_TIPW] (1/2 on a uniform mesh)."""
    n = th.shape[0]
    if n < 2:
        return th[n - 1]
    return (1.0 + w) * th[n - 1] - w * th[n - 2]


def end_angles(P: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """:func:`end_angle` of each row of ``theta`` (..., n) (rad)."""
    w = float(P[I_TIPW])
    return (1.0 + w) * theta[..., -1] - w * theta[..., -2]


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


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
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


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def generalized_forces(P, th, phi, bx, K, b, ell):
    """Q = b - K theta + magnetic torques (+ disk in-plane magnetic torque in torque mode), N m.

    Also returns the diagonal of -dQ/dtheta's magnetic part (for the implicit step's matrix).
    """
    n = th.shape[0]
    tq, dtq = magnetic_torques(P, th, bx, ell)
    Q = b - K @ th + tq
    dmag = -dtq
    if P[I_DMODE] == DISK_TORQUE and P[I_RD] > 0.0:
        # disk moment -m_d n: in-plane torque m_d B_x sin(phi) cos(alpha_L) on the tip link
        aL = end_angle(th, P[I_TIPW])
        Q[n - 1] += P[I_MD] * bx * math.sin(phi) * math.cos(aL)
        dmag[n - 1] += (1.0 + P[I_TIPW]) * P[I_MD] * bx * math.sin(phi) * math.sin(aL)
    return Q, dmag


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


# ---------------------------------------------------------------------------------------------
# O(n) structured linear algebra.
#
# R_eff has the form  SSS(u, v) + tridiag(lo, dg, up)  where SSS is the symmetric semiseparable
# matrix of generator rank 3,  SSS[m, j] = u_m . v_j for m <= j and u_j . v_m for m > j:
#   u_m = ds_m (px_m, py_m, wx_m),  v_j = (ds_j wx_j, ds_j wy_j, a_j)
# (the first two columns are the link-link drag ds_m ds_j p_m . W_j p_j, the third the body-speed
# Schur complement ds_m wx_m a_j), dg_j = -ds_j^3 C_N / 6 is the difference between the true
# diagonal ds_j^2 p.S p + ds_j^3 C_N / 3 and u_j . v_j (W_j = S_j + ds_j/2 C_j, p.C p = C_N), and the
# disk's rotational drag puts (1 + w) zeta_r on dg_{n-1} and -w zeta_r on lo_{n-1}. The stepper adds
# c (K + K_mag), which is tridiagonal. Such a matrix is factored in O(n) by eliminating the
# unknowns from the tip backwards (a structured UL factorization: the pivots D_m are those of
# Gaussian elimination in reverse order, which for the SPD resistance matrix need no pivoting),
# carrying the 3x3 tail response M: g_m = sum_{j>=m} v_j x_j = M_m f_m + b_m x_{m-1} + c_m with
# f_m = sum_{j<m} u_j x_j.
# ---------------------------------------------------------------------------------------------


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def stiffness_bands(K):
    """Diagonal, sub- and super-diagonal of the tridiagonal stiffness matrix K (lo[0] = up[n-1] = 0)."""
    n = K.shape[0]
    kd = np.empty(n)
    kl = np.zeros(n)
    ku = np.zeros(n)
    for i in range(n):
        kd[i] = K[i, i]
        if i > 0:
            kl[i] = K[i, i - 1]
        if i < n - 1:
            ku[i] = K[i, i + 1]
    return kd, kl, ku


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


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def generalized_forces_banded(P, th, phi, bx, kd, kl, ku, b, ell, Q, dmag):
    """:func:`generalized_forces` with K given by its bands, written into Q and dmag (O(n))."""
    n = th.shape[0]
    m = P[I_MLINE]
    g = P[I_GAMMA]
    if n == 1:
        Q[0] = b[0] - kd[0] * th[0]
    else:
        Q[0] = b[0] - (kd[0] * th[0] + ku[0] * th[1])
        for k in range(1, n - 1):
            Q[k] = b[k] - (kl[k] * th[k - 1] + kd[k] * th[k] + ku[k] * th[k + 1])
        Q[n - 1] = b[n - 1] - (kl[n - 1] * th[n - 2] + kd[n - 1] * th[n - 1])
    for k in range(n):
        dmag[k] = 0.0
    for k in range(n):
        if ell[k] > 0.0:
            Q[k] += -m * ell[k] * bx * math.sin(th[k] + g)
            dmag[k] = m * ell[k] * bx * math.cos(th[k] + g)
    if P[I_DMODE] == DISK_TORQUE and P[I_RD] > 0.0:
        aL = end_angle(th, P[I_TIPW])
        Q[n - 1] += P[I_MD] * bx * math.sin(phi) * math.cos(aL)
        dmag[n - 1] += (1.0 + P[I_TIPW]) * P[I_MD] * bx * math.sin(phi) * math.sin(aL)


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def rates_dense(P, th, phi, bx, K, b, ell):
    """:func:`rates` with the dense resistance matrix and LAPACK (reference path)."""
    R, a = resistance_matrix(P, th, phi)
    Q, _ = generalized_forces(P, th, phi, bx, K, b, ell)
    thd = np.linalg.solve(R, Q)
    phd, _ = disk_rate(P, end_angle(th, P[I_TIPW]), phi, bx)
    return thd, phd, a @ thd


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def rates(P, th, phi, bx, K, b, ell):
    """Full right-hand side: (theta_dot, phi_dot, U) at one state (O(n) structured solve)."""
    u, v, dg, lo, a = resistance_generators(P, th, phi)
    Q, _ = generalized_forces(P, th, phi, bx, K, b, ell)
    thd = sss_factor_solve(u, v, dg, lo, np.zeros(th.shape[0]), Q)
    phd, _ = disk_rate(P, end_angle(th, P[I_TIPW]), phi, bx)
    return thd, phd, a @ thd


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def tip_velocity(P, th, thd, U):
    """Lab-frame velocity of the tip (m/s), 2-vector."""
    v = np.zeros(2)
    v[0] = U
    for j in range(th.shape[0]):
        ds = P[N_PARAMS + j]
        v[0] += -ds * thd[j] * math.sin(th[j])
        v[1] += ds * thd[j] * math.cos(th[j])
    return v


def shape(P: np.ndarray, th: np.ndarray) -> np.ndarray:
    """Joint positions (n + 1, 2) relative to the base, in m."""
    ds = P[N_PARAMS:]
    xy = np.zeros((th.shape[0] + 1, 2))
    xy[1:, 0] = np.cumsum(ds * np.cos(th))
    xy[1:, 1] = np.cumsum(ds * np.sin(th))
    return xy
