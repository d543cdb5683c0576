"""paddlebot: simulate magnetic paddle microrobots and plan independent control of several."""

from ._version import MODEL_REVISION, VERSION_STAMP, __version__

from .params import Body, Cilium, ConfigError, Disk, Field, Fluid, Robot, SolverSettings, load_config, load_robot  # noqa: E402

# The function names win over the submodule `paddlebot.simulate` as package attributes; the
# submodule stays importable as `paddlebot.simulate` through sys.modules.
from .simulate import mean_speed, simulate, steady_state  # noqa: E402

__all__ = [
    "__version__", "MODEL_REVISION", "VERSION_STAMP", "Robot", "Fluid", "Cilium", "Disk", "Body", "Field", "SolverSettings",
    "ConfigError", "load_robot", "load_config", "simulate", "steady_state", "mean_speed",
]
