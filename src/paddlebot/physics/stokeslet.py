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
  x_k* = (x1, x2, -h), plus a regularized potential dipole, Stokeslet doublet and rotlets at x_k*.
  With X = x - x_k*, R = |X|, s = R^2 + eps^2, M = diag(1, 1, -1) and sum over j (force component):
      8 pi mu u_i = [S_eps_ij(x - x_k) - S_eps_ij(X)] f_j
                    + 2 h M_jj f_j [ (h - X_3) D_ij(X) - (delta_j3 X_i - delta_i3 X_j) / s^(3/2) ],
      D_ij(X) = delta_ij (R^2 - 2 eps^2) / s^(5/2) - 3 X_i X_j / s^(5/2)  (regularized dipole).
  (h - X_3) D = h D - X_3 D: the first is the potential dipole of strength 2 h^2 M f, the second
  with the 1/s^(3/2) term is the Stokeslet doublet (its rotlet part included) of strength 2 h M f;
  for eps -> 0 this is exactly Blake's (1971) image system. The paper could not be consulted here,
  so the regularized image terms were derived from two conditions, both checked in the tests:
  u = 0 *exactly* on z = 0 (there the two S_eps differ by d_i d_j-type terms that the 1/s^(3/2)
  rotlet term cancels identically, and the dipole carries the factor h - X_3 = 0), and
  div u = 0 *exactly* (which fixes D, given that rotlet function). These image terms differ from
  the exact derivatives of S_eps by O(eps^2) rotlet-type fields centred on the image point, so the
  Stokes equations hold in z > 0 up to O(eps^2) tails of the image forces, as in the paper; the
  blob functions of the paper's individual image terms may differ from these at O(eps^2).

Accuracy: on a surface the method's error is first order in the point spacing h at fixed
eps / h (regularization and quadrature errors both O(h), of opposite sign); see
:func:`richardson_first_order` and docs/stokes.md for the measured constants.

A per-point blob (eps an (N,) array) is allowed; the mobility matrix then uses the pair blob
eps_jk = sqrt((eps_j^2 + eps_k^2) / 2), which keeps it symmetric. The wall kernel is found
(tests) to be reciprocal to round-off, G_ij(x, y) = G_ji(y, x), like Blake's, for any eps.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

__all__ = [
    "ROD_BLOB_PER_RADIUS",
    "brenner_normal_factor",
    "disk_points",
    "mobility_matrix",
    "prolate_spheroid_drag",
    "reflections_parallel_factor",
    "regularized_stokeslet",
    "richardson_first_order",
    "rigid_body_resistance",
    "rigid_modes",
    "rod_points",
    "sphere_points",
    "stokeslet_velocity",
    "wall_stokeslet",
    "wall_stokeslet_velocity",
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


def _free_blocks(d: np.ndarray, eps2: np.ndarray | float, scale: float = 1.0) -> np.ndarray:
    """scale * S_eps(d) (Cortez et al. 2005) for separations d (M, N, 3), as (M, 3, N, 3)."""
    s = np.einsum("mnk,mnk->mn", d, d)
    s += eps2
    b = scale / (s * np.sqrt(s))  # (r^2 + eps^2)^(-3/2)
    a = (s + eps2) * b  # (r^2 + 2 eps^2) / (r^2 + eps^2)^(3/2)
    dt = d.transpose(0, 2, 1)  # (M, 3, N)
    out = dt[:, :, :, None] * (d * b[:, :, None])[:, None, :, :]  # d_i d_j b, one pass
    for i in range(3):
        out[:, i, :, i] += a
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


def _wall_blocks(
    x_eval: np.ndarray, x_src: np.ndarray, eps2: np.ndarray | float, scale: float = 1.0
) -> np.ndarray:
    """scale * 8 pi mu times the wall Green's tensor (module docstring), as (M, 3, N, 3)."""
    h = x_src[:, 2]
    if np.any(h <= 0):
        raise ValueError("wall kernel: every source must lie above the wall (z > 0)")
    d = x_eval[:, None, :] - x_src[None, :, :]
    img = x_src * np.array([1.0, 1.0, -1.0])
    X = x_eval[:, None, :] - img[None, :, :]
    out = _free_blocks(d, eps2, scale)
    s = np.einsum("mnk,mnk->mn", X, X) + eps2
    bR = scale / (s * np.sqrt(s))
    aR = (s + eps2) * bR
    s52 = bR / s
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
    system of the module docstring; symmetric to round-off). eps: blob (m), scalar or (N,) (the
    pair blob sqrt((eps_j^2 + eps_k^2)/2) is used between points j and k).
    """
    X_m = np.atleast_2d(np.asarray(X_m, dtype=float))
    n = len(X_m)
    eps2 = _pair_eps2(eps, n, n, same=True)
    scale = 1.0 / (8 * math.pi * mu_Pa_s)
    if wall:
        g = _wall_blocks(X_m, X_m, eps2, scale)
    else:
        g = _free_blocks(X_m[:, None, :] - X_m[None, :, :], eps2, scale)
    return g.reshape(3 * n, 3 * n)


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
    N s, N m s. Dense Cholesky (LU if that fails): O(N^3) time, M alone 72 N^2 bytes.
    """
    X_m = np.atleast_2d(np.asarray(X_m, dtype=float))
    m = mobility_matrix(X_m, eps, mu_Pa_s, wall=wall)
    modes = rigid_modes(X_m, center_m)
    try:  # M is symmetric (free space and, to round-off, the wall kernel) and in practice SPD
        factor = scipy.linalg.cho_factor(m, check_finite=False)
        f = scipy.linalg.cho_solve(factor, modes, check_finite=False)
    except np.linalg.LinAlgError:
        f = scipy.linalg.solve(m, modes, overwrite_a=True, check_finite=False)
    # (F, T) of each mode = modes^T f: sum_j f_j and sum_j (x_j - c) x f_j.
    return modes.T @ f


