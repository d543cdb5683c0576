"""Regularized-Stokeslet kernels and rigid-body drag (physics/stokeslet.py) against analytic Stokes
results. Every body uses the same blob rule, eps = spacing / 2, and the method's error at fixed
eps / spacing is first order in the spacing h (measured here: observed order ~1), so each body is
solved at two spacings and the first-order Richardson extrapolation is held to the target
tolerance; the raw finest-level value is also bounded and must improve on the coarser one.
docs/stokes.md tabulates the numbers these tests measure.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from paddlebot.physics import stokeslet as st

MU = 1e-3  # Pa s (water)
A = 10e-6  # m, body radius
C_BLOB = 0.5  # eps / spacing for the surface bodies (common practice: eps ~ spacing / 2)


def rel(x: float, exact: float) -> float:
    return x / exact - 1.0


def order(e_coarse: float, e_fine: float, h_ratio: float) -> float:
    """Observed convergence order from the errors at two spacings."""
    return math.log(abs(e_coarse) / abs(e_fine)) / math.log(h_ratio)


# ---------------------------------------------------------------- cached solves (shared by tests)


@functools.cache
def sphere_R(n_points: int, h_over_a: float | None = None) -> np.ndarray:
    """Resistance matrix of a sphere (free space, or centre at h above the wall)."""
    z = 0.0 if h_over_a is None else h_over_a * A
    X, sp = st.sphere_points(n_points, A, (0.0, 0.0, z))
    wall = h_over_a is not None
    return st.rigid_body_resistance(X, np.array([0.0, 0.0, z]), C_BLOB * sp, MU, wall=wall)


@functools.cache
def disk_R(n_rings: int, c_blob: float = C_BLOB) -> tuple[np.ndarray, int]:
    X, sp = st.disk_points(n_rings, A)
    return st.rigid_body_resistance(X, np.zeros(3), c_blob * sp, MU), len(X)


def disk_errors(n_rings: int, c_blob: float = C_BLOB) -> np.ndarray:
    """Relative errors: broadside 16 mu a, edgewise 32/3 mu a, rotation about a diameter and about
    the axis, both 32/3 mu a^3 (Happel & Brenner, Low Reynolds Number Hydrodynamics, 1965)."""
    R, _ = disk_R(n_rings, c_blob)
    exact = np.array([16 * MU * A, 32 / 3 * MU * A, 32 / 3 * MU * A**3, 32 / 3 * MU * A**3])
    return np.array([R[2, 2], R[0, 0], R[3, 3], R[5, 5]]) / exact - 1.0


# ------------------------------------------------------------------------------------ kernels


def test_regularized_stokeslet_is_the_stokeslet_far_away_and_matrix_matches_velocity() -> None:
    eps = 1e-7
    d = np.array([[3.0, -4.0, 12.0]]) * 1e-5  # r = 1.3e-4 m = 1300 eps
    r = np.linalg.norm(d)
    S = st.regularized_stokeslet(d, eps)[0]
    S0 = np.eye(3) / r + np.outer(d[0], d[0]) / r**3
    # S_eps - S_0 = O(eps^2 / r^2) relative: delta part +eps^2/(2 r^3), dd part -3 eps^2/(2 r^5)
    assert np.abs(S - S0).max() / np.abs(S0).max() < 2 * (eps / r) ** 2
    assert np.allclose(st.regularized_stokeslet(np.zeros(3), eps), 2 / eps * np.eye(3))
    rng = np.random.default_rng(0)
    X = rng.normal(size=(7, 3)) * A
    f = rng.normal(size=(7, 3)) * 1e-12
    for wall in (False, True):
        Xw = X + np.array([0, 0, 5 * A]) if wall else X
        M = st.mobility_matrix(Xw, 0.3 * A, MU, wall=wall)
        vel = st.wall_stokeslet_velocity if wall else st.stokeslet_velocity
        assert np.allclose(M @ f.ravel(), vel(Xw, Xw, f, 0.3 * A, MU).ravel(), rtol=1e-12)
        assert np.abs(M - M.T).max() <= 1e-13 * np.abs(M).max()


def blake(x: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """Blake's (1971) wall tensor, 8 pi mu G, in the form of Pozrikidis (1992)."""
    h = x0[2]
    d, X = x - x0, x - x0 * np.array([1, 1, -1])
    r, R = np.linalg.norm(d), np.linalg.norm(X)

    def S(y: np.ndarray, q: float) -> np.ndarray:
        return np.eye(3) / q + np.outer(y, y) / q**3

    PD = np.eye(3) / R**3 - 3 * np.outer(X, X) / R**5
    SD = X[2] * PD + (np.outer(X, [0, 0, 1]) - np.outer([0, 0, 1], X)) / R**3
    return S(d, r) - S(X, R) + (2 * h * h * PD - 2 * h * SD) * np.array([1, 1, -1.0])


