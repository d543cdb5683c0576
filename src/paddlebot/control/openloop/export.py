"""Turn a :class:`~paddlebot.control.openloop.plan.Plan` into a sampled field program for coil drivers.

The field is ``B(t) = b(theta(t)) * axis_p`` in phase ``p``, where ``theta`` is the cycle phase
(in cycles), accumulated across phases so that frequency changes are phase continuous
(design.md sec 4), and ``b`` is the waveform:

- ``square``: bipolar, duty ``D`` (the phase's, 0.5 by default): ``+B0`` for the first ``D`` of every cycle, ``-B0`` for the rest;
- ``sine``: ``B0 sin(2 pi theta)``.

Samples are at ``t_n = n / sample_rate_Hz``; sample ``n`` belongs to phase ``p`` when
``start_p <= t_n < end_p`` (boundaries are rounded to the sample grid with a 1e-6-sample
tolerance, so a phase of whole cycles whose duration is a multiple of the sample period gets
exactly ``duration * rate`` samples). Coil currents are ``I_c = B_c / calibration_c`` per axis
``c`` (calibration in T/A).
"""

from __future__ import annotations

import csv
import math
import warnings
from pathlib import Path
from typing import Sequence

import numpy as np
import xarray as xr

from ...drive import period_segments
from ...field import value_at_phase
from .plan import Plan

__all__ = ["sample_field", "write_field_program", "phase_table", "write_phase_table", "DEFAULT_MAX_SAMPLES"]

#: Refuse to sample more than this many points (a plan of hours at kHz is GBs of CSV);
#: the phase table is the compact description a driver can play from.
DEFAULT_MAX_SAMPLES = 20_000_000


def phase_boundaries(plan: Plan, fs: float) -> np.ndarray:
    """(n_phases + 1,) sample index of each phase boundary."""
    ends = np.concatenate([[0.0], np.cumsum(plan.durations_s)])
    return np.ceil(np.round(ends * fs, 6)).astype(np.int64)


def n_samples(plan: Plan, sample_rate_Hz: float) -> int:
    """Number of samples :func:`sample_field` produces."""
    return int(phase_boundaries(plan, sample_rate_Hz)[-1]) if plan.phases else 0


def sample_field(plan: Plan, sample_rate_Hz: float, calibration_T_per_A: Sequence[float] | None = None,
                 max_samples: int = DEFAULT_MAX_SAMPLES) -> xr.Dataset:
    """Sample the plan's field.

    Parameters
    ----------
    plan : the plan.
    sample_rate_Hz : samples per second (must exceed twice the highest phase frequency; a
        warning below 20x, where a square wave's edges are visibly quantised).
    calibration_T_per_A : (cx, cy, cz) coil constants (T/A) or None for no currents.
    max_samples : ValueError above this (lower the rate or use the phase table).

    Returns
    -------
    Dataset with coordinate ``time`` (s) and variables ``Bx, By, Bz`` (T), ``Ix, Iy, Iz`` (A, when
    calibrated), ``phase`` (phase index per sample), ``frequency`` (Hz) and ``cycle_phase``
    (cycles since t = 0, continuous across phases).
    """
    fs = float(sample_rate_Hz)
    if not (fs > 0 and math.isfinite(fs)):
        raise ValueError(f"sample_rate_Hz = {sample_rate_Hz!r} must be a positive number (Hz)")
    fmax = max((p.frequency_Hz for p in plan.phases), default=0.0)
    if plan.phases and fs <= 2 * fmax:
        raise ValueError(f"sample_rate_Hz = {fs:g} must exceed 2 x the highest phase frequency ({fmax:g} Hz)")
    if plan.phases and fs < 20 * fmax:
        warnings.warn(f"sample_rate_Hz = {fs:g} is below 20 x the highest phase frequency ({fmax:g} Hz): "
                      f"square-wave edges are quantised to 1/{fs:g} s", stacklevel=2)
    cal = None
    if calibration_T_per_A is not None:
        cal = np.asarray(calibration_T_per_A, dtype=float)
        if cal.shape != (3,) or np.any(~np.isfinite(cal)) or np.any(cal <= 0):
            raise ValueError(f"calibration_T_per_A must be three positive numbers (T/A), got {calibration_T_per_A!r}")
    bnd = phase_boundaries(plan, fs) if plan.phases else np.zeros(1, dtype=np.int64)
    N = int(bnd[-1])
    if N > max_samples:
        raise ValueError(
            f"the plan lasts {plan.total_duration_s:.6g} s: {N} samples at {fs:g} Hz exceed max_samples = "
            f"{max_samples}; lower sample_rate_Hz, raise max_samples, or drive from the phase table")
    counts = np.diff(bnd)
    idx = np.repeat(np.arange(len(plan.phases)), counts)
    t = np.arange(N) / fs
    starts = plan.start_times_s
    freq = np.array([p.frequency_Hz for p in plan.phases])
    cyc0 = np.concatenate([[0.0], np.cumsum([p.cycles for p in plan.phases])[:-1]]) if plan.phases else np.zeros(0)
    if N:
        theta = cyc0[idx] + freq[idx] * (t - starts[idx])
        b = np.empty(N)
        for k, p in enumerate(plan.phases):  # the waveform's one home: paddlebot.field
            segs = period_segments(p.drive)
            b[bnd[k]:bnd[k + 1]] = value_at_phase(segs, theta[bnd[k]:bnd[k + 1]])
        axes = np.array([p.axis for p in plan.phases])[idx]
        B = b[:, None] * axes
    else:
        theta = np.zeros(0)
        B = np.zeros((0, 3))
    data = {
        "Bx": ("time", B[:, 0], {"units": "T"}),
        "By": ("time", B[:, 1], {"units": "T"}),
        "Bz": ("time", B[:, 2], {"units": "T"}),
        "phase": ("time", idx.astype(np.int32), {"description": "phase index"}),
        "frequency": ("time", freq[idx] if N else np.zeros(0), {"units": "Hz"}),
        "cycle_phase": ("time", theta, {"units": "cycles", "description": "continuous across phases"}),
    }
    if cal is not None:
        I = B / cal[None, :]
        for c, name in enumerate(("Ix", "Iy", "Iz")):
            data[name] = ("time", I[:, c], {"units": "A"})
    return xr.Dataset(
        data, coords={"time": ("time", t, {"units": "s"})},
        attrs={"sample_rate_Hz": fs, "total_duration_s": plan.total_duration_s, "robots": ",".join(plan.robots),
               "calibration_T_per_A": "none" if cal is None else ",".join(f"{c:g}" for c in cal),
               "square_wave": "bipolar, +B0 for the first duty fraction of each cycle (phase_table.csv), then -B0; "
                              "phase continuous"},
    )


