"""paddlebot: simulate magnetic paddle microrobots and plan independent control of several."""

from ._version import MODEL_REVISION, VERSION_STAMP, __version__
from .configfiles import load_config, load_robot
from .params import Body, Cilium, ConfigError, Disk, Field, Fluid, Robot, SolverSettings

__all__ = [
    "__version__", "MODEL_REVISION", "VERSION_STAMP", "Robot", "Fluid", "Cilium", "Disk", "Body", "Field",
    "SolverSettings", "ConfigError", "load_robot", "load_config", "simulate", "steady_state", "mean_speed",
    "SimulationError",
]

# The simulator (numba, xarray) is imported on first use, so that `import paddlebot` and
# `paddlebot --help` stay light. Its module is `paddlebot.simulation`; these names are its functions.
_FROM_SIMULATION = ("simulate", "steady_state", "mean_speed", "SimulationError")


def __getattr__(name: str):
    if name in _FROM_SIMULATION:
        import importlib

        module = importlib.import_module(".simulation", __name__)
        for n in _FROM_SIMULATION:
            globals()[n] = getattr(module, n)
        return globals()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