def test_wall_kernel_no_slip_divergence_free_reciprocal_and_blake_limit() -> None:
    rng = np.random.default_rng(1)
    src = np.array([[0.1, -0.2, 0.7], [0.3, 0.4, 0.25]]) * A
    eps = 0.05 * A
    # no slip on z = 0: exact by construction (the terms cancel identically)
    xw = np.c_[rng.normal(size=(50, 2)) * A, np.zeros(50)]
    G = st.wall_stokeslet(xw, src, eps)
    assert np.abs(G).max() < 1e-12 * np.abs(st.wall_stokeslet(xw + [0, 0, A], src, eps)).max()
    # divergence free: central differences (truncation ~1e-9 of the scale at step 1e-5 A)
    x = np.c_[rng.normal(size=(20, 2)) * A, rng.uniform(0.05, 1.5, 20) * A]
    step = 1e-5 * A
    def dG(e: np.ndarray) -> np.ndarray:
        return st.wall_stokeslet(x + step * e, src, eps) - st.wall_stokeslet(x - step * e, src, eps)

    div = sum(dG(e)[:, k] / (2 * step) for k, e in enumerate(np.eye(3)))
    scale = np.abs(st.wall_stokeslet(x, src, eps)).max() / A
    assert np.abs(div).max() < 1e-6 * scale
    # eps -> 0: Blake; finite eps: Blake + O(eps^2 / distance^2)
    x3 = np.array([[0.5, 0.2, 0.9], [-0.4, 0.1, 0.3], [0.0, 0.0, 2.0]]) * A
    for xe in x3:
        gb = blake(xe, src[0])
        g0 = st.wall_stokeslet(xe, src[:1], 1e-9 * A)[0, :, 0, :]
        assert np.abs(g0 - gb).max() < 1e-9 * np.abs(gb).max()
        ge = st.wall_stokeslet(xe, src[:1], eps)[0, :, 0, :]
        dist = min(np.linalg.norm(xe - src[0]), src[0, 2])
        assert np.abs(ge - gb).max() < 5 * (eps / dist) ** 2 * np.abs(gb).max()
    # reciprocity G_ij(x, y) = G_ji(y, x), with the regularization too
    a, b = np.array([[0.2, 0.1, 0.6]]) * A, np.array([[-0.3, 0.5, 0.9]]) * A
    gab, gba = st.wall_stokeslet(a, b, eps)[0, :, 0, :], st.wall_stokeslet(b, a, eps)[0, :, 0, :]
    assert np.abs(gab - gba.T).max() < 1e-12 * np.abs(gab).max()
    # point force at height h: image velocity at the source is -3/(4h) (parallel) and -3/(2h)
    # (normal) in 8 pi mu units, i.e. the 9/16 and 9/8 wall corrections of Lorentz / Faxen
    h = 2 * A
    p = np.array([[0.0, 0.0, h]])
    g = st.wall_stokeslet(p, p, 1e-9 * A)[0, :, 0, :] - 2 / (1e-9 * A) * np.eye(3)
    assert np.allclose(np.diag(g), [-3 / (4 * h), -3 / (4 * h), -3 / (2 * h)], rtol=1e-6)


