"""`paddlebot coils`: the field map, each axis's frequency-amplitude envelope, realized waveforms.

:func:`coil_report` writes field_map.png (|B| per ampere and the along-axis non-uniformity over the
workspace, per axis), envelope.png/.csv (the largest amplitude each axis's driver makes as a square
wave, vs frequency, and the limit that sets it), waveforms.png (realized B(t), current and voltage
over one period at a few frequencies beside the ideal square wave) and coils.md.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .. import units
from ..drive import max_amplitude_T, rise_time_s, waveform_samples  # noqa: E402
from .config import AXES, CoilSystem  # noqa: E402
from .field import field_map, uniformity  # noqa: E402
from .speeds import realized_field  # noqa: E402

__all__ = ["coil_report", "max_frequency_Hz", "envelope_table", "axis_summary"]

#: Frequencies (Hz) of the realized-waveform figure.
WAVEFORM_FREQUENCIES = (1.0, 5.0, 10.0, 20.0)


def max_frequency_Hz(system: CoilSystem, axis: str, amplitude_T: float, f_lo: float = 1e-3, f_hi: float = 1e4) -> float:
    """The highest frequency (Hz) at which ``axis`` plays ``amplitude_T`` within the envelope (0: none)."""
    d, env = system.driver(axis), system.envelope
    ok = lambda f: max_amplitude_T(d, f, env.rise_level, env.max_rise_fraction)[0] >= amplitude_T * (1 - 1e-9)  # noqa: E731
    if not ok(f_lo):
        return 0.0
    if ok(f_hi):
        return f_hi
    lo, hi = math.log(f_lo), math.log(f_hi)
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(math.exp(mid)) else (lo, mid)
    return math.exp(lo)


def envelope_table(system: CoilSystem, frequencies_Hz: np.ndarray) -> list[dict[str, Any]]:
    rows = []
    env = system.envelope
    for a in AXES:
        d = system.driver(a)
        for f in frequencies_Hz:
            b, why = max_amplitude_T(d, float(f), env.rise_level, env.max_rise_fraction)
            rows.append({"axis": a, "frequency_Hz": float(f), "max_amplitude_T": b, "limit": why})
    return rows


def axis_summary(system: CoilSystem, axis: str, amplitude_T: float) -> dict[str, Any]:
    ax, d = system.axis(axis), system.driver(axis)
    u = uniformity(system, axis)
    I0 = amplitude_T / d.tesla_per_amp
    return {"axis": axis, "kind": ax.kind, "radius_m": ax.radius_m, "turns": ax.turns,
            "T_per_A": d.tesla_per_amp, "inductance_H": d.inductance_H, "inductance": ax.inductance_source,
            "resistance_ohm": d.resistance_ohm, "tau_ms": units.ms(d.time_constant_s), "mode": d.mode,
            "voltage_limit_V": d.voltage_limit_V, "current_limit_A": d.current_limit_A,
            "current_A": I0, "rise_ms_1Hz": units.ms(rise_time_s(d, I0, 1.0, system.envelope.rise_level)),
            "max_frequency_Hz": max_frequency_Hz(system, axis, amplitude_T),
            "max_deviation": u["max_deviation"], "max_transverse": u["max_transverse"]}


def _field_map_png(system: CoilSystem, path: Path) -> Path:
    fig, axs = plt.subplots(2, 3, figsize=(12, 7), constrained_layout=True)
    for c, a in enumerate(AXES):
        ds = field_map(system, a, n=41)
        U, V = np.meshgrid(units.mm(ds.u.values), units.mm(ds.v.values), indexing="ij")
        im = axs[0, c].pcolormesh(U, V, units.mT(ds.B_per_A.values), shading="auto", cmap="viridis")
        fig.colorbar(im, ax=axs[0, c], label="|B| per ampere (mT/A)")
        axs[0, c].set_title(f"axis {a}: |B|, centre {units.mT(ds.attrs['centre_T_per_A']):.4g} mT/A", fontsize=9)
        nu = ds.nonuniformity.values * 100
        lim = max(float(np.abs(nu).max()), 1e-6)
        im2 = axs[1, c].pcolormesh(U, V, nu, shading="auto", cmap="RdBu_r", vmin=-lim, vmax=lim)
        fig.colorbar(im2, ax=axs[1, c], label="B_axis / B_axis(0) - 1 (%)")
        axs[1, c].set_title(f"axis {a}: non-uniformity, max {lim:.3g} %", fontsize=9)
        for r in (0, 1):
            axs[r, c].set_xlabel(f"{ds.attrs['u_axis']} (mm)")
            axs[r, c].set_ylabel(f"{ds.attrs['v_axis']} (mm)")
            axs[r, c].set_aspect("equal")
    fig.suptitle(f"{system.name}: field over the workspace (magpylib current loops)")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _envelope_png(system: CoilSystem, rows: list[dict], amplitude_T: float, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
    for a in AXES:
        r = [x for x in rows if x["axis"] == a]
        ax.loglog([x["frequency_Hz"] for x in r], [units.mT(max(x["max_amplitude_T"], 1e-7)) for x in r], label=f"axis {a}")
    ax.axhline(units.mT(amplitude_T), color="k", ls="--", lw=0.8, label=f"{units.mT(amplitude_T):g} mT")
    env = system.envelope
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("largest square-wave amplitude (mT)")
    ax.set_title(f"{system.name}: envelope (reaches {env.rise_level:.0%} of B0 within "
                 f"{env.max_rise_fraction:.0%} of each half period)", fontsize=9)
    ax.set_ylim(bottom=max(1e-2, ax.get_ylim()[0]))
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _waveforms_png(system: CoilSystem, amplitude_T: float, path: Path) -> Path:
    fig, axs = plt.subplots(3, 3, figsize=(12, 8), constrained_layout=True, sharex=True)
    for c, a in enumerate(AXES):
        for f in WAVEFORM_FREQUENCIES:
            w = waveform_samples(realized_field(system, a, f, amplitude_T), 800)
            x = w["time"] * f
            axs[0, c].plot(x, units.mT(w["field"]), label=f"{f:g} Hz")
            axs[1, c].plot(x, w["current"], label=f"{f:g} Hz")
            axs[2, c].plot(x, w["voltage"], label=f"{f:g} Hz")
        axs[0, c].plot(x, units.mT(w["ideal"]), "k--", lw=0.8, label="ideal")
        axs[0, c].set_title(f"axis {a}")
        axs[0, c].set_ylabel("B at the centre (mT)")
        axs[1, c].set_ylabel("current (A)")
        axs[2, c].set_ylabel("driver voltage (V)")
        axs[2, c].set_xlabel("t / T")
        axs[0, c].legend(fontsize=7)
    fig.suptitle(f"{system.name}: realized waveforms at {units.mT(amplitude_T):g} mT")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def summary_markdown(system: CoilSystem, rows: list[dict[str, Any]], amplitude_T: float) -> str:
    half = system.workspace.half_size_mm
    lines = [f"# Coil system {system.name}", "",
             f"Workspace +-({half[0]:g}, {half[1]:g}, {half[2]:g}) mm; amplitude {units.mT(amplitude_T):g} mT; envelope: "
             f"B reaches {system.envelope.rise_level:.0%} of B0 within {system.envelope.max_rise_fraction:.0%} of "
             f"each half period.", "",
             "| axis | kind | R (cm) | turns | mT/A | L (mH) | R (ohm) | L/R (ms) | driver | I at B0 (A) | rise (ms) "
             "| highest f at B0 (Hz) | max non-uniformity | max transverse |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['axis']} | {r['kind']} | {r['radius_m'] * 100:.3g} | {r['turns']} | {units.mT(r['T_per_A']):.4g} "
                     f"| {r['inductance_H'] * 1e3:.4g} ({r['inductance'].split(' ')[0]}) | {r['resistance_ohm']:.3g} "
                     f"| {r['tau_ms']:.3g} | {r['mode']}, {r['voltage_limit_V']:g} V, {r['current_limit_A']:g} A "
                     f"| {r['current_A']:.3g} | {r['rise_ms_1Hz']:.3g} | {r['max_frequency_Hz']:.3g} "
                     f"| {r['max_deviation']:.2e} | {r['max_transverse']:.2e} |")
    return "\n".join(lines) + "\n"


def coil_report(system: CoilSystem, out: Path, amplitude_T: float = 7e-3) -> dict[str, Any]:
    """Write the figures, envelope.csv and coils.md for ``system`` into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    freqs = np.geomspace(0.1, 1000.0, 61)
    env = envelope_table(system, freqs)
    files = {"field_map": _field_map_png(system, out / "field_map.png"),
             "envelope_png": _envelope_png(system, env, amplitude_T, out / "envelope.png"),
             "waveforms": _waveforms_png(system, amplitude_T, out / "waveforms.png")}
    with open(out / "envelope.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=["axis", "frequency_Hz", "max_amplitude_T", "limit"])
        w.writeheader()
        w.writerows(env)
    files["envelope_csv"] = out / "envelope.csv"
    rows = [axis_summary(system, a, amplitude_T) for a in AXES]
    summary = summary_markdown(system, rows, amplitude_T)
    files["coils_md"] = out / "coils.md"
    files["coils_md"].write_text(summary + "\nFigures: field_map.png, envelope.png, waveforms.png; envelope.csv.\n")
    return {"summary": summary, "files": files, "axes": rows}
