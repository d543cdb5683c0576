"""The robots' speed maps side by side: one speed matrix on one drive grid, and how separable it is.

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

from ...speedmap_format import SpeedSurface, read_speed_surface

__all__ = ["SpeedTable", "stack_speed_maps", "speed_matrix", "heterogeneity_index", "condition", "HETEROGENEITY_WARN_BELOW"]

#: ``heterogeneity_index`` below this triggers a warning: the robots' speed maps are so nearly
#: proportional that separating them needs gross travel of order 1/index times the net
#: displacement (and small speed-map errors are amplified by the same factor).
HETEROGENEITY_WARN_BELOW = 0.02


@dataclass
class SpeedTable:
    """Speed maps stacked on one drive grid: names, the columns' frequencies ``f`` (K,) Hz, amplitudes
    ``B`` (K,) T and duties ``D`` (K,) (NaN for frequency maps, which do not say: the planner's
    drive), ``U`` (n, K) m/s, ``E`` (n, K) error estimates in m/s (NaN where a map carries none), and
    notes on what stacking did. A frequency map has one column per frequency; a speed surface one per
    (frequency, amplitude, duty), frequency fastest (speedmap_format)."""

    names: list[str]
    f: np.ndarray
    U: np.ndarray
    E: np.ndarray
    notes: list[str]
    B: np.ndarray | None = None
    D: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.B is None:
            self.B = np.full(self.f.shape, np.nan)
        if self.D is None:
            self.D = np.full(self.f.shape, np.nan)


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    if a.shape != b.shape:
        return False
    nan_a, nan_b = ~np.isfinite(a), ~np.isfinite(b)
    return bool(np.array_equal(nan_a, nan_b) and np.allclose(a[~nan_a], b[~nan_b], rtol=1e-12, atol=0))


def stack_speed_maps(speed_maps: Sequence[xr.DataArray]) -> SpeedTable:
    """Stack speed maps or surfaces (and their error estimates) on one drive grid.

    Maps on different frequency grids are linearly interpolated onto the union of their grid points
    inside the common range (a note says so; an error estimate is interpolated the same way);
    surfaces must share their amplitudes and duties. No overlap, duplicate names, different
    amplitude/duty grids, wrong dims or all-NaN maps raise ValueError. Columns where any speed is NaN
    are dropped (noted).
    """
    maps = list(speed_maps)
    if not maps:
        raise ValueError("plan_motion needs at least one speed map")
    data = [read_speed_surface(da, i) for i, da in enumerate(maps)]
    names = [d.robot for d in data]
    notes: list[str] = []
    if len(set(names)) != len(names):
        raise ValueError(f"robot names in the speed maps must be unique, got {names}")
    for d in data[1:]:
        if not (_same(d.amplitudes_T, data[0].amplitudes_T) and _same(d.duties, data[0].duties)):
            raise ValueError(f"speed surfaces of {data[0].robot} and {d.robot} have different amplitude or duty grids "
                             f"({data[0].amplitudes_T.tolist()} T x {data[0].duties.tolist()} vs "
                             f"{d.amplitudes_T.tolist()} T x {d.duties.tolist()}): compute them on one drive grid")
    grids = [d.frequencies_Hz for d in data]
    same = all(g.shape == grids[0].shape and np.allclose(g, grids[0], rtol=1e-12, atol=0) for g in grids)
    if same:
        f = grids[0]
        U = np.stack([d.speeds_m_s for d in data])
        E = np.stack([d.errors_m_s for d in data])
    else:
        lo, hi = max(g[0] for g in grids), min(g[-1] for g in grids)
        if lo > hi:
            raise ValueError(
                "speed maps do not share a frequency range: "
                + ", ".join(f"{n} {g[0]:g}-{g[-1]:g} Hz" for n, g in zip(names, grids))
            )
        f = np.unique(np.concatenate([g[(g >= lo) & (g <= hi)] for g in grids]))

        def on_f(d: SpeedSurface, v: np.ndarray) -> np.ndarray:
            return np.array([[np.interp(f, d.frequencies_Hz, row) for row in plane] for plane in v])
        U = np.stack([on_f(d, d.speeds_m_s) for d in data])
        E = np.stack([on_f(d, d.errors_m_s) for d in data])
        notes.append(
            f"speed maps were on different frequency grids; interpolated linearly onto {f.size} points "
            f"in their common range {lo:g}-{hi:g} Hz"
        )
    ref = data[0]._replace(frequencies_Hz=f, speeds_m_s=U[0])
    fc, Bc, Dc, _, _ = ref.columns()
    n = len(data)
    U, E = U.reshape(n, -1), E.reshape(n, -1)
    bad = ~np.all(np.isfinite(U), axis=0)
    if bad.any():
        what = "frequencies" if fc.size == f.size else "drive points"
        notes.append(f"dropped {int(bad.sum())} {what} where a speed map is NaN: {np.round(fc[bad], 4).tolist()}"
                     + ("" if fc.size == f.size else " Hz"))
        fc, Bc, Dc, U, E = fc[~bad], Bc[~bad], Dc[~bad], U[:, ~bad], E[:, ~bad]
    if fc.size == 0:
        raise ValueError("no frequency has a finite speed for every robot")
    return SpeedTable(names, fc, U, E, notes, Bc, Dc)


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


