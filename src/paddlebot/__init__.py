"""paddlebot: simulate magnetic paddle microrobots and plan independent control of several."""

from ._version import MODEL_REVISION, VERSION_STAMP, __version__

__all__ = [
    "__version__", "MODEL_REVISION", "VERSION_STAMP", "Robot", "Fluid", "Cilium", "Disk", "Body", "Field",
    "SolverSettings", "ConfigError", "load_robot", "load_config", "simulate", "steady_state", "mean_speed",
    "SimulationError",
]

# The models (pydantic) and the simulator (numba, xarray) are imported on first use, so that
# `import paddlebot` and `paddlebot --help` stay light; each name comes from the module named here.
_LAZY = {
    **{n: ".params" for n in ("Robot", "Fluid", "Cilium", "Disk", "Body", "Field", "SolverSettings")},
    "ConfigError": ".errors",
    "load_robot": ".configfiles", "load_config": ".configfiles",
    **{n: ".simulation" for n in ("simulate", "steady_state", "mean_speed", "SimulationError")},
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
