"""Benchmark of the control planner. Run: `.venv/bin/python benchmarks/bench_planner.py`.

Prints a table of planner wall time (median of --repeats runs, one process) on synthetic
crossing speed maps (``synthetic_speed_maps``, ~1-5 um/s like the simulator's robots) over 200
log-spaced frequencies in 0.3-25 Hz, targets ~ mm (chosen inside the axes-mode cone so every mode
is feasible). Targets: continuous LP < 0.1 s and whole-cycle MILP < 5 s for 3 robots x 200
frequencies; 10 robots (band-pass maps peaking at 0.5-20 Hz, since ten curves of the 3-parameter
synthetic family are numerically dependent) are reported for scale. "10 lattice": 10 robots over 100
drive columns with signed axes, each column moving one robot by whole 0.5 um lattice steps of up
to 20 um a cycle (the test's known-optimum case, ``tests/test_planner.py``), so rounding the LP
fails and the whole-cycle MILP must combine columns: target < 60 s (on 2 cores), with the LP
bound and the plan's gap to it beside it.
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings

import numpy as np
from rich.console import Console
from rich.table import Table

from paddlebot.control import PlannerWarning, make_speed_map, plan_motion
from paddlebot.testing import synthetic_speed_maps


def _targets(maps, seed: int, scale_s: float = 3000.0) -> np.ndarray:
    U = np.vstack([m.values for m in maps])
    rng = np.random.default_rng(seed)
    n, K = U.shape
    e = np.zeros((n, 3))
    for a in range(3):
        cols = rng.choice(K, size=n, replace=False)
        e[:, a] = U[:, cols] @ rng.uniform(0.5, 1.5, n) * scale_s
    return e


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--frequencies", type=int, default=200)
    args = ap.parse_args()
    f = np.geomspace(0.3, 25.0, args.frequencies)
    cases = [
        # (robots, directions, whole_cycles, target_s)
        (3, "axes", False, 0.1),
        (3, "axes", True, 5.0),
        (3, "signed-axes", False, 0.1),
        (3, "signed-axes", True, 5.0),
        (3, "any", False, None),
        (3, "any", True, None),
        (10, "axes", False, None),
        (10, "axes", True, None),
        (10, "any", False, None),
        ("10 lattice", "signed-axes", True, 60.0),
    ]
    table = Table(title=f"plan_motion wall time, synthetic speed maps, {args.frequencies} frequencies")
    for col in ("robots", "directions", "whole cycles", "median (s)", "max (s)", "target", "ok",
                "plan time (s)", "LP bound (s)", "phases", "max error (um)", "status"):
        table.add_column(col, justify="right")
    plan_motion(*_case(3, f), directions="axes")  # warm up imports / HiGHS
    for n, mode, wc, target in cases:
        maps, starts, targets = _case(n, f)
        times, res = [], None
        for _ in range(args.repeats):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", PlannerWarning)
                t0 = time.perf_counter()
                res = plan_motion(maps, starts, targets, directions=mode, whole_cycles=wc,
                                  compare_with_axes=False, time_limit_s=target or 5.0)
                times.append(time.perf_counter() - t0)
        med = statistics.median(times)
        status = ",".join(sorted({v.get("status", "") for v in res.per_axis.values()}))
        table.add_row(str(n), mode, "yes" if wc else "no", f"{med:.4f}", f"{max(times):.4f}",
                      "-" if target is None else f"< {target:g} s",
                      "-" if target is None else ("yes" if max(times) < target else "NO"),
                      f"{res.total_time_s:.1f}", "-" if res.lower_bound_s is None else f"{res.lower_bound_s:.1f}",
                      str(res.plan.n_phases), f"{res.max_error_m * 1e6:.3g}", status)
    Console(width=160).print(table)


def _lattice_case(seed: int = 7):
    """10 robots x 100 columns, one robot per column, whole lattice steps per cycle (module doc)."""
    rng = np.random.default_rng(seed)
    n, F, q = 10, 100, 0.5e-6
    f = np.geomspace(1.0, 25.0, F)
    U = np.zeros((n, F))
    U[np.arange(F) % n, np.arange(F)] = rng.integers(3, 41, F) * q * f
    maps = [make_speed_map(f"robot{i + 1}", f, U[i]) for i in range(n)]
    starts = np.zeros((n, 3))
    return maps, starts, starts + np.column_stack([rng.uniform(0.5e-3, 1.5e-3, (n, 3))])


def _case(n, f: np.ndarray):
    if n == "10 lattice":
        return _lattice_case()
    if n <= 3:
        maps = synthetic_speed_maps(n, f, seed=0, speed_scale_m_s=2e-6)
    else:  # the 3-parameter synthetic family is nearly rank-deficient for 10 robots: use band-pass maps
        peaks = np.geomspace(0.5, 20.0, n)
        maps = [make_speed_map(f"robot{i + 1}", f, 2e-6 * (np.exp(-np.log(f / p) ** 2 / (2 * 0.35**2)) - 0.05))
                for i, p in enumerate(peaks)]
    e = _targets(maps, seed=3)
    starts = np.zeros((n, 3))
    return maps, starts, starts + e


if __name__ == "__main__":
    main()
