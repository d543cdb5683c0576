"""Generalized forces on one paddle's N-link cilium (compiled) and the right-hand side they drive.

Discretization (design.md 5, the tangent-angle "coarse-graining" of Moreau, Giraldi & Gadelha
2018): the cilium is ``n`` rigid links of lengths ds_k; the state is the link angles theta_k
(rad, tangent angle at the link midpoint, from +x) and the disk angle phi. The clamp is a spring of
stiffness EI / (ds_0 / 2) between alpha0 and theta_0, the joint between links k - 1 and k one of
EI / h_k with h_k = (ds_{k-1} + ds_k) / 2 the distance of their midpoints: the finite-difference
bending energy of the continuum rod (EI / 2) int alpha_s^2 ds, second order. Q (N m per link) holds
the elastic, magnetic (distributed m x B, Eq 3) and, in torque mode, the disk's in-plane magnetic
torque at the tip; :func:`rates` solves R_eff theta_dot = Q (:mod:`.drag`) for the full
right-hand side (rad/s, and the body speed U in m/s).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .drag import disk_rate, resistance_generators, resistance_matrix
from .geometry import end_angle
from .packing import (
    DISK_TORQUE,
    I_ALPHA0,
    I_DMODE,
    I_EI,
    I_GAMMA,
    I_MD,
    I_MLINE,
    I_N,
    I_RD,
    I_TIPW,
    N_PARAMS,
)
from .semiseparable import sss_factor_solve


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