# --- discretizations --------------------------------------------------------------------------


def sphere_points(
    n_points: int, radius_m: float, center_m: np.ndarray | tuple = (0.0, 0.0, 0.0)
) -> tuple[np.ndarray, np.ndarray]:
    """n_points near-uniform points (N, 3) on a sphere, the Fibonacci (golden-angle) spiral
    z_k = 1 - (2k + 1)/N, azimuth (k + 1/2) pi (3 - sqrt 5), and their spacing (N,) in m, all
    equal to sqrt(4 pi a^2 / N) (the side of the area per point). Use eps = c * spacing."""
    k = np.arange(n_points) + 0.5
    z = 1.0 - 2.0 * k / n_points
    rho = np.sqrt(1.0 - z * z)
    phi = math.pi * (3.0 - math.sqrt(5.0)) * k
    p = np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1) * radius_m
    spacing = np.full(n_points, math.sqrt(4 * math.pi / n_points) * radius_m)
    return p + np.asarray(center_m, dtype=float), spacing


def _disk_ring_radii(n_rings: int, edge_ratio: float) -> np.ndarray:
    """Radii (units of a) of the centre and n_rings rings, the last at the edge, for the local
    spacing D(r) = D0 sqrt(max(1 - r, q)), q = edge_ratio^2: equal steps in the stretched
    coordinate xi(r) = int_0^r dr' / D(r'), so D0 = (2 - edge_ratio) / n_rings."""
    q = edge_ratio**2
    d0 = (2.0 - edge_ratio) / n_rings
    xi = np.arange(n_rings + 1, dtype=float)
    xi_q = 2.0 / d0 * (1.0 - edge_ratio)  # xi at r_q = 1 - q
    inner = 1.0 - (1.0 - xi * d0 / 2.0) ** 2
    outer = (1.0 - q) + (xi - xi_q) * d0 * edge_ratio
    r = np.where(xi <= xi_q, inner, outer)
    r[-1] = 1.0
    return r


