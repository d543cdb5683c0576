"""Time to target: the paper's Sec 2.5 robots planned over richer field programs, beside the co-designed set.

:func:`drive_grid_plans` plans ``examples/plans/paper_sec25_drive.toml`` on one frequency grid with
frequency only (7 mT, 50 % duty: today's plan), with its amplitudes, with its duties and with both,
from the cached speed maps (:func:`paddlebot.control.openloop.request.request_speed_maps`); the
benchmark ``benchmarks/bench_drive_grid.py`` prints it and ``reproduce`` puts it in its report,
verifying the amplitude variant by simulation (:func:`time_to_target_section`).
"""

from __future__ import annotations

import copy
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from .. import units
from ..configfiles import load_toml, toml_table
from ..control.openloop.planner import PlannerWarning, plan_motion
from ..control.openloop.request import PlanRequest, request_speed_maps
from ..control.openloop.speeds import stack_speed_maps
from ..params import validate
from ..resources import EXAMPLES
from .plan import plan_and_verify, request_speed_map_fn

__all__ = ["VARIANTS", "DRIVE_REQUEST", "drive_grid_plans", "variant_request", "time_to_target_section"]

#: The shipped request with a drive grid (signed axes, whole cycles, <= 3 phases per axis).
DRIVE_REQUEST = EXAMPLES / "plans" / "paper_sec25_drive.toml"
#: label -> (with the request's amplitudes, with its duties)
VARIANTS = {"frequency only": (False, False), "+ amplitude": (True, False), "+ duty": (False, True),
            "+ amplitude + duty": (True, True)}


def variant_request(amplitudes: bool, duties: bool, count: int | None = None) -> dict[str, Any]:
    """The drive request's table without its amplitude and/or duty grid (robot configs made absolute)."""
    d = copy.deepcopy(load_toml(DRIVE_REQUEST))
    for key, keep in (("amplitudes_T", amplitudes), ("duties", duties)):
        if not keep:
            d["planner"].pop(key, None)
    if count:
        d["planner"]["frequencies_Hz"]["count"] = int(count)
    for r in d["robots"]:
        r["config"] = (DRIVE_REQUEST.parent / r["config"]).resolve().as_posix()
    return d


def drive_grid_plans(client: Any = None, count: int | None = None, progress: bool = False) -> list[dict[str, Any]]:
    """One row per :data:`VARIANTS` entry: plan hours, phases, the amplitudes (mT) and duties the plan
    uses, the fastest |speed| of any robot on the grid (um/s), columns, and the maps' wall time (s).
    ``count``: frequency grid points (default: the request's)."""
    rows = []
    for label, (amp, duty) in VARIANTS.items():
        req = validate(PlanRequest, variant_request(amp, duty, count), "")
        configs = [Path(r.config) for r in req.robots]
        t0 = time.perf_counter()
        maps = request_speed_maps(req, configs, request_speed_map_fn(req, client=client, progress=progress))
        t_maps = time.perf_counter() - t0
        P = req.planner
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PlannerWarning)
            res = plan_motion(maps, req.starts_m(), req.targets_m(), directions=P.directions,
                              whole_cycles=P.whole_cycles, position_tol_m=P.position_tol_m, max_phases=P.max_phases,
                              amplitude_T=P.amplitude_T, time_limit_s=P.time_limit_s)
        U = stack_speed_maps(maps).U
        rows.append({"variant": label, "plan_h": units.hours(res.total_time_s), "phases": len(res.plan.phases),
                     "amplitudes_mT": sorted({round(units.mT(p.amplitude_T), 4) for p in res.plan.phases}),
                     "duties": sorted({p.duty for p in res.plan.phases}),
                     "max_speed_um_s": float(units.um(np.abs(U).max())), "maps_s": t_maps, "columns": int(U.shape[1])})
    return rows


