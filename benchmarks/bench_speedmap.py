"""Cost of a controlled speed map, one by one and as a batch on every core. Prints a table.

    .venv/bin/python benchmarks/bench_speedmap.py                  # robots 1-3 + 20 random designs
    .venv/bin/python benchmarks/bench_speedmap.py --quick          # robots 1-3 + 4 designs
    .venv/bin/python benchmarks/bench_speedmap.py --json out.json  # map_median_ms, batch_speedup, ...

Maps: 16 frequencies log-spaced over 1-25 Hz (the design example's drive grid) at the default
(controlled) accuracy, for the robots of examples/robots/robot{1,2,3}.toml and seeded random designs
drawn as in tests/test_fuzz.py (their field amplitude kept, their frequency replaced by the grid).
Each map is solved point by point in this process after compilation: its wall time, process CPU time
and link-steps (links x time steps over every level: the cost without the machine). Then every map's
points go to :func:`paddlebot.simulation.solve_batch` on one worker and on ``--workers`` (2): the
batch speedup is the ratio of their wall times (on a shared machine it is bounded by the cores the
other jobs leave: the load average is printed beside it). Targets (the issue that asked
for this benchmark): map median <= 150 ms on one core, batch speedup >= 1.8 on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
import warnings
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import numpy as np  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402
from test_fuzz import _design  # noqa: E402  (the fuzz test's design generator: one home)

from paddlebot.configfiles import load_robot  # noqa: E402
from paddlebot.params import ConfigError, Field, SolverSettings, validate  # noqa: E402
from paddlebot.simulation import SimulationError, solve_batch, steady_state  # noqa: E402
from paddlebot.solver.accuracy import solve_controlled  # noqa: E402

FREQUENCIES_HZ = np.geomspace(1.0, 25.0, 16)


def _maps(designs: int, seed: int) -> list[tuple[str, object, Field]]:
    """(name, robot, field at the first frequency) of robots 1-3 and ``designs`` random designs."""
    out = [(f"robot{i}", load_robot(ROOT / "examples" / "robots" / f"robot{i}.toml"), Field()) for i in (1, 2, 3)]
    rng = np.random.default_rng(seed)
    while len(out) < 3 + designs:
        try:
            robot, field = _design(rng)
        except ConfigError:
            continue
        out.append((f"design {len(out) - 3}", robot, field))
    return out


def _points(robot, field: Field) -> list[tuple[object, Field]]:
    return [(robot, validate(Field, {**field.model_dump(), "frequency_Hz": float(f)})) for f in FREQUENCIES_HZ]


def _one_map(robot, field: Field, settings: SolverSettings) -> dict:
    """Solve one map point by point: wall and CPU seconds, link-steps, failures."""
    t, c = time.perf_counter(), time.process_time()
    link_steps, failures = 0, 0
    for r, f in _points(robot, field):
        try:
            link_steps += solve_controlled(r, f, settings).link_steps
        except SimulationError:
            failures += 1
    return {"wall_s": time.perf_counter() - t, "cpu_s": time.process_time() - c, "link_steps": link_steps,
            "failures": failures}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--designs", type=int, default=20, help="random designs")
    ap.add_argument("--seed", type=int, default=20240801, help="seed of the random designs")
    ap.add_argument("--quick", action="store_true", help="4 random designs")
    ap.add_argument("--workers", type=int, default=2, help="workers of the batch run (against one)")
    ap.add_argument("--no-batch", action="store_true", help="one by one only")
    ap.add_argument("--json", metavar="FILE", help="write map_median_ms, batch_speedup and the table's columns")
    args = ap.parse_args()
    warnings.simplefilter("ignore", RuntimeWarning)
    settings = SolverSettings()
    maps = _maps(4 if args.quick else args.designs, args.seed)
    steady_state(maps[0][1], _points(maps[0][1], maps[0][2])[0][1])  # compile

    rows = [(name, _one_map(robot, field, settings)) for name, robot, field in maps]
    console = Console()
    table = Table(title=f"controlled speed maps, {len(FREQUENCIES_HZ)} frequencies 1-25 Hz, one core")
    for col in ("map", "wall ms", "CPU ms", "link-steps", "failed points"):
        table.add_column(col, justify="right")
    for name, r in rows:
        table.add_row(name, f"{1e3 * r['wall_s']:.0f}", f"{1e3 * r['cpu_s']:.0f}", f"{r['link_steps']:,}",
                      str(r["failures"]))
    console.print(table)
    wall = [r["wall_s"] for _, r in rows]
    cpu = [r["cpu_s"] for _, r in rows]
    ls = [r["link_steps"] for _, r in rows]
    out = {"map_median_ms": 1e3 * statistics.median(wall), "map_median_cpu_ms": 1e3 * statistics.median(cpu),
           "map_p95_ms": 1e3 * float(np.percentile(wall, 95)), "map_median_link_steps": statistics.median(ls),
           "maps": len(rows), "failed_points": sum(r["failures"] for _, r in rows),
           "load_average": os.getloadavg()[0]}
    console.print(f"map median {out['map_median_ms']:.0f} ms wall, {out['map_median_cpu_ms']:.0f} ms CPU, "
                  f"{out['map_median_link_steps']:,.0f} link-steps (p95 {out['map_p95_ms']:.0f} ms; load average "
                  f"{out['load_average']:.1f})")

    if not args.no_batch:
        points = [p for _, robot, field in maps for p in _points(robot, field)]
        timing = {}
        solve_batch(points[: 2 * args.workers], workers=args.workers)  # start the pool
        for w in (1, args.workers):
            t = time.perf_counter()
            res = solve_batch(points, settings, workers=w)
            timing[w] = time.perf_counter() - t
            assert len(res) == len(points)
        w1, wn = timing[1], timing[args.workers]
        out["batch_speedup"] = w1 / wn
        out["batch_wall_s"] = {str(w): v for w, v in timing.items()}
        console.print(f"batch of {len(points)} points: {w1:.2f} s on 1 worker, {wn:.2f} s on {args.workers} "
                      f"-> speedup {out['batch_speedup']:.2f}x (load average {os.getloadavg()[0]:.1f})")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