def phase_table(plan: Plan) -> list[dict]:
    """One row per phase: index, axis, axis_x/y/z, waveform, frequency_Hz, cycles, start_s, end_s,
    duration_s, amplitude_T, duty, whole_cycles."""
    rows = []
    for i, (p, s) in enumerate(zip(plan.phases, plan.start_times_s)):
        rows.append({
            "index": i, "axis": p.label, "axis_x": p.axis[0], "axis_y": p.axis[1], "axis_z": p.axis[2],
            "waveform": p.waveform, "frequency_Hz": p.frequency_Hz,
            "cycles": p.n_cycles if p.n_cycles is not None else p.cycles,
            "start_s": float(s), "end_s": float(s + p.duration_s), "duration_s": p.duration_s,
            "amplitude_T": p.amplitude_T, "duty": p.duty, "whole_cycles": p.is_whole_cycle,
        })
    return rows


def write_phase_table(plan: Plan, path: str | Path) -> Path:
    """Write :func:`phase_table` as CSV."""
    path = Path(path)
    rows = phase_table(plan)
    cols = ["index", "axis", "axis_x", "axis_y", "axis_z", "waveform", "frequency_Hz", "cycles", "start_s",
            "end_s", "duration_s", "amplitude_T", "duty", "whole_cycles"]
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    return path


def write_field_program(plan: Plan, out_dir: str | Path, sample_rate_Hz: float,
                        calibration_T_per_A: Sequence[float] | None = None,
                        max_samples: int = DEFAULT_MAX_SAMPLES, stem: str = "field_program") -> dict[str, Path]:
    """Write ``<stem>.csv`` (time, B, currents, phase per sample), ``<stem>.npz`` (same arrays) and
    ``phase_table.csv`` into ``out_dir``. Returns the paths by kind (``csv``, ``npz``, ``phase_table``)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ds = sample_field(plan, sample_rate_Hz, calibration_T_per_A, max_samples=max_samples)
    names = ["time"] + [v for v in ("Bx", "By", "Bz", "Ix", "Iy", "Iz") if v in ds] + ["phase", "frequency"]
    units = {"time": "s", "Bx": "T", "By": "T", "Bz": "T", "Ix": "A", "Iy": "A", "Iz": "A", "phase": "", "frequency": "Hz"}
    header = ",".join(f"{n}_{units[n]}" if units[n] else n for n in names)
    arrays = {n: np.asarray(ds[n].values) for n in names}
    csv_path = out / f"{stem}.csv"
    fmts = ["%.9g" if n != "phase" else "%d" for n in names]
    with open(csv_path, "w") as fh:
        fh.write(header + "\n")
        N = ds.sizes["time"]
        chunk = 200_000
        for s in range(0, N, chunk):
            block = np.column_stack([arrays[n][s:s + chunk] for n in names])
            np.savetxt(fh, block, fmt=fmts, delimiter=",")
    npz_path = out / f"{stem}.npz"
    np.savez_compressed(npz_path, sample_rate_Hz=np.float64(sample_rate_Hz),
                        **{n: arrays[n] for n in names}, cycle_phase=ds["cycle_phase"].values)
    table = write_phase_table(plan, out / "phase_table.csv")
    return {"csv": csv_path, "npz": npz_path, "phase_table": table}
