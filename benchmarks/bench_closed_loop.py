"""Benchmark of a closed-loop trial (issue 10). Run: `.venv/bin/python benchmarks/bench_closed_loop.py`.

Prints a table, one row per trial of the paper's Sec 2.5 signed-axes request (20 % scatter, 2 um
noise, 0.1 frames/s, default solver settings, one process): the closed loop's wall time, the robot
time it simulated, its chunks and switches, and where the wall time went (plant simulation,
nominal twin, planner, the rest: estimator and bookkeeping). Target: < 30 s per trial on one core.
Speed maps come from the cache (computed first if missing; not timed).
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings
from pathlib import Path

from rich.console import Console
from rich.table import Table

import paddlebot.control.closed_loop as closed_loop
import paddlebot.control.plant as plant_mod
from paddlebot.control.closed_loop import run_closed_loop
from paddlebot.control.montecarlo import Case, problem_from_request, trial_plant, trial_seed
from paddlebot.params import load_robot
from paddlebot.studies.speedmap import speed_map

REQUEST = Path(__file__).resolve().parents[1] / "examples" / "plans" / "paper_sec25_signed.toml"
TARGET_S = 30.0


class _Clock:
    """Accumulates the wall time spent inside a wrapped callable."""

    def __init__(self, owner, name: str) -> None:
        self.owner, self.name, self.orig, self.s = owner, name, getattr(owner, name), 0.0

        def timed(*a, **k):
            t0 = time.perf_counter()
            try:
                return self.orig(*a, **k)
            finally:
                self.s += time.perf_counter() - t0

        setattr(owner, name, timed)

    def restore(self) -> None:
        setattr(self.owner, self.name, self.orig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--scatter", type=float, default=0.2)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    pb = problem_from_request(REQUEST, lambda cp, f: speed_map(load_robot(cp), f, client="serial"))
    case = Case(f"scatter {args.scatter:.0%}", args.scatter)
    table = Table(title=f"closed-loop trial, {case.name}, 2 um noise, nominal plan "
                        f"{pb.nominal_plan.total_time_s / 3600:.1f} h (one process)")
    for col in ("trial", "status", "robot time (h)", "x nominal", "chunks", "switches", "max error (um)",
                "wall (s)", "plant (s)", "twin (s)", "planner (s)", "rest (s)", f"< {TARGET_S:g} s"):
        table.add_column(col, justify="right")
    walls = []
    for k in range(args.trials):
        plant = trial_plant(pb, case, trial_seed(args.seed, 0, k))
        clocks = [_Clock(plant_mod.SimulatedPlant, "apply"), _Clock(closed_loop.NominalTwin, "advance"),
                  _Clock(closed_loop.NominalTwin, "predict"), _Clock(closed_loop, "plan_motion")]
        t0 = time.perf_counter()
        res = run_closed_loop(plant, pb.robots, pb.maps, pb.targets_m, pb.controller)
        wall = time.perf_counter() - t0
        for c in clocks:
            c.restore()
        sim, twin, plan = clocks[0].s, clocks[1].s + clocks[2].s, clocks[3].s
        walls.append(wall)
        ds = res.dataset
        switches = int((ds.frequency.values[1:] != ds.frequency.values[:-1]).sum())
        table.add_row(str(k), res.status, f"{res.total_time_s / 3600:.1f}",
                      f"{res.total_time_s / pb.nominal_plan.total_time_s:.2f}", str(ds.sizes["step"]), str(switches),
                      f"{res.true_errors_m().max() * 1e6:.1f}", f"{wall:.1f}", f"{sim:.1f}", f"{twin:.1f}",
                      f"{plan:.1f}", f"{wall - sim - twin - plan:.1f}", "yes" if wall < TARGET_S else "no")
    Console().print(table)
    print(f"median wall time per trial: {statistics.median(walls):.1f} s (target < {TARGET_S:g} s)")


if __name__ == "__main__":
    main()