def reg_blakelet(x: np.ndarray, y: np.ndarray, eps: float) -> np.ndarray:
    """8 pi mu G_ij (3, 3) of the regularized Blakelet, velocity i at x per unit force j at y: a port
    of D. J. Smith's RegBlakelet.m (the public NearestStokeslets code; Ainley et al. 2008 with the
    sign correction of Smith, Proc. R. Soc. A 465:3605, 2009), term by term as written there, and
    independent of the package's own derivation of the image terms."""
    h, e2, eye, m = y[2], eps * eps, np.eye(3), np.diag([1.0, 1.0, -1.0])
    d, X = x - y, x - y * np.array([1.0, 1.0, -1.0])
    r2, R2 = d @ d, X @ X
    s = R2 + e2
    XXm = np.outer(X, X) @ m  # X_i X_j M_jj
    z = eye[2]
    g = (eye * (r2 + 2 * e2) + np.outer(d, d)) / (r2 + e2) ** 1.5  # the regularized Stokeslet
    g -= (eye * (R2 + 2 * e2) + np.outer(X, X)) / s**1.5  # its image
    g -= 2 * h * h * m * 3 * e2 / s**2.5  # the blob term
    g += 2 * h * h * (m / s**1.5 - 3 * XXm / s**2.5)  # the potential source dipole
    g += 2 * h * (np.outer(z, X @ m) * (R2 + 4 * e2) / s**2.5 - m * X[2] / s**1.5
                  + np.outer(X, z) / s**1.5 + 3 * X[2] * XXm / s**2.5)  # the Stokes dipole
    g -= 6 * h * e2 / s**2.5 * (np.outer(z, X) - eye * X[2])  # the rotlet difference
    return g


@pytest.mark.parametrize("eps_over_h", [0.01, 0.1, 1.0, 3.0])
def test_wall_kernel_equals_smiths_regularized_blakelet(eps_over_h: float) -> None:
    """20 random source/field pairs above the wall, all nine components: the package's kernel is
    Smith's regularized Blakelet to round-off (1e-14 of the pair's largest term, the direct
    regularized Stokeslet, which the image nearly cancels next to the wall)."""
    rng = np.random.default_rng(7)
    for _ in range(20):
        y = np.r_[rng.uniform(-1, 1, 2), rng.uniform(0.1, 2)] * A
        x = np.r_[rng.uniform(-1, 1, 2), rng.uniform(0, 2)] * A
        eps = eps_over_h * y[2]
        g = st.wall_stokeslet(x, y, eps)[0, :, 0, :]
        scale = np.abs(st.regularized_stokeslet(x - y, eps)).max()
        assert np.abs(g - reg_blakelet(x, y, eps)).max() <= 1e-14 * scale


def test_regularized_blakelet_tends_to_blake_at_second_order() -> None:
    """eps -> 0: the kernel (and the port) differ from Blake's 1971 system by C eps^2, the order
    from eps = 1e-2 and 1e-3 of the distance within 2 +- 0.01."""
    y, x = np.array([0.1, 0.2, 1.0]) * A, np.array([0.5, -0.3, 0.7]) * A
    gb = blake(x, y)
    err = [np.abs(st.wall_stokeslet(x, y, e * A)[0, :, 0, :] - gb).max() for e in (1e-2, 1e-3)]
    assert abs(math.log10(err[0] / err[1]) - 2.0) < 0.01
    assert np.abs(reg_blakelet(x, y, 1e-3 * A) - gb).max() == pytest.approx(err[1], rel=1e-6)


def oneill_parallel_factor(h_over_a: float, n_terms: int = 200) -> float:
    """O'Neill's (1964) exact drag factor F / (6 pi mu a U) of a sphere (centre height h) translating
    parallel to a no-slip wall: his tridiagonal system for A_n in bispherical coordinates
    (cosh alpha = h/a), truncated at n_terms (converged to 1e-12 by 200 at h/a >= 1.005)."""
    al = math.acosh(h_over_a)
    n = np.arange(n_terms + 2, dtype=float)
    k = (n + 0.5) / np.tanh((n + 0.5) * al) - 1 / math.tanh(al)
    i = np.arange(1, n_terms + 1, dtype=float)
    ca = (2 * i - 1) * k[:-2] - (2 * i - 3) * k[1:-1]
    cb = (2 * i + 5) * k[1:-1] - (2 * i + 3) * k[2:]
    mat = np.diag(-ca * i / (2 * i + 1) - cb * (i + 1) / (2 * i + 1))
    mat += np.diag((ca * (i - 1) / (2 * i - 1))[1:], -1) + np.diag((cb * (i + 2) / (2 * i + 3))[:-1], 1)
    coth = lambda v: 1 / np.tanh(v)  # noqa: E731
    rhs = math.sqrt(2) * (2 * coth((i + 0.5) * al) - coth((i - 0.5) * al) - coth((i + 1.5) * al))
    a = np.r_[0.0, np.linalg.solve(mat, rhs), 0.0, 0.0]  # a[m] = A_m, A_0 = 0 and A_{N+1} = 0
    m = n[:-2].astype(int)
    am1, a0, ap1 = a[np.maximum(m - 1, 0)], a[m], a[m + 1]
    q = np.exp(-(2 * m + 1) * al)
    e = 4 * math.sqrt(2) * q / (1 - q) + k[m] * (np.where(m >= 2, (m - 1) * m / (2 * m - 1) * am1, 0.0)
                                                 - (m + 1) * (m + 2) / (2 * m + 3) * ap1)
    c = np.where(m >= 1, -2 * k[m] * (np.where(m >= 2, (m - 1) / (2 * m - 1) * am1, 0.0) - a0
                                      + (m + 2) / (2 * m + 3) * ap1), 0.0)
    return math.sqrt(2) / 6 * math.sinh(al) * float(np.sum(e + m * (m + 1) * c))


