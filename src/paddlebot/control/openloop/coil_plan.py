"""Plans a coil system can play: one plan per moving axis on that axis's realized speed maps.

A plan request with a ``[coils]`` section (control.openloop.request) is planned here: per axis only
the grid frequencies that axis's driver makes at the commanded amplitude (coils.planning.playable),
the robots' speed maps under that axis's realized wave (coils.speeds), one plan per moving axis
(planner.plan_motion, the other coordinates held), merged in x, y, z order; "any" directions are
refused (a direction off the axes mixes three drivers' edges). Every phase is checked against the
limits (coils.planning.check_plan).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np
import xarray as xr

from ...coils.config import AXES, CoilSystem
from ...coils.planning import CoilLimitError, check_plan, limit_text, playable
from ...coils.speeds import realized_field
from ...speedmap_format import SpeedMapFn, as_speed_map
from .plan import Plan
from .planner import PlanResult, plan_motion

__all__ = ["plan_with_coils"]


def plan_with_coils(system: CoilSystem, configs: Sequence[Path], names: Sequence[str], starts_m: np.ndarray,
                    targets_m: np.ndarray, frequencies_Hz: np.ndarray, speed_map_fn: SpeedMapFn,
                    options: dict[str, Any]) -> tuple[dict[str, list[xr.DataArray]], Any, list[str]]:
    """Plan with per-axis realized speed maps on each axis's playable frequencies.

    ``speed_map_fn(config, frequencies, field)`` returns a robot's map under ``field``;
    ``options``: plan_motion's keyword arguments (directions 'axes' or 'signed-axes').
    Returns (maps per axis, the merged PlanResult, notes).
    """
    if options.get("directions") == "any":
        raise CoilLimitError("planner.directions = 'any' with [coils]: a direction off the axes mixes three drivers' "
                             "edges; use 'axes' or 'signed-axes'")
    B0 = float(options["amplitude_T"])
    starts, targets = np.asarray(starts_m, float), np.asarray(targets_m, float)
    moving = [a for i, a in enumerate(AXES) if np.any(np.abs(targets[:, i] - starts[:, i]) > 1e-12)] or ["x"]
    maps: dict[str, list[xr.DataArray]] = {}
    notes: list[str] = []
    results = {}
    limit = float(options.get("time_limit_s", 5.0))
    for a in moving:
        ok = playable(system, a, frequencies_Hz, B0)
        if not ok.any():
            raise CoilLimitError(f"axis {a}, {frequencies_Hz[0]:.4g} Hz: "
                                 f"{limit_text(system, a, float(frequencies_Hz[0]), B0)} ({system.name}); no grid "
                                 f"frequency is playable")
        f_ok = frequencies_Hz[ok]
        if not ok.all():
            notes.append(f"axis {a}: {int((~ok).sum())} of {ok.size} grid frequencies dropped, beyond the driver "
                         f"(above {f_ok.max():.4g} Hz: {limit_text(system, a, float(frequencies_Hz[~ok][0]), B0)})")
        field = realized_field(system, a, float(f_ok[0]), B0)
        maps[a] = [as_speed_map(speed_map_fn(cp, f_ok, field), nm, cp, f_ok) for cp, nm in zip(configs, names)]
        i = AXES.index(a)
        tg = starts.copy()
        tg[:, i] = targets[:, i]
        results[a] = plan_motion(maps[a], starts, tg, **{**options, "time_limit_s": limit / len(moving)})
    return maps, _merge(results, starts, targets, system, notes), notes


def _merge(results: dict[str, Any], starts: np.ndarray, targets: np.ndarray, system: CoilSystem,
           notes: list[str]) -> Any:
    """One PlanResult from per-axis ones (phases in x, y, z order)."""
    rs = [results[a] for a in AXES if a in results]
    first = rs[0]
    phases = [p for r in rs for p in r.plan.phases]
    per_axis = {a: results[a].per_axis[a] for a in results}
    meta = {**first.plan.meta, "targets_m": targets.tolist(), "coils": system.name,
            "planned_per_axis": "one plan per axis on that axis's realized speed maps (paddlebot.control.openloop.coil_plan)"}
    plan = Plan(phases=phases, robots=first.robots, meta=meta)
    disp = sum(r.predicted_final_m - starts for r in rs)
    final = starts + disp
    bounds = [r.position_error_bound_m for r in rs]
    bound = None if any(b is None for b in bounds) else sum(bounds)
    warnings = list(dict.fromkeys(w for r in rs for w in r.warnings)) + notes
    result = PlanResult(
        plan=plan, robots=first.robots, starts_m=starts, targets_m=targets, predicted_final_m=final,
        errors_m=final - targets, total_time_s=plan.total_duration_s,
        gross_travel_m=sum(r.gross_travel_m for r in rs), per_axis=per_axis,
        heterogeneity_index=min(r.heterogeneity_index for r in rs), condition=max(r.condition for r in rs),
        warnings=warnings, position_error_bound_m=bound)
    check_plan(system, plan)
    return result
