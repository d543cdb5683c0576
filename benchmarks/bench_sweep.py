"""Time a sweep with 1 and 2 (or more) worker processes and print wall time, points/s and
parallel efficiency.

    .venv/bin/python benchmarks/bench_sweep.py                      # synthetic point function
    .venv/bin/python benchmarks/bench_sweep.py --points 24 --sleep 0.2 --workers 1 2
    .venv/bin/python benchmarks/bench_sweep.py --real --points 8    # the simulator (once wired)

The synthetic point function (:class:`paddlebot.testing.SyntheticPoint`) sleeps ``--sleep``
seconds per point, so the ideal wall time with n workers is points * sleep / n; what is left is
the engine's overhead (scheduling, serialization, one atomic file write per point). Cluster
start-up is timed separately and is not included in the wall time. With ``--real`` each fresh
worker process pays the simulator's JIT compilation on its first point (inside the wall time),
which the warmed-up serial run does not. Each run writes to a fresh
store (``--store-dir``, default a temp dir), as a real sweep would.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--points", type=int, default=32, help="number of sweep points (frequency axis)")
    ap.add_argument("--sleep", type=float, default=0.1, help="seconds per synthetic point")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="worker counts to time")
    ap.add_argument("--real", action="store_true", help="use the real point function (paddlebot.simulation)")
    ap.add_argument("--store-dir", type=Path, default=None, help="where to put the stores (default: temp)")
    args = ap.parse_args(argv)

    from rich.console import Console
    from rich.table import Table

    from paddlebot.cluster import dask_client
    from paddlebot.studies import SweepSpec, run_sweep
    from paddlebot.studies.engine import default_point_fn
    from paddlebot.testing import SyntheticPoint

    spec = SweepSpec(
        name="bench",
        axes={"field.frequency_Hz": [float(f) for f in np.geomspace(0.1, 10.0, args.points)]},
    )
    point_fn = default_point_fn if args.real else SyntheticPoint(sleep_s=args.sleep)
    tmp = Path(tempfile.mkdtemp(prefix="paddlebot-bench-")) if args.store_dir is None else args.store_dir
    tmp.mkdir(parents=True, exist_ok=True)

    rows = []
    t1 = None
    try:
        # warm-up (one-time imports of the Zarr backend etc., and the JIT of the real simulator)
        warm = SweepSpec(name="warm", axes={"field.frequency_Hz": spec.axes["field.frequency_Hz"][:1]})
        run_sweep(warm, store=tmp / "warm.zarr", client="serial", point_fn=point_fn, progress=False, overwrite=True)
        # serial reference: the same point function in-process, no dask
        t0 = time.perf_counter()
        run_sweep(spec, store=tmp / "serial.zarr", client="serial", point_fn=point_fn, progress=False, overwrite=True)
        ts = time.perf_counter() - t0
        rows.append(("serial", "-", ts, args.points / ts, None))
        for n in args.workers:
            t0 = time.perf_counter()
            with dask_client(workers=n) as client:
                client.wait_for_workers(n)
                startup = time.perf_counter() - t0
                t0 = time.perf_counter()
                ds = run_sweep(spec, store=tmp / f"w{n}.zarr", client=client, point_fn=point_fn,
                               progress=False, overwrite=True)
                wall = time.perf_counter() - t0
            assert ds.attrs["n_missing"] == 0
            if t1 is None and n == 1:
                t1 = wall
            eff = (t1 / (n * wall)) if t1 is not None else None
            rows.append((f"dask x{n}", f"{startup:.1f}", wall, args.points / wall, eff))
    finally:
        if args.store_dir is None:
            shutil.rmtree(tmp, ignore_errors=True)

    ideal = args.points * args.sleep if not args.real else None
    table = Table(title=f"sweep benchmark: {args.points} points, "
                        + ("real point function" if args.real else f"synthetic {args.sleep * 1e3:.0f} ms/point")
                        + f", {os.cpu_count()} cores")
    for c in ("run", "startup (s)", "wall (s)", "points/s", "parallel eff.", "vs ideal"):
        table.add_column(c, justify="right")
    for name, startup, wall, rate, eff in rows:
        n = 1 if name == "serial" else int(name.split("x")[1])
        vs_ideal = f"{ideal / n / wall:.0%}" if ideal else "-"
        table.add_row(name, startup, f"{wall:.2f}", f"{rate:.1f}", f"{eff:.0%}" if eff is not None else "-", vs_ideal)
    Console().print(table)
    print("parallel eff. = T(1 worker) / (n * T(n workers)); vs ideal = (points * sleep / n) / wall")
    return 0


if __name__ == "__main__":
    sys.exit(main())
