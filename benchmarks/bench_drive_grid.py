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
from pathlib import Path

from rich.console import Console
from rich.table import Table

from paddlebot.workflows.time_to_target import drive_grid_plans, variant_request


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=None, help="frequency grid points (default: the request's)")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    rows = drive_grid_plans(client=None, count=a.count, progress=True)
    count = variant_request(False, False, a.count)["planner"]["frequencies_Hz"]["count"]
    t = Table(title=f"paper Sec 2.5, signed axes, whole cycles ({count} frequencies)")
    for c in ("variant", "plan (h)", "vs frequency only", "phases", "amplitudes (mT)", "duties", "max |U| (um/s)",
              "columns", "maps (s)"):
        t.add_column(c)
    ref = rows[0]["plan_h"]
    for r in rows:
        t.add_row(r["variant"], f"{r['plan_h']:.2f}", f"{r['plan_h'] / ref:.2f}x", str(r["phases"]),
                  ", ".join(f"{v:g}" for v in r["amplitudes_mT"]), ", ".join(f"{v:g}" for v in r["duties"]),
                  f"{r['max_speed_um_s']:.3g}", str(r["columns"]), f"{r['maps_s']:.0f}")
    Console(width=150).print(t)
    if a.json:
        a.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
