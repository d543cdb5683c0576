"""The paper's design studies drawn and compared: Figs 5-8, Table 2 and their report sections.

The studies are defined and run in :mod:`paddlebot.studies.paper`; this module draws each figure and
writes, for each study, the paper's reported value or trend beside the model's with a verdict and a
reason. Nothing here is tuned toward the paper's numbers (design.md 6).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import xarray as xr

from .. import units
from ..control.openloop.figures import plot_speed_maps
from ..speedmap_format import crossings
from ..studies.paper import STUDIES, TABLE2_PAPER, UNALIGNED_PAPER, trend

__all__ = ["plot_studies", "plot_fig8", "report_sections"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


#: How a figure marks a point whose cilium tip would touch the body (the sweep's ``tip_contact``).
CONTACT_LABEL = "tip touches body (not modelled)"


def _contact(ds: xr.Dataset) -> np.ndarray:
    """The sweep's points (flat) whose tip would touch the body (none for a dataset without the flag)."""
    return ds.tip_contact.values.ravel() if "tip_contact" in ds else np.zeros(ds.status.size, dtype=bool)


def plot_studies(results: dict[str, xr.Dataset], out: Path) -> list[Path]:
    """Fig 5, Fig 6 (2x2 panels each), Fig 7 and the Table 2 bar chart."""
    plt = _plt()
    paths = []
    groups = {"fig5": [s for s in STUDIES if s.key.startswith("fig5")],
              "fig6": [s for s in STUDIES if s.key.startswith("fig6")],
              "fig7": [s for s in STUDIES if s.key.startswith("fig7")]}
    titles = {"fig5": "Fig 5: mean speed vs geometry", "fig6": "Fig 6: mean speed vs magnetization and elasticity",
              "fig7": "Fig 7: mean speed vs disk time constant"}
    for g, studies in groups.items():
        n = len(studies)
        fig, axes = plt.subplots(1 if n == 1 else 2, 1 if n == 1 else 2, figsize=(5.5, 4) if n == 1 else (9, 7))
        axes = np.atleast_1d(axes).ravel()
        for ax, st in zip(axes, studies):
            ds = results[st.key]
            x = ds[st.param].values / st.scale
            y = units.um(ds.mean_speed.values)
            ax.plot(x, y, "o-", color="tab:blue")
            bad = ds.status.values != "ok"
            if bad.any():
                ax.plot(x[bad], np.zeros(bad.sum()), "rx", label="failed")
            touch = _contact(ds)
            if touch.any():
                ax.plot(x[touch], y[touch], "o", mfc="none", mec="tab:red", ms=10, label=CONTACT_LABEL)
            if bad.any() or touch.any():
                ax.legend(fontsize=8)
            ax.axhline(0, color="gray", lw=0.8)
            ax.set_xlabel(st.label)
            ax.set_ylabel("mean speed (um/s)")
            if st.key == "fig7_disk_time_constant" or st.key == "fig5_body_radius":
                from matplotlib.ticker import NullFormatter

                ax.set_xscale("log")
                ax.xaxis.set_minor_formatter(NullFormatter())
            ax.grid(alpha=0.3)
        fig.suptitle(titles[g])
        fig.tight_layout()
        p = out / f"{g}.png"
        fig.savefig(p, dpi=120)
        plt.close(fig)
        paths.append(p)
    ds = results["table2"]
    beta = -ds["robot.cilium.magnetization_angle_deg"].values
    fig, ax = plt.subplots(figsize=(5.5, 4))
    xs = np.arange(beta.size)
    bars = ax.bar(xs - 0.2, units.um(ds.mean_speed.values), 0.4, label="model (lag mode, tau_d = 0.2 s)")
    for k, bar in enumerate(b for b, touch in zip(bars, _contact(ds)) if touch):
        bar.set_hatch("//")
        if k == 0:
            bar.set_label(CONTACT_LABEL)  # one legend entry
    paper = [units.um(TABLE2_PAPER.get(float(b), UNALIGNED_PAPER if b == 55 else np.nan)) for b in beta]
    ax2 = ax.twinx()
    ax2.bar(xs + 0.2, paper, 0.4, color="tab:orange", label="paper (right axis)")
    ax.set_xticks(xs, [f"beta={b:g}" + (" (default)" if b == 55 else "") for b in beta])
    ax.set_ylabel("model mean speed (um/s)")
    ax2.set_ylabel("paper mean speed (um/s)")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax2.legend(h1 + h2, l1 + l2, loc="upper center", fontsize=8)
    ax.set_ylim(0, 1.3 * np.nanmax(units.um(ds.mean_speed.values)))
    ax2.set_ylim(0, 1.3 * np.nanmax(paper))
    ax.set_title("Table 2: mean speed vs magnetization angle")
    fig.tight_layout()
    p = out / "table2.png"
    fig.savefig(p, dpi=120)
    plt.close(fig)
    paths.append(p)
    return paths


def plot_fig8(maps: list[xr.DataArray], out: Path) -> Path:
    return plot_speed_maps(maps, out / "fig8.png", title="Fig 8: speed maps of robots 1-3", mark_crossings=True)


