"""The drive waveform: one period as a table of smooth segments, and its one evaluator.

A period of a waveform is split at the field's sign changes into segments on which the field is
smooth: ``bx(t) = c0 + c1 sin(omega t + psi) + c2 exp(-rate (t - t0))`` with t (s) measured from
the period start and t0 the segment's start, and a sign ``sgn`` (the disk's lag target). Square
wave (bipolar, duty D): +B0 on [0, D T), -B0 on [D T, T). Sine: B0 sin(2 pi f t), positive on the
first half period. The exponential term is the realized square wave of a coil behind a real driver
(``Field.driver``: an R-L circuit, voltage saturation, a current loop's bandwidth; built by
:mod:`paddlebot.drive`, docs/coils.md); ideal waves have c2 = rate = 0, so their values are
bit for bit those of the two-term form.

``S_W`` weighs a segment's time steps: the integrator gives it ``round(w * steps_per_stroke)``
steps (at least :data:`MIN_SEGMENT_STEPS`; exactly ``steps_per_stroke`` for w = 1, every ideal
segment), so a realized half period cut into several segments costs what one ideal stroke does.

The table's columns are named once here (``S_T0`` ... ``S_SGN``); the compiled integrator
(``solver.stepper.field_at``) reads a row through the same names, and every Python-side value of
the field (the simulator's time series, the coil-driver export) comes from :func:`segment_value`.
"""

from __future__ import annotations

import math

import numpy as np

from .params import Field

__all__ = [
    "S_T0", "S_T1", "S_C0", "S_C1", "S_OMEGA", "S_PSI", "S_SGN", "S_C2", "S_RATE", "S_W", "N_COLUMNS",
    "SWITCH_TOL_CYCLES", "MIN_SEGMENT_STEPS", "segment_steps",
    "waveform_segments", "prebend_segment", "segment_value", "value_at_phase",
]

#: Segment table columns: start and end time (s), c0 (T), c1 (T), omega (rad/s), psi (rad), the
#: sign of the field on the whole segment (+1 / -1; segments end at field zero crossings), c2 (T),
#: rate (1/s) of the exponential term, and the step weight w (1 for ideal segments).
S_T0, S_T1, S_C0, S_C1, S_OMEGA, S_PSI, S_SGN, S_C2, S_RATE, S_W = range(10)
N_COLUMNS = 10

#: Fewest time steps a weighted segment (w != 1) gets.
MIN_SEGMENT_STEPS = 4

#: A cycle phase within this many cycles before a segment start counts as in that segment: phases
#: accumulated in floating point land a few ulps short of a switch (control.openloop.export samples).
SWITCH_TOL_CYCLES = 1e-9


def waveform_segments(waveform: str, amplitude_T: float, frequency_Hz: float, duty: float) -> np.ndarray:
    """Segment table (k, N_COLUMNS) for one period of a ``square`` (duty ``duty``) or ``sine`` wave."""
    T = 1.0 / frequency_Hz
    B0 = amplitude_T
    if waveform == "square":
        tD = duty * T
        rows = [[0.0, tD, B0, 0.0, 0.0, 0.0, 1.0], [tD, T, -B0, 0.0, 0.0, 0.0, -1.0]]
    elif waveform == "sine":
        w = 2.0 * math.pi * frequency_Hz
        rows = [[0.0, T / 2, 0.0, B0, w, 0.0, 1.0], [T / 2, T, 0.0, B0, w, 0.0, -1.0]]
    else:
        raise ValueError(f"waveform {waveform!r}: allowed 'square', 'sine'")
    return np.array([r + [0.0, 0.0, 1.0] for r in rows])


def segment_steps(segs: np.ndarray, steps: int) -> np.ndarray:
    """Time steps the integrator takes on each segment of ``segs`` at ``steps`` per stroke (the
    compiled ``solver.stepper.seg_steps`` gives the same)."""
    w = np.asarray(segs, dtype=float).reshape(-1, N_COLUMNS)[:, S_W]
    m = np.maximum(np.rint(steps * w).astype(np.int64), min(steps, MIN_SEGMENT_STEPS))
    return np.where(w == 1.0, steps, m)


def prebend_segment(field: Field, duration_s: float) -> np.ndarray:
    """A constant -x field of the drive's amplitude that pre-bends the cilium (design.md 4)."""
    seg = np.zeros((1, N_COLUMNS))
    seg[0, S_T1] = duration_s
    seg[0, S_C0] = -field.amplitude_T
    seg[0, S_SGN] = -1.0
    seg[0, S_W] = 1.0
    return seg


def segment_value(rows: np.ndarray, t_s: np.ndarray | float) -> np.ndarray:
    """B_x (T) of segment row(s) ``rows`` ((N_COLUMNS,) or (m, N_COLUMNS)) at times ``t_s`` (s from
    the period start)."""
    rows = np.asarray(rows, dtype=float)
    return (rows[..., S_C0] + rows[..., S_C1] * np.sin(rows[..., S_OMEGA] * t_s + rows[..., S_PSI])
            + rows[..., S_C2] * np.exp(-rows[..., S_RATE] * (t_s - rows[..., S_T0])))


def value_at_phase(segs: np.ndarray, cycle_phase: np.ndarray) -> np.ndarray:
    """B_x (T) of the periodic waveform ``segs`` at cycle phases (cycles from a period start, any real).

    A phase within :data:`SWITCH_TOL_CYCLES` before a segment start is evaluated in that segment.
    """
    theta = np.asarray(cycle_phase, dtype=float)
    T = segs[-1, S_T1]
    frac = np.mod(theta + SWITCH_TOL_CYCLES, 1.0) - SWITCH_TOL_CYCLES  # in [-tol, 1 - tol)
    k = np.searchsorted(segs[:, S_T0] / T, frac + SWITCH_TOL_CYCLES, side="right") - 1
    return segment_value(segs[np.clip(k, 0, segs.shape[0] - 1)], frac * T)


