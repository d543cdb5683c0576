"""Parameter sweeps and speed maps (parallel on dask.distributed, resumable stores)."""

from paddlebot.studies.spec import SweepSpec, SweepSpecError
from paddlebot.studies.speedmap import (
    SpeedMapError,
    speed_map,
    speed_map_key,
    speed_maps,
)
from paddlebot.studies.store import (
    StoreError,
    StoreLockedError,
    StoreMismatchError,
    StoreRepairWarning,
)
from paddlebot.studies.sweep import load_sweep, run_sweep

__all__ = [
    "SweepSpec",
    "SweepSpecError",
    "StoreError",
    "StoreMismatchError",
    "StoreLockedError",
    "StoreRepairWarning",
    "run_sweep",
    "load_sweep",
    "speed_map",
    "speed_maps",
    "speed_map_key",
    "SpeedMapError",
]
