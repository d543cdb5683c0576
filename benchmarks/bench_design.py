"""Benchmark of the design study. Run: `.venv/bin/python benchmarks/bench_design.py [--workers 2]`.

Runs ``examples/design/paper_targets.toml`` twice on a local cluster of ``--workers`` processes:
cold (a fresh cache directory: every simulation computed) and warm (the same cache: every batch read
back from its store), and prints a table of wall times per stage with the study's figures (fastest
single design at 7 mT, the co-designed set's +x/+y/+z plan time against the paper robots' 63.3 h
signed-axes plan, simulated final errors against the tolerance). Target: cold < 15 min on 2 cores.
``--cache DIR`` reuses a cache (then both runs are warm); ``--quick`` times the reproduce section.
"""

from __future__ import annotations

import argparse
import tempfile
import time
import warnings
from pathlib import Path

from rich.console import Console
from rich.table import Table

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--cache", type=Path, default=None)
    ap.add_argument("--quick", action="store_true", help="time design_section(quick=True) instead")
    args = ap.parse_args()
    warnings.simplefilter("ignore")

    import os

    from paddlebot.cluster import dask_client
    from paddlebot.workflows.design import design_section, run_design

    tmp = tempfile.TemporaryDirectory()
    cache = args.cache or Path(tmp.name) / "cache"
    os.environ["PADDLEBOT_CACHE_DIR"] = str(cache)  # the final maps' cache too
    runs = []
    with dask_client(None, args.workers) as client:
        for label in ("cold", "warm"):
            t0 = time.perf_counter()
            out = Path(tmp.name) / label
            if args.quick:
                _, res = design_section(out, client, quick=True)
            else:
                res = run_design(ROOT / "examples" / "design" / "paper_targets.toml", out, client=client, cache_dir=cache)
            runs.append((label, time.perf_counter() - t0, res))

    con = Console()
    t = Table(title=f"design study {'(reproduce quick section)' if args.quick else 'examples/design/paper_targets.toml'}, "
                    f"{args.workers} workers")
    stages = list(runs[0][2]["timings"])
    t.add_column("run")
    for s in stages:
        t.add_column(f"{s} (s)", justify="right")
    t.add_column("wall (s)", justify="right")
    for label, wall, res in runs:
        t.add_row(label, *(f"{res['timings'][s]:.1f}" for s in stages), f"{wall:.1f}")
    con.print(t)
    res = runs[0][2]
    s, p = res["single"], res["plan"]
    f = Table(title="figures (cold run)", show_header=False)
    f.add_row("fastest single design", f"{s.speed_m_s * 1e6:.4g} +- {s.speed_error_m_s * 1e6:.2g} um/s at "
              f"{s.frequency_Hz:.3g} Hz, {res['space'].drive.amplitude_T * 1e3:g} mT ({s.body_lengths_per_s:.3g} body lengths/s)")
    f.add_row("same cilium, no disk", f"{s.no_disk_speed_m_s * 1e6:.4g} um/s")
    if p.get("feasible"):
        f.add_row("co-designed plan (+x/+y/+z)", f"{p['time_s'] / 3600:.3g} h, {p['phases']} phases; "
                  f"{63.3 / (p['time_s'] / 3600):.1f}x shorter than 63.3 h")
        if "verification" in p:
            tol = res["space"].planner.position_tol_m * 1e6
            f.add_row("simulated errors", ", ".join(f"{e * 1e6:.1f}" for e in p["simulated_error_m"]) + f" um (tol {tol:g} um)")
            c = p.get("corrected")
            if c and c.get("feasible"):
                f.add_row("transient-compensated plan", f"{c['time_s'] / 3600:.3g} h; errors "
                          + ", ".join(f"{e * 1e6:.1f}" for e in c["simulated_error_m"]) + " um")
    else:
        f.add_row("co-designed plan", "infeasible")
    f.add_row("target sets feasible (sampled)", f"{res['sets'] - res['sets_infeasible']} of {res['sets']}")
    bc = res.get("box")
    if bc is not None:
        f.add_row("whole box (exact, vertices)", (f"feasible; worst case {bc.worst_s / 3600:.3g} h" if bc.feasible else
                                                  f"{bc.n_infeasible} of {len(bc.vertices)} vertices infeasible"))
    sc = res["scatter"]
    f.add_row("+-10 % scatter (final set)", f"{sc.infeasible} (combination, set) pairs lost of {sc.combinations} x {sc.sets}; "
              f"box lost at {sc.box_lost} of {sc.combinations}; paper targets worst {sc.first_worst_s / 3600:.3g} h")
    con.print(f)
    tmp.cleanup()


if __name__ == "__main__":
    main()
