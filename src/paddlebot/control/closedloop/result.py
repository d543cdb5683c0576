"""What a closed-loop run returns: :class:`ClosedLoopResult` and its dataset (:func:`loop_dataset`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import xarray as xr

from ..openloop.plan import Plan
from ..openloop.planner import PlanResult
from .estimator import Estimator

__all__ = ["ClosedLoopResult", "loop_dataset"]


@dataclass
class ClosedLoopResult:
    """A closed-loop run: ``status`` (``"converged"``, ``"time budget"``, ``"max steps"``,
    ``"workspace"``, ``"infeasible: ..."``), the first plan (the nominal maps from the first position
    estimates, to the tolerance: the open-loop plan), the chunks commanded, and ``dataset`` (per
    step and per observation point)."""

    status: str
    first_plan: PlanResult
    executed: Plan
    dataset: xr.Dataset
    estimator: Estimator
    targets_m: np.ndarray

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    @property
    def total_time_s(self) -> float:
        return self.executed.total_duration_s

    @property
    def estimated_final_m(self) -> np.ndarray:
        return self.dataset.estimate.isel(point=-1).values

    def true_errors_m(self) -> np.ndarray:
        """Each robot's true distance from its target at the end (m; NaN when the plant hides the truth)."""
        return self.dataset.true_error.isel(point=-1).values


def loop_dataset(names: Sequence[str], targets: np.ndarray, steps: list[dict], points: list[dict], status: str,
                 first: PlanResult, tolerance_m: float, total_s: float, budget_s: float) -> xr.Dataset:
    """A run's record: per observation point the estimated and true positions and errors, per step
    the chunk commanded (start, duration, drive, cycles, axis, kind, the plan's time)."""
    est = np.array([p["estimate"] for p in points])
    true = np.array([p["true"] for p in points])
    col = lambda k, dt=float: np.array([st[k] for st in steps], dtype=dt)  # noqa: E731
    return xr.Dataset(
        {
            "estimate": (("point", "robot", "xyz"), est, {"units": "m", "long_name": "estimated position"}),
            "estimate_sd": (("point", "robot", "xyz"), np.array([p["sd"] for p in points]),
                            {"units": "m", "long_name": "sd of the estimated position"}),
            "true_position": (("point", "robot", "xyz"), true, {"units": "m", "long_name": "true position (evaluation only)"}),
            "estimated_error": (("point", "robot"), np.linalg.norm(est - targets[None], axis=2),
                                {"units": "m", "long_name": "estimated distance from the target"}),
            "true_error": (("point", "robot"), np.linalg.norm(true - targets[None], axis=2),
                           {"units": "m", "long_name": "true distance from the target"}),
            "start": ("step", col("start_s"), {"units": "s"}),
            "duration": ("step", col("duration_s"), {"units": "s"}),
            "frequency": ("step", col("frequency_Hz"), {"units": "Hz"}),
            "amplitude": ("step", col("amplitude_T"), {"units": "T"}),
            "duty": ("step", col("duty"), {"long_name": "square wave: fraction of the period at +B0"}),
            "cycles": ("step", col("cycles", np.int64)),
            "axis": ("step", col("axis", object).astype(str)),
            "kind": ("step", col("kind", object).astype(str),
                     {"long_name": "probe | chunk | phase (the rest of one) | final (a committed end-game plan)"}),
            "plan_time": ("step", col("plan_time_s"), {"units": "s", "long_name": "remaining plan's time when chosen"}),
        },
        coords={"time": ("point", np.array([p["time_s"] for p in points]), {"units": "s"}),
                "robot": list(names), "xyz": ["x", "y", "z"], "target": (("robot", "xyz"), targets, {"units": "m"})},
        attrs={"status": status, "tolerance_m": tolerance_m, "first_plan_time_s": first.total_time_s,
               "total_time_s": total_s, "budget_s": budget_s},
    )
