"""Speed maps U_i(f): steady mean speed of a robot versus drive frequency, cached on disk.

A speed map is a one-axis sweep over ``field.frequency_Hz`` run by the sweep engine
(:func:`paddlebot.studies.engine.run_batch`) into a store inside the cache directory, keyed by a
SHA-256 of the canonical JSON of (robot, field without its frequency, solver settings, package
version, frequency grid). A complete cached map is returned without computing anything; a partial one
(an interrupted run) resumes, computing only its missing points. :func:`speed_maps` runs the
points of several robots as one parallel batch: on a given dask client or scheduler, else on the
solver's process pool (one worker per core, ``workers``; :mod:`paddlebot.solver.batch`).

Cache directory: ``cache_dir`` argument, else ``$PADDLEBOT_CACHE_DIR``, else ``~/.cache/paddlebot``;
maps live in ``<cache>/speedmaps/<key>.zarr``. The DataArray format is
:mod:`paddlebot.speedmap_format`'s.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from paddlebot._version import VERSION_STAMP
from paddlebot.params import Field, Robot, SolverSettings, set_dotted
from paddlebot.speedmap_format import make_speed_map
from paddlebot.studies.engine import run_batch
from paddlebot.studies.spec import SweepSpec, hydro_data_key, json_sha256

__all__ = ["speed_map", "speed_maps", "speed_map_key", "default_cache_dir", "SpeedMapError"]

_KEY_FORMAT = "paddlebot-speedmap/1"


class SpeedMapError(RuntimeError):
    """Some points of a speed map failed; the message names the robot, frequency and error."""

    def __init__(self, message: str, failures: list[tuple[str, float, str]]):
        super().__init__(message)
        self.failures = failures  # (robot name, frequency Hz, error message)


def default_cache_dir() -> Path:
    """``$PADDLEBOT_CACHE_DIR`` if set, else ``~/.cache/paddlebot``."""
    env = os.environ.get("PADDLEBOT_CACHE_DIR")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "paddlebot"


def _frequencies(frequencies: Sequence[float] | np.ndarray) -> list[float]:
    freqs = [float(f) for f in np.asarray(frequencies, dtype=float).ravel()]
    if not freqs:
        raise ValueError("speed map needs at least one frequency")
    if any(not np.isfinite(f) or f <= 0 for f in freqs):
        raise ValueError(f"frequencies must be finite and > 0 Hz, got {freqs}")
    if len(set(freqs)) != len(freqs):
        raise ValueError("frequencies must be unique")
    return freqs


def speed_map_key(robot: Robot, frequencies: Sequence[float], field: Field | None = None,
                  settings: SolverSettings | None = None) -> str:
    """The cache key: SHA-256 of the canonical JSON of robot, field (without frequency), solver
    settings, package version and frequency grid."""
    field = field or Field()
    settings = settings or SolverSettings()
    fd = field.model_dump(mode="json")
    fd.pop("frequency_Hz", None)
    doc = {
        "format": _KEY_FORMAT,
        "robot": robot.model_dump(mode="json"),
        "field": fd,
        "solver": settings.model_dump(mode="json"),
        "paddlebot_version": VERSION_STAMP,
        "frequencies_Hz": _frequencies(frequencies),
        **hydro_data_key([robot.hydrodynamics.model]),
    }
    return json_sha256(doc)


def _safe(name: str) -> str:
    s = re.sub(r"[^A-Za-z0-9_.\-]", "_", name).lstrip("._-")
    return s[:60] or "robot"


def speed_maps(
    robots: Sequence[Robot],
    frequencies: Sequence[float] | np.ndarray,
    field: Field | None = None,
    settings: SolverSettings | None = None,
    cache_dir: str | Path | None = None,
    client: Any = None,
    point_fn: Callable[..., Any] | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = False,
    retry_failed: bool = False,
) -> list[xr.DataArray]:
    """Speed maps of several robots at the same frequencies, computed as one parallel batch.

    Returns one DataArray per robot (see :func:`speed_map`). Cached maps are not recomputed;
    missing points of all robots go to the cluster together. If any point fails, the rest are
    still computed and stored, then :class:`SpeedMapError` is raised naming each failed robot
    and frequency (failed points stay cached as failed; ``retry_failed=True`` recomputes them).
    """
    field = field or Field()
    settings = settings or SolverSettings()
    freqs = _frequencies(frequencies)
    # the swept axis overrides the field's own frequency: pin it so it cannot split the cache
    field = set_dotted(field, "frequency_Hz", freqs[0])
    root = Path(cache_dir).expanduser() if cache_dir is not None else default_cache_dir()
    sweeps, keys = [], []
    for robot in robots:
        key = speed_map_key(robot, freqs, field, settings)
        spec = SweepSpec(
            name=f"speedmap-{_safe(robot.name)}", mode="grid", robot=robot, field=field, solver=settings,
            axes={"field.frequency_Hz": freqs},
        )
        sweeps.append((spec, root / "speedmaps" / f"{key}.zarr"))
        keys.append(key)
    if client is None and not scheduler:
        client = "processes"  # the solver's process pool: a local dask cluster's start costs more than a map
    datasets = run_batch(sweeps, client=client, scheduler=scheduler, workers=workers, point_fn=point_fn,
                         progress=progress, label="speed maps", retry_failed=retry_failed)

    maps, failures = [], []
    for robot, ds, key, (_, store) in zip(robots, datasets, keys, sweeps):
        for f, st, err in zip(freqs, ds.status.values, ds.error.values):
            if st != "ok":
                failures.append((robot.name, f, str(err) or str(st)))
        maps.append(make_speed_map(robot.name, freqs, ds["mean_speed"].values, ds["mean_speed_error"].values,
                                   cache_key=key, store=str(store), paddlebot_version=VERSION_STAMP))
    if failures:
        lines = [f"robot {r!r} at f = {f:g} Hz: {e}" for r, f, e in failures]
        raise SpeedMapError(
            f"{len(failures)} speed-map point(s) failed (the other points are computed and cached): "
            + "; ".join(lines),
            failures,
        )
    return maps


def speed_map(
    robot: Robot,
    frequencies: Sequence[float] | np.ndarray,
    field: Field | None = None,
    settings: SolverSettings | None = None,
    cache_dir: str | Path | None = None,
    client: Any = None,
    point_fn: Callable[..., Any] | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = False,
    retry_failed: bool = False,
) -> xr.DataArray:
    """Steady mean speed of ``robot`` at each drive frequency (the field's own frequency is
    ignored): DataArray ``mean_speed`` (m/s) with dim/coordinate ``frequency`` (Hz), attrs
    ``robot`` (name), ``cache_key``, ``store``. Cached on disk; see the module docstring."""
    return speed_maps(
        [robot], frequencies, field=field, settings=settings, cache_dir=cache_dir, client=client,
        point_fn=point_fn, scheduler=scheduler, workers=workers, progress=progress, retry_failed=retry_failed,
    )[0]
