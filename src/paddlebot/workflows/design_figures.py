"""A design run's figures and tables: the speed maps, the search history, the library, and the
nominal against the scattered plan time (the candidate sets' trade-off, and each scatter combination)."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any, Sequence

import matplotlib
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .. import units  # noqa: E402
from ..control.openloop.figures import plot_speed_maps  # noqa: E402
from ..design.coset import separability  # noqa: E402
from ..design.evaluate import Evaluated  # noqa: E402

__all__ = ["plot_maps", "plot_history", "plot_library", "plot_tradeoff", "write_tradeoff_csv", "write_scatter_csv",
           "read_tradeoff_csv", "plot_scaling"]


def plot_maps(maps: list, path: Path, plan: Any) -> Path | None:
    """The chosen set's final maps (a map without any error-controlled speed is left out; none: no figure)."""

    shown = [m for m in maps if np.isfinite(m.values).any()]
    if not shown:
        return None
    return plot_speed_maps(shown, path, plan if len(shown) == len(maps) else None,
                           title="co-designed set: speed maps (error-controlled)")


def plot_history(history: list[dict[str, Any]], path: Path) -> Path:
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    sp = [h["speed_um_s"] for h in history if h["stage"] == "single"]
    if sp:
        y = np.array(sp, float)
        a1.plot(np.arange(y.size), y, ".", ms=3, color="0.6", label="evaluated (valid)")
        a1.plot(np.arange(y.size), np.fmax.accumulate(np.nan_to_num(y, nan=-np.inf)), "C0-", label="best so far")
        a1.legend()
    a1.set(xlabel="evaluation", ylabel="best speed on the band (um/s)", title="fastest single design")
    co = [h for h in history if h["stage"] != "single"]
    if co:
        J = np.array([h["objective_s"] for h in co], float)
        feas = J < 1e9
        x = np.arange(J.size)
        a2.semilogy(x[feas], J[feas] / 3600, ".", ms=3, color="0.6", label="feasible subsets / candidates")
        best = np.minimum.accumulate(J)
        a2.semilogy(x[best < 1e9], best[best < 1e9] / 3600, "C1-", label="best so far (before the scatter-margin filter)")
        a2.legend()
    a2.set(xlabel="evaluation (subset search, then refinement)", ylabel="planned time (h)", title="robot-set co-design")
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_library(pool: Evaluated, chosen: list[int], path: Path) -> Path:
    """Speed against separability: each valid design's best speed and the median heterogeneity
    index of its pairs with the other valid designs (how differently shaped its map is)."""
    fig, ax = plt.subplots(figsize=(6, 4.5), constrained_layout=True)
    V = np.flatnonzero(pool.valid)
    if V.size >= 2:
        sep = np.array([np.median([separability(pool.U[[i, j]]) for j in V if j != i]) for i in V])
        ax.scatter(units.um(pool.best_speed_m_s[V]), sep, s=12, c="0.5", label="library (within the limits)")
        sel = [k for k, i in enumerate(V) if i in chosen]
        ax.scatter(units.um(pool.best_speed_m_s[V][sel]), sep[sel], s=60, c="C3", marker="*", label="chosen set")
        ax.legend()
    ax.set(xlabel="best forward speed on the band (um/s)", ylabel="separability (median pairwise heterogeneity)",
           title="design library: speed against separability")
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def write_tradeoff_csv(tradeoff: Sequence[dict[str, Any]], path: Path, final: dict[str, float] | None = None) -> Path:
    """tradeoff.csv: each candidate subset the scatter selection tried (search maps: its objective's
    time nominal and at the worst scatter combination, the margin level kept), and the chosen set on
    the final maps (``final``: nominal_s, worst_s)."""
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["set", "maps", "margin_level", "nominal_h", "worst_combination_h"])
        for t in tradeoff:
            w.writerow([f"subset {t['rank']}", "search", t["level"], f"{t['nominal_s'] / 3600:.6g}",
                        f"{t['worst_s'] / 3600:.6g}"])
        if final is not None:
            w.writerow(["chosen", "final", final.get("level", ""), f"{final['nominal_s'] / 3600:.6g}",
                        f"{final['worst_s'] / 3600:.6g}"])
    return path


def read_tradeoff_csv(path: Path) -> list[dict[str, Any]]:
    """The rows of :func:`write_tradeoff_csv`'s file (hours as floats)."""
    with Path(path).open() as fh:
        return [{**r, "nominal_h": float(r["nominal_h"]), "worst_combination_h": float(r["worst_combination_h"])}
                for r in csv.DictReader(fh)]


