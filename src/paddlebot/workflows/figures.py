"""Figures of a single simulation: the paper's Fig 3 (one steady cycle) and Fig 4 (stroke shapes)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import xarray as xr  # noqa: E402

from .. import units


def _shade_strokes(ax, ds: xr.Dataset) -> None:
    t = ds.time.values
    pos = ds.field.values > 0
    edges = np.flatnonzero(np.diff(pos.astype(int))) + 1
    bounds = np.concatenate([[0], edges, [t.size - 1]])
    for a, b in zip(bounds[:-1], bounds[1:]):
        if pos[a]:
            ax.axvspan(t[a], t[b], color="tab:blue", alpha=0.07, lw=0)


def plot_cycle(ds: xr.Dataset, path: str | Path, title: str = "") -> Path:
    """Fig 3: disk drag, cilium end angle, disk angle and body displacement over one steady cycle."""
    fig, axes = plt.subplots(4, 1, figsize=(6.5, 8.0), sharex=True)
    t = ds.time.values
    axes[0].plot(t, ds.disk_drag.values * 1e12, color="k")
    axes[0].set_ylabel("disk drag (pN)")
    axes[1].plot(t, ds.tip_angle.values, color="tab:red")
    axes[1].set_ylabel("cilium end angle (deg)")
    axes[2].plot(t, ds.disk_angle.values, color="tab:green")
    axes[2].axhline(85, ls=":", c="gray")
    axes[2].axhline(5, ls=":", c="gray")
    axes[2].set_ylabel("disk angle (deg)")
    axes[3].plot(t, units.um(ds.body_position.values), color="tab:blue")
    axes[3].set_ylabel("displacement (um)")
    axes[3].set_xlabel("time in steady cycle (s)")
    for ax in axes:
        _shade_strokes(ax, ds)
        ax.grid(alpha=0.3)
    v = units.um(ds.attrs.get("mean_speed_m_s", float("nan")))
    fig.suptitle(title or f"one steady cycle (shaded: +B propulsive stroke); mean speed {v:.3g} um/s")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def plot_shapes(ds: xr.Dataset, path: str | Path, title: str = "") -> Path:
    """Fig 4: cilium shapes during the propulsive (+B) and recovery (-B) strokes."""
    fig, ax = plt.subplots(figsize=(6.0, 5.0))
    for i in range(ds.sizes["instant"]):
        prop = str(ds.stroke.values[i]) == "propulsive"
        ax.plot(units.um(ds.shape_x.values[i]), units.um(ds.shape_y.values[i]),
                color="tab:blue" if prop else "tab:red", ls="-" if prop else "--",
                marker="*" if prop else "o", markevery=[-1], lw=1.2,
                label=("propulsive (+B)" if prop else "recovery (-B)") if i in (0, ds.sizes["instant"] - 1) else None)
    ax.axhline(0, color="k", lw=2)
    ax.set_aspect("equal")
    ax.set_xlabel("x (um, swim axis; forward is -x)")
    ax.set_ylabel("y (um)")
    ax.legend(loc="lower left", fontsize=8)
    ax.set_title(title or "cilium shapes over one steady cycle")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path