def test_oneill_parallel_factor_matches_the_tabulated_exact_values() -> None:
    """O'Neill's values as Goldman, Cox & Brenner (1967) tabulate them (alpha = 1, 0.3, 0.1), and
    the method-of-reflections series (Faxen) 1.23 % above the exact value at h/a = 1.5 (1.6153
    against 1.5957), 0.24 % at h/a = 2, converging to it far away."""
    for alpha, value in ((1.0, 1.5675), (0.3, 2.6475), (0.1, 3.7863)):
        assert oneill_parallel_factor(math.cosh(alpha)) == pytest.approx(value, abs=1e-4)
    assert oneill_parallel_factor(1.5) == pytest.approx(1.5957, abs=1e-4)
    assert st.reflections_parallel_factor(1.5) / oneill_parallel_factor(1.5) - 1 == pytest.approx(0.0123, abs=2e-4)
    assert st.reflections_parallel_factor(2.0) / oneill_parallel_factor(2.0) - 1 == pytest.approx(0.0024, abs=2e-4)
    assert st.reflections_parallel_factor(10.0) == pytest.approx(oneill_parallel_factor(10.0), rel=1e-5)


def test_brenner_series_matches_table_and_far_field() -> None:
    # Brenner (1961) Table 1: alpha = 0.5 -> 9.2518, alpha = 1.0 -> 3.0361
    assert st.brenner_normal_factor(math.cosh(0.5)) == pytest.approx(9.2518, abs=2e-4)
    assert st.brenner_normal_factor(math.cosh(1.0)) == pytest.approx(3.0361, abs=2e-4)
    # far field: method of reflections 1 / (1 - 9/8 x + 1/2 x^3), next term 0.57 x^4 ~ 4e-6
    x = 1 / 20
    assert st.brenner_normal_factor(20.0) == pytest.approx(1 / (1 - 9 / 8 * x + x**3 / 2), rel=2e-5)


# ------------------------------------------------------------------------------------- sphere


def test_sphere_translation_and_rotation_drag() -> None:
    """6 pi mu a and 8 pi mu a^3 within 1 % (extrapolated from N = 500, 1000 at eps = h/2)."""
    hr = math.sqrt(1000 / 500)
    exact = np.array([6 * math.pi * MU * A, 8 * math.pi * MU * A**3])
    e = {n: np.array([sphere_R(n)[0, 0], sphere_R(n)[3, 3]]) / exact - 1 for n in (500, 1000)}
    for k in range(2):
        assert abs(e[1000][k]) < abs(e[500][k]) < 0.06  # raw: 1.0 % and 3.4 % at N = 1000
        assert 0.7 < order(e[500][k], e[1000][k], hr) < 1.4  # first order, so Richardson applies
    ext = st.richardson_first_order(e[500] + 1, e[1000] + 1, hr) - 1
    assert np.all(np.abs(ext) < 0.01)
    R = sphere_R(1000)  # isotropy: the three diagonal entries of each block agree
    assert np.ptp(np.diag(R)[:3]) < 0.01 * R[0, 0] and np.ptp(np.diag(R)[3:]) < 0.01 * R[3, 3]