def write_scatter_csv(sc: Any, path: Path) -> Path:
    """scatter.csv: the first target set's (the paper's) plan time at nominal and at each scatter
    combination of the final report (each robot's corner: signs of the scatter parameters)."""
    n = len(sc.parameters)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["combination", "corners", "first_set_h", "nominal_h", "ratio"])
        for c, (combo, t) in enumerate(zip(sc.combos, sc.first_times_s)):
            signs = " ".join("".join("+" if (k >> (n - 1 - b)) & 1 else "-" for b in range(n)) for k in combo)
            w.writerow([c, signs, f"{t / 3600:.6g}", f"{sc.first_nominal_s / 3600:.6g}",
                        f"{t / sc.first_nominal_s:.4g}" if math.isfinite(t) and sc.first_nominal_s > 0 else ""])
    return path


def plot_tradeoff(series: dict[str, list[dict[str, Any]]], path: Path, title: str = "") -> Path:
    """Nominal against worst-combination plan time: per series (a run, a seed) the candidate sets
    the scatter selection tried on the search maps (dots) and the chosen set on the final maps (a
    star); the 1 h / 2 h targets dashed."""
    fig, ax = plt.subplots(figsize=(6.5, 4.8), constrained_layout=True)
    for k, (name, rows) in enumerate(series.items()):
        cand = [r for r in rows if r["maps"] == "search" and math.isfinite(r["worst_combination_h"])]
        fin = [r for r in rows if r["maps"] == "final"]
        if cand:
            ax.scatter([r["nominal_h"] for r in cand], [r["worst_combination_h"] for r in cand], s=14, color=f"C{k}",
                       alpha=0.6, label=f"{name}: candidate sets (search maps)")
        if fin:
            ax.scatter([r["nominal_h"] for r in fin], [r["worst_combination_h"] for r in fin], s=160, marker="*",
                       color=f"C{k}", edgecolor="k", label=f"{name}: chosen set (final maps)")
    ax.axvline(1.0, color="0.5", ls="--", lw=1)
    ax.axhline(2.0, color="0.5", ls="--", lw=1)
    lo, hi = ax.get_xlim()
    ax.plot([lo, hi], [lo, hi], color="0.8", lw=1, label="worst = nominal")
    ax.set_xlim(lo, hi)
    ax.set(xscale="log", yscale="log", xlabel="nominal plan time (h)",
           ylabel="plan time at the worst +-10 % combination (h)",
           title=title or "nominal against scattered plan time")
    for axis in (ax.xaxis, ax.yaxis):  # a decade or two: label the minor ticks too
        axis.set_minor_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
        axis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
    ax.legend(fontsize=7)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_scaling(rows: Sequence[dict[str, Any]], path: Path, verified: Sequence[dict[str, Any]] = (),
                 title: str = "") -> Path:
    """Time to target against the number of robots (``benchmarks/bench_scaling.py``'s rows: robots,
    plan_h, lp_bound_h, ideal_bound_h, phases, planner_cpu_s), with ``verified`` design runs' plans
    (robots, plan_h) marked; log time axis, phases and the planner's time on the right panel."""
    rows = sorted((r for r in rows if "plan_h" in r), key=lambda r: r["robots"])
    K = [r["robots"] for r in rows]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    a1.plot(K, [r["plan_h"] for r in rows], "o-", label="co-designed set: whole-cycle plan")
    a1.plot(K, [r["lp_bound_h"] for r in rows], "s--", label="its LP bound")
    a1.plot(K, [r["ideal_bound_h"] for r in rows], "^:", label="ideal set's bound")
    if verified:
        a1.plot([v["robots"] for v in verified], [v["plan_h"] for v in verified], "*", ms=12,
                label="design run (final maps, simulated)")
    a1.set(xlabel="robots", ylabel="time to target (h)", yscale="log", xticks=K, title=title or "time to target")
    a1.legend(fontsize=8)
    a2.plot(K, [r["phases"] for r in rows], "o-", color="C0", label="phases")
    a2.set(xlabel="robots", ylabel="phases", xticks=K)
    b2 = a2.twinx()
    b2.plot(K, [r["planner_cpu_s"] for r in rows], "s--", color="C3", label="planner CPU time")
    b2.set_ylabel("planner CPU time (s; wall is load-dependent)", color="C3")
    a2.set_title("plan size and planner time")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
