"""Steering along any direction: the exact continuous-direction LP by column generation."""

from __future__ import annotations

import math

import numpy as np

from .lp import polish, solve_lp

__all__ = ["fibonacci_directions", "any_columns", "plan_any"]


def fibonacci_directions(n: int) -> np.ndarray:
    """(n, 3) near-uniform unit vectors on the sphere (Fibonacci lattice)."""
    if n <= 0:
        return np.zeros((0, 3))
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    r = np.sqrt(np.clip(1 - z * z, 0, None))
    phi = math.pi * (3 - math.sqrt(5)) * i
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def any_columns(U: np.ndarray, dirs: np.ndarray, ks: np.ndarray) -> np.ndarray:
    """(3n, len(dirs)) columns for (direction d_j, frequency index ks_j): rows (robot i, coord c)."""
    return (U[:, ks][:, None, :] * dirs.T[None, :, :]).reshape(3 * U.shape[0], len(ks))


def plan_any(U: np.ndarray, e: np.ndarray, cost_k: np.ndarray, n_directions: int,
              max_iter: int = 200) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Exact continuous-direction LP by column generation.

    Columns are (d, f_k). With duals ``y_i`` (3-vectors, scaled rows ``r_i``) the reduced cost of
    column (d, f_k) is ``c_k - d . g_k`` with ``g_k = sum_i r_i U_i(f_k) y_i``; its minimum over the
    unit sphere is ``c_k - |g_k|`` at ``d = g_k/|g_k|``. Add those columns while any is negative;
    at the end no direction on the sphere improves the LP, so the optimum is the continuous one.
    Returns (durations, dirs, freq index, iterations) of the final column set.
    """
    n = U.shape[0]
    base = np.vstack([np.eye(3), -np.eye(3), fibonacci_directions(n_directions)])
    K = U.shape[1]
    dirs = np.repeat(base, K, axis=0)
    ks = np.tile(np.arange(K), len(base))
    b = e.reshape(-1)
    rows = np.repeat(np.arange(n), 3)
    it = 0
    while True:
        A = any_columns(U, dirs, ks)
        lp = solve_lp(A, b, cost_k[ks], rows, polish_basis=False)
        if lp.x is None:
            raise RuntimeError(f"'any' LP failed: {lp.message}")
        y = lp.y.reshape(n, 3)
        g = np.einsum("i,ik,ic->kc", lp.r[::3], U, y)  # (K, 3)
        gn = np.linalg.norm(g, axis=1)
        red = cost_k - gn
        new = np.flatnonzero(red < -1e-9 * cost_k.max())
        it += 1
        if new.size == 0 or it >= max_iter:
            break
        dirs = np.vstack([dirs, g[new] / gn[new, None]])
        ks = np.concatenate([ks, new])
    x = polish(A * lp.r[:, None], b * lp.r, cost_k[ks], lp.x)
    return x, dirs, ks, it
