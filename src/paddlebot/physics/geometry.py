"""Geometry of one paddle's N-link cilium (compiled where the stepper calls it): joint arc lengths,
the magnetized length of each link, the end angle alpha(L), the tip velocity and the shape.

The state is the link angles theta_k (rad, the tangent angle at link k's midpoint, from +x) on the
mesh of the parameter vector ``P`` (:mod:`.packing`); lengths are in m, velocities in m/s, in the
beat plane relative to the base (x = swim axis).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .packing import I_N, I_SMAG, I_TIPW, N_PARAMS


def joint_positions(P: np.ndarray) -> np.ndarray:
    """Arc length of the n + 1 joints, base to tip (m)."""
    return np.concatenate([[0.0], np.cumsum(P[N_PARAMS:])])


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
