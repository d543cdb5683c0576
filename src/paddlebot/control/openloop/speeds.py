"""The robots' speed maps side by side: one speed matrix on one frequency grid, and how separable it is.

:func:`speed_matrix` stacks speed maps (the format of :mod:`paddlebot.speedmap_format`) on a common
grid; :func:`heterogeneity_index` says how different the robots' maps are (0: they cannot be
steered apart), the quantity the planner warns on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import xarray as xr

from ...speedmap_format import read_speed_map

__all__ = ["SpeedTable", "stack_speed_maps", "speed_matrix", "heterogeneity_index", "condition", "HETEROGENEITY_WARN_BELOW"]

#: ``heterogeneity_index`` below this triggers a warning: the robots' speed maps are so nearly
#: proportional that separating them needs gross travel of order 1/index times the net
#: displacement (and small speed-map errors are amplified by the same factor).
HETEROGENEITY_WARN_BELOW = 0.02


@dataclass
class SpeedTable:
    """Speed maps stacked on one frequency grid: names, ``f`` (K,) Hz, ``U`` (n, K) m/s, ``E`` (n, K)
    error estimates in m/s (NaN where a map carries none), and notes on what stacking did."""

    names: list[str]
    f: np.ndarray
    U: np.ndarray
    E: np.ndarray
    notes: list[str]


def stack_speed_maps(speed_maps: Sequence[xr.DataArray]) -> SpeedTable:
    """Stack speed maps (and their error estimates) on one frequency grid.

    Maps on different grids are linearly interpolated onto the union of their grid points inside
    the common range (a note says so; an error estimate is interpolated the same way); no overlap,
    duplicate names, wrong dims or all-NaN maps raise ValueError. Frequencies where any speed is
    NaN are dropped (noted).
    """
    maps = list(speed_maps)
    if not maps:
        raise ValueError("plan_motion needs at least one speed map")
    data = [read_speed_map(da, i) for i, da in enumerate(maps)]
    names = [d.robot for d in data]
    notes: list[str] = []
    if len(set(names)) != len(names):
        raise ValueError(f"robot names in the speed maps must be unique, got {names}")
    grids = [d.frequencies_Hz for d in data]
    same = all(g.shape == grids[0].shape and np.allclose(g, grids[0], rtol=1e-12, atol=0) for g in grids)
    if same:
        f = grids[0]
        U = np.vstack([d.speeds_m_s for d in data])
        E = np.vstack([d.errors_m_s for d in data])
    else:
        lo, hi = max(g[0] for g in grids), min(g[-1] for g in grids)
        if lo > hi:
            raise ValueError(
                "speed maps do not share a frequency range: "
                + ", ".join(f"{n} {g[0]:g}-{g[-1]:g} Hz" for n, g in zip(names, grids))
            )
        f = np.unique(np.concatenate([g[(g >= lo) & (g <= hi)] for g in grids]))
        U = np.vstack([np.interp(f, d.frequencies_Hz, d.speeds_m_s) for d in data])
        E = np.vstack([np.interp(f, d.frequencies_Hz, d.errors_m_s) for d in data])
        notes.append(
            f"speed maps were on different frequency grids; interpolated linearly onto {f.size} points "
            f"in their common range {lo:g}-{hi:g} Hz"
        )
    bad = ~np.all(np.isfinite(U), axis=0)
    if bad.any():
        notes.append(f"dropped {int(bad.sum())} frequencies where a speed map is NaN: {np.round(f[bad], 4).tolist()}")
        f, U, E = f[~bad], U[:, ~bad], E[:, ~bad]
    if f.size == 0:
        raise ValueError("no frequency has a finite speed for every robot")
    return SpeedTable(names, f, U, E, notes)


def speed_matrix(speed_maps: Sequence[xr.DataArray]) -> tuple[list[str], np.ndarray, np.ndarray, list[str]]:
    """Stack speed maps on one frequency grid: ``(names, frequencies_Hz (K,), U (n_robots, K) in m/s,
    notes)``; see :func:`stack_speed_maps` (which also stacks the error estimates)."""
    t = stack_speed_maps(speed_maps)
    return t.names, t.f, t.U, t.notes


def heterogeneity_index(speed_maps: Sequence[xr.DataArray] | np.ndarray) -> float:
    """How different the robots' speed maps are, in [0, 1]; 0 means they cannot be separated.

    Let ``W`` be the (n_robots, K) speed matrix with each row divided by that robot's largest
    ``|U_i(f)|`` (so all robots count equally whatever their speed). The index is the smallest
    singular value of ``W / sqrt(K)``: the ``1/sqrt(K)`` makes it independent of how finely the
    grid samples the same curves (it is the smallest singular value of the RMS-normalised
    matrix), and it is at most 1. It is 0 when some combination of robots' speeds vanishes at
    every frequency (e.g. two robots with proportional speed maps), in which case some relative
    displacement can never be produced. A small index means separating the robots needs gross
    travel ~ 1/index times the net displacement and amplifies speed-map errors by the same factor;
    :data:`HETEROGENEITY_WARN_BELOW` is the warning threshold. For ``n_robots > K`` it is 0.

    Accepts a list of speed maps or a ready (n_robots, K) array (m/s).
    """
    U = speed_matrix(speed_maps)[2] if not isinstance(speed_maps, np.ndarray) else np.asarray(speed_maps, float)
    n, K = U.shape
    if n > K:
        return 0.0
    m = np.abs(U).max(axis=1, keepdims=True)
    W = np.divide(U, m, out=np.zeros_like(U), where=m > 0)
    return float(np.linalg.svd(W / math.sqrt(K), compute_uv=False)[-1])


def condition(U: np.ndarray) -> float:
    """sigma_max / sigma_min of the row-normalised speed matrix (inf when singular)."""
    m = np.abs(U).max(axis=1, keepdims=True)
    W = np.divide(U, m, out=np.zeros_like(U), where=m > 0)
    s = np.linalg.svd(W, compute_uv=False)
    if U.shape[0] > U.shape[1] or s[-1] <= s[0] * 1e-15:
        return math.inf
    return float(s[0] / s[-1])