def time_to_target_section(out: Path, client: Any, design: dict[str, Any] | None = None,
                           signed_plan: dict[str, Any] | None = None, count: int | None = None) -> str:
    """The report's time-to-target table: the paper robots' plan per drive grid (the amplitude grid
    verified by simulation into ``out/plan_amplitude``), the signed-axes plan of the plan section
    (``signed_plan``: its result and verification) and the co-designed set (``design``: a
    ``run_design`` result)."""
    rows = drive_grid_plans(client, count)
    amp_dir = out / "plan_amplitude"
    amp_dir.mkdir(parents=True, exist_ok=True)
    req_path = amp_dir / "paper_sec25_amplitude.toml"
    lines_t: list[str] = []  # the request written back as TOML
    for key, table in variant_request(True, False, count).items():
        if key == "robots":
            for r in table:
                toml_table(lines_t, "[robots]", r)
        else:
            toml_table(lines_t, key, table)
    req_path.write_text("\n".join(lines_t) + "\n")
    run = plan_and_verify(req_path, amp_dir, client=client, trajectories_title="paper robots, amplitude grid")
    ver = run.verification
    um = lambda v: ", ".join(f"{units.um(x):.0f}" for x in v)  # noqa: E731
    L = ["## Time to target", "",
         "The paper's Sec 2.5 targets (10-15 mm per robot), whole cycles, 10 um tolerance, signed axes. The paper "
         "robots' plan over richer field programs: each phase also picks its amplitude (3.5-20 mT, the coil limit) "
         "and/or its square wave's duty (30-70 %) from `examples/plans/paper_sec25_drive.toml` "
         f"({rows[0]['columns']} frequencies; docs/control.md, *Richer field programs*).", "",
         "| robots | drive | plan (h) | vs frequency only | amplitudes used (mT) | duties used | simulated errors (um) |",
         "|---|---|---|---|---|---|---|"]
    ref = rows[0]["plan_h"]
    for r in rows:
        errs = um(ver.errors_m) if r["variant"] == "+ amplitude" else "not simulated here"
        L.append(f"| paper | {r['variant']} | {r['plan_h']:.2f} | {r['plan_h'] / ref:.2f}x | "
                 f"{', '.join(f'{v:g}' for v in r['amplitudes_mT'])} | {', '.join(f'{v:g}' for v in r['duties'])} | {errs} |")
    if signed_plan and signed_plan.get("result") is not None:
        res, sv = signed_plan["result"], signed_plan["verification"]
        L.append(f"| paper | frequency only, the plan section's grid ({res.plan.meta['frequency_grid_Hz']['count']} "
                 f"frequencies) | {units.hours(res.total_time_s):.2f} | | 7 | 0.5 | {um(sv.errors_m)} |")
    if design is not None and design["plan"].get("feasible"):
        p, sp = design["plan"], design["space"]
        grid = sp.drive.grid
        amps = ", ".join(f"{units.mT(a):g}" for a in (grid[0] if grid else (sp.drive.amplitude_T,)))
        errs = um(p["simulated_error_m"]) if "simulated_error_m" in p else "not verified"
        L.append(f"| co-designed (quick, section below) | {amps} mT grid, {sp.planner.directions} | "
                 f"{units.hours(p['time_s']):.2f} | | | | {errs} |")
    L += ["", f"The amplitude grid's plan, verified by simulation: {ver.verdict()} (`plan_amplitude/`). The duty and "
          "both-grid plans are predictions here: `paddlebot plan examples/plans/paper_sec25_drive.toml` verifies the "
          "both-grid plan, re-planning without a drive point where a robot never settles (4.6 h, docs/control.md). "
          "The closed loop (`paddlebot control`, `paddlebot lab`) plays these drive grids too, learning each robot's "
          "speed surface (docs/closed_loop.md, Speed over the drive); on the shipped co-designed set "
          "`examples/plans/codesigned_sec25.toml` it ends within the tolerance at 0 and 10 % scatter.", ""]
    return "\n".join(L)
