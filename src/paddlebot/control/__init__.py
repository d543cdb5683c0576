"""Control: steer several paddle robots with one shared field. Two systems, a folder each:

- :mod:`.openloop` - a whole plan from the speed maps: the plan model, the planner (LP / MILP), the
  plan request, execution and verification by simulation, exports for hardware, figures.
- :mod:`.closedloop` - re-planning from tracked positions: plant, digital twin, estimator,
  controller, coil loop, Monte Carlo.

The planner's main names are re-exported here.
"""

from .openloop.plan import AXIS_VECTORS, Phase, Plan, axis_label
from .openloop.planner import (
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