def disk_points(
    n_rings: int,
    radius_m: float,
    center_m: np.ndarray | tuple = (0.0, 0.0, 0.0),
    edge_ratio: float = 0.25,
) -> tuple[np.ndarray, np.ndarray]:
    """Points (N, 3) on an infinitely thin flat disk of radius_m in the plane z = center_z (normal
    z; both faces collapsed to one sheet) and their local spacing (N,) in m. Use eps = c * spacing.

    A centre point and n_rings concentric rings, the last on the edge. The local spacing is
    D(r) = D0 sqrt(max(1 - r/a, edge_ratio^2)), D0 = (2 - edge_ratio) a / n_rings: it shrinks
    towards the edge (to edge_ratio D0), where the traction of a thin disk grows like
    (a^2 - r^2)^(-1/2); edge_ratio = 1 gives equally spaced rings, D0 = a / n_rings. Ring m holds
    round(2 pi r_m / D_m) points (D_m its radial spacing), alternate rings offset by half a step;
    about 3.5 n_rings^2 points at edge_ratio = 1/4 (pi n_rings^2 at 1).
    """
    if not 0 < edge_ratio <= 1:
        raise ValueError(f"edge_ratio must be in (0, 1], got {edge_ratio}")
    radii = _disk_ring_radii(n_rings, edge_ratio) * radius_m
    pts = [np.zeros((1, 3))]
    spacing = [radii[1]]
    for m in range(1, len(radii)):
        last = m == len(radii) - 1
        dr = radii[m] - radii[m - 1] if last else 0.5 * (radii[m + 1] - radii[m - 1])
        k = max(1, round(2 * math.pi * radii[m] / dr))
        th = 2 * math.pi * (np.arange(k) + 0.5 * (m % 2)) / k
        pts.append(radii[m] * np.stack([np.cos(th), np.sin(th), np.zeros(k)], axis=1))
        spacing += [dr] * k
    return np.concatenate(pts) + np.asarray(center_m, dtype=float), np.array(spacing)


#: Blob of a line of regularized Stokeslets per local body radius, eps = sqrt(e) r (derived in
#: :func:`rod_points`).
ROD_BLOB_PER_RADIUS = math.sqrt(math.e)


def rod_points(
    n_points: int,
    length_m: float,
    radius_m: float,
    center_m: np.ndarray | tuple = (0.0, 0.0, 0.0),
    profile: str = "spheroid",
) -> tuple[np.ndarray, np.ndarray]:
    """n_points (N, 3) on the axis (x) of a slender straight rod of length_m centred on center_m,
    and the blob eps (N,) in m of each, eps = sqrt(e) r(s) with r(s) the local radius.

    Why sqrt(e): a line of blobs of uniform density f has, for eps << s1, s2 (distances to the
    ends), 8 pi mu u = [(I + tt) ln(4 s1 s2 / eps^2) + 2 (I - tt)] f, while slender-body theory
    (Keller & Rubinow 1976; Johnson 1980) gives [(I + tt) ln(4 s1 s2 / r^2) + (I - 3 tt)] f:
    they agree in both directions iff eps^2 = e r^2.

    profile="spheroid": r(s) = radius_m sin t, s = (L/2)(1 - cos t), t_k = (k + 1/2) pi / N (the
    prolate spheroid of length L and equatorial radius r; the spacing is proportional to r(s), so
    eps / spacing = 2 sqrt(e) r N / (pi L) all along; keep it >= 1). profile="cylinder": equally
    spaced midpoints, r(s) = radius_m (eps / spacing = sqrt(e) r N / L).
    """
    if profile == "cylinder":
        s = (np.arange(n_points) + 0.5) * length_m / n_points
        rho = np.ones(n_points)
    elif profile == "spheroid":
        t = (np.arange(n_points) + 0.5) * math.pi / n_points
        s = 0.5 * length_m * (1.0 - np.cos(t))
        rho = np.sin(t)
    else:
        raise ValueError(f"profile must be 'spheroid' or 'cylinder', got {profile!r}")
    p = np.zeros((n_points, 3))
    p[:, 0] = s - 0.5 * length_m
    return p + np.asarray(center_m, dtype=float), ROD_BLOB_PER_RADIUS * radius_m * rho


