"""Regularized Stokeslets: free-space and no-slip-wall kernels, point discretizations of a sphere,
a thin disk and a slender rod, and the rigid-body resistance matrix they give (the full-Stokes
reference for the RFT of :mod:`.resistance`; validated in tests/test_stokeslet.py, docs/stokes.md).

Kernels (SI: positions in m, forces in N, viscosity in Pa s, velocities in m/s):

* Free space, Cortez, Fauci & Medovikov, Phys. Fluids 17, 031504 (2005), blob
  phi_eps(r) = 15 eps^4 / (8 pi (r^2 + eps^2)^(7/2)):
      8 pi mu u(x) = sum_k S_eps(x - x_k) f_k,
      S_eps_ij(d) = delta_ij (r^2 + 2 eps^2) / (r^2 + eps^2)^(3/2) + d_i d_j / (r^2 + eps^2)^(3/2).
* No-slip plane wall z = 0, after Ainley, Durkin, Embid, Boindala & Cortez, J. Comput. Phys. 227,
  4600 (2008): the regularized Stokeslet at x_k = (x1, x2, h), minus its image at
  x_k* = (x1, x2, -h), plus a regularized potential dipole and Stokeslet doublet and rotlets at x_k*.
  With X = x - x_k*, R = |X|, s = R^2 + eps^2, M = diag(1, 1, -1) and sum over j (force component):
      8 pi mu u_i = [S_eps_ij(x - x_k) - S_eps_ij(X)] f_j
                    + 2 h M_jj f_j [ (h - X_3) D_ij(X) - (delta_j3 X_i - delta_i3 X_j) / s^(3/2) ],
      D_ij(X) = delta_ij (R^2 - 2 eps^2) / s^(5/2) - 3 X_i X_j / s^(5/2)  (regularized dipole).
  (h - X_3) D = h D - X_3 D: the first is the potential dipole of strength 2 h^2 M f, the second
  with the 1/s^(3/2) term is the Stokeslet doublet (its rotlet part included) of strength 2 h M f;
  for eps -> 0 this is exactly Blake's (1971) image system. The paper was not at hand: the blob
  functions of the image terms were derived here from two conditions, checked in the tests:
  u vanishes *exactly* on z = 0 (the S_eps difference there is d_i d_j-type, cancelled term by term
  by the 1/s^(3/2) rotlet term; the dipole is multiplied by h - X_3 = 0), and u is *exactly*
  divergence free (which fixes D given the rotlet function). The image terms differ from the
  exact derivative of S_eps by O(eps^2) rotlet-type fields centred on the image point, so the
  Stokes equations hold in z > 0 up to the O(eps^2) tails of image forces below the wall, as for
  the paper's system; individual terms may be grouped differently from the paper's Eq. numbers.

A per-point blob (eps an (N,) array) is allowed; the mobility matrix then uses the pair blob
eps_jk = sqrt((eps_j^2 + eps_k^2) / 2), which keeps it symmetric in free space.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

__all__ = [
    "regularized_stokeslet",
    "stokeslet_velocity",
    "wall_stokeslet",
    "wall_stokeslet_velocity",
    "mobility_matrix",
    "rigid_modes",
    "rigid_body_resistance",
    "sphere_points",
    "disk_points",
    "rod_points",
    "brenner_normal_factor",
    "reflections_parallel_factor",
    "prolate_spheroid_drag",
]

ArrayLike = np.ndarray | float


def _pair_eps2(eps: ArrayLike, n_eval: int, n_src: int, same: bool) -> np.ndarray | float:
    """Squared blob for each (evaluation, source) pair: a scalar, the source's, or the pair mean."""
    e = np.asarray(eps, dtype=float)
    if e.ndim == 0:
        if not e > 0:
            raise ValueError(f"blob eps must be > 0, got {float(e)}")
        return float(e) ** 2
    if e.shape != (n_src,) or not np.all(e > 0):
        raise ValueError(f"per-point eps must be positive with shape ({n_src},), got {e.shape}")
    e2 = e**2
    if same and n_eval == n_src:
        return 0.5 * (e2[:, None] + e2[None, :])
    return np.broadcast_to(e2[None, :], (n_eval, n_src))


