"""Control: plan field programs that steer several paddle robots with one shared field.

- :mod:`.plan` - the plan model (:class:`Phase`, :class:`Plan`), TOML/JSON round trip.
- :mod:`.planner` - :func:`plan_motion` (LP / MILP / continuous-direction LP), diagnostics.
- :mod:`.export` - sampled field programs (B and coil currents) for hardware.
- :mod:`.figures` - field-program step plot (paper Fig 9), 3-D trajectories (Figs 10-11).
- :mod:`.request` - PLAN_REQUEST TOML files and :func:`run_plan_request`.
"""

from .plan import AXIS_VECTORS, Phase, Plan, axis_label
from .planner import (
    HETEROGENEITY_WARN_BELOW,
    InfeasiblePlanError,
    PlannerWarning,
    PlanResult,
    fibonacci_directions,
    heterogeneity_index,
    make_speed_map,
    plan_motion,
    speed_matrix,
)

__all__ = [
    "AXIS_VECTORS",
    "Phase",
    "Plan",
    "axis_label",
    "HETEROGENEITY_WARN_BELOW",
    "InfeasiblePlanError",
    "PlannerWarning",
    "PlanResult",
    "fibonacci_directions",
    "heterogeneity_index",
    "make_speed_map",
    "plan_motion",
    "speed_matrix",
]
