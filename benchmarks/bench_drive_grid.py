"""What each drive dimension saves: the paper's Sec 2.5 plan with frequency only, + amplitude, + duty, + both.

Run: `.venv/bin/python benchmarks/bench_drive_grid.py [--count 64] [--json FILE]`.

Plans ``examples/plans/paper_sec25_drive.toml`` (signed axes, whole cycles, <= 3 phases per axis)
four times on the same frequency grid: frequency only at 7 mT and 50 % duty (today's plan), with its
amplitudes, with its duties, with both. Prints a table (plan hours, phases, the amplitudes and duties
the plan uses, the fastest |speed| any robot reaches on the grid) and writes the rows as JSON.
Speed maps come from the cache (computed first if missing; the first run takes a few minutes).
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from paddlebot.configfiles import load_toml
from paddlebot.control.openloop.request import PlanRequest, request_speed_maps
from paddlebot.params import validate
from paddlebot.control.openloop.planner import PlannerWarning, plan_motion
from paddlebot.control.openloop.speeds import stack_speed_maps
from paddlebot.resources import EXAMPLES
from paddlebot.workflows.plan import request_speed_map_fn

VARIANTS = {"frequency only": (False, False), "+ amplitude": (True, False), "+ duty": (False, True),
            "+ amplitude + duty": (True, True)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=None, help="frequency grid points (default: the request's)")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    src = EXAMPLES / "plans" / "paper_sec25_drive.toml"
    base = load_toml(src)
    if a.count:
        base["planner"]["frequencies_Hz"]["count"] = a.count
    rows = []
    for label, (amp, duty) in VARIANTS.items():
        d = json.loads(json.dumps(base))
        if not amp:
            d["planner"].pop("amplitudes_T")
        if not duty:
            d["planner"].pop("duties")
        req = validate(PlanRequest, d, "")
        configs = [(src.parent / r.config).resolve() for r in req.robots]
        t0 = time.perf_counter()
        maps = request_speed_maps(req, configs, request_speed_map_fn(req, client=None, progress=True))
        t_maps = time.perf_counter() - t0
        P = req.planner
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PlannerWarning)
            res = plan_motion(maps, req.starts_m(), req.targets_m(), directions=P.directions,
                              whole_cycles=P.whole_cycles, position_tol_m=P.position_tol_m, max_phases=P.max_phases,
                              amplitude_T=P.amplitude_T, time_limit_s=P.time_limit_s)
        U = stack_speed_maps(maps).U
        rows.append({"variant": label, "plan_h": res.total_time_s / 3600, "phases": len(res.plan.phases),
                     "amplitudes_mT": sorted({round(p.amplitude_T * 1e3, 4) for p in res.plan.phases}),
                     "duties": sorted({p.duty for p in res.plan.phases}),
                     "max_speed_um_s": float(np.abs(U).max() * 1e6), "maps_s": t_maps,
                     "columns": int(U.shape[1])})
    t = Table(title=f"paper Sec 2.5, signed axes, whole cycles ({base['planner']['frequencies_Hz']['count']} frequencies)")
    for c in ("variant", "plan (h)", "vs frequency only", "phases", "amplitudes (mT)", "duties", "max |U| (um/s)", "columns"):
        t.add_column(c)
    ref = rows[0]["plan_h"]
    for r in rows:
        t.add_row(r["variant"], f"{r['plan_h']:.2f}", f"{r['plan_h'] / ref:.2f}x", str(r["phases"]),
                  ", ".join(f"{v:g}" for v in r["amplitudes_mT"]), ", ".join(f"{v:g}" for v in r["duties"]),
                  f"{r['max_speed_um_s']:.3g}", str(r["columns"]))
    Console(width=150).print(t)
    if a.json:
        a.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
