"""Speed maps under the field a coil system really makes, and how far they move from the ideal's.

:func:`realized_field` is the :class:`paddlebot.params.Field` a robot at a position feels on one
axis: the square wave that axis's driver realizes (drive), scaled by the along-axis field
per ampere at the robot (coils.field). Speed maps of it are ordinary cached speed maps
(studies.speedmap): the driver is part of the field, so of the cache key.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
import xarray as xr

from ..params import Field, Robot, SolverSettings
from ..speedmap_format import read_speed_map
from ..studies.speedmap import speed_maps
from .config import AXES, CoilSystem
from .field import amplitude_factor

__all__ = ["realized_field", "coil_speed_maps", "first_departure", "DEPARTURE_FLOOR"]

#: Where the ideal map is below this fraction of its largest |U| (near a sign change) a relative
#: difference means nothing; such points are not counted as departures.
DEPARTURE_FLOOR = 0.05


def realized_field(system: CoilSystem, axis: str, frequency_Hz: float, amplitude_T: float,
                   position_m: Sequence[float] | None = None) -> Field:
    """The field a robot at ``position_m`` (None: the centre) feels on ``axis`` when the drivers
    are commanded for ``amplitude_T`` at the centre."""
    a = axis.strip("+-")
    k0 = system.centre_T_per_A[a]
    factor = 1.0
    if position_m is not None:

        factor = float(amplitude_factor(system, a, np.asarray(position_m, float).reshape(1, 3))[0])
    return Field(waveform="square", amplitude_T=amplitude_T * factor, frequency_Hz=frequency_Hz,
                 driver=system.driver(a, tesla_per_amp=k0 * factor))


def coil_speed_maps(robots: Sequence[Robot], system: CoilSystem, frequencies_Hz: Sequence[float],
                    amplitude_T: float, axes: Sequence[str] = AXES, settings: SolverSettings | None = None,
                    **kw: Any) -> dict[str, list[xr.DataArray]]:
    """Per axis, the robots' speed maps under that axis's realized wave at the centre (cached)."""

    out = {}
    for a in axes:
        f = realized_field(system, a, float(frequencies_Hz[0]), amplitude_T)
        out[a] = speed_maps(robots, frequencies_Hz, field=f, settings=settings, **kw)
    return out


def first_departure(ideal: xr.DataArray, realized: xr.DataArray, threshold: float = 0.05) -> dict[str, Any]:
    """The lowest frequency where the realized map differs from the ideal by more than ``threshold``
    of the ideal speed (points where |U_ideal| < DEPARTURE_FLOOR max |U_ideal| skipped), and the
    relative difference at each frequency."""
    a, b = read_speed_map(ideal), read_speed_map(realized)
    f = a.frequencies_Hz
    ub = np.interp(f, b.frequencies_Hz, b.speeds_m_s)
    scale = np.max(np.abs(a.speeds_m_s))
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(np.abs(a.speeds_m_s) >= DEPARTURE_FLOOR * scale, (ub - a.speeds_m_s) / np.abs(a.speeds_m_s), np.nan)
    over = np.flatnonzero(np.abs(np.nan_to_num(rel)) > threshold)
    return {"robot": a.robot, "frequencies_Hz": f, "relative_difference": rel,
            "first_Hz": float(f[over[0]]) if over.size else None,
            "last_within_Hz": float(f[over[0] - 1]) if over.size and over[0] > 0 else (None if over.size else float(f[-1]))}