@pytest.mark.parametrize("h_over_a", [1.5, 3.0])
def test_sphere_near_wall_normal_and_parallel(h_over_a: float) -> None:
    """Normal: Brenner's (1961) exact series, within 2 %; parallel: O'Neill's (1964) exact value,
    within 0.5 % (measured -0.22 % at h/a = 1.5, -0.16 % at 3)."""
    hr = math.sqrt(1000 / 500)
    stokes = 6 * math.pi * MU * A
    exact = np.array(
        [st.brenner_normal_factor(h_over_a), oneill_parallel_factor(h_over_a)]
    )
    e = {
        n: np.array([sphere_R(n, h_over_a)[2, 2], sphere_R(n, h_over_a)[0, 0]]) / (stokes * exact)
        - 1
        for n in (500, 1000)
    }
    ext = st.richardson_first_order(e[500] + 1, e[1000] + 1, hr) - 1
    assert abs(ext[0]) < 0.02 and abs(ext[1]) < 0.005
    assert abs(e[1000][0]) < abs(e[500][0]) < 0.05  # normal: raw 2.1 % (h/a 1.5), 1.5 % (3)
    assert np.all(np.abs(e[1000]) < 0.03)
    R = sphere_R(1000, h_over_a)
    assert R[2, 2] > R[0, 0] > sphere_R(1000)[0, 0]  # the wall slows normal motion the most


# --------------------------------------------------------------------------------------- disk


@pytest.mark.slow
def test_thin_disk_broadside_edgewise_and_rotation() -> None:
    """16 mu a, 32/3 mu a, 32/3 mu a^3 (and 32/3 mu a^3 about the axis): extrapolated from
    12 and 16 rings (908, 1581 points), each within 1 %. Raw at 16 rings: broadside and rotation
    about a diameter within 1 %; the in-plane motions carry the sheet's first-order error (a flat
    sheet of blobs lags an in-plane force density f by eps f / (4 mu)): edgewise +2.6 %."""
    e12, e16 = disk_errors(12), disk_errors(16)
    ext = st.richardson_first_order(e12 + 1, e16 + 1, 16 / 12) - 1
    assert np.all(np.abs(ext) < 0.01)
    assert abs(e16[0]) < 0.01 and abs(e16[2]) < 0.01  # broadside, about a diameter
    assert 0 < e16[1] < 0.03  # edgewise: too stiff by the in-plane O(eps) error
    R, _ = disk_R(16)
    assert R[0, 0] == pytest.approx(R[1, 1], rel=0.01)
    assert R[3, 3] == pytest.approx(R[4, 4], rel=0.01)


@pytest.mark.slow
def test_thin_disk_error_decreases_with_refinement_and_with_blob() -> None:
    errs = np.array([disk_errors(n) for n in (10, 12, 16)])  # 643, 908, 1581 points
    for k in (1, 2, 3):  # edgewise, about a diameter, about the axis: monotone, ~first order
        assert abs(errs[0, k]) > abs(errs[1, k]) > abs(errs[2, k])
        assert 0.6 < order(errs[1, k], errs[2, k], 16 / 12) < 2.0
    assert np.all(np.abs(errs[:, 0]) < 0.005)  # broadside within 0.5 % at every level
    # fixed points, larger blob: the in-plane error grows ~linearly with eps (regularization error)
    e_blob = np.array([disk_errors(12, c)[1] for c in (0.5, 0.75, 1.0)])
    assert e_blob[0] < e_blob[1] < e_blob[2]


# ---------------------------------------------------------------------------------------- rod


def test_rod_line_of_blobs_matches_slender_body_theory() -> None:
    """L/r = 100, a line of blobs with eps = sqrt(e) r(s) (rod_points derives it) on the prolate
    spheroid profile: the leading-order SBT drags 2 pi mu L / (ln(L/r) - 1/2) (parallel) and
    4 pi mu L / (ln(L/r) + 1/2) (perpendicular) (Lighthill; Johnson 1980) are the spheroid's, exact
    to O((r/L)^2) here (0.04 %); the line must match them, and the exact spheroid, within 1 %."""
    L, r = 100 * A, A
    X, eps = st.rod_points(200, L, r)  # eps / spacing = 2.1
    R = st.rigid_body_resistance(X, np.zeros(3), eps, MU)
    lam = math.log(L / r)
    par, perp = st.prolate_spheroid_drag(L, r, MU)
    assert rel(R[0, 0], 2 * math.pi * MU * L / (lam - 0.5)) == pytest.approx(0, abs=0.01)
    assert rel(R[1, 1], 4 * math.pi * MU * L / (lam + 0.5)) == pytest.approx(0, abs=0.01)
    assert rel(R[0, 0], par) == pytest.approx(0, abs=0.01)
    assert rel(R[2, 2], perp) == pytest.approx(0, abs=0.01)
    # the blob rule matters: eps = r instead (a thinner body) gives ~11 % less parallel drag
    R1 = st.rigid_body_resistance(X, np.zeros(3), eps / st.ROD_BLOB_PER_RADIUS, MU)
    assert rel(R1[0, 0], par) < -0.05


