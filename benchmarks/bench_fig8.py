"""Benchmark: the Fig 8 speed maps, 3 robots x 50 frequencies (0.3-25 Hz, log), every point
converged to its periodic steady state, on 1 and 2 local worker processes.

Run: `.venv/bin/python benchmarks/bench_fig8.py`. Prints wall time (after compilation: the
workers load the numba cache before timing), points/s and the parallel efficiency
T1 / (2 T2), and whether the 2-worker maps are identical to the 1-worker ones. Targets: < 30 s with
2 workers, efficiency >= 85 %; with the controlled accuracy (every point within its
error tolerance), <= 5 s on 2 workers, identical to serial. Each run uses a fresh cache dir.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np
from dask.distributed import Client
from rich.console import Console
from rich.table import Table

from paddlebot.cluster import dask_client
from paddlebot.params import Field
from paddlebot.studies.paper import fig8_config
from paddlebot.studies.speedmap import speed_maps


def _warm(client: Client) -> None:
    from paddlebot.params import Robot

    def one(_):
        from paddlebot.simulation import steady_state

        return steady_state(Robot(), Field(frequency_Hz=5.0)).mean_speed_m_s

    client.gather(client.map(one, range(len(client.scheduler_info()["workers"]) * 2), pure=False))


def run(workers: int) -> tuple[float, list]:
    robots, freqs = fig8_config(quick=False)
    with dask_client(workers=workers) as client:
        _warm(client)
        with tempfile.TemporaryDirectory() as cache:
            t0 = time.perf_counter()
            maps = speed_maps(robots, freqs, cache_dir=cache, client=client)
            return time.perf_counter() - t0, maps


def main() -> None:
    argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter).parse_args()
    t1, m1 = run(1)
    t2, m2 = run(2)
    n = sum(m.size for m in m1)
    same = all(np.array_equal(a.values, b.values) for a, b in zip(m1, m2))
    table = Table(title="Fig 8 speed maps: 3 robots x 50 frequencies, periodic steady state")
    for c in ("workers", "wall (s)", "points/s", "efficiency", "identical maps"):
        table.add_column(c, justify="right")
    table.add_row("1", f"{t1:.1f}", f"{n / t1:.1f}", "-", "-")
    table.add_row("2", f"{t2:.1f}", f"{n / t2:.1f}", f"{t1 / (2 * t2):.0%}", str(same))
    Console().print(table)


if __name__ == "__main__":
    main()
