"""Benchmarks of the simulator. Run: `make bench` or `.venv/bin/python benchmarks/run.py`.

Prints a table: wall time of one steady-state mean-speed evaluation of the default robot (after
compilation, one core) at 0.7 Hz and 10 Hz, against the solve_ivp(BDF) plain-marching baseline of
the same discretization (benchmarks/baseline_bdf.py), with the speed-up and the relative
difference of the two speeds. Targets: >= 100x faster, < 50 ms per evaluation.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).parent))

from baseline_bdf import steady_speed_bdf  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402

from paddlebot.params import Field, Robot, SolverSettings  # noqa: E402
from paddlebot.simulation import steady_state  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--frequencies", type=float, nargs="+", default=[0.7, 10.0])
    ap.add_argument("--no-baseline", action="store_true", help="skip the (slow) solve_ivp baseline")
    args = ap.parse_args()
    robot, settings = Robot(), SolverSettings()
    steady_state(robot, Field(), settings)  # compile (or load the cache)
    for kernel in ("dense", "fast"):  # compile the baseline's kernels too
        steady_speed_bdf(robot, Field(frequency_Hz=50.0), settings, max_periods=1, kernel=kernel)
    table = Table(title="steady-state mean speed, default robot (1 core)")
    for col in ("f (Hz)", "paddlebot (ms)", "periods", "speed (um/s)", "BDF dense (s)", "BDF periods",
                "BDF speed (um/s)", "speed-up", "rel. diff", "BDF+O(n) rhs (s)", "speed-up vs it"):
        table.add_column(col, justify="right")
    for f in args.frequencies:
        field = Field(frequency_Hz=f)
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            st = steady_state(robot, field, settings)
            times.append(time.perf_counter() - t0)
        t_pkg = statistics.median(times)
        row = [f"{f:g}", f"{t_pkg * 1e3:.1f}", str(st.periods), f"{st.mean_speed_m_s * 1e6:.5f}"]
        if args.no_baseline:
            row += ["-"] * 7
        else:
            t0 = time.perf_counter()
            v_bdf, k_bdf = steady_speed_bdf(robot, field, settings, kernel="dense")
            t_bdf = time.perf_counter() - t0
            t0 = time.perf_counter()
            steady_speed_bdf(robot, field, settings, kernel="fast")
            t_fast = time.perf_counter() - t0
            row += [f"{t_bdf:.2f}", str(k_bdf), f"{v_bdf * 1e6:.5f}", f"{t_bdf / t_pkg:.0f}x",
                    f"{abs(v_bdf - st.mean_speed_m_s) / abs(v_bdf):.2%}", f"{t_fast:.2f}", f"{t_fast / t_pkg:.0f}x"]
        table.add_row(*row)
    Console(width=170).print(table)


if __name__ == "__main__":
    main()
