"""Interleaved A/B of the controlled speed's cost: this tree against another source tree. Prints a table.

    git worktree add /tmp/base <commit>                       # the baseline, e.g. the last release
    .venv/bin/python benchmarks/ab_accuracy.py --baseline /tmp/base/src [--repeats 2] [--quick]

Why: on a shared or virtual machine the time of the same code drifts by up to ~1.4x within minutes,
so two runs of benchmarks/bench_accuracy.py taken one after the other cannot resolve a 10 %
change. Here two worker processes, one importing ``paddlebot`` from this tree's ``src`` and one from
``--baseline``, solve the points of bench_accuracy.py (the same generator) in turn, alternating which
goes first, each the fastest of ``--repeats`` solves after compilation; the per-point time ratio
cancels the drift. Also reported: link-steps (machine-free) and the largest difference of the two
speeds relative to the error estimate (0 when the numerics are unchanged).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import warnings
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def _worker(quick: bool) -> None:
    """Answer 'k repeats' lines on stdin with one JSON line each (time s, link-steps, d m, estimate m)."""
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    sys.path.insert(0, str(HERE))
    sys.path.insert(0, str(ROOT / "tests"))
    warnings.simplefilter("ignore")
    from bench_accuracy import points

    from paddlebot.params import SolverSettings
    from paddlebot.solver.accuracy import solve_controlled

    pts = points(4 if quick else 12, 10 if quick else 50, 20240801)
    settings = SolverSettings()
    solve_controlled(pts[0][2], pts[0][3], settings)  # compile
    print(json.dumps({"points": len(pts)}), flush=True)
    for line in sys.stdin:
        k, repeats = map(int, line.split())
        best, c = float("inf"), None
        for _ in range(repeats):
            t0 = time.perf_counter()
            c = solve_controlled(pts[k][2], pts[k][3], settings)
            best = min(best, time.perf_counter() - t0)
        print(json.dumps({"t": best, "work": c.link_steps, "d": c.displacement_m, "e": c.error_m}), flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", required=True, help="the other tree's src directory (holding paddlebot/)")
    ap.add_argument("--repeats", type=int, default=2, help="solves per point and side (the fastest counts)")
    ap.add_argument("--quick", action="store_true", help="4 frequencies and 10 designs")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        _worker(args.quick)
        return 0
    base = Path(args.baseline).expanduser().resolve()
    if not (base / "paddlebot" / "__init__.py").is_file():
        print(f"ab_accuracy.py: --baseline {str(base)!r} holds no paddlebot/ package (give the tree's src directory)",
              file=sys.stderr)
        return 2

    def start(src: Path) -> subprocess.Popen:
        env = dict(os.environ, PYTHONPATH=str(src))
        cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--baseline", str(src)]
        if args.quick:
            cmd.append("--quick")
        p = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env, cwd=str(ROOT))
        p.n_points = json.loads(p.stdout.readline())["points"]
        return p

    sides = {"this tree": start(ROOT / "src"), "baseline": start(base)}
    n = sides["this tree"].n_points

    def ask(p: subprocess.Popen, k: int) -> dict:
        p.stdin.write(f"{k} {args.repeats}\n")
        p.stdin.flush()
        return json.loads(p.stdout.readline())

    rows: dict[str, list[dict]] = {name: [] for name in sides}
    order = list(sides)
    for k in range(n):
        for name in order if k % 2 == 0 else order[::-1]:
            rows[name].append(ask(sides[name], k))
    for p in sides.values():
        p.stdin.close()
        p.wait()

    import numpy as np
    from rich.console import Console
    from rich.table import Table

    t = {name: np.array([r["t"] for r in rs]) * 1e3 for name, rs in rows.items()}
    work = {name: np.array([r["work"] for r in rs]) / 1e3 for name, rs in rows.items()}
    ratio = t["this tree"] / t["baseline"]
    table = Table(title=f"controlled speed, {n} points, interleaved, one core")
    for c in ("side", "median ms", "p95 ms", "k link-steps median / p95"):
        table.add_column(c, justify="right")
    for name in sides:
        table.add_row(name, f"{np.median(t[name]):.1f}", f"{np.percentile(t[name], 95):.1f}",
                      f"{np.median(work[name]):.0f} / {np.percentile(work[name], 95):.0f}")
    Console(width=120).print(table)
    diff = max(abs(a["d"] - b["d"]) / max(b["e"], 1e-300) for a, b in zip(rows["this tree"], rows["baseline"]))
    print(f"time ratio this tree / baseline per point: median {np.median(ratio):.3f} "
          f"(quartiles {np.percentile(ratio, 25):.3f}-{np.percentile(ratio, 75):.3f}); "
          f"largest speed difference {diff:.3g} of the error estimate")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
