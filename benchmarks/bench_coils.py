"""Speed maps under realized coil waveforms: cost per point and departure from the ideal.

Run: `.venv/bin/python benchmarks/bench_coils.py [--quick] [--coils FILE ...] [--axis x]`

For the robots of examples/robots (the paper's robots 1-3) at log-spaced frequencies, computes
each steady mean speed (controlled accuracy, one core, in process, no cache, fastest of --repeats) under the ideal
square wave and under the wave each coil system's driver realizes on one axis, and prints one
table per coil system (speeds, relative difference, ms per point, ratio) and a summary: the
median and total cost ratio realized / ideal per point (target <= 2) and, per robot, the lowest
frequency where the realized speed differs from the ideal by more than 5 % (skipping points where
the ideal speed is below 5 % of its largest magnitude, i.e. near a sign change).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402

from paddlebot.coils.config import load_coils  # noqa: E402
from paddlebot.coils.speeds import DEPARTURE_FLOOR, realized_field  # noqa: E402
from paddlebot.configfiles import load_robot  # noqa: E402
from paddlebot.params import Field, SolverSettings
from paddlebot.simulation import steady_state  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _timed(robot, field, settings, repeats: int) -> tuple[float, float]:
    best = float("inf")
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        u = steady_state(robot, field, settings).mean_speed_m_s
        best = min(best, time.perf_counter() - t0)
    return u, best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="6 frequencies instead of 16")
    ap.add_argument("--coils", nargs="+", default=[str(ROOT / "examples/coils/helmholtz_10cm.toml"),
                                                    str(ROOT / "examples/coils/helmholtz_5cm.toml")])
    ap.add_argument("--axis", default="x")
    ap.add_argument("--amplitude-mT", type=float, default=7.0)
    ap.add_argument("--threshold", type=float, default=0.05)
    ap.add_argument("--repeats", type=int, default=2, help="time each point this often, keep the fastest")
    args = ap.parse_args()
    robots = [load_robot(ROOT / f"examples/robots/robot{i}.toml") for i in (1, 2, 3)]
    freqs = np.geomspace(0.3, 25.0, 6 if args.quick else 16)
    B0 = args.amplitude_mT * 1e-3
    settings = SolverSettings()
    console = Console()
    steady_state(robots[0], Field(frequency_Hz=1.0), settings)  # compile
    ideal: dict[tuple[str, float], tuple[float, float]] = {}
    for r in robots:
        for f in freqs:
            u, dt = _timed(r, Field(frequency_Hz=float(f), amplitude_T=B0), settings, args.repeats)
            ideal[(r.name, f)] = (u, dt)
    for path in args.coils:
        system = load_coils(path)
        table = Table(title=f"{system.name}, axis {args.axis}, B0 = {args.amplitude_mT:g} mT (1 core, controlled accuracy)")
        for c in ("robot", "f (Hz)", "ideal (um/s)", "realized (um/s)", "rel. diff", "ideal (ms)", "realized (ms)", "ratio"):
            table.add_column(c, justify="right")
        ratios, t_i, t_r = [], 0.0, 0.0
        first: dict[str, float | None] = {}
        for r in robots:
            scale = max(abs(ideal[(r.name, f)][0]) for f in freqs)
            first[r.name] = None
            for f in freqs:
                field = realized_field(system, args.axis, float(f), B0)
                u, dt = _timed(r, field, settings, args.repeats)
                ui, ti = ideal[(r.name, f)]
                rel = (u - ui) / abs(ui) if abs(ui) >= DEPARTURE_FLOOR * scale else float("nan")
                if first[r.name] is None and np.isfinite(rel) and abs(rel) > args.threshold:
                    first[r.name] = float(f)
                ratios.append(dt / ti)
                t_i += ti
                t_r += dt
                table.add_row(r.name, f"{f:.3g}", f"{ui * 1e6:.5f}", f"{u * 1e6:.5f}",
                              "-" if not np.isfinite(rel) else f"{rel:+.2%}", f"{ti * 1e3:.1f}", f"{dt * 1e3:.1f}",
                              f"{dt / ti:.2f}")
        console.print(table)
        console.print(f"{system.name}: cost per point realized / ideal: median {statistics.median(ratios):.2f}, "
                      f"total {t_r / t_i:.2f} ({t_r / len(ratios) * 1e3:.1f} vs {t_i / len(ratios) * 1e3:.1f} ms mean)")
        for name, f in first.items():
            console.print(f"  {name}: realized speed first differs by > {args.threshold:.0%} at "
                          + (f"{f:.3g} Hz" if f is not None else f"no frequency up to {freqs[-1]:g} Hz"))


if __name__ == "__main__":
    sys.exit(main())
