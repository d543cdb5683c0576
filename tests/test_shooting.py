"""The compiled Newton-Krylov shooting's linear algebra (solver.shooting) against its formulas."""

from __future__ import annotations

import math

import numpy as np
import pytest

from paddlebot.solver import shooting


def _subspace_map(n: int, k: int, seed: int):
    """A period map linearised as M = V S V^T: k slow modes (S, multipliers 0.3-0.95) on span(V),
    every other mode fully decayed (M = 0 off it), as the Newton-Picard step assumes."""
    rng = np.random.default_rng(seed)
    V, _ = np.linalg.qr(rng.normal(size=(n, k)))
    Q, _ = np.linalg.qr(rng.normal(size=(k, k)))
    S = Q @ np.diag(rng.uniform(0.3, 0.95, k)) @ Q.T
    A = V @ S @ V.T - np.eye(n)  # A = M - I
    return V, A @ V, A


@pytest.mark.parametrize("n, k, seed", [(7, 3, 0), (25, 6, 1), (49, 12, 2)])
def test_picard_step_is_the_newton_step_when_the_fast_modes_have_decayed(n, k, seed):
    V, AV, A = _subspace_map(n, k, seed)
    G = np.random.default_rng(seed + 10).normal(size=n)
    Vt, AVt = np.ascontiguousarray(V.T), np.ascontiguousarray(AV.T)
    delta, ok = shooting.picard_step(Vt, AVt, shooting._projection(Vt, AVt), G)
    assert ok
    # the exact Newton step of A delta = -G; conditioning of A is ~1/(1 - 0.95) = 20, so 1e-12
    np.testing.assert_allclose(delta, np.linalg.solve(A, -G), rtol=0, atol=1e-12 * np.abs(G).max())


def test_picard_step_reports_a_singular_subspace_system():
    V = np.eye(5)[:, :2]
    G = np.arange(5.0)
    Vt = np.ascontiguousarray(V.T)
    AVt = np.zeros_like(Vt)  # V^T AV = 0
    _, ok = shooting.picard_step(Vt, AVt, shooting._projection(Vt, AVt), G)
    assert not ok


def test_the_basis_of_a_gmres_solve_satisfies_the_arnoldi_relation():
    # Hbar (k + 1, k) and Vt (k + 1, n): AV = V Hbar, so AV^T = Hbar^T V^T row by row
    rng = np.random.default_rng(3)
    Vt = np.linalg.qr(rng.normal(size=(9, 4)))[0].T.copy()
    Hbar = np.triu(rng.normal(size=(4, 3)), -1)
    V_k, AV_k = shooting._basis_from_gmres(Vt, Hbar)
    np.testing.assert_array_equal(V_k, Vt[:3])
    np.testing.assert_allclose(AV_k, (Vt.T @ Hbar).T, rtol=0, atol=1e-14)


def test_maxabs_propagates_nan_like_numpy():
    assert shooting._maxabs(np.array([1.0, -3.0, 2.0])) == 3.0
    assert math.isnan(shooting._maxabs(np.array([1.0, np.nan, 5.0])))
    assert math.isnan(shooting._maxabs(np.array([np.nan, 1.0])))
