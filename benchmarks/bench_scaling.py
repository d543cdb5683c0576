"""The scaling law: time to target against the number of robots, for sets co-designed from one library.

Run: `.venv/bin/python benchmarks/bench_scaling.py [--robots 2 3 5 7 10] [--spec SPEC] [--compare] [--json FILE]`

For each K: the seeded target set of the paper's scale for K robots (`targets.scale_mm`, each robot
moved 10-15 mm; `coset.scale_set`), the subset search of `paddlebot design` on the spec's library
(its search maps, every displacement of the 10 mm forward box feasible; subset enumeration up to 3
robots, greedy construction and swaps beyond: `design/subsets.py`), the chosen set's whole-cycle
plan (`plan_motion`, signed axes, at most K phases per axis), its LP bound, and the ideal set's
bound (`design.bound`: every robot any speed up to the fastest any library design reaches). Prints
the subset search's cost (lists planned, CPU s) and the planner's wall and CPU time beside them.
`--compare`: also the other subset method at each K (enumeration is skipped beyond 5 robots).
The library is simulated once (stores in the cache; `examples/design/five_robots.toml` and
`ten_robots.toml` share it); a cold library is ~160 designs x 32 drive points.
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

from paddlebot.control import PlannerWarning, plan_motion
from paddlebot.design.bound import ideal_set_time, speed_envelope
from paddlebot.design.coset import ENUMERATE_MAX_K, choose_subset, scale_set, set_objective, space_box
from paddlebot.design.evaluate import evaluate_designs
from paddlebot.design.space import load_design_space
from paddlebot.resources import EXAMPLES
from paddlebot.workflows.design import LIBRARY_CHUNK, _library
from paddlebot.workflows.design_figures import plot_scaling

SPEC = EXAMPLES / "design" / "five_robots.toml"


def point(space, lib, cand, k: int, method: str, plan: bool = True) -> dict:
    """One K: the subset search's choice and cost, its whole-cycle plan and the bounds."""
    T = space.targets
    signed = space.planner.directions == "signed-axes"
    ts = scale_set(k, T.scale_mm or (10.0, 15.0), T.box_mm, T.seed, signed)
    box = space_box(space)
    hist: list = []
    c0 = time.process_time()
    S, J = choose_subset(lib.U, cand, k, [ts], "first", space.search.candidates, seed=space.search.seed,
                         history=hist, box=box, method=method)
    cpu = time.process_time() - c0
    n_inf, lp_s, _ = set_objective(lib.U[S], [ts], "first", box)
    row = {"robots": k, "method": method, "subset_cpu_s": cpu, "full_sets_planned": len(hist),
           "objective_s": J, "lp_time_h": lp_s / 3600, "infeasible": n_inf,
           "ideal_bound_h": float(ideal_set_time(speed_envelope(lib), [ts])[0]) / 3600, "designs": [int(i) for i in S]}
    if plan and n_inf == 0:
        maps = [lib.speed_map(int(i), f"robot{j + 1}", space.drive) for j, i in enumerate(S)]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PlannerWarning)
            c0, w0 = time.process_time(), time.perf_counter()
            res = plan_motion(maps, ts.starts_m, ts.targets_m, directions=space.planner.directions, whole_cycles=True,
                              position_tol_m=space.planner.position_tol_m, max_phases=k, time_limit_s=60.0)
            row.update(planner_wall_s=time.perf_counter() - w0, planner_cpu_s=time.process_time() - c0)
        row.update(plan_h=res.total_time_s / 3600, phases=res.plan.n_phases, lp_bound_h=(res.lower_bound_s or np.nan) / 3600,
                   max_error_um=res.max_error_m * 1e6,
                   status=",".join(sorted({v.get("status", "")[:20] for v in res.per_axis.values()})))
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", type=Path, default=SPEC)
    ap.add_argument("--robots", type=int, nargs="+", default=[2, 3, 5, 7, 10])
    ap.add_argument("--compare", action="store_true", help="also the other subset method at each K")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--figure", type=Path, default=None, help="write the scaling figure (docs/img/scaling.png)")
    args = ap.parse_args()
    space = load_design_space(args.spec)
    lib = evaluate_designs(space, _library(space), label="design library", chunk=LIBRARY_CHUNK)
    cand = [i for i in np.flatnonzero(lib.valid) if np.nanmax(lib.U[i]) > 0]
    rows = []
    for k in args.robots:
        auto = "enumerate" if k <= ENUMERATE_MAX_K else "greedy"
        rows.append(point(space.model_copy(update={"n_robots": k}), lib, cand, k, auto))
        other = "greedy" if auto == "enumerate" else "enumerate"
        if args.compare and (other == "greedy" or k <= 5):
            rows.append(point(space.model_copy(update={"n_robots": k}), lib, cand, k, other, plan=False))
        Console().print(rows[-1] if not args.compare else rows[-2:])
    table = Table(title=f"time to target vs robots: {args.spec.name}'s library ({len(cand)} designs), search maps")
    for c in ("robots", "subset search", "sets planned", "CPU (s)", "LP (h)", "whole cycles (h)", "phases",
              "LP bound (h)", "ideal set (h)", "planner wall (s)", "planner CPU (s)", "max error (um)"):
        table.add_column(c, justify="right")
    f = lambda r, k, fmt: fmt.format(r[k]) if k in r else "-"  # noqa: E731
    for r in rows:
        table.add_row(str(r["robots"]), r["method"], str(r["full_sets_planned"]), f(r, "subset_cpu_s", "{:.1f}"),
                      f(r, "lp_time_h", "{:.3f}"), f(r, "plan_h", "{:.3f}"), f(r, "phases", "{}"),
                      f(r, "lp_bound_h", "{:.3f}"), f(r, "ideal_bound_h", "{:.3f}"), f(r, "planner_wall_s", "{:.2f}"),
                      f(r, "planner_cpu_s", "{:.2f}"), f(r, "max_error_um", "{:.3g}"))
    Console(width=200).print(table)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1, default=float))
    if args.figure:
        plot_scaling([r for r in rows if r["method"] in ("greedy", "enumerate") and "plan_h" in r], args.figure,
                     title=f"{len(cand)}-design library, search maps")


if __name__ == "__main__":
    main()
