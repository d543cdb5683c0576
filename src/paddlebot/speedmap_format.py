"""The speed-map data format, written and read in this one place.

A speed map is an ``xarray.DataArray`` named ``mean_speed``: dim and coordinate ``frequency`` (Hz,
positive, distinct), values the steady mean speed along the robot's forward axis (m/s, signed),
``attrs["robot"]`` the robot's name and ``attrs["units"] = "m/s"``, and optionally a coordinate
``mean_speed_error`` along ``frequency``: the solver's error estimate of each speed (m/s, >= 0;
NaN where unknown). Producers (the speed-map cache, synthetic maps, plan requests) build it with
:func:`make_speed_map`; consumers (the planner, plans, figures) read it with :func:`read_speed_map`.

A *speed surface* is the same DataArray over more of the drive: dims ``("duty", "amplitude",
"frequency")`` with coordinates ``duty`` (fraction of the square wave's period at +B0) and
``amplitude`` (T) besides ``frequency``, and ``mean_speed_error`` on the same dims. It is built
with :func:`make_speed_surface` (or :func:`stack_drive_maps` from one frequency map per
(amplitude, duty)) and read with :func:`read_speed_surface`, which also reads a frequency map (as a
surface with one amplitude and one duty, unknown unless given). Its *columns* are the drive points
(frequency, amplitude, duty) in the canonical order, frequency fastest: what the planner chooses
among. A consumer that only knows frequency maps (the closed loop's estimator) gets a ValueError
from :func:`read_speed_map` naming the surface's dims.
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import xarray as xr

__all__ = ["make_speed_map", "read_speed_map", "speed_map_name", "SpeedMapData", "SpeedMapFn", "as_speed_map", "crossings",
           "make_speed_surface", "read_speed_surface", "stack_drive_maps", "SpeedSurface", "is_surface", "DRIVE_RTOL",
           "drive_columns", "write_speed_maps_csv", "DUTY_RANGE", "drive_grid_shape", "drive_problem"]

NAME = "mean_speed"
DIM = "frequency"
ERROR = "mean_speed_error"
AMPLITUDE = "amplitude"
DUTY = "duty"
#: A speed surface's dims, in this canonical order (frequency varies fastest in its columns).
SURFACE_DIMS = (DUTY, AMPLITUDE, DIM)
#: Two drive values within this relative distance are the same grid value (phase vs surface slice).
DRIVE_RTOL = 1e-9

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


def read_speed_map(da: Any, index: int = 0, allow_nan: bool = False) -> SpeedMapData:
    """Check a speed map and return its :class:`SpeedMapData`, sorted by frequency.

    Raises ValueError naming the map for a wrong type or dims, non-positive or repeated
    frequencies, or a map that is all NaN (unless ``allow_nan``: a writer's input).
    """
    if is_surface(da):
        raise ValueError(f"speed map {index} ({speed_map_name(da, index)}) is a speed surface over {da.dims}: this "
                         f"needs a frequency-only map (one amplitude and duty; select a slice with .sel)")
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
    if not allow_nan and not np.isfinite(v).any():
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


def as_speed_map(da: Any, name: str, config: Path, freqs: np.ndarray, allow_nan: bool = False) -> xr.DataArray:
    """``da`` (a speed map from ``speed_map_fn(config, ...)``) checked and relabelled as robot ``name``
    with its ``config`` recorded (``allow_nan``: a slice of a speed surface, which may be all NaN)."""
    try:
        m = read_speed_map(da, allow_nan=allow_nan)
    except ValueError as err:
        raise ValueError(f"speed_map_fn({config}): {err}") from None
    attrs = {k: v for k, v in da.attrs.items() if k not in ("robot", "units", "long_name")}
    errors = m.errors_m_s if np.isfinite(m.errors_m_s).any() else None
    return make_speed_map(name, m.frequencies_Hz, m.speeds_m_s, errors, **{**attrs, "config": str(config)})


# ---------------------------------------------------------------------------- speed surfaces
class SpeedSurface(NamedTuple):
    """A speed surface read back: robot name, the grid (frequencies Hz ascending, amplitudes T and
    duties, each ascending; NaN for a frequency map's unknown amplitude/duty), speeds and error
    estimates (m/s) shaped (n_duty, n_amplitude, n_frequency)."""

    robot: str
    frequencies_Hz: np.ndarray
    amplitudes_T: np.ndarray
    duties: np.ndarray
    speeds_m_s: np.ndarray
    errors_m_s: np.ndarray

    def columns(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The drive points flattened (:func:`drive_columns`): (f Hz, B T, duty, U m/s, error m/s), each (K,)."""
        F, B, D = drive_columns(self.frequencies_Hz, self.amplitudes_T, self.duties)
        return F, B, D, self.speeds_m_s.ravel(), self.errors_m_s.ravel()

    def slice_index(self, amplitude_T: float, duty: float) -> tuple[int, int] | None:
        """(duty index, amplitude index) of the slice at this drive (within DRIVE_RTOL; an unknown
        amplitude or duty matches any value); None when the surface has no such slice."""
        def find(grid: np.ndarray, v: float) -> int | None:
            if grid.size == 1 and not np.isfinite(grid[0]):
                return 0
            hit = np.flatnonzero(np.abs(grid - v) <= DRIVE_RTOL * max(abs(v), 1e-300))
            return int(hit[0]) if hit.size else None
        a, d = find(self.amplitudes_T, amplitude_T), find(self.duties, duty)
        return None if a is None or d is None else (d, a)


def drive_columns(frequencies_Hz: Any, amplitudes_T: Any, duties: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The drive points of a (duty, amplitude, frequency) grid as flat columns, frequency fastest:
    (f Hz, B T, duty), each (n_duty * n_amplitude * n_frequency,). The one column order of speed
    surfaces, plan tables and design batches."""
    D, B, F = np.meshgrid(np.asarray(duties, float), np.asarray(amplitudes_T, float),
                          np.asarray(frequencies_Hz, float), indexing="ij")
    return F.ravel(), B.ravel(), D.ravel()


def is_surface(da: Any) -> bool:
    """True for a speed surface (a DataArray with an ``amplitude`` or ``duty`` dim)."""
    return isinstance(da, xr.DataArray) and (AMPLITUDE in da.dims or DUTY in da.dims)


def make_speed_surface(robot: str, frequencies_Hz: Sequence[float], amplitudes_T: Sequence[float],
                       duties: Sequence[float], speeds_m_s: Any, errors_m_s: Any = None, **attrs: Any) -> xr.DataArray:
    """A speed surface of ``robot``: speeds (m/s) shaped (n_duty, n_amplitude, n_frequency) on the
    grid ``duties`` x ``amplitudes_T`` (T) x ``frequencies_Hz`` (Hz), with error estimates (m/s) when
    given; extra ``attrs`` are kept."""
    f, a, d = (np.asarray(x, dtype=float).reshape(-1) for x in (frequencies_Hz, amplitudes_T, duties))
    u = np.asarray(speeds_m_s, dtype=float)
    shape = (d.size, a.size, f.size)
    if u.shape != shape:
        raise ValueError(f"speeds {u.shape} must be shaped (duty, amplitude, frequency) = {shape}")
    coords: dict[str, Any] = {
        DIM: (DIM, f, {"units": "Hz", "long_name": "drive frequency"}),
        AMPLITUDE: (AMPLITUDE, a, {"units": "T", "long_name": "field amplitude B0"}),
        DUTY: (DUTY, d, {"units": "1", "long_name": "square wave: fraction of the period at +B0"}),
    }
    if errors_m_s is not None:
        err = np.asarray(errors_m_s, dtype=float)
        if err.shape != shape:
            raise ValueError(f"errors {err.shape} must be shaped like the speeds {shape}")
        coords[ERROR] = (SURFACE_DIMS, err, {"units": "m/s", "long_name": "estimated error of the mean speed"})
    return xr.DataArray(u, dims=SURFACE_DIMS, coords=coords, name=NAME,
                        attrs={"units": "m/s", "long_name": "steady mean speed along the robot's forward axis",
                               **attrs, "robot": str(robot)})


def stack_drive_maps(robot: str, amplitudes_T: Sequence[float], duties: Sequence[float],
                     maps: Sequence[Sequence[xr.DataArray]], **attrs: Any) -> xr.DataArray:
    """The surface of ``robot`` from frequency maps ``maps[d][a]`` (one per duty and amplitude, all on
    one frequency grid); a map may be all NaN (a drive the plan may not use), not all of them."""
    data = [[read_speed_map(m, i, allow_nan=True) for i, m in enumerate(row)] for row in maps]
    if not any(np.isfinite(m.speeds_m_s).any() for row in data for m in row):
        raise ValueError(f"{robot}: speed surface is all NaN")
    f = data[0][0].frequencies_Hz
    for row in data:
        for m in row:
            if m.frequencies_Hz.shape != f.shape or not np.allclose(m.frequencies_Hz, f, rtol=1e-12, atol=0):
                raise ValueError(f"{robot}: the maps of a speed surface must share one frequency grid")
    U = np.array([[m.speeds_m_s for m in row] for row in data])
    E = np.array([[m.errors_m_s for m in row] for row in data])
    return make_speed_surface(robot, f, amplitudes_T, duties, U, E if np.isfinite(E).any() else None, **attrs)


def read_speed_surface(da: Any, index: int = 0, allow_nan: bool = False) -> SpeedSurface:
    """Check a speed surface (or a frequency map: one slice, amplitude and duty NaN unless the map has
    scalar ``amplitude`` / ``duty`` coordinates) and return its :class:`SpeedSurface`, each axis sorted.

    Raises ValueError naming the map for wrong dims, non-positive or repeated grid values, or all NaN.
    """
    if not is_surface(da):
        m = read_speed_map(da, index, allow_nan)
        amp = float(da.coords[AMPLITUDE]) if AMPLITUDE in da.coords else np.nan
        duty = float(da.coords[DUTY]) if DUTY in da.coords else np.nan
        return SpeedSurface(m.robot, m.frequencies_Hz, np.array([amp]), np.array([duty]),
                            m.speeds_m_s[None, None, :], m.errors_m_s[None, None, :])
    name = speed_map_name(da, index)
    if set(da.dims) - set(SURFACE_DIMS) or DIM not in da.dims:
        raise ValueError(f"{name}: a speed surface's dims must be a subset of {SURFACE_DIMS} including "
                         f"'{DIM}'; got {da.dims}")
    for d in SURFACE_DIMS:
        if d not in da.dims:
            if d not in da.coords:
                raise ValueError(f"{name}: a speed surface without a '{d}' dim needs a scalar '{d}' coordinate")
            da = da.expand_dims(d)
    da = da.transpose(*SURFACE_DIMS).sortby(list(SURFACE_DIMS))
    f, a, d = (np.asarray(da[k].values, dtype=float) for k in (DIM, AMPLITUDE, DUTY))
    for key, g, lo, hi in ((DIM, f, 0.0, np.inf), (AMPLITUDE, a, 0.0, 1.0), (DUTY, d, 0.0, 1.0)):
        if np.any(~np.isfinite(g)) or np.any(g <= lo) or np.any(g > hi) or np.any(np.diff(g) <= 0):
            raise ValueError(f"{name}: speed-surface {key} values must be finite, distinct and in ({lo:g}, {hi:g}]")
    v = np.asarray(da.values, dtype=float)
    if not allow_nan and not np.isfinite(v).any():
        raise ValueError(f"{name}: speed surface is all NaN")
    err = np.asarray(da[ERROR].values, dtype=float) if ERROR in da.coords else np.full(v.shape, np.nan)
    return SpeedSurface(name, f, a, d, v, err)


def write_speed_maps_csv(maps: Sequence[xr.DataArray], path: str | Path) -> Path:
    """speed_maps.csv: frequency (and, for speed surfaces, amplitude and duty), then each robot's speed
    and its error estimate (m/s; NaN: none)."""
    data = [read_speed_surface(m, i, allow_nan=True) for i, m in enumerate(maps)]
    f = data[0].frequencies_Hz
    surface = any(np.isfinite(d.amplitudes_T).any() or np.isfinite(d.duties).any() for d in data)
    ref = data[0]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["frequency_Hz"] + (["amplitude_T", "duty"] if surface else [])
                   + [c for d in data for c in (f"{d.robot}_m_per_s", f"{d.robot}_error_m_per_s")])
        for di in range(ref.duties.size):
            for ai in range(ref.amplitudes_T.size):
                for k in range(f.size):
                    row = [repr(float(f[k]))] + ([repr(float(ref.amplitudes_T[ai])), repr(float(ref.duties[di]))]
                                                 if surface else [])
                    for d in data:
                        row += [repr(float(np.interp(f[k], d.frequencies_Hz, d.speeds_m_s[di, ai]))),
                                repr(float(np.interp(f[k], d.frequencies_Hz, d.errors_m_s[di, ai])))]
                    w.writerow(row)
    return Path(path)


# ---------------------------------------------------------------------------- the drive a file asks for
#: Duties a drive grid may hold: a square wave's +B0 fraction of the period (params.Field allows
#: 0.01-0.99; below 0.1 a 25 Hz stroke lasts < 4 ms, shorter than the drivers' rise times).
DUTY_RANGE = (0.1, 0.9)

_GRID_KEYS = {"amplitudes_T": ("amplitudes (T)", "[3.5e-3, 7e-3, 14e-3]", "omit it for one amplitude, amplitude_T"),
              "duties": ("duties (the fraction of each period at +B0)", "[0.3, 0.5, 0.7]", "omit it for 50 % duty")}


def drive_grid_shape(table: Any, max_items: int) -> Any:
    """A ``pydantic`` before-check of a table's ``amplitudes_T`` and ``duties``: each a list of 1 to
    ``max_items`` values (raises ValueError naming the key, its value and what is allowed); the
    lists become tuples."""
    if not isinstance(table, dict):
        return table
    table = dict(table)
    for key, (what, example, omit) in _GRID_KEYS.items():
        v = table.get(key)
        if v is None:
            continue
        if not isinstance(v, (list, tuple)):
            example = f"[{v!r}]" if isinstance(v, (int, float)) and not isinstance(v, bool) else example
            got = "a table" if isinstance(v, dict) else repr(v)[:60]
            raise ValueError(f"{key} = {got} must be a list of {what}, e.g. {example}; {omit}")
        if not 1 <= len(v) <= max_items:
            got = f"{key} = []" if not v else f"{key}: {len(v)} values"
            raise ValueError(f"{got}: give 1 to {max_items} {what}; {omit}")
        table[key] = tuple(v)
    return table


def drive_problem(waveform: str, amplitude_T: float, max_amplitude_T: float, amplitudes_T: Sequence[float] | None,
                  duties: Sequence[float] | None) -> str | None:
    """What is wrong with a drive (a plan request's ``[planner]``, a design space's ``[design.drive]``),
    or None: every amplitude (``amplitude_T`` and each ``amplitudes_T`` entry) in (0, max_amplitude_T],
    each duty in :data:`DUTY_RANGE`, none for a sine wave, the grid's values distinct."""
    fmt = lambda g: "[" + ", ".join(f"{x:g}" for x in g) + "]"  # noqa: E731
    grid = f"amplitudes_T = {fmt(amplitudes_T or ())}: entry"
    for label, a in [("amplitude_T =", amplitude_T)] + [(grid, a) for a in amplitudes_T or ()]:
        if not a > 0:
            return f"{label} {a:g} must be > 0 (T)"
        if a > max_amplitude_T:
            return (f"{label} {a:g} exceeds max_amplitude_T = {max_amplitude_T:g} T (the coil system's limit; "
                    f"in T: 7 mT is 7e-3): lower it or raise max_amplitude_T")
    lo, hi = DUTY_RANGE
    bad = [d for d in duties or () if not lo <= d <= hi]
    if bad:
        return f"duties = {fmt(duties or ())}: {bad[0]:g} is outside [{lo:g}, {hi:g}] (the fraction of each period at +B0)"
    if waveform == "sine" and duties not in (None, (0.5,)):
        return f"duties = {fmt(duties or ())}: a sine wave has no duty cycle (omit duties)"
    for key, g in (("amplitudes_T", amplitudes_T), ("duties", duties)):
        if g is not None and len(set(g)) != len(g):
            return f"{key} = {fmt(g)}: values must be distinct"
    return None