def test_rod_uniform_line_is_a_cylinder_not_a_spheroid() -> None:
    """A uniform blob eps = sqrt(e) r on equally spaced points (spacing r) is slender-body theory
    for a *cylinder* of radius r, stiffer than the spheroid formulas by ~9-11 %. First order in
    1/ln(L/r) (uniform force, Batchelor 1970; derivation in docs/stokes.md) a cylinder has
    2 pi mu L / (ln(L/r) - 3/2 + ln 2) and 4 pi mu L / (ln(L/r) - 1/2 + ln 2); the neglected
    O(1/ln^2) terms are a few % at L/r = 100, so 5 % here."""
    L, r = 100 * A, A
    X, eps = st.rod_points(100, L, r, profile="cylinder")
    R = st.rigid_body_resistance(X, np.zeros(3), eps, MU)
    lam = math.log(L / r)
    par_cyl = 2 * math.pi * MU * L / (lam - 1.5 + math.log(2))
    perp_cyl = 4 * math.pi * MU * L / (lam - 0.5 + math.log(2))
    assert rel(R[0, 0], par_cyl) == pytest.approx(0, abs=0.05)  # measured +2.9 %
    assert rel(R[1, 1], perp_cyl) == pytest.approx(0, abs=0.05)  # measured +2.1 %
    assert rel(R[0, 0], 2 * math.pi * MU * L / (lam - 0.5)) > 0.05
    assert rel(R[1, 1], 4 * math.pi * MU * L / (lam + 0.5)) > 0.05


# ------------------------------------------------------------------------------- reciprocity


@pytest.mark.parametrize("wall", [False, True])
def test_resistance_matrix_is_symmetric(wall: bool) -> None:
    """Lorentz reciprocity: R = R^T to 1e-6 (relative, after scaling by its diagonal) for a body
    with every coupling present: a tilted disk joined to a skew rod, off-centre reference point."""
    Xd, sp = st.disk_points(9, A)
    th = 0.7
    rot = np.array([[1, 0, 0], [0, math.cos(th), -math.sin(th)], [0, math.sin(th), math.cos(th)]])
    Xd = Xd @ rot.T + np.array([0.3, 0, 2.0]) * A
    Xr, er = st.rod_points(40, 3 * A, 0.05 * A)
    Xr = Xr @ np.array([[0.6, 0.8, 0], [-0.8, 0.6, 0], [0, 0, 1]]).T + np.array([0, 0.5, 2.5]) * A
    X, eps = np.r_[Xd, Xr], np.r_[0.5 * sp, er]
    R = st.rigid_body_resistance(X, np.array([0.1, 0.2, 2.2]) * A, eps, MU, wall=wall)
    d = np.sqrt(np.diag(R))
    Rn = R / np.outer(d, d)
    assert np.abs(Rn - np.diag(np.diag(Rn))).max() > 0.05  # couplings are not trivially zero
    assert np.abs(Rn - Rn.T).max() < 1e-6
    assert np.linalg.eigvalsh(0.5 * (Rn + Rn.T)).min() > 0  # dissipation is positive


def test_bad_input_is_refused() -> None:
    X, sp = st.sphere_points(20, A)
    with pytest.raises(ValueError, match="above the wall"):
        st.mobility_matrix(X, 0.5 * sp, MU, wall=True)
    with pytest.raises(ValueError, match="eps"):
        st.mobility_matrix(X, 0.0, MU)
    with pytest.raises(ValueError, match="eps"):
        st.mobility_matrix(X, sp[:5], MU)
