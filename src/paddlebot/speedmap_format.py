"""The speed-map data format, written and read in this one place.

A speed map is an ``xarray.DataArray`` named ``mean_speed``: dim and coordinate ``frequency`` (Hz,
positive, distinct), values the steady mean speed along the robot's forward axis (m/s, signed),
``attrs["robot"]`` the robot's name and ``attrs["units"] = "m/s"``, and optionally a coordinate
``mean_speed_error`` along ``frequency``: the solver's error estimate of each speed (m/s, >= 0;
NaN where unknown). Producers (the speed-map cache, synthetic maps, plan requests) build it with
:func:`make_speed_map`; consumers (the planner, plans, figures) read it with :func:`read_speed_map`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import xarray as xr

__all__ = ["make_speed_map", "read_speed_map", "speed_map_name", "SpeedMapData", "SpeedMapFn", "as_speed_map", "crossings"]

NAME = "mean_speed"
DIM = "frequency"
ERROR = "mean_speed_error"

#: ``fn(robot_config_path, frequencies_Hz[, field])`` -> that robot's speed map (plan requests, closed loop).
SpeedMapFn = Callable[..., xr.DataArray]


class SpeedMapData(NamedTuple):
    """A speed map read back: robot name, frequencies (Hz, ascending), speeds and their error
    estimates (m/s; NaN where the map carries none)."""

    robot: str
    frequencies_Hz: np.ndarray
    speeds_m_s: np.ndarray
    errors_m_s: np.ndarray


def make_speed_map(robot: str, frequencies_Hz: Sequence[float], speeds_m_s: Sequence[float],
                   errors_m_s: Sequence[float] | None = None, **attrs: Any) -> xr.DataArray:
    """A speed map of ``robot``: speeds (m/s) at ``frequencies_Hz`` (Hz), with their error estimates
    (m/s) when given; extra ``attrs`` are kept."""
    f = np.asarray(frequencies_Hz, dtype=float)
    u = np.asarray(speeds_m_s, dtype=float)
    if f.ndim != 1 or u.shape != f.shape:
        raise ValueError(f"frequencies ({f.shape}) and speeds ({u.shape}) must be 1-D of equal length")
    coords: dict[str, Any] = {DIM: (DIM, f, {"units": "Hz", "long_name": "drive frequency"})}
    if errors_m_s is not None:
        err = np.asarray(errors_m_s, dtype=float)
        if err.shape != f.shape:
            raise ValueError(f"errors ({err.shape}) and frequencies ({f.shape}) must have equal length")
        coords[ERROR] = (DIM, err, {"units": "m/s", "long_name": "estimated error of the mean speed"})
    return xr.DataArray(
        u, dims=(DIM,), coords=coords,
        name=NAME, attrs={"units": "m/s", "long_name": "steady mean speed along the robot's forward axis",
                          **attrs, "robot": str(robot)},
    )


def speed_map_name(da: xr.DataArray, index: int) -> str:
    """The robot a map belongs to: ``attrs["robot"]``, else its name, else ``robot<index + 1>``."""
    if "robot" in da.attrs:
        return str(da.attrs["robot"])
    return str(da.name) if da.name not in (None, NAME) else f"robot{index + 1}"


def read_speed_map(da: Any, index: int = 0) -> SpeedMapData:
    """Check a speed map and return its :class:`SpeedMapData`, sorted by frequency.

    Raises ValueError naming the map for a wrong type or dims, non-positive or repeated
    frequencies, or a map that is all NaN.
    """
    if not isinstance(da, xr.DataArray) or da.dims != (DIM,) or DIM not in da.coords:
        raise ValueError(
            f"speed map {index} must be an xarray.DataArray with dims ('{DIM}',) and a '{DIM}' "
            f"coordinate in Hz; got {type(da).__name__} with dims {getattr(da, 'dims', None)}"
        )
    name = speed_map_name(da, index)
    g = np.asarray(da[DIM].values, dtype=float)
    v = np.asarray(da.values, dtype=float)
    order = np.argsort(g)
    g, v = g[order], v[order]
    if np.any(~np.isfinite(g)) or np.any(g <= 0) or np.any(np.diff(g) <= 0):
        raise ValueError(f"{name}: speed-map frequencies must be finite, positive and distinct")
    if not np.isfinite(v).any():
        raise ValueError(f"{name}: speed map is all NaN")
    err = np.asarray(da[ERROR].values, dtype=float)[order] if ERROR in da.coords else np.full(g.shape, np.nan)
    return SpeedMapData(name, g, v, err)


def crossings(f: np.ndarray, a: np.ndarray, b: np.ndarray) -> list[float]:
    """Frequencies (Hz, log-interpolated) where curves a and b cross."""
    d = a - b
    out = []
    for i in range(len(f) - 1):
        if np.isfinite(d[i]) and np.isfinite(d[i + 1]) and d[i] * d[i + 1] < 0:
            w = d[i] / (d[i] - d[i + 1])
            out.append(float(np.exp(np.log(f[i]) + w * (np.log(f[i + 1]) - np.log(f[i])))))
    return out


def as_speed_map(da: Any, name: str, config: Path, freqs: np.ndarray) -> xr.DataArray:
    """``da`` (a speed map from ``speed_map_fn(config, ...)``) checked and relabelled as robot ``name``
    with its ``config`` recorded."""
    try:
        m = read_speed_map(da)
    except ValueError as err:
        raise ValueError(f"speed_map_fn({config}): {err}") from None
    attrs = {k: v for k, v in da.attrs.items() if k not in ("robot", "units", "long_name")}
    errors = m.errors_m_s if np.isfinite(m.errors_m_s).any() else None
    return make_speed_map(name, m.frequencies_Hz, m.speeds_m_s, errors, **{**attrs, "config": str(config)})
