"""Newton-Krylov shooting on the period map, compiled (the inner loop of periodic._shoot).

:func:`shoot` finds y with P(y) = y, P the one-period map integrated by :mod:`stepper`: Newton on
G(y) = P(y) - y whose linear systems are solved by GMRES with finite-difference Jacobian-vector
products (one period each), and Newton-Picard steps that reuse the last Krylov basis (V, AV) with
(M - I) V ~ AV at no cost in periods. The algorithm and its decisions are documented in
docs/model.md (*Periodic steady state*) and at :func:`paddlebot.solver.periodic._shoot`, the Python
entry point, which builds its inputs and its result.

Compiled because the linear algebra is small (n <= a few hundred, k <= 20) and each Newton
iteration is a handful of numpy calls: in Python those were ~20 % of a controlled speed's time on
meshes of 6-24 links, where a period takes 0.2-0.6 ms. The paddle's kernels it reaches through the
stepper live in physics/ (packing, geometry, forces, drag, semiseparable): a numba cache compiled
before they were split from one module is invalidated by this file's change.

The basis travels as rows: Vt (k, n) and AVt (k, n) are V^T and AV^T (C-contiguous). Every failure
(a diverged period, a non-finite state, a singular Newton-Picard system, no convergence within
``max_newton`` iterations) returns status FAILED with the best state found; the caller marches.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .stepper import integrate_segment, integrate_segments

OK, FAILED = 0, 1
#: Halvings of a Newton step that does not reduce |G| before it is taken anyway.
BACKTRACKS = 3
#: Relative residual of a Newton step's GMRES solve. A slow mode (Floquet multiplier 0.999 on a
#: robot at 27 Hz) makes M - I ill-conditioned, so a residual of 1e-3 left the step ~1x wrong along
#: it and Newton stalled for 10+ iterations (118 periods on one mesh); 1e-6 costs a GMRES iteration
#: or two more and 4 % fewer periods over the accuracy benchmark (1e-9: no better).
GMRES_RTOL = 1e-6
#: Most GMRES iterations (matvecs, one period each) per Newton step.
GMRES_KMAX = 20
#: Relative size of the finite-difference perturbation of a Jacobian-vector product.
FD_EPS = 1e-7

_NJ = dict(cache=True, fastmath={"contract"}, error_model="numpy")


@nb.njit(**_NJ)
def period_map(P, K, b, ell, segs, steps, grading, method, y):
    """One period from y (link angles, disk angle): (P(y), body displacement m, ok)."""
    n = y.shape[0] - 1
    th, phi, X, ok = integrate_segments(P, y[:n], y[n], 0.0, segs, steps, grading, K, b, ell, method)
    out = np.empty(n + 1)
    out[:n] = th
    out[n] = phi
    return out, X, ok


@nb.njit(**_NJ)
def record_period(P, K, b, ell, segs, ms, starts, grading, method, y, rec_t, rec_th, rec_phi, rec_X):
    """One period from y with every step's state written to the rec_* rows (``ms`` steps per
    segment, segment k from row ``starts[k]``): (end state, displacement m, ok)."""
    n = y.shape[0] - 1
    rec_t[0] = segs[0, 0]
    rec_th[0, :] = y[:n]
    rec_phi[0] = y[n]
    rec_X[0] = 0.0
    th = y[:n].copy()
    phi = y[n]
    X = 0.0
    ok = True
    for k in range(segs.shape[0]):
        th, phi, X, ok = integrate_segment(P, th, phi, X, segs[k], ms[k], grading, K, b, ell,
                                           rec_t, rec_th, rec_phi, rec_X, starts[k], method)
        if not ok:
            break
    out = np.empty(n + 1)
    out[:n] = th
    out[n] = phi
    return out, X, ok


@nb.njit(**_NJ)
def _norm(v):
    s = 0.0
    for x in v:
        s += x * x
    return math.sqrt(s)


@nb.njit(**_NJ)
def _maxabs(v):
    """max |v_i|, NaN if any entry is NaN (as np.max)."""
    m = 0.0
    for x in v:
        a = abs(x)
        if a != a:
            return a
        if a > m:
            m = a
    return m


@nb.njit(**_NJ)
def _clamped(y, lo, hi):
    """y with its disk angle (last entry) clamped to the stops [lo, hi], in place; returns y."""
    n = y.shape[0] - 1
    y[n] = min(max(y[n], lo), hi)
    return y


@nb.njit(**_NJ)
def _projection(Vt, AVt):
    """B = V^T AV (k x k), the Newton-Picard system matrix of the basis."""
    k, n = Vt.shape
    B = np.zeros((k, k))
    for i in range(k):
        for j in range(k):
            s = 0.0
            for m in range(n):
                s += Vt[i, m] * AVt[j, m]
            B[i, j] = s
    return B


@nb.njit(**_NJ)
def picard_step(Vt, AVt, B, G):
    """Approximate Newton step for A delta = -G, A = M - I, from the subspace where A is known.

    On span(V) (orthonormal rows of Vt) A V = AV is used; off it the period map's fast modes are
    taken as fully decayed (M ~ 0, so A ~ -I): delta = G + (V + AV) c with (V^T AV) c = -V^T G,
    B = V^T AV. Returns (delta, ok); ok is False when B is singular.
    """
    k, n = Vt.shape
    r = np.empty(k)
    for i in range(k):
        s = 0.0
        for m in range(n):
            s += Vt[i, m] * G[m]
        r[i] = -s
    try:
        c = np.linalg.solve(B, r)
    except Exception:  # noqa: BLE001 - a singular system ends the shooting (the caller marches)
        return G.copy(), False
    out = G.copy()
    for i in range(k):
        ci = c[i]
        for m in range(n):
            out[m] += (Vt[i, m] + AVt[i, m]) * ci
    return out, True


@nb.njit(**_NJ)
def gmres(P, K, b, ell, segs, steps, grading, method, y, base, rhs, rtol, atol, kmax):
    """GMRES from x0 = 0 for (M - I) x = rhs, M the period map's Jacobian at y (P(y) = base),
    keeping its Arnoldi basis. Returns (x, Vt, Hbar, periods, ok): Vt (k + 1, n) the orthonormal
    basis as rows, Hbar (k + 1, k) with A V[:, :k] = V Hbar; ok False when a matvec diverged."""
    n = rhs.shape[0]
    beta = _norm(rhs)
    if beta == 0.0:
        return np.zeros(n), np.zeros((1, n)), np.zeros((1, 0)), 0, True
    Vt = np.zeros((kmax + 1, n))
    H = np.zeros((kmax + 1, kmax))
    for m in range(n):
        Vt[0, m] = rhs[m] / beta
    k = 0
    periods = 0
    yls = np.zeros(0)
    for j in range(kmax):
        v = Vt[j]
        nv = _norm(v)
        w = np.zeros(n)
        if nv > 0.0:
            eps = FD_EPS / nv
            yp, _, ok = period_map(P, K, b, ell, segs, steps, grading, method, y + eps * v)
            periods += 1
            if not ok:
                return np.zeros(n), Vt[:1].copy(), H[:1, :0].copy(), periods, False
            for m in range(n):
                w[m] = (yp[m] - base[m]) / eps - v[m]
        h = np.zeros(j + 1)
        for _ in range(2):  # (classical) Gram-Schmidt twice: the basis is reused by later Newton steps
            for i in range(j + 1):
                s = 0.0
                for m in range(n):
                    s += Vt[i, m] * w[m]
                h[i] = s
            for i in range(j + 1):
                H[i, j] += h[i]
                for m in range(n):
                    w[m] -= h[i] * Vt[i, m]
        H[j + 1, j] = _norm(w)
        e1 = np.zeros(j + 2)
        e1[0] = beta
        Hj = np.ascontiguousarray(H[: j + 2, : j + 1])
        yls = np.linalg.lstsq(Hj, e1)[0]
        res = _norm(Hj @ yls - e1)
        k = j + 1
        breakdown = H[j + 1, j] <= 1e-14 * beta
        if not breakdown:
            for m in range(n):
                Vt[j + 1, m] = w[m] / H[j + 1, j]
        if breakdown or res <= max(rtol * beta, atol):
            break
    x = np.zeros(n)
    for i in range(k):
        for m in range(n):
            x[m] += Vt[i, m] * yls[i]
    return x, Vt[: k + 1].copy(), H[: k + 1, :k].copy(), periods, True


@nb.njit(**_NJ)
def _basis_from_gmres(Vt, Hbar):
    """The Newton-Picard basis (V^T, AV^T) of a GMRES solve: V = V[:, :k], AV = V Hbar."""
    k = Hbar.shape[1]
    n = Vt.shape[1]
    AVt = np.zeros((k, n))
    for j in range(k):
        for i in range(k + 1):
            h = Hbar[i, j]
            for m in range(n):
                AVt[j, m] += h * Vt[i, m]
    return np.ascontiguousarray(Vt[:k]), AVt


@nb.njit(**_NJ)
def shoot(P, K, b, ell, segs, steps, grading, method, lo, hi, y, y1, d1, tol, scale, state_tol, speed_rtol,
          resolution, max_newton, Vt, AVt, ms, starts, rec_t, rec_th, rec_phi, rec_X):
    """Newton-GMRES with Newton-Picard steps on G(y) = P(y) - y from y (P(y) = y1, displacement d1).

    ``tol``: the state tolerance (rad) to reach before the speed check; ``scale``: the tip swing
    (rad) the residual is reported against; ``resolution`` (m): the floor of the relative speed
    change's denominator; (Vt, AVt): a starting basis (k = 0 rows: none). The check period from the
    converged state is recorded into rec_* (see :func:`record_period`).

    Returns (status, y0, displacement m, residual, speed change, Newton iterations, periods, Vt, AVt).
    """
    periods = 0
    best = y.copy()
    B = _projection(Vt, AVt)
    prev_gnorm = math.inf
    for it in range(1, max_newton + 1):
        G = y1 - y
        gnorm = _maxabs(G)
        if not math.isfinite(gnorm):
            return FAILED, best, 0.0, math.inf, math.inf, it - 1, periods, Vt, AVt
        best = y1.copy()
        has_basis = Vt.shape[0] > 0
        pstep = G
        dist = gnorm
        if has_basis:
            # distance to the orbit: |G| underestimates it by 1 / (1 - rho) when a slow mode contracts
            # by rho ~ 1 per period (high frequency), so estimate it from the basis
            pstep, ok = picard_step(Vt, AVt, B, G)
            if not ok:
                return FAILED, best, 0.0, math.inf, math.inf, it - 1, periods, Vt, AVt
            dist = _maxabs(pstep)
        if max(gnorm, dist) <= tol:
            # On the orbit to tol. One more period, from the state corrected by the (free) Newton-Picard
            # step, checks the speed: its displacement minus that of the period from y measures the
            # speed error of y itself, which a plain period-to-period change underestimates by
            # 1 / (1 - rho) when the slow mode contracts by rho ~ 1 per period. It is recorded.
            y_new = y1.copy() if not has_basis else _clamped(y + pstep, lo, hi)
            y2, d2, ok = record_period(P, K, b, ell, segs, ms, starts, grading, method, y_new,
                                       rec_t, rec_th, rec_phi, rec_X)
            periods += 1
            if not ok:
                return FAILED, best, 0.0, math.inf, math.inf, it - 1, periods, Vt, AVt
            res = max(gnorm, _maxabs(y2 - y_new)) / scale
            dchange = abs(d2 - d1) / max(abs(d2), resolution)
            if res <= state_tol and dchange <= speed_rtol:
                return OK, y_new, d2, res, dchange, it - 1, periods, Vt, AVt
            # the state repeats but the displacement does not yet (a net motion that is a tiny
            # difference of large strokes): tighten the state tolerance and go on
            tol = max(tol * 1e-2, 1e-13 * scale)
            y, y1, d1 = y_new, y2, d2
            prev_gnorm = math.inf
            continue
        picard = has_basis and (gnorm <= 0.2 * prev_gnorm or gnorm * gnorm <= tol * prev_gnorm)
        if picard:
            delta = pstep  # the last step contracted: a Newton-Picard step on the subspace (no matvecs)
        else:
            # solve tightly: more GMRES iterations are cheaper than another Newton step
            delta, Vg, Hbar, pg, ok = gmres(P, K, b, ell, segs, steps, grading, method, y, y1, -G,
                                           GMRES_RTOL, 0.05 * tol, GMRES_KMAX)
            periods += pg
            if not ok:
                return FAILED, best, 0.0, math.inf, math.inf, it - 1, periods, Vt, AVt
            Vt, AVt = _basis_from_gmres(Vg, Hbar)
            B = _projection(Vt, AVt)
        # far from the orbit the period map is strongly nonlinear: a GMRES step that diverges or does
        # not reduce |G| is halved (up to BACKTRACKS times, then taken as it is); such a Newton-Picard
        # step (a poor subspace, e.g. a warm start's) gives way to GMRES from y
        reduced = False
        y_new = y
        y1_new = y1
        d1_new = d1
        for halving in range(BACKTRACKS + 1):
            y_new = _clamped(y + delta, lo, hi)
            y1_try, d1_try, ok = period_map(P, K, b, ell, segs, steps, grading, method, y_new)
            periods += 1
            if ok:
                y1_new, d1_new = y1_try, d1_try
                reduced = _maxabs(y1_new - y_new) < gnorm
            else:
                if not picard and halving == BACKTRACKS:
                    return FAILED, best, 0.0, math.inf, math.inf, it - 1, periods, Vt, AVt
                reduced = False
            if reduced or picard or halving == BACKTRACKS:
                break
            delta = 0.5 * delta
        if picard and not reduced:
            Vt = np.zeros((0, y.shape[0]))
            AVt = np.zeros((0, y.shape[0]))
            B = np.zeros((0, 0))
            prev_gnorm = math.inf
            continue
        prev_gnorm = gnorm
        y, y1, d1 = y_new, y1_new, d1_new
    return FAILED, best, 0.0, math.inf, math.inf, max_newton, periods, Vt, AVt
