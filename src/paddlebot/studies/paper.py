"""The paper's design studies (Table 2, Figs 5-8): definitions, runs, figures and the comparison.

Each study is a sweep config in ``examples/studies/``; this module runs them (in parallel, through
the resumable sweep engine and the speed-map cache), draws each figure and writes, for each
study, the paper's reported value or trend beside the model's with a verdict and a reason.
Nothing here is tuned toward the paper's numbers (design.md 6).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import xarray as xr

from ..control.speeds import crossings
from ..params import load_robot, load_toml
from .speedmap import speed_maps
from .spec import SweepSpec
from .sweep import run_sweep

EXAMPLES = Path(__file__).resolve().parents[3] / "examples"
if not EXAMPLES.is_dir():  # installed non-editable: fall back to the working directory
    EXAMPLES = Path.cwd() / "examples"
STUDIES_DIR = EXAMPLES / "studies"


@dataclass(frozen=True)
class Study:
    """One sweep study of the paper."""

    key: str
    param: str  # dotted name of the swept parameter
    label: str  # axis label
    scale: float  # plotted value = parameter / scale
    paper: str  # what the paper reports
    paper_trend: str  # "increasing" | "decreasing" | "peak" | "table"
    why: Callable[[str], str] = field(default=lambda trend: "")


def _why_body(trend: str) -> str:
    return (
        "with 40 paddles the cilia and disks carry ~94 % of the robot's drag (N (C_N L + mu K) ~ 1.3e-5 N s/m "
        "vs 8.5 mu r_m = 8.5e-7 N s/m), so the body radius matters only once it is several hundred um; "
        "the paper's strong dependence needs its N-counted-twice force balance (Eqs 26 + 29)"
    )


def _why_disk(trend: str) -> str:
    return (
        "a larger disk adds propulsive drag at the tip but its rotational drag (32/3 mu r_d^3) and "
        "translational drag slow the cilium's sweep; past ~5-10 um the slower, smaller stroke wins. "
        "The paper's monotonic rise assumes the disk moves the fluid without loading the cilium"
        if trend != "increasing" else "more blade area gives more thrust"
    )


def _why_diameter(trend: str) -> str:
    return (
        "a thin cilium carries too little magnetic moment (m ~ d^2) to swing, a thick one is too stiff "
        "(EI ~ d^4): an optimum in between, as the paper describes (its 'R < 12 nm' reads as ~0.12 um)"
    )


def _why_length(trend: str) -> str:
    return (
        "with the magnetized length fixed at the tip, a short cilium is too stiff for the tip torque "
        "(swing ~ torque L / EI) and a long one too slow (tau ~ L^4); the model shows an optimum "
        "rather than the paper's monotone decrease"
    )


def _why_modulus(trend: str) -> str:
    return (
        "in the reconstruction the magnetic tip torque (~1.8 EI/L) is only just enough to swing the "
        "cilium, so a stiffer cilium swings less and the speed falls; the paper's 'faster bending time "
        "constant' gain applies to a cilium too slow to follow the field, which the default is not"
        if trend != "increasing" else "a stiffer cilium recovers faster within each stroke"
    )


def _why_monotone(trend: str) -> str:
    return "a larger magnetic torque gives a larger swing" if trend == "increasing" else \
        "the swing saturates once the cilium reaches the field-aligned equilibrium within a stroke"


def _why_tau(trend: str) -> str:
    return (
        "the slower the disk feathers, the less its drag differs between the strokes "
        "(a faster disk is never slower in lag mode)" if trend == "decreasing" else
        "the optimum tau_d is not zero when the disk must stay square through the whole sweep"
    )


STUDIES: tuple[Study, ...] = (
    Study("fig5_body_radius", "robot.body.radius_m", "body radius (um)", 1e-6,
          "speed falls with body radius (larger body drag)", "decreasing", _why_body),
    Study("fig5_disk_radius", "robot.disk.radius_m", "disk radius (um)", 1e-6,
          "speed rises with disk radius", "increasing", _why_disk),
    Study("fig5_cilium_radius", "robot.cilium.diameter_m", "cilium radius (um)", 2e-6,
          "speed first rises then falls with cilium radius", "peak", _why_diameter),
    Study("fig5_cilium_length", "robot.cilium.length_m", "cilium length (um)", 1e-6,
          "speed falls with cilium length (slower bending dominates)", "decreasing", _why_length),
    Study("fig6_field", "field.amplitude_T", "field amplitude (mT)", 1e-3,
          "speed rises with field strength", "increasing", _why_monotone),
    Study("fig6_magnetization", "robot.cilium.magnetization_A_per_m", "cilium magnetization (kA/m)", 1e3,
          "speed rises with magnetization", "increasing", _why_monotone),
    Study("fig6_magnetized_length", "robot.cilium.magnetized_length_m", "magnetized length (um)", 1e-6,
          "speed rises with magnetized length", "increasing", _why_monotone),
    Study("fig6_youngs_modulus", "robot.cilium.youngs_modulus_Pa", "Young's modulus (MPa)", 1e6,
          "speed rises with Young's modulus", "increasing", _why_modulus),
    Study("fig7_disk_time_constant", "robot.disk.time_constant_s", "disk time constant (s)", 1.0,
          "speed falls as the disk time constant grows", "decreasing", _why_tau),
)

TABLE2_PAPER = {15.0: 10.21e-6, 30.0: 6.16e-6, 45.0: 1.53e-6}
UNALIGNED_PAPER = 13.13e-6


def trend(x: np.ndarray, y: np.ndarray) -> str:
    """Shape of y(x): 'increasing', 'decreasing', 'peak', 'dip' or 'flat' (ignoring NaNs)."""
    m = np.isfinite(y)
    x, y = np.asarray(x)[m], np.asarray(y)[m]
    if y.size < 2:
        return "flat"
    span = np.ptp(y)
    if span <= 0.1 * max(np.abs(y).max(), 1e-30):
        return "flat"  # within 10 %: no trend worth the name
    tol = 0.01 * span
    d = np.diff(y)
    if np.all(d >= -tol):
        return "increasing"
    if np.all(d <= tol):
        return "decreasing"
    i = int(np.argmax(y))
    return "peak" if 0 < i < y.size - 1 and y[i] - max(y[0], y[-1]) > tol else "dip"


def _quick_spec(spec: SweepSpec, num: int) -> SweepSpec:
    axes = {}
    for k, vals in spec.axes.items():
        if len(vals) > num:
            idx = np.unique(np.round(np.linspace(0, len(vals) - 1, num)).astype(int))
            vals = [vals[i] for i in idx]
        axes[k] = list(vals)
    return SweepSpec(name=f"{spec.name}_quick", mode=spec.mode, robot=spec.robot, field=spec.field,
                     solver=spec.solver, axes=axes, description=spec.description + " (quick)")


def load_study(key: str, quick: bool = False) -> SweepSpec:
    spec = SweepSpec.from_toml(STUDIES_DIR / f"{key}.toml")
    return _quick_spec(spec, 5) if quick else spec


def run_studies(out: Path, quick: bool = False, client: Any = None, progress: bool = True) -> dict[str, xr.Dataset]:
    """Run Table 2 and the Fig 5-7 sweeps into resumable stores under ``out/stores``."""
    results = {}
    for key in ["table2"] + [s.key for s in STUDIES]:
        spec = load_study(key, quick)
        results[key] = run_sweep(spec, store=out / "stores" / f"{spec.name}.zarr", client=client,
                                 progress=progress, overwrite=True)
    return results


def fig8_config(quick: bool = False) -> tuple[list, np.ndarray]:
    """Robots 1-3 and the Fig 8 frequency grid (log-spaced, 0.3-25 Hz; 50 points, 12 if quick)."""
    path = STUDIES_DIR / "fig8_speed_maps.toml"
    cfg = load_toml(path)["speedmap"]
    robots = [load_robot((path.parent / p).resolve()) for p in cfg["robots"]]
    fr = cfg["frequencies_Hz"]
    num = 12 if quick else int(fr["num"])
    freqs = np.geomspace(fr["start"], fr["stop"], num) if fr.get("spacing", "log") == "log" else \
        np.linspace(fr["start"], fr["stop"], num)
    return robots, np.round(freqs, 6)


def fig8_maps(quick: bool = False, client: Any = None, progress: bool = True) -> list[xr.DataArray]:
    robots, freqs = fig8_config(quick)
    return speed_maps(robots, freqs, client=client, progress=progress)


# ------------------------------------------------------------------------------------------ figures


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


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
            y = ds.mean_speed.values * 1e6
            ax.plot(x, y, "o-", color="tab:blue")
            bad = ds.status.values != "ok"
            if bad.any():
                ax.plot(x[bad], np.zeros(bad.sum()), "rx", label="failed")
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
    ax.bar(xs - 0.2, ds.mean_speed.values * 1e6, 0.4, label="model (lag mode, tau_d = 0.2 s)")
    paper = [TABLE2_PAPER.get(float(b), UNALIGNED_PAPER if b == 55 else np.nan) * 1e6 for b in beta]
    ax2 = ax.twinx()
    ax2.bar(xs + 0.2, paper, 0.4, color="tab:orange", label="paper (right axis)")
    ax.set_xticks(xs, [f"beta={b:g}" + (" (default)" if b == 55 else "") for b in beta])
    ax.set_ylabel("model mean speed (um/s)")
    ax2.set_ylabel("paper mean speed (um/s)")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax2.legend(h1 + h2, l1 + l2, loc="upper center", fontsize=8)
    ax.set_ylim(0, 1.3 * np.nanmax(ds.mean_speed.values * 1e6))
    ax2.set_ylim(0, 1.3 * np.nanmax(paper))
    ax.set_title("Table 2: mean speed vs magnetization angle")
    fig.tight_layout()
    p = out / "table2.png"
    fig.savefig(p, dpi=120)
    plt.close(fig)
    paths.append(p)
    return paths


def plot_fig8(maps: list[xr.DataArray], out: Path) -> Path:
    from ..control.figures import plot_speed_maps

    return plot_speed_maps(maps, out / "fig8.png", title="Fig 8: speed maps of robots 1-3", mark_crossings=True)


# ------------------------------------------------------------------------------------------ report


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
        lines.append(f"| {name} | {p * 1e6:.2f} | {vi * 1e6:.4f} |")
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
                  f"- model: {tr}; {np.nanmin(y) * 1e6:.3g} to {np.nanmax(y) * 1e6:.3g} um/s over "
                  f"{x.min():.3g}-{x.max():.3g}, maximum at {x[i]:.3g}"
                  + (f"; {int((ds.status.values != 'ok').sum())} failed point(s)" if (ds.status.values != 'ok').any() else ""),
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
        lines.append(f"| {da.attrs['robot']} | {y[i] * 1e6:.3g} at {f[i]:.3g} | "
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
