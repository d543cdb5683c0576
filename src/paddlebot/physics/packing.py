"""The parameter vector of one paddle: its layout (the ``I_*`` indices, the disk-mode codes), the
link mesh, and :func:`pack`, which turns a :class:`~paddlebot.params.Robot` into it.

Every compiled kernel reads a robot through one float64 vector ``P``: ``N_PARAMS`` scalars (SI,
angles in rad), then the ``n`` link lengths ``P[N_PARAMS + k] = ds_k`` (m). The mesh
(:func:`link_lengths`) is uniform, or *zoned*: a joint at the start of the magnetized part
s = L - L_m, uniform links on either side, so that the speed's mesh error is a smooth c / n^2 that
Richardson extrapolation can remove (docs/model.md, *Cilium*).
"""

from __future__ import annotations

import math

import numpy as np

from ..params import Robot
from . import resistance
from .resistance import DRAG_LAWS

# Parameter vector layout: N_PARAMS scalars, then the n link lengths (P[N_PARAMS + k] = ds_k, m).
# I_DS is the mean link length L / n; I_TIPW the weight w of the end-angle extrapolation
# alpha(L) = (1 + w) theta_{n-1} - w theta_{n-2}, w = ds_{n-1} / (ds_{n-2} + ds_{n-1}) (1/2 uniform).
I_N, I_DS, I_CT, I_CN, I_EI, I_ALPHA0, I_MLINE, I_SMAG, I_GAMMA, I_NPAD = range(10)
I_ZETA, I_MU, I_RD, I_DLAW, I_ROT, I_TAUD, I_SMIN, I_SMAX, I_DMODE, I_MD = range(10, 20)
I_ZFEATHER, I_BFIXED, I_LOCKED, I_TIPW = range(20, 24)
N_PARAMS = 24

# Codes stored in P[I_DMODE] (floats, as the whole parameter vector); P[I_DLAW] holds a
# resistance.DRAG_LAWS code.
DISK_LAG, DISK_TORQUE, DISK_LOCKED = 0.0, 1.0, 2.0
DISK_MODES = {"lag": DISK_LAG, "torque": DISK_TORQUE, "locked": DISK_LOCKED}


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
    # where the magnetization starts; on a zoned mesh exactly the joint geometry.magnetized_lengths sums to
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
    """Arc length of joint k, summed left to right as geometry.magnetized_lengths does."""
    s = 0.0
    for j in range(k):
        s += float(ds[j])
    return s
