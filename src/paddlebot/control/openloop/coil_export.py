"""A plan as per-axis coil currents and driver voltages (CSV/NPZ), within the drivers' limits.

In phase p along +-axis a the axis-a coil carries the periodic current its driver realizes for the
commanded square wave (drive; sign - for a -a phase), the other two coils none; the cycle
phase is continuous across phases, as in control.openloop.export. The driver voltage is
V = R i + L di/dt (saturated pieces: exactly +-V_max). The periodic waveform is written from each
phase's first sample: the coil's own transient from zero current at a phase start (a few L/R, tens
of ms, beside phases of 1e2-1e5 s) is not. Every sample is checked against the axis's current and
voltage limits (:class:`~paddlebot.coils.planning.CoilLimitError` otherwise), and every phase
against the envelope (coils.planning.check_plan).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import xarray as xr

from ... import units
from ...coils.config import AXES, CoilSystem
from ...coils.planning import CoilLimitError, axis_of, check_plan
from ...coils.speeds import realized_field
from ...drive import realized_segments, rise_time_s, segment_voltage
from ...field import value_at_phase
from .export import phase_boundaries

__all__ = ["coil_phase_table", "write_coil_phase_table", "sample_coil_program", "write_coil_program"]


def coil_phase_table(plan, system: CoilSystem) -> list[dict]:
    """One row per phase: axis, sign, frequency, cycles, start/duration, current amplitude (A), peak
    |V| (V), rise time (ms), the axis's limits."""
    check_plan(system, plan)
    rows = []
    for i, (p, s) in enumerate(zip(plan.phases, plan.start_times_s)):
        a = axis_of(p)
        f = realized_field(system, a, p.frequency_Hz, p.amplitude_T)
        d = f.driver
        segs = realized_segments(f)
        t = np.linspace(0.0, f.period_s, 2001)
        v = segment_voltage(segs, t, d)
        I0 = p.amplitude_T / d.tesla_per_amp
        rows.append({"index": i, "axis": a, "sign": -1 if p.label.startswith("-") else 1,
                     "frequency_Hz": p.frequency_Hz, "cycles": p.cycles, "start_s": float(s), "duration_s": p.duration_s,
                     "amplitude_T": p.amplitude_T, "current_A": I0, "peak_voltage_V": float(np.max(np.abs(v))),
                     "rise_ms": units.ms(rise_time_s(d, I0, p.frequency_Hz, system.envelope.rise_level)),
                     "current_limit_A": d.current_limit_A, "voltage_limit_V": d.voltage_limit_V, "mode": d.mode})
    return rows


def write_coil_phase_table(plan, system: CoilSystem, path: str | Path) -> Path:
    rows = coil_phase_table(plan, system)
    path = Path(path)
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]) if rows else ["index"])
        w.writeheader()
        for r in rows:
            w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    return path


def sample_coil_program(plan, system: CoilSystem, sample_rate_Hz: float, max_samples: int = 20_000_000) -> xr.Dataset:
    """Per-axis currents (A), voltages (V) and centre fields (T) at ``sample_rate_Hz``."""

    check_plan(system, plan)
    fs = float(sample_rate_Hz)
    bnd = phase_boundaries(plan, fs) if plan.phases else np.zeros(1, dtype=np.int64)
    N = int(bnd[-1])
    if N > max_samples:
        raise ValueError(f"{N} samples at {fs:g} Hz exceed max_samples = {max_samples}; use coil_phase_table.csv")
    t = np.arange(N) / fs
    I, V, B = np.zeros((N, 3)), np.zeros((N, 3)), np.zeros((N, 3))
    phase_idx = np.zeros(N, dtype=np.int32)
    cyc0 = 0.0
    for k, (p, s) in enumerate(zip(plan.phases, plan.start_times_s)):
        sl = slice(bnd[k], bnd[k + 1])
        a = axis_of(p)
        c = AXES.index(a)
        sign = -1.0 if p.label.startswith("-") else 1.0
        f = realized_field(system, a, p.frequency_Hz, p.amplitude_T)
        d = f.driver
        segs = realized_segments(f)
        theta = cyc0 + p.frequency_Hz * (t[sl] - s)
        b = value_at_phase(segs, theta)
        B[sl, c] = sign * b
        I[sl, c] = sign * b / d.tesla_per_amp
        V[sl, c] = sign * segment_voltage(segs, np.mod(theta, 1.0) / p.frequency_Hz, d)
        phase_idx[sl] = k
        cyc0 += p.cycles
        if np.max(np.abs(I[sl, c]), initial=0.0) > d.current_limit_A * (1 + 1e-9):
            raise CoilLimitError(f"axis {a}, {p.frequency_Hz:.4g} Hz: current {np.max(np.abs(I[sl, c])):.4g} A above "
                                 f"the limit of {d.current_limit_A:g} A")
        if np.max(np.abs(V[sl, c]), initial=0.0) > d.voltage_limit_V * (1 + 1e-9):
            raise CoilLimitError(f"axis {a}, {p.frequency_Hz:.4g} Hz: voltage above the limit of {d.voltage_limit_V:g} V")
    data = {}
    for c, a in enumerate(AXES):
        data[f"I{a}"] = ("time", I[:, c], {"units": "A"})
        data[f"V{a}"] = ("time", V[:, c], {"units": "V"})
        data[f"B{a}"] = ("time", B[:, c], {"units": "T", "long_name": "realized field at the centre"})
    data["phase"] = ("time", phase_idx, {"description": "phase index"})
    return xr.Dataset(data, coords={"time": ("time", t, {"units": "s"})},
                      attrs={"coils": system.name, "sample_rate_Hz": fs,
                             "note": "periodic realized waveform from each phase's first sample (docs/coils.md)"})


def write_coil_program(plan, system: CoilSystem, out_dir: str | Path, sample_rate_Hz: float,
                       max_samples: int = 20_000_000, stem: str = "coil_program") -> dict[str, Path]:
    """``<stem>.csv`` and ``<stem>.npz`` (time, I, V, B per axis, phase) and coil_phase_table.csv."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {"coil_phase_table": write_coil_phase_table(plan, system, out / "coil_phase_table.csv")}
    ds = sample_coil_program(plan, system, sample_rate_Hz, max_samples)
    names = ["time"] + [f"{q}{a}" for a in AXES for q in ("I", "V", "B")] + ["phase"]
    unit_of = {"I": "A", "V": "V", "B": "T"}
    header = ",".join("time_s" if n == "time" else n if n == "phase" else f"{n}_{unit_of[n[0]]}" for n in names)
    arrays = {n: np.asarray(ds[n].values) for n in names}
    csv_path = out / f"{stem}.csv"
    with open(csv_path, "w") as fh:
        fh.write(header + "\n")
        N = ds.sizes["time"]
        for s in range(0, N, 200_000):
            block = np.column_stack([arrays[n][s:s + 200_000] for n in names])
            np.savetxt(fh, block, fmt=["%.9g"] * (len(names) - 1) + ["%d"], delimiter=",")
    npz_path = out / f"{stem}.npz"
    np.savez_compressed(npz_path, sample_rate_Hz=np.float64(sample_rate_Hz), **arrays)
    files.update({"coil_program_csv": csv_path, "coil_program_npz": npz_path})
    return files
