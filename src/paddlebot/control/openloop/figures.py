"""Figures for control plans: the field program (paper Fig 9) and 3-D trajectories (Figs 10-11).

All inputs are SI (m, s, Hz); trajectories are drawn in mm. Matplotlib uses the Agg backend
(no display needed); the HTML trajectory plot embeds plotly.js so it opens offline.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ... import units
from ...speedmap_format import (  # noqa: E402
    SpeedSurface,
    crossings,
    read_speed_surface,
)
from .plan import Plan  # noqa: E402

__all__ = ["plot_field_program", "plot_trajectories_3d", "piecewise_linear_trajectories", "plot_speed_maps"]


def piecewise_linear_trajectories(plan: Plan, speed_maps: Sequence, starts_m) -> dict[str, np.ndarray]:
    """Predicted trajectories from the speed maps: robot -> (n_phases + 1, 3) corner points (m).

    Row 0 is the start; row p + 1 the position at the end of phase p (each phase moves robot i
    by ``U_i(f_p) t_p axis_p``; within a phase the mean motion is a straight line). Use this when
    simulated trajectories are not available.
    """
    starts = np.asarray(starts_m, dtype=float).reshape(len(plan.robots), 3)
    steps = plan.phase_displacements(speed_maps)  # (P, n, 3)
    out = {}
    for i, r in enumerate(plan.robots):
        out[r] = np.vstack([starts[i], starts[i] + np.cumsum(steps[:, i, :], axis=0)])
    return out


def _time_label(total_s: float) -> tuple[float, str]:
    if total_s > 3 * 3600:
        return 3600.0, "h"
    if total_s > 300:
        return 60.0, "min"
    return 1.0, "s"


def plot_field_program(plan: Plan, path: str | Path, title: str | None = None) -> Path:
    """Step plot of the field program: frequency (Hz) and field axis versus time (paper Fig 9).

    For axis-aligned plans the lower panel shows the axis (+x ... -z) as a category; for
    arbitrary directions it shows the three components of the unit direction.
    """
    path = Path(path)
    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(8, 5), constrained_layout=True)
    if plan.phases:
        scale, unit = _time_label(plan.total_duration_s)
        t = np.concatenate([plan.start_times_s, [plan.total_duration_s]]) / scale
        f = np.array([p.frequency_Hz for p in plan.phases])
        a1.step(t, np.append(f, f[-1]), where="post", color="C0")
        a1.set_yscale("log" if f.max() / f.min() > 20 else "linear")
        labels = [p.label for p in plan.phases]
        if all(not lab.startswith("(") for lab in labels):
            cats = [c for c in ("+x", "+y", "+z", "-x", "-y", "-z") if c in labels]
            y = np.array([cats.index(lab) for lab in labels])
            a2.step(t, np.append(y, y[-1]), where="post", color="C1")
            a2.set_yticks(range(len(cats)), cats)
            a2.set_ylim(-0.5, len(cats) - 0.5)
            a2.set_ylabel("field axis")
        else:
            ax = np.array([p.axis for p in plan.phases])
            for c, name in enumerate("xyz"):
                a2.step(t, np.append(ax[:, c], ax[-1, c]), where="post", label=f"d_{name}")
            a2.set_ylabel("field direction")
            a2.legend(loc="upper right", fontsize=8)
        for tb in t[1:-1]:
            a1.axvline(tb, color="0.85", lw=0.5, zorder=0)
            a2.axvline(tb, color="0.85", lw=0.5, zorder=0)
        a2.set_xlabel(f"time ({unit})")
    a1.set_ylabel("frequency (Hz)")
    a1.set_title(title or f"field program: {plan.n_phases} phases, {plan.total_duration_s:.4g} s")
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def plot_trajectories_3d(trajectories: Mapping[str, np.ndarray], path_png: str | Path, path_html: str | Path | None = None,
                         targets_m: Mapping[str, Sequence[float]] | None = None, title: str = "robot trajectories") -> list[Path]:
    """3-D trajectories (input m, plotted in mm): a matplotlib PNG and, if ``path_html`` is given,
    an interactive plotly HTML with plotly.js embedded (works offline). Starts are circles, ends
    squares, optional targets crosses. Returns the written paths."""
    written = []
    fig = plt.figure(figsize=(7, 6), constrained_layout=True)
    ax = fig.add_subplot(projection="3d")
    for k, (name, xyz) in enumerate(trajectories.items()):
        p = units.mm(np.asarray(xyz, dtype=float))
        c = f"C{k % 10}"
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=c, label=name)
        ax.scatter(*p[0], color=c, marker="o")
        ax.scatter(*p[-1], color=c, marker="s")
        if targets_m is not None and name in targets_m:
            ax.scatter(*(units.mm(np.asarray(targets_m[name]))), color=c, marker="x", s=60)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.set_title(title)
    ax.legend()
    fig.savefig(path_png, dpi=130)
    plt.close(fig)
    written.append(Path(path_png))
    if path_html is not None:
        import plotly.graph_objects as go

        traces = []
        for name, xyz in trajectories.items():
            p = units.mm(np.asarray(xyz, dtype=float))
            traces.append(go.Scatter3d(x=p[:, 0], y=p[:, 1], z=p[:, 2], mode="lines+markers", name=name,
                                       marker={"size": 3}))
            if targets_m is not None and name in targets_m:
                tg = units.mm(np.asarray(targets_m[name]))
                traces.append(go.Scatter3d(x=[tg[0]], y=[tg[1]], z=[tg[2]], mode="markers", name=f"{name} target",
                                           marker={"symbol": "x", "size": 5}))
        gfig = go.Figure(traces)
        gfig.update_layout(title=title, scene={"xaxis_title": "x (mm)", "yaxis_title": "y (mm)", "zaxis_title": "z (mm)"})
        gfig.write_html(str(path_html), include_plotlyjs=True)
        written.append(Path(path_html))
    return written


def plot_speed_maps(speed_maps: Sequence, path: str | Path, plan: Plan | None = None, title: str | None = None,
                    mark_crossings: bool = False) -> Path:
    """Speed maps U_i(f) (um/s vs Hz, paper Fig 8): each map's error estimate as a band and bars
    where it has one, the plan's phase frequencies (dashed) and the maps' crossings (dotted) if asked.
    Speed surfaces get one panel per (amplitude, duty) slice, each marking its own phases."""
    data = [read_speed_surface(da, k) for k, da in enumerate(speed_maps)]
    nd, na = data[0].duties.size, data[0].amplitudes_T.size
    fig, axes = plt.subplots(nd, na, figsize=(7 if na == 1 else 3.6 * na, 4.5 if nd == 1 else 3.0 * nd),
                             constrained_layout=True, squeeze=False, sharex=True, sharey=True)
    shown_err = False
    for di in range(nd):
        for ai in range(na):
            ax = axes[di, ai]
            amp, duty = data[0].amplitudes_T[ai], data[0].duties[di]
            shown_err |= _draw_slice(ax, data, di, ai, mark_crossings)
            if plan is not None:
                for fr in sorted({p.frequency_Hz for p in plan.phases
                                  if (nd * na == 1 or data[0].slice_index(p.amplitude_T, p.duty) == (di, ai))}):
                    ax.axvline(fr, color="0.7", lw=0.6, ls="--", zorder=0)
            if nd * na > 1:
                ax.set_title(f"{units.mT(amp):.3g} mT, duty {duty:.2g}", fontsize=9)
            if di == nd - 1:
                ax.set_xlabel("drive frequency (Hz)")
            if ai == 0:
                ax.set_ylabel("mean speed (um/s)")
    notes = [n for n, on in (("dotted: crossings", mark_crossings), ("bands: error estimate", shown_err),
                             ("dashed: the plan's phases", plan is not None and nd * na > 1)) if on]
    head = (title or "speed maps") + (f" ({'; '.join(notes)})" if notes else "")
    if nd * na == 1:
        axes[0, 0].set_title(head, fontsize=10)
    else:
        fig.suptitle(head, fontsize=10)
    axes[0, 0].legend(fontsize=8)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return Path(path)


def _draw_slice(ax: Any, data: Sequence[SpeedSurface], di: int, ai: int, mark_crossings: bool) -> bool:
    """One (duty, amplitude) slice of every robot's map on ``ax``; True when an error band was drawn."""
    shown_err = False
    for k, m in enumerate(data):
        color = f"C{k % 10}"
        u, e = m.speeds_m_s[di, ai], m.errors_m_s[di, ai]
        ax.plot(m.frequencies_Hz, units.um(u), "o-", ms=3, color=color, label=m.robot)
        if np.isfinite(e).any():
            ax.fill_between(m.frequencies_Hz, units.um(u - e), units.um(u + e), color=color, alpha=0.25, lw=0)
            ax.errorbar(m.frequencies_Hz, units.um(u), yerr=units.um(e), fmt="none", ecolor=color,
                        elinewidth=0.8, capsize=1.5)
            shown_err = True
    if mark_crossings:
        for i in range(len(data)):
            for j in range(i + 1, len(data)):
                fi = data[i].frequencies_Hz
                for fc in crossings(fi, data[i].speeds_m_s[di, ai],
                                    np.interp(fi, data[j].frequencies_Hz, data[j].speeds_m_s[di, ai])):
                    ax.axvline(fc, color="gray", ls=":", lw=0.8)
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xscale("log")
    ax.grid(alpha=0.3, which="both")
    return shown_err