def _free_blocks(d: np.ndarray, eps2: np.ndarray | float) -> np.ndarray:
    """S_eps(d) (Cortez et al. 2005) for separations d (M, N, 3), as an (M, 3, N, 3) array."""
    s = np.einsum("mnk,mnk->mn", d, d) + eps2
    b = s**-1.5
    a = (s + eps2) * b  # (r^2 + 2 eps^2) / (r^2 + eps^2)^(3/2)
    m, n = s.shape
    out = np.empty((m, 3, n, 3))
    for i in range(3):
        for j in range(i, 3):
            v = d[:, :, i] * d[:, :, j] * b
            if i == j:
                v += a
            out[:, i, :, j] = v
            out[:, j, :, i] = v
    return out


def regularized_stokeslet(d: np.ndarray, eps: ArrayLike) -> np.ndarray:
    """The regularized Stokeslet tensor S_eps(d) of Cortez et al. (2005), shape (..., 3, 3).

    d: separations x - x_k (..., 3) in m; eps: blob in m (scalar or broadcastable to d[..., 0]).
    Velocity u = S_eps f / (8 pi mu); S_eps -> delta/r + d d/r^3 (the Stokeslet) for r >> eps.
    """
    d = np.asarray(d, dtype=float)
    eps2 = np.asarray(eps, dtype=float) ** 2
    s = np.sum(d * d, axis=-1) + eps2
    b = s**-1.5
    a = (s + eps2) * b
    return a[..., None, None] * np.eye(3) + d[..., :, None] * d[..., None, :] * b[..., None, None]


def stokeslet_velocity(
    x_eval: np.ndarray, x_src: np.ndarray, f_N: np.ndarray, eps: ArrayLike, mu_Pa_s: float
) -> np.ndarray:
    """Free-space velocity (M, 3) in m/s at x_eval (M, 3) of regularized forces f_N (N, 3) at x_src.

    eps: the blob (m) of every source, scalar or (N,). Cortez, Fauci & Medovikov (2005) Eq. for
    phi_eps = 15 eps^4 / (8 pi (r^2 + eps^2)^(7/2)).
    """
    x_eval, x_src = np.atleast_2d(x_eval), np.atleast_2d(x_src)
    eps2 = _pair_eps2(eps, len(x_eval), len(x_src), same=False)
    g = _free_blocks(x_eval[:, None, :] - x_src[None, :, :], eps2)
    return np.einsum("minj,nj->mi", g, np.asarray(f_N, dtype=float)) / (8 * math.pi * mu_Pa_s)


def _wall_blocks(x_eval: np.ndarray, x_src: np.ndarray, eps2: np.ndarray | float) -> np.ndarray:
    """8 pi mu times the wall Green's tensor (module docstring) as an (M, 3, N, 3) array."""
    h = x_src[:, 2]
    if np.any(h <= 0):
        raise ValueError("wall kernel: every source must lie above the wall (z > 0)")
    d = x_eval[:, None, :] - x_src[None, :, :]
    img = x_src * np.array([1.0, 1.0, -1.0])
    X = x_eval[:, None, :] - img[None, :, :]
    out = _free_blocks(d, eps2)
    s = np.einsum("mnk,mnk->mn", X, X) + eps2
    bR = s**-1.5
    aR = (s + eps2) * bR
    s52 = s**-2.5
    pR = (s - 3 * eps2) * s52  # (R^2 - 2 eps^2) / s^(5/2)
    qR = -3.0 * s52
    hh = h[None, :]
    two_h = 2.0 * hh
    lever = two_h * (hh - X[:, :, 2])  # 2 h (h - X_3)
    for i in range(3):
        for j in range(3):
            xij = X[:, :, i] * X[:, :, j]
            image = -xij * bR  # minus the image Stokeslet S_eps(X)
            corr = lever * (xij * qR)  # 2 h (h - X_3) D_ij(X)
            if i == j:
                image -= aR
                corr += lever * pR
            if j == 2 and i != 2:  # -2 h (delta_j3 X_i - delta_i3 X_j) / s^(3/2)
                corr -= two_h * X[:, :, i] * bR
            if i == 2 and j != 2:
                corr += two_h * X[:, :, j] * bR
            out[:, i, :, j] += image + (-corr if j == 2 else corr)  # M_jj
    return out


