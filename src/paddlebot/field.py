"""Drive waveforms as smooth segments for the integrator, and phase-continuous field programs.

A period of a waveform is split at the field's sign changes into segments on which the field is
smooth: ``bx(t) = c0 + c1 sin(omega t + psi)`` with t measured from the period start, and a sign
``sgn`` (the disk's lag target). Square wave (bipolar, duty D): +B0 on [0, D T), -B0 on [D T, T).
Sine: B0 sin(2 pi f t), positive on the first half period.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .params import Field

__all__ = ["period_segments", "field_value", "prebend_segment", "FieldPhase", "FieldProgram"]


def period_segments(field: Field) -> np.ndarray:
    """Segment table (k, 7) for one period of ``field`` (columns: t0, t1, c0, c1, omega, psi, sgn)."""
    T = field.period_s
    B0 = field.amplitude_T
    if field.waveform == "square":
        tD = field.duty * T
        return np.array([[0.0, tD, B0, 0.0, 0.0, 0.0, 1.0], [tD, T, -B0, 0.0, 0.0, 0.0, -1.0]])
    w = 2.0 * math.pi * field.frequency_Hz
    return np.array([[0.0, T / 2, 0.0, B0, w, 0.0, 1.0], [T / 2, T, 0.0, B0, w, 0.0, -1.0]])


def prebend_segment(field: Field, duration_s: float) -> np.ndarray:
    """A constant -x field of the drive's amplitude that pre-bends the cilium (design.md 4)."""
    return np.array([[0.0, duration_s, -field.amplitude_T, 0.0, 0.0, 0.0, -1.0]])


def field_value(field: Field, t_s: np.ndarray) -> np.ndarray:
    """B_x(t) in T for times measured from a period start (any t, periodic)."""
    t = np.asarray(t_s, dtype=float)
    frac = np.mod(t * field.frequency_Hz, 1.0)
    if field.waveform == "square":
        return np.where(frac < field.duty, field.amplitude_T, -field.amplitude_T)
    return field.amplitude_T * np.sin(2.0 * math.pi * frac)


@dataclass(frozen=True)
class FieldPhase:
    """A phase of a field program: ``field`` applied for ``n_cycles`` whole periods."""

    field: Field
    n_cycles: int

    @property
    def duration_s(self) -> float:
        return self.n_cycles * self.field.period_s


@dataclass(frozen=True)
class FieldProgram:
    """Consecutive phases. Each phase holds whole cycles, so each starts at phase 0 of its waveform
    and the field's phase is continuous across frequency changes (a square wave switches on at
    the boundary exactly as it would have at the end of a cycle)."""

    phases: tuple[FieldPhase, ...]

    @property
    def duration_s(self) -> float:
        return sum(p.duration_s for p in self.phases)

    def value(self, t_s: np.ndarray) -> np.ndarray:
        """B_x(t) in T over the whole program (0 after its end)."""
        t = np.asarray(t_s, dtype=float)
        out = np.zeros_like(t)
        start = 0.0
        for ph in self.phases:
            end = start + ph.duration_s
            m = (t >= start) & (t < end)
            out[m] = field_value(ph.field, t[m] - start)
            start = end
        return out
