"""The whole robot in regularized Stokeslets: body, N cilia and N disks in one discretization, reduced
by the paddles' symmetry to one paddle's generalized resistance (the ``stokeslet`` model's drag).

Geometry (design.md 1 and 11): the body is a sphere of radius r_m centred on the swim axis x; the
N paddles are spread evenly round its equator (the default :class:`Layout`, design.md section 1:
"N identical paddles spread symmetrically round the body"), paddle k at azimuth 2 pi k / N about
x, beating in the plane spanned by x and its radial direction e_r. The cilium is a line of
regularized Stokeslets on its centreline (blob sqrt(e) r_c, the slender-body calibration of
:func:`.stokeslet.rod_points`), the disk a graded sheet of blobs (:func:`.stokeslet.disk_points`)
centred on the tip, containing the tip tangent and turned by the disk angle phi about it, the body
a ring-wise sphere whose points split into N congruent sectors. ``feather="alternate"`` (default,
even N) mirrors every other paddle through its beat plane, so the disks' out-of-plane forces cancel
between neighbours as the RFT model assumes (design.md 3); ``"same"`` turns them all alike.

Symmetry: all paddles beat alike, so paddle k's force density is g_k f_0 (g_k the rotation, times
the mirror for alternate paddles, that places it), and one paddle's points plus one body sector
carry all the unknowns: the reduced mobility is M_red = sum_l G(x_a, g_l x_b) g_l (free space:
N kernel blocks instead of N^2 and a 3m x 3m system instead of 3mN). Above a wall the symmetry
is broken; the paddles are still taken to beat alike and to carry the same force density (the
ring's mean paddle), M_red = (1/N) sum_{k,l} g_k^T G_wall(c + g_k x_a, c + g_l x_b) g_l: the
free-space part as before plus an N^2 sum of the image part.

The generalized resistance of one paddle's unit (its cilium, disk and body sector) in the link
rates theta_dot and the body speed U is R_gen = J^T M_red^{-1} J, J the point velocities per unit
rate; eliminating U with the x-force balance gives (R_eff, a), exactly what
:func:`.drag.resistance_matrix` gives for RFT. The disk's feathering rate about the shaft is a
torque taken by the joint and is left out (it exerts no force on the cilium at leading order);
forces other than along x and torques are held, as in the RFT model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import numba as nb
import numpy as np
import scipy.linalg

from ..params import Robot
from .geometry import end_angle
from .packing import I_N, I_TIPW, N_PARAMS
from .stokeslet import ROD_BLOB_PER_RADIUS, disk_points

__all__ = ["Layout", "Resolution", "Discretization", "discretize", "unit_points", "reduced_mobility",
           "generalized_resistance", "eliminate_body", "paddle_resistance"]


@dataclass(frozen=True)
class Layout:
    """Where the paddles sit: evenly round the body's equator (design.md 1), every other one
    mirrored through its beat plane (``alternate``, even N) or all alike (``same``)."""

    feather: Literal["alternate", "same"] = "alternate"


@dataclass(frozen=True)
class Resolution:
    """Point spacings: the body's (fraction of r_m), the disk's rings, the cilium's points per
    length (fraction of L). Blob = spacing / 2 on surfaces (docs/stokes.md), sqrt(e) r_c on the rod."""

    body_spacing: float = 0.12
    disk_rings: int = 5
    cilium_spacing: float = 1.0 / 80.0

    def refined(self, factor: float) -> "Resolution":
        """Every spacing divided by ``factor`` (disk rings multiplied, rounded)."""
        return replace(self, body_spacing=self.body_spacing / factor,
                       disk_rings=max(2, round(self.disk_rings * factor)),
                       cilium_spacing=self.cilium_spacing / factor)


@dataclass(frozen=True)
class Discretization:
    """The fixed parts of one paddle's unit: body-sector points and blobs (lab frame, body centre
    at the origin), the disk's flat template, the cilium's sample arclengths and blob, and the
    group elements g_l (N, 3, 3) that place the N units."""

    body: np.ndarray
    body_eps: np.ndarray
    disk: np.ndarray
    disk_eps: np.ndarray
    cilium_s: np.ndarray
    cilium_eps: float
    group: np.ndarray
    body_radius_m: float
    mu: float
    wall_height_m: float  # 0: no wall
    clusters: np.ndarray | None = None  # each point's representative for the image sum (None: exact)

    @property
    def points(self) -> int:
        return len(self.body) + len(self.disk) + len(self.cilium_s)


def _group(n: int, feather: str) -> np.ndarray:
    """g_l = R_x(2 pi l / N) (times diag(1, 1, -1), the mirror through paddle 0's beat plane, for odd l
    under ``alternate``)."""
    g = np.zeros((n, 3, 3))
    for k in range(n):
        a = 2.0 * math.pi * k / n
        r = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(a), -math.sin(a)], [0.0, math.sin(a), math.cos(a)]])
        if feather == "alternate" and k % 2 == 1:
            r = r @ np.diag([1.0, 1.0, -1.0])
        g[k] = r
    return g


def _body_sector(radius: float, spacing: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """One of N congruent sectors of a sphere (about x, mirror-symmetric about azimuth 0) and the
    local spacing of each point: rings at polar angles (j + 1/2) pi / n_r from +x, each with a
    multiple of N points (at least N)."""
    n_r = max(2, round(math.pi / spacing))
    pts, sp = [], []
    for j in range(n_r):
        t = (j + 0.5) * math.pi / n_r
        p = max(1, round(2.0 * math.pi * math.sin(t) / (spacing * n)))
        d = 2.0 * math.pi / (n * p)
        az = (np.arange(p) + 0.5) * d - math.pi / n
        ring = np.stack([np.full(p, math.cos(t)), math.sin(t) * np.cos(az), math.sin(t) * np.sin(az)], axis=1)
        pts.append(ring * radius)
        sp += [radius * math.sqrt(2.0 * math.pi * math.sin(t) * (math.pi / n_r) / (n * p))] * p
    return np.concatenate(pts), np.array(sp)


def discretize(robot: Robot, resolution: Resolution | None = None, layout: Layout | None = None,
               wall_height_m: float | None = None) -> Discretization:
    """The fixed parts of :class:`Discretization` for ``robot`` (N = robot.n_paddles)."""
    res = resolution or Resolution()
    lay = layout or Layout()
    n = robot.n_paddles
    feather = lay.feather if n % 2 == 0 else "same"
    rb = robot.body.radius_m
    body, bsp = _body_sector(rb, res.body_spacing, n)
    disk, dsp = disk_points(res.disk_rings, robot.disk.radius_m) if robot.disk.radius_m > 0 else (
        np.zeros((0, 3)), np.zeros(0))
    L = robot.cilium.length_m
    nc = max(4, round(1.0 / res.cilium_spacing))
    s = (np.arange(nc) + 0.5) * L / nc
    clusters = _clusters(len(body), disk, nc) if wall_height_m and n >= IMAGE_CLUSTER_MIN_N else None
    return Discretization(body, 0.5 * bsp, disk, 0.5 * dsp, s,
                          ROD_BLOB_PER_RADIUS * 0.5 * robot.cilium.diameter_m, _group(n, feather), rb,
                          robot.fluid.viscosity_Pa_s, float(wall_height_m or 0.0), clusters)


#: From this many paddles on, the wall's image sum (N^2 unit pairs) runs on clustered points.
IMAGE_CLUSTER_MIN_N = 8
#: Cilium points per image cluster; the disk's clusters are the points of a 2-ring disk.
IMAGE_CLUSTER_CILIUM = 4


def _clusters(n_body: int, disk: np.ndarray, n_cil: int) -> np.ndarray:
    """Each point's representative (a point index) for the image sum: body points their own, the
    cilium's in runs of IMAGE_CLUSTER_CILIUM (the run's middle point), the disk's the nearest point
    of a 2-ring disk's template (its nearest own point). The image kernel is smooth on the scale of
    a cluster (the images lie >= 2 x the wall gap away), so this costs ~1 % of the image part
    (tests/test_stokes_robot.py) and ~15x less time."""
    rep = list(range(n_body))
    for i in range(n_cil):
        g = i // IMAGE_CLUSTER_CILIUM
        lo = g * IMAGE_CLUSTER_CILIUM
        hi = min(lo + IMAGE_CLUSTER_CILIUM, n_cil)
        rep.append(n_body + (lo + hi - 1) // 2)
    if len(disk):
        coarse, _ = disk_points(2, float(np.max(np.linalg.norm(disk, axis=1))))
        own = [int(np.argmin(np.linalg.norm(disk - c, axis=1))) for c in coarse]
        near = np.argmin(np.linalg.norm(disk[:, None, :] - disk[own][None, :, :], axis=2), axis=1)
        rep += [n_body + n_cil + own[k] for k in near]
    return np.array(rep, dtype=np.int64)


def unit_points(P: np.ndarray, disc: Discretization, th: np.ndarray, phi: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points (m, 3), blobs (m,) and velocity Jacobian J (3m, n + 1) of paddle 0's unit at state
    (theta, phi): columns the link rates (rad/s) and the body speed U (m/s, along x)."""
    n = int(P[I_N])
    ds = P[N_PARAMS:N_PARAMS + n]
    c, s = np.cos(th), np.sin(th)
    joints = np.concatenate([[0.0], np.cumsum(ds)])
    base = np.array([0.0, disc.body_radius_m, 0.0])
    # cilium: portion of link j below arclength s_i
    por = np.clip(disc.cilium_s[:, None] - joints[None, :-1], 0.0, ds[None, :])
    nc = len(disc.cilium_s)
    xc = np.zeros((nc, 3))
    xc[:, 0] = por @ c
    xc[:, 1] = por @ s
    xc += base
    Jc = np.zeros((nc, 3, n + 1))
    Jc[:, 0, :n] = -por * s
    Jc[:, 1, :n] = por * c
    # disk: rigid on the tip, turning with the end angle alpha_L
    tip = base + np.array([ds @ c, ds @ s, 0.0])
    a = end_angle(th, P[I_TIPW])
    t = np.array([math.cos(a), math.sin(a), 0.0])
    p = np.array([-math.sin(a), math.cos(a), 0.0])
    e3 = np.array([0.0, 0.0, 1.0])
    bvec = math.cos(phi) * p - math.sin(phi) * e3
    r = disc.disk[:, :1] * t + disc.disk[:, 1:2] * bvec
    xd = tip + r
    nd = len(xd)
    Jd = np.zeros((nd, 3, n + 1))
    Jd[:, 0, :n] = -ds * s
    Jd[:, 1, :n] = ds * c
    rot = np.cross(e3, r)  # per unit d alpha_L / dt
    dadth = np.zeros(n)
    if n >= 2:
        w = P[I_TIPW]
        dadth[n - 1], dadth[n - 2] = 1.0 + w, -w
    else:
        dadth[0] = 1.0
    Jd[:, :, :n] += rot[:, :, None] * dadth[None, None, :]
    nb_ = len(disc.body)
    Jb = np.zeros((nb_, 3, n + 1))
    X = np.concatenate([disc.body, xc, xd])
    J = np.concatenate([Jb, Jc, Jd])
    J[:, 0, n] = 1.0
    eps = np.concatenate([disc.body_eps, np.full(nc, disc.cilium_eps), disc.disk_eps])
    return X, eps, J.reshape(3 * len(X), n + 1)


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def _free_sum(X, eps, G, scale):
    """sum_l S_eps(x_a - g_l x_b) g_l (3m x 3m) times scale."""
    m = X.shape[0]
    M = np.zeros((3 * m, 3 * m))
    for lg in range(G.shape[0]):
        g = G[lg]
        Y = X @ g.T
        for a in range(m):
            for b in range(m):
                e2 = 0.5 * (eps[a] * eps[a] + eps[b] * eps[b])
                d0 = X[a, 0] - Y[b, 0]
                d1 = X[a, 1] - Y[b, 1]
                d2 = X[a, 2] - Y[b, 2]
                sq = d0 * d0 + d1 * d1 + d2 * d2 + e2
                bb = scale / (sq * math.sqrt(sq))
                aa = (sq + e2) * bb
                d = (d0, d1, d2)
                for i in range(3):
                    for k in range(3):
                        acc = 0.0
                        for j in range(3):
                            sij = d[i] * d[j] * bb + (aa if i == j else 0.0)
                            acc += sij * g[j, k]
                        M[3 * a + i, 3 * b + k] += acc
    return M


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def _image_block(x, y, e2, scale, out):
    """The wall's image part (the wall kernel minus the free Stokeslet; stokeslet._wall_blocks) of the
    velocity at x per force at y, times scale, into out (3 x 3)."""
    h = y[2]
    X0 = x[0] - y[0]
    X1 = x[1] - y[1]
    X2 = x[2] + h
    Xv = (X0, X1, X2)
    s = X0 * X0 + X1 * X1 + X2 * X2 + e2
    bR = scale / (s * math.sqrt(s))
    aR = (s + e2) * bR
    s52 = bR / s
    pR = (s - 3.0 * e2) * s52
    qR = -3.0 * s52
    two_h = 2.0 * h
    lever = two_h * (h - X2)
    for i in range(3):
        for j in range(3):
            xij = Xv[i] * Xv[j]
            image = -xij * bR
            corr = lever * (xij * qR)
            if i == j:
                image -= aR
                corr += lever * pR
            if j == 2 and i != 2:
                corr -= two_h * Xv[i] * bR
            if i == 2 and j != 2:
                corr += two_h * Xv[j] * bR
            out[i, j] = image + (-corr if j == 2 else corr)


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def _image_sum(X, eps, G, height, scale):
    """(1/N) sum_{k,l} g_k^T W(c + g_k x_a, c + g_l x_b) g_l, W the image part, c = (0, 0, height)."""
    m = X.shape[0]
    ng = G.shape[0]
    M = np.zeros((3 * m, 3 * m))
    pos = np.empty((ng, m, 3))
    for k in range(ng):
        pos[k] = X @ G[k].T
        for a in range(m):
            pos[k, a, 2] += height
    W = np.empty((3, 3))
    T = np.empty((3, 3))
    w = scale / ng
    for k in range(ng):
        gk = G[k]
        for lg in range(ng):
            gl = G[lg]
            for a in range(m):
                for b in range(m):
                    e2 = 0.5 * (eps[a] * eps[a] + eps[b] * eps[b])
                    _image_block(pos[k, a], pos[lg, b], e2, w, W)
                    for i in range(3):
                        for q in range(3):
                            T[i, q] = W[i, 0] * gl[0, q] + W[i, 1] * gl[1, q] + W[i, 2] * gl[2, q]
                    for p in range(3):
                        for q in range(3):
                            M[3 * a + p, 3 * b + q] += gk[0, p] * T[0, q] + gk[1, p] * T[1, q] + gk[2, p] * T[2, q]
    return M


