"""The paper's design studies (Table 2, Figs 5-8): their definitions and runs.

Each study is a sweep config in ``examples/studies/``; this module runs them (in parallel, through
the resumable sweep engine and the speed-map cache), the figures and the
comparison with the paper are drawn in :mod:`paddlebot.workflows.paper`.
Nothing here is tuned toward the paper's numbers (design.md 6).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import xarray as xr

from ..configfiles import load_robot, load_toml
from ..resources import EXAMPLES
from .spec import SweepSpec
from .speedmap import speed_maps
from .sweep import run_sweep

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


# ------------------------------------------------------------------------------------------ report