def wall_stokeslet(x_eval: np.ndarray, x_src: np.ndarray, eps: ArrayLike) -> np.ndarray:
    """8 pi mu times the regularized wall Green's tensor, shape (M, 3, N, 3): velocity at
    x_eval[m] (component i) per unit force at x_src[n] (component j) above the wall z = 0.

    Kernel of the module docstring (Ainley et al. 2008 structure; exact zero on z = 0, exactly
    divergence free; Blake 1971 for eps -> 0). eps: source blob (m), scalar or (N,).
    """
    x_eval, x_src = np.atleast_2d(x_eval).astype(float), np.atleast_2d(x_src).astype(float)
    return _wall_blocks(x_eval, x_src, _pair_eps2(eps, len(x_eval), len(x_src), same=False))


def wall_stokeslet_velocity(
    x_eval: np.ndarray, x_src: np.ndarray, f_N: np.ndarray, eps: ArrayLike, mu_Pa_s: float
) -> np.ndarray:
    """Velocity (M, 3) in m/s above the no-slip wall z = 0 of regularized forces f_N at x_src."""
    g = wall_stokeslet(x_eval, x_src, eps)
    return np.einsum("minj,nj->mi", g, np.asarray(f_N, dtype=float)) / (8 * math.pi * mu_Pa_s)


def mobility_matrix(
    X_m: np.ndarray, eps: ArrayLike, mu_Pa_s: float, wall: bool = False
) -> np.ndarray:
    """The (3N, 3N) mobility matrix of N regularized Stokeslets at X_m (N, 3): u = M f, u[3j + i]
    the i-th velocity component (m/s) at point j, f[3k + l] the l-th force component (N) at k.

    Free space (Cortez et al. 2005; symmetric) or above a no-slip wall z = 0 (wall=True; image
    system of the module docstring; symmetric to O(eps^2)). eps: blob (m), scalar or (N,) (the
    pair blob sqrt((eps_j^2 + eps_k^2)/2) is used between points j and k).
    """
    X_m = np.atleast_2d(np.asarray(X_m, dtype=float))
    n = len(X_m)
    eps2 = _pair_eps2(eps, n, n, same=True)
    if wall:
        g = _wall_blocks(X_m, X_m, eps2)
    else:
        g = _free_blocks(X_m[:, None, :] - X_m[None, :, :], eps2)
    g = g.reshape(3 * n, 3 * n)
    g *= 1.0 / (8 * math.pi * mu_Pa_s)
    return g


def rigid_modes(X_m: np.ndarray, center_m: np.ndarray) -> np.ndarray:
    """The (3N, 6) point velocities of the six unit rigid motions: translations along x, y, z
    (1 m/s) and rotations about x, y, z through center_m (1 rad/s), u = e_k x (x - center)."""
    X_m = np.atleast_2d(np.asarray(X_m, dtype=float))
    r = X_m - np.asarray(center_m, dtype=float)
    n = len(X_m)
    U = np.zeros((n, 3, 6))
    for k in range(3):
        U[:, k, k] = 1.0
        e = np.zeros(3)
        e[k] = 1.0
        U[:, :, 3 + k] = np.cross(e, r)
    return U.reshape(3 * n, 6)