def report_sections(results: dict[str, xr.Dataset], maps: list[xr.DataArray]) -> str:
    """Markdown: for each study, the paper's value or trend beside the model's, and why."""
    lines = ["## Table 2: speed vs magnetization angle", "",
             "| beta (deg) | paper (um/s) | model (um/s) |", "|---|---|---|"]
    ds = results["table2"]
    beta = -ds["robot.cilium.magnetization_angle_deg"].values
    v = ds.mean_speed.values
    for b, vi in zip(beta, v):
        p = TABLE2_PAPER.get(float(b), UNALIGNED_PAPER if b == 55 else np.nan)
        name = f"{b:g}" + (" (default, 'unaligned' in the paper)" if b == 55 else "")
        lines.append(f"| {name} | {units.um(p):.2f} | {units.um(vi):.4f} |")
    ratios = [TABLE2_PAPER.get(float(b), UNALIGNED_PAPER if b == 55 else np.nan) / vi for b, vi in zip(beta, v)]
    order = np.argsort(beta)
    tr = trend(beta[order], v[order])
    lines += ["", f"Paper: speed falls as beta grows (10.21, 6.16, 1.53 um/s) and the unaligned design is fastest "
              f"(13.13). Model: speed is **{tr}** in beta. "
              + ("Matches the trend in beta; " if tr == "decreasing" else "Differs in trend; ")
              + "differs on the unaligned design: in `lag` mode (the paper's own assumption, tau_d = 0.2 s for every "
              "row) the disk's magnetization plays no role, so 'aligned vs unaligned' reduces to the cilium's "
              "magnetization angle and the default (-55 deg) is simply beta = 55 deg, continuing the trend. "
              f"Magnitudes are {min(ratios):.0f}-{max(ratios):.0f}x below the paper's: a Stokes disk's broadside drag is only 1.5x its "
              "edgewise drag and the shaft does not feather (design.md 6).", ""]
    for st in STUDIES:
        ds = results[st.key]
        x = ds[st.param].values / st.scale
        y = ds.mean_speed.values
        tr = trend(x, y)
        verdict = "matches" if tr == st.paper_trend else "differs"
        i = int(np.nanargmax(y)) if np.isfinite(y).any() else 0
        lines += [f"## {st.key}: {st.label}", "",
                  f"- paper: {st.paper}",
                  f"- model: {tr}; {units.um(np.nanmin(y)):.3g} to {units.um(np.nanmax(y)):.3g} um/s over "
                  f"{x.min():.3g}-{x.max():.3g}, maximum at {x[i]:.3g}"
                  + (f"; {int((ds.status.values != 'ok').sum())} failed point(s)" if (ds.status.values != 'ok').any() else "")
                  + (f"; {int(_contact(ds).sum())} point(s) where the cilium tip would touch the body (contact is not "
                     "modelled)" if _contact(ds).any() else ""),
                  f"- **{verdict}**, because {st.why(tr)}", ""]
    f = maps[0].frequency.values
    lines += ["## Fig 8: speed maps of robots 1-3", "",
              "| robot | max speed (um/s) at f (Hz) | first negative speed at (Hz) |", "|---|---|---|"]
    first_neg = {}
    for da in maps:
        y = da.values
        i = int(np.nanargmax(y))
        neg = f[y < 0]
        first_neg[da.attrs["robot"]] = float(neg[0]) if neg.size else None
        lines.append(f"| {da.attrs['robot']} | {units.um(y[i]):.3g} at {f[i]:.3g} | "
                     + (f"{neg[0]:.3g}" if neg.size else "never (<= 25 Hz)") + " |")
    cross = []
    for i in range(len(maps)):
        for j in range(i + 1, len(maps)):
            for fc in crossings(f, maps[i].values, maps[j].values):
                cross.append(f"{maps[i].attrs['robot']} / {maps[j].attrs['robot']} at {fc:.2f} Hz")
    c12 = crossings(f, maps[0].values, maps[1].values)
    negs = {k: v for k, v in first_neg.items() if v is not None}
    first = min(negs, key=negs.get) if negs else None
    lines += ["", "Crossings: " + (", ".join(cross) if cross else "none"), "",
              "- paper: robots 1 and 2 cross at 12 Hz. Model: "
              + (f"they cross at {', '.join(f'{c:.2f}' for c in c12)} Hz" if c12 else "they do not cross: robot 1 "
                 "(the fastest disk) is faster at every frequency, since with tau_d = 0.02 s its disk completes "
                 "its turn even at 25 Hz")
              + (" - **matches**." if any(abs(c - 12) < 3 for c in c12) else " - **differs**."),
              "- paper: robot 1 (smallest tau_d) turns negative first. Model: "
              + (f"{first} turns negative first (at {negs[first]:.3g} Hz)" if first else "no robot turns negative")
              + (" - **matches**." if first == maps[0].attrs["robot"] else
                 " - **differs**: the backward swimming at high frequency comes from the cilium's shape "
                 "asymmetry once the disk cannot finish its turn; the disk with the slowest turn relative to "
                 "the stroke loses its oar effect first, and robot 3's larger disk and magnetized length make "
                 "that shape effect strongest."),
              "- Both in the paper and here the three maps differ and (some) cross, and at least one robot has "
              "both signs: that is what makes independent control possible (Sec 2.5).", ""]
    return "\n".join(lines)
