"""Parameter sweeps and speed maps (parallel on dask.distributed, resumable stores)."""

from paddlebot.studies.speedmap import SpeedMapError, speed_map, speed_map_key, speed_maps
from paddlebot.studies.sweep import (
    StoreMismatchError,
    SweepSpec,
    SweepSpecError,
    SyntheticPoint,
    load_sweep,
    run_sweep,
    sweep_command,
)

__all__ = [
    "SweepSpec",
    "SweepSpecError",
    "StoreMismatchError",
    "run_sweep",
    "load_sweep",
    "sweep_command",
    "SyntheticPoint",
    "speed_map",
    "speed_maps",
    "speed_map_key",
    "SpeedMapError",
]