def rigid_body_resistance(
    X_m: np.ndarray,
    center_m: np.ndarray,
    eps: ArrayLike,
    mu_Pa_s: float,
    wall: bool = False,
) -> np.ndarray:
    """The 6 x 6 resistance matrix of a rigid body represented by regularized Stokeslets at X_m.

    Solves M f = U for the six unit rigid motions of :func:`rigid_modes` (M of
    :func:`mobility_matrix`) and returns R with (F, T) = R (U, Omega): the total force (N) and
    torque about center_m (N m) the body exerts on the fluid per unit velocity (m/s) and angular
    velocity (rad/s); the hydrodynamic drag on the body is -R (U, Omega). Blocks in N s/m, N s,
    N s, N m s. Dense LU, O(N^3).
    """
    X_m = np.atleast_2d(np.asarray(X_m, dtype=float))
    m = mobility_matrix(X_m, eps, mu_Pa_s, wall=wall)
    modes = rigid_modes(X_m, center_m)
    f = scipy.linalg.solve(m, modes, overwrite_a=True, check_finite=False)
    # (F, T) of each mode = modes^T f: sum_j f_j and sum_j (x_j - c) x f_j.
    return modes.T @ f


# --- discretizations --------------------------------------------------------------------------


def sphere_points(
    n_points: int, radius_m: float, center_m: np.ndarray | tuple = (0.0, 0.0, 0.0)
) -> np.ndarray:
    """n_points (N, 3) near-uniform points on a sphere: the Fibonacci (golden-angle) spiral,
    z_k = 1 - (2k + 1)/N, azimuth k * pi (3 - sqrt 5). Mean spacing sqrt(4 pi a^2 / N)."""
    k = np.arange(n_points) + 0.5
    z = 1.0 - 2.0 * k / n_points
    rho = np.sqrt(1.0 - z * z)
    phi = math.pi * (3.0 - math.sqrt(5.0)) * k
    p = np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1) * radius_m
    return p + np.asarray(center_m, dtype=float)


def disk_points(
    n_rings: int, radius_m: float, center_m: np.ndarray | tuple = (0.0, 0.0, 0.0)
) -> np.ndarray:
    """Points on an infinitely thin flat disk of radius_m in the plane z = center_z (normal z):
    a centre point and n_rings concentric rings at r_m = m a / n_rings (m = 1..n_rings, the last on
    the edge), ring m holding round(2 pi m) points (spacing ~ a / n_rings in both directions),
    alternate rings rotated by half a spacing. About pi n_rings^2 points."""
    dr = radius_m / n_rings
    pts = [np.zeros((1, 3))]
    for m in range(1, n_rings + 1):
        k = max(1, round(2 * math.pi * m))
        th = 2 * math.pi * (np.arange(k) + 0.5 * (m % 2)) / k
        r = m * dr
        pts.append(np.stack([r * np.cos(th), r * np.sin(th), np.zeros(k)], axis=1))
    return np.concatenate(pts) + np.asarray(center_m, dtype=float)


def rod_points(
    n_points: int,
    length_m: float,
    center_m: np.ndarray | tuple = (0.0, 0.0, 0.0),
    spacing: str = "uniform",
) -> tuple[np.ndarray, np.ndarray]:
    """n_points along a straight rod's axis (x) of length_m centred on center_m, and the profile
    rho_k = the rod's relative radius at each point (to scale the blob: eps_k = c r rho_k).

    spacing="uniform": midpoints s_k = (k + 1/2) L / N, rho = 1 (a cylinder).
    spacing="spheroid": s_k = (L/2)(1 - cos t_k), t_k = (k + 1/2) pi / N, rho = sin t_k: the local
    spacing is proportional to the radius of the prolate spheroid of length L inscribed in it, so
    eps / spacing is the same all along.
    """
    if spacing == "uniform":
        s = (np.arange(n_points) + 0.5) * length_m / n_points
        rho = np.ones(n_points)
    elif spacing == "spheroid":
        t = (np.arange(n_points) + 0.5) * math.pi / n_points
        s = 0.5 * length_m * (1.0 - np.cos(t))
        rho = np.sin(t)
    else:
        raise ValueError(f"spacing must be 'uniform' or 'spheroid', got {spacing!r}")
    p = np.zeros((n_points, 3))
    p[:, 0] = s - 0.5 * length_m
    return p + np.asarray(center_m, dtype=float), rho