def reduced_mobility(X: np.ndarray, eps: np.ndarray, disc: Discretization) -> np.ndarray:
    """M_red (3m x 3m, m/s per N) of the module docstring for unit-0 points X (body centre at the
    origin; the wall, if any, is the plane z = -wall_height_m)."""
    scale = 1.0 / (8.0 * math.pi * disc.mu)
    X = np.ascontiguousarray(X)
    M = _free_sum(X, eps, disc.group, scale)
    if disc.wall_height_m > 0.0:
        if disc.clusters is None:
            M += _image_sum(X, eps, disc.group, disc.wall_height_m, scale)
        else:
            reps, inv = np.unique(disc.clusters, return_inverse=True)
            Mc = _image_sum(np.ascontiguousarray(X[reps]), eps[reps], disc.group, disc.wall_height_m, scale)
            Mc = Mc.reshape(len(reps), 3, len(reps), 3)
            M += Mc[inv][:, :, inv].reshape(M.shape)
    return M


def generalized_resistance(P: np.ndarray, disc: Discretization, th: np.ndarray, phi: float) -> np.ndarray:
    """R_gen = J^T M_red^{-1} J ((n + 1) x (n + 1): link rates, then U), one paddle's unit, SI."""
    X, eps, J = unit_points(P, disc, np.asarray(th, dtype=float), float(phi))
    M = reduced_mobility(X, eps, disc)
    M = 0.5 * (M + M.T)
    try:
        F = scipy.linalg.cho_solve(scipy.linalg.cho_factor(M, check_finite=False), J, check_finite=False)
    except np.linalg.LinAlgError:
        F = scipy.linalg.solve(M, J, check_finite=False)
    R = J.T @ F
    return 0.5 * (R + R.T)


def eliminate_body(R_gen: np.ndarray, body_fixed: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(R_eff, a) from R_gen: the x-force balance R_UU U + R_U . theta_dot = 0 gives U = a . theta_dot,
    R_eff the Schur complement (a = 0, R_eff = R_thth for a held body)."""
    n = R_gen.shape[0] - 1
    Rtt = R_gen[:n, :n]
    if body_fixed:
        return Rtt.copy(), np.zeros(n)
    a = -R_gen[n, :n] / R_gen[n, n]
    return Rtt + np.outer(R_gen[:n, n], a), a


def paddle_resistance(P: np.ndarray, disc: Discretization, th: np.ndarray, phi: float,
                      body_fixed: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(R_eff (n x n, N m s), a (n, m/s per rad/s)) of one paddle in the whole robot, as
    :func:`.drag.resistance_matrix` gives for RFT."""
    return eliminate_body(generalized_resistance(P, disc, th, phi), body_fixed)