def richardson_first_order(coarse: np.ndarray, fine: np.ndarray, h_ratio: float) -> np.ndarray:
    """Extrapolate a quantity whose error is first order in the spacing h (the regularized
    Stokeslet method's at fixed eps / h: Cortez et al. 2005) to h -> 0 from two levels,
    h_ratio = h_coarse / h_fine > 1: (h_ratio fine - coarse) / (h_ratio - 1)."""
    if not h_ratio > 1:
        raise ValueError(f"h_ratio must be > 1, got {h_ratio}")
    return (h_ratio * np.asarray(fine) - np.asarray(coarse)) / (h_ratio - 1.0)


# --- analytic references -----------------------------------------------------------------------


def brenner_normal_factor(h_over_a: float, n_terms: int | None = None) -> float:
    """Brenner (1961) exact drag factor F / (6 pi mu a U) of a sphere (radius a, centre height h)
    moving normal to a no-slip plane wall: cosh(alpha) = h/a,
    lambda = (4/3) sinh(alpha) sum_{n>=1} n(n+1)/((2n-1)(2n+3))
             [ (2 sinh((2n+1) alpha) + (2n+1) sinh(2 alpha))
               / (4 sinh^2((n+1/2) alpha) - (2n+1)^2 sinh^2(alpha)) - 1 ].
    """
    if not h_over_a > 1:
        raise ValueError(f"h/a must be > 1, got {h_over_a}")
    al = math.acosh(h_over_a)
    if n_terms is None:  # terms fall like exp(-2 n alpha): 20 e-folds at least
        n_terms = max(200, math.ceil(10.0 / al))
    n = np.arange(1, n_terms + 1, dtype=float)
    # Divide numerator and denominator by exp((2n+1) alpha) to stay finite for large n alpha.
    e = np.exp(-(2 * n + 1) * al)
    num = (1.0 - e * e) + (2 * n + 1) * math.sinh(2 * al) * e
    den = (1.0 - e) ** 2 - (2 * n + 1) ** 2 * math.sinh(al) ** 2 * e
    term = n * (n + 1) / ((2 * n - 1) * (2 * n + 3)) * (num / den - 1.0)
    return 4.0 / 3.0 * math.sinh(al) * float(np.sum(term))


def reflections_parallel_factor(h_over_a: float) -> float:
    """Faxen's method-of-reflections drag factor F / (6 pi mu a U) of a sphere translating parallel
    to a no-slip wall, x = a/h: [1 - 9/16 x + 1/8 x^3 - 45/256 x^4 - 1/16 x^5]^-1. A truncated
    far-field series, not exact: 1.23 % above O'Neill's (1964) exact value at h/a = 1.5 (1.6153
    against 1.5957), 0.24 % at h/a = 2 (tests/test_stokeslet.py holds the exact values)."""
    x = 1.0 / h_over_a
    return 1.0 / (1 - 9 / 16 * x + x**3 / 8 - 45 / 256 * x**4 - x**5 / 16)


def prolate_spheroid_drag(
    length_m: float, radius_m: float, mu_Pa_s: float
) -> tuple[float, float]:
    """Exact (parallel, perpendicular) translational drag coefficients (N s/m) of a prolate
    spheroid of length 2l = length_m and equatorial radius b = radius_m (Oberbeck 1876; Chwang &
    Wu, J. Fluid Mech. 67, 787, 1975), e = sqrt(1 - b^2/l^2), Le = ln((1 + e)/(1 - e)):
    parallel 16 pi mu l e^3 / ((1 + e^2) Le - 2 e),
    perpendicular 32 pi mu l e^3 / (2 e + (3 e^2 - 1) Le).
    For b << l these tend to 2 pi mu L / (ln(L/b) - 1/2) and 4 pi mu L / (ln(L/b) + 1/2) (SBT)."""
    ell = 0.5 * length_m
    if not 0 < radius_m < ell:
        raise ValueError(f"prolate: need 0 < radius < length/2, got {radius_m}, {length_m}")
    e = math.sqrt(1.0 - (radius_m / ell) ** 2)
    le = math.log((1 + e) / (1 - e))
    par = 16 * math.pi * mu_Pa_s * ell * e**3 / ((1 + e * e) * le - 2 * e)
    perp = 32 * math.pi * mu_Pa_s * ell * e**3 / (2 * e + (3 * e * e - 1) * le)
    return par, perp