# --- analytic references -----------------------------------------------------------------------


def brenner_normal_factor(h_over_a: float, n_terms: int = 200) -> float:
    """Brenner (1961) exact drag factor F / (6 pi mu a U) of a sphere (radius a, centre height h)
    moving normal to a no-slip plane wall: cosh(alpha) = h/a,
    lambda = (4/3) sinh(alpha) sum_{n>=1} n(n+1)/((2n-1)(2n+3))
             [ (2 sinh((2n+1) alpha) + (2n+1) sinh(2 alpha))
               / (4 sinh^2((n+1/2) alpha) - (2n+1)^2 sinh^2(alpha)) - 1 ].
    """
    if not h_over_a > 1:
        raise ValueError(f"h/a must be > 1, got {h_over_a}")
    al = math.acosh(h_over_a)
    n = np.arange(1, n_terms + 1, dtype=float)
    # Divide numerator and denominator by exp((2n+1) alpha) to stay finite for large n alpha.
    e = np.exp(-(2 * n + 1) * al)
    num = (1.0 - e * e) + (2 * n + 1) * math.sinh(2 * al) * e
    den = (1.0 - e) ** 2 - (2 * n + 1) ** 2 * math.sinh(al) ** 2 * e
    term = n * (n + 1) / ((2 * n - 1) * (2 * n + 3)) * (num / den - 1.0)
    return 4.0 / 3.0 * math.sinh(al) * float(np.sum(term))


def reflections_parallel_factor(h_over_a: float) -> float:
    """Method-of-reflections drag factor F / (6 pi mu a U) of a sphere translating parallel to a
    no-slip wall (Goldman, Cox & Brenner 1967 far field), x = a/h:
    [1 - 9/16 x + 1/8 x^3 - 45/256 x^4 - 1/16 x^5]^-1; good to ~1 % for h/a >= 1.5."""
    x = 1.0 / h_over_a
    return 1.0 / (1 - 9 / 16 * x + x**3 / 8 - 45 / 256 * x**4 - x**5 / 16)


def prolate_spheroid_drag(
    length_m: float, radius_m: float, mu_Pa_s: float
) -> tuple[float, float]:
    """Exact (parallel, perpendicular) translational drag coefficients (N s/m) of a prolate
    spheroid of length 2l = length_m and equatorial radius b = radius_m (Oberbeck 1876; Chwang &
    Wu, J. Fluid Mech. 67, 787, 1975), e = sqrt(1 - b^2/l^2), Le = ln((1 + e)/(1 - e)):
    parallel 16 pi mu l e^3 / ((1 + e^2) Le - 2 e), perpendicular 32 pi mu l e^3 / (2 e + (3 e^2 - 1) Le).
    For b << l these tend to 2 pi mu L / (ln(L/b) - 1/2) and 4 pi mu L / (ln(L/b) + 1/2) (SBT)."""
    ell = 0.5 * length_m
    e = math.sqrt(1.0 - (radius_m / ell) ** 2)
    le = math.log((1 + e) / (1 - e))
    par = 16 * math.pi * mu_Pa_s * ell * e**3 / ((1 + e * e) * le - 2 * e)
    perp = 32 * math.pi * mu_Pa_s * ell * e**3 / (2 * e + (3 * e * e - 1) * le)
    return par, perp
