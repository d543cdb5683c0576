"""Benchmark of the fastest-design search: how far apart its seeds end.
Run: `.venv/bin/python benchmarks/bench_search.py --budget 600 [--seeds 0 1 2 3] [--workers 2] [--json FILE]`.

For each ``search.seed`` it runs the fastest-design search of ``examples/design/paper_targets.toml``
(:func:`paddlebot.design.single.fastest_design`, as ``paddlebot design`` does: the seed's Halton
library first, whose fastest valid designs seed the first population) with ``search.single_budget =
--budget`` designs (restarts with populations growing ``single_pop_growth``-fold; ``--maxiter``
caps each restart's generations, default 1000: restarts end when they stall, after ``--stall``
generations without a 0.1 % gain (default the spec's ``single_stall``), or when the budget is spent;
``--budget 0``: the spec's own search settings). It prints a table per
seed: the returned design's speed on the final (error-controlled) maps with its error estimate and
frequency, its speed on the search maps, which of the finalists re-ranked on the final maps won,
the designs evaluated, the restarts (population x generations, how each ended), the wall times of
the library and of the search (final maps included); and the spread of the final speeds over the
seeds, max/min - 1; and the best search-map speed after 100, 200, ... designs per seed with its
spread over the seeds (from one run: the budget at which the seeds come together). ``--optimiser
de|cma``, ``--popsize``, ``--margin`` override ``search.single_optimiser``, ``single_popsize``,
``single_margin``; ``--workers 0`` evaluates in this process (no Dask); ``--spec`` another design
space (a cheaper proxy). ``--json FILE`` writes the same as JSON (after each seed too). A fresh cache directory unless
``--cache DIR`` (then warm batches are read back). ``--no-library`` starts from the Latin hypercube
alone.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "examples" / "design" / "paper_targets.toml"
CHECKPOINTS = (100, 200, 300, 400, 600, 800, 1000, 1200, 1500, 2000, 2500, 3000, 4000, 5000, 6000, 8000)


def run_seed(spec: Path, seed: int, args: argparse.Namespace, client: Any, cache: Path) -> dict[str, Any]:
    """One seed's search; its figures as a JSON-ready dict (speeds in um/s)."""
    from paddlebot.design.evaluate import evaluate_designs
    from paddlebot.design.single import fastest_design
    from paddlebot.design.space import load_design_space
    from paddlebot.workflows.design import LIBRARY_CHUNK, _library

    space = load_design_space(spec)
    upd: dict[str, Any] = {"seed": seed}
    if args.budget > 0:
        upd.update(single_budget=args.budget, single_maxiter=args.maxiter)
    if args.finalists is not None:
        upd["single_finalists"] = args.finalists
    if args.stall is not None:
        upd["single_stall"] = args.stall
    if args.optimiser is not None:
        upd["single_optimiser"] = args.optimiser
    if args.popsize is not None:
        upd["single_popsize"] = args.popsize
    if args.margin is not None:
        upd["single_margin"] = args.margin
    space = space.model_copy(update={"search": space.search.model_copy(update=upd)})
    kw: dict[str, Any] = {"client": client, "cache_dir": cache}
    t0 = time.perf_counter()
    lib = None if args.no_library else evaluate_designs(space, _library(space), label="library", chunk=LIBRARY_CHUNK, **kw)
    t1 = time.perf_counter()
    s = fastest_design(space, library=lib, log=print if args.verbose else (lambda m: None), **kw)
    t2 = time.perf_counter()
    best, curve = float("nan"), []
    for h in s.history:  # the best valid search-map speed after each design evaluated
        if h["valid"] and not best >= h["speed_um_s"]:
            best = h["speed_um_s"]
        curve.append(best)
    won = next((i + 1 for i, c in enumerate(s.finalists) if c["values"] == s.values), 0)
    return {"seed": seed, "speed_um_s": s.speed_m_s * 1e6, "error_um_s": s.speed_error_m_s * 1e6,
            "frequency_Hz": s.frequency_Hz, "search_speed_um_s": s.search_speed_m_s * 1e6, "valid_final": s.valid_final,
            "finalist": won, "finalists": [{"speed_um_s": c["speed_m_s"] * 1e6, "search_speed_um_s": c["search_speed_m_s"] * 1e6,
                                             "frequency_Hz": c["frequency_Hz"], "valid_final": c["valid_final"]}
                                            for c in s.finalists],
            "evaluations": s.evaluations, "restarts": s.restarts, "values": s.values, "active_bounds": s.active_bounds,
            "library_s": t1 - t0, "search_s": t2 - t1,
            "best_by_designs": {n: curve[n - 1] for n in CHECKPOINTS if n <= len(curve)}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--budget", type=int, default=600, help="search.single_budget (designs); 0: the spec's own settings")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--maxiter", type=int, default=1000, help="search.single_maxiter: generations per restart at most")
    ap.add_argument("--finalists", type=int, default=None, help="search.single_finalists (default: the spec's)")
    ap.add_argument("--stall", type=int, default=None, help="search.single_stall (default: the spec's)")
    ap.add_argument("--optimiser", choices=["de", "cma"], default=None, help="search.single_optimiser (default: the spec's)")
    ap.add_argument("--margin", type=float, default=None, help="search.single_margin (default: the spec's)")
    ap.add_argument("--popsize", type=int, default=None, help="search.single_popsize (default: the spec's)")
    ap.add_argument("--workers", type=int, default=2, help="local Dask workers; 0: serial, in this process")
    ap.add_argument("--spec", type=Path, default=SPEC)
    ap.add_argument("--cache", type=Path, default=None)
    ap.add_argument("--no-library", action="store_true")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--verbose", action="store_true", help="print the search's progress lines")
    args = ap.parse_args()
    warnings.simplefilter("ignore")

    from paddlebot.cluster import dask_client

    tmp = tempfile.TemporaryDirectory()
    cache = args.cache or Path(tmp.name) / "cache"
    os.environ["PADDLEBOT_CACHE_DIR"] = str(cache)
    rows = []
    t0 = time.perf_counter()
    with (dask_client(None, args.workers) if args.workers > 0 else contextlib.nullcontext("serial")) as client:
        for seed in args.seeds:
            rows.append(run_seed(args.spec, seed, args, client, cache))
            r = rows[-1]
            print(f"seed {seed}: {r['speed_um_s']:.4g} um/s at {r['frequency_Hz']:.3g} Hz, {r['evaluations']} designs, "
                  f"{r['search_s']:.0f} s", flush=True)
            if args.json:  # each seed as it ends (a long run can be read part-way)
                args.json.write_text(json.dumps({"rows": rows, "partial": True}, indent=1, default=float))
    wall = time.perf_counter() - t0
    v = [r["speed_um_s"] for r in rows]
    spread = max(v) / min(v) - 1 if min(v) > 0 else float("inf")

    budget = f"budget {args.budget}" if args.budget > 0 else "the spec's search settings"
    t = Table(title=f"fastest design, {args.spec.name}, {budget}, {args.workers} workers")
    for c in ("seed", "um/s (final)", "+-", "Hz", "um/s (search)", "finalist", "designs", "restarts (pop x gens, end)",
              "library (s)", "search (s)"):
        t.add_column(c, justify="right")
    for r in rows:
        rs = ", ".join(f"{x['population']}x{x['generations']} {x['ended']}" for x in r["restarts"])
        t.add_row(str(r["seed"]), f"{r['speed_um_s']:.4g}" + ("" if r["valid_final"] is None else " (invalid)"),
                  f"{r['error_um_s']:.2g}", f"{r['frequency_Hz']:.3g}", f"{r['search_speed_um_s']:.4g}",
                  f"{r['finalist']} of {len(r['finalists'])}", str(r["evaluations"]), rs, f"{r['library_s']:.0f}",
                  f"{r['search_s']:.0f}")
    con = Console(width=200)
    con.print(t)
    c = Table(title="best search-map speed (um/s) after n designs, and its spread over the seeds (max/min - 1)")
    for col in ["designs"] + [f"seed {r['seed']}" for r in rows] + ["spread"]:
        c.add_column(col, justify="right")
    for n in CHECKPOINTS:
        b = [r["best_by_designs"].get(n, float("nan")) for r in rows]
        if all(x == x for x in b):
            c.add_row(str(n), *[f"{x:.4g}" for x in b], f"{max(b) / min(b) - 1:.3f}" if min(b) > 0 else "inf")
    con.print(c)
    con.print(f"spread over seeds {args.seeds}: max/min - 1 = {spread:.3f} ({min(v):.4g} - {max(v):.4g} um/s); "
              f"wall {wall:.0f} s")
    if args.json:
        args.json.write_text(json.dumps({"spec": str(args.spec), "budget": args.budget, "maxiter": args.maxiter,
                                         "stall": args.stall, "optimiser": args.optimiser, "popsize": args.popsize,
                                         "margin": args.margin,
                                         "workers": args.workers, "library": not args.no_library, "rows": rows,
                                         "spread": spread, "wall_s": wall}, indent=1, default=float))
        con.print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
