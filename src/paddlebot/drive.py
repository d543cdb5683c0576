"""Driver dynamics: the current a coil axis carries for a commanded square wave, and the field it makes.

The coil is an R-L load (``L di/dt + R i = V``) behind a driver (:class:`paddlebot.params.CoilDriver`):

- ``voltage`` mode: the driver applies ``V = R i_ref`` (the level that gives the commanded current
  I0 in steady state); the current relaxes with ``tau = L/R``:
  ``i(t) = i_ref + (i_0 - i_ref) exp(-t/tau)``.
- ``current`` mode: a first-order current loop, ``di/dt = omega_b (i_ref - i)`` with
  ``omega_b = 2 pi bandwidth_Hz``, as long as the voltage it needs, ``L omega_b (i_ref - i) + R i``,
  is within ``+-voltage_limit_V``; while it is not the driver is saturated at ``+-V_max`` and the
  current relaxes toward ``+-V_max/R`` with ``tau = L/R`` (it slews at ~V_max/L) until the loop's
  demand falls to the limit, at ``i* = (V_max - L omega_b i_ref)/(R - L omega_b)``.

Every piece is ``i_inf + (i_start - i_inf) exp(-(t - t_start)/tau)``: the field segments of
:mod:`paddlebot.field` carry it as ``c0 + c2 exp(-rate (t - t0))``. The periodic response (the
current at the period start equals that at its end) is found by a bracketed root search on the
one-period map; pieces are split where the current crosses zero (the disk's lag target changes
sign there, design.md 3). Each segment's time-step weight is its share of its commanded stroke, so
a realized period costs the integrator what an ideal one does.
"""

from __future__ import annotations

import math

import numpy as np

from .field import (
    N_COLUMNS,
    S_C0,
    S_C2,
    S_RATE,
    S_SGN,
    S_T0,
    S_T1,
    S_W,
    SWITCH_TOL_CYCLES,
    value_at_phase,
    waveform_segments,
)
from .params import CoilDriver, Field

__all__ = ["current_pieces", "realized_segments", "segment_current", "segment_voltage", "rise_time_s",
           "max_amplitude_T", "waveform_samples", "period_segments", "field_value"]

#: A piece shorter than this fraction of the period is dropped (merged into its neighbour).
_MIN_PIECE = 1e-12
#: Least share of its stroke's steps a segment gets: the cilium's fast response to a ramp of a few
#: ms needs them (robot 1, 10 cm driver, 48 links, 32 steps: ramps of 4 + 4 graded steps left a
#: 1.7e-3 speed error at 0.5 Hz; a quarter of the steps 2.6e-4 / 8.1e-4 at 0.5 / 5 Hz, half of
#: them 1.7e-4 / 1.7e-4, as the ideal wave's 1.7e-4; with a quarter robot 3 needed 128 steps per
#: stroke where the ideal needs 64, and the paper robots' points cost 1.66x the ideal's, with
#: half 1.40x: docs/coils.md).
MIN_STEP_SHARE = 0.5


def _level(d: CoilDriver, i_ref: float, i_s: float, dur: float) -> list[tuple[float, float, float, float, bool]]:
    """Response to a constant command ``i_ref`` for ``dur`` s from current ``i_s``:
    pieces (t_start, t_end, i_inf, tau, saturated) relative to the level's start."""
    tau_l = d.inductance_H / d.resistance_ohm
    if d.mode == "voltage":
        return [(0.0, dur, i_ref, tau_l, False)]
    wb = 2.0 * math.pi * d.bandwidth_Hz
    L, R, V = d.inductance_H, d.resistance_ohm, d.voltage_limit_V
    need = L * wb * (i_ref - i_s) + R * i_s  # the loop's voltage at the start
    if abs(need) <= V or L * wb <= R:
        return [(0.0, dur, i_ref, 1.0 / wb, False)]
    vs = math.copysign(V, need)
    i_inf = vs / R
    i_star = (vs - L * wb * i_ref) / (R - L * wb)
    ratio = (i_s - i_inf) / (i_star - i_inf) if i_star != i_inf else math.inf
    t_star = tau_l * math.log(ratio) if 1.0 <= ratio < math.inf else math.inf  # inf: never leaves the limit
    if t_star >= dur:
        return [(0.0, dur, i_inf, tau_l, True)]
    return [(0.0, t_star, i_inf, tau_l, True), (t_star, dur, i_ref, 1.0 / wb, False)]


def _at(i_s: float, i_inf: float, tau: float, t: float) -> float:
    return i_inf + (i_s - i_inf) * math.exp(-t / tau)


def _period(d: CoilDriver, I0: float, T: float, duty: float, i0: float) -> list[tuple]:
    """Pieces (t0, t1, i_start, i_inf, tau, saturated, stroke_length) over one period from i(0) = i0."""
    out = []
    i = i0
    for t_lvl, dur, ref in ((0.0, duty * T, I0), (duty * T, (1.0 - duty) * T, -I0)):
        for a, b, i_inf, tau, sat in _level(d, ref, i, dur):
            out.append((t_lvl + a, t_lvl + b, i, i_inf, tau, sat, dur))
            i = _at(i, i_inf, tau, b - a)
    return out


def _end(pieces: list[tuple]) -> float:
    t0, t1, i_s, i_inf, tau, _, _ = pieces[-1]
    return _at(i_s, i_inf, tau, t1 - t0)


def current_pieces(d: CoilDriver, I0: float, frequency_Hz: float, duty: float = 0.5) -> list[tuple]:
    """The periodic current response to a +-I0 square command: pieces
    (t0, t1, i_start, i_inf, tau, saturated, stroke_length) in s and A over one period."""
    T = 1.0 / frequency_Hz
    if I0 <= 0.0:
        return [(0.0, duty * T, 0.0, 0.0, 1.0, False, duty * T), (duty * T, T, 0.0, 0.0, 1.0, False, (1 - duty) * T)]
    g = lambda i0: _end(_period(d, I0, T, duty, i0)) - i0  # noqa: E731 (decreasing: a contraction)
    lo, hi = -I0, I0
    glo, ghi = g(lo), g(hi)
    if glo <= 0.0:
        i0 = lo
    elif ghi >= 0.0:
        i0 = hi
    else:
        from scipy.optimize import brentq  # here: scipy.optimize costs ~0.4 s to import, `simulate` never needs it

        i0 = brentq(g, lo, hi, xtol=1e-15 * I0, rtol=4 * np.finfo(float).eps, maxiter=200)
    return _period(d, I0, T, duty, i0)


def _graded_share(a: float, b: float, t_stroke: float, stroke: float, grading: float) -> float:
    """The share of a stroke's steps that the ideal graded mesh t_i = (i/M)^p of the stroke puts in
    [a, b]: ((b - t_s)/D)^(1/p) - ((a - t_s)/D)^(1/p)."""
    u = lambda t: min(max((t - t_stroke) / stroke, 0.0), 1.0) ** (1.0 / grading)  # noqa: E731
    return u(b) - u(a)


def realized_segments(field: Field, grading: float = 3.0) -> np.ndarray:
    """Segment table (k, N_COLUMNS) of the square wave ``field.driver`` realizes for ``field``
    (amplitude at the robot: current I0 = amplitude_T / tesla_per_amp), split at zero crossings.

    Step weights: each segment gets the share of its stroke's steps that the ideal stroke's graded
    mesh (exponent ``grading``, the solver default 3) puts on its time span, so the steps fall where
    an ideal stroke's would, and at least :data:`MIN_STEP_SHARE` of them: a realized stroke of
    three segments costs 1.5-2x the steps of an ideal one."""
    d = field.driver
    if d is None:
        raise ValueError("realized_segments needs a field with a driver")
    k = d.tesla_per_amp
    I0 = field.amplitude_T / k
    T = field.period_s
    rows = []
    for t0, t1, i_s, i_inf, tau, _sat, stroke in current_pieces(d, I0, field.frequency_Hz, field.duty):
        t_stroke = 0.0 if t0 < field.duty * T else field.duty * T
        cuts = [t0, t1]
        if i_inf != 0.0 and (i_s - i_inf) / (-i_inf) > 1.0:  # crosses zero on its way to i_inf
            tz = t0 + tau * math.log((i_s - i_inf) / (-i_inf))
            if t0 < tz < t1:
                cuts = [t0, tz, t1]
        for a, b in zip(cuts[:-1], cuts[1:]):
            if b - a < _MIN_PIECE * T:
                continue
            ia = _at(i_s, i_inf, tau, a - t0)
            im = _at(i_s, i_inf, tau, 0.5 * (a + b) - t0)
            row = np.zeros(N_COLUMNS)
            row[S_T0], row[S_T1] = a, b
            row[S_C0] = k * i_inf
            row[S_C2] = k * (ia - i_inf)
            row[S_RATE] = 1.0 / tau
            row[S_SGN] = 1.0 if (im > 0 or (im == 0 and a < field.duty * T)) else -1.0
            row[S_W] = max(_graded_share(a, b, t_stroke, stroke, grading), MIN_STEP_SHARE)
            rows.append(row)
    segs = np.array(rows)
    segs[0, S_T0] = 0.0
    segs[-1, S_T1] = T
    for j in range(1, segs.shape[0]):  # contiguous: a dropped sliver joins the segment before it
        segs[j - 1, S_T1] = segs[j, S_T0]
    return segs


def segment_current(segs: np.ndarray, t_s: np.ndarray, tesla_per_amp: float) -> np.ndarray:
    """The coil current (A) of realized segments at times within one period."""

    T = segs[-1, S_T1]
    return value_at_phase(segs, np.asarray(t_s, float) / T) / tesla_per_amp


def segment_voltage(segs: np.ndarray, t_s: np.ndarray, d: CoilDriver) -> np.ndarray:
    """The driver's voltage V = R i + L di/dt (V) at times within one period of realized segments."""

    t = np.asarray(t_s, float)
    T = segs[-1, S_T1]
    frac = np.mod(t / T + SWITCH_TOL_CYCLES, 1.0) - SWITCH_TOL_CYCLES
    j = np.clip(np.searchsorted(segs[:, S_T0] / T, frac + SWITCH_TOL_CYCLES, side="right") - 1, 0, len(segs) - 1)
    r = segs[j]
    tt = frac * T
    e = np.exp(-r[:, S_RATE] * (tt - r[:, S_T0]))
    b = r[:, S_C0] + r[:, S_C2] * e
    db = -r[:, S_RATE] * r[:, S_C2] * e
    v = (d.resistance_ohm * b + d.inductance_H * db) / d.tesla_per_amp
    return np.clip(v, -d.voltage_limit_V, d.voltage_limit_V)  # saturated pieces: exactly the limit


def rise_time_s(d: CoilDriver, I0: float, frequency_Hz: float, level: float = 0.95, duty: float = 0.5) -> float:
    """Time after a command switch until the periodic current reaches ``level`` of I0 (s; inf if it
    does not within the stroke)."""
    if I0 <= 0:
        return 0.0
    for t0, t1, i_s, i_inf, tau, _sat, _ in current_pieces(d, I0, frequency_Hz, duty):
        if t0 >= duty / frequency_Hz:
            break
        i_end = _at(i_s, i_inf, tau, t1 - t0)
        if i_s >= level * I0:
            return t0
        if i_end >= level * I0:
            return t0 + tau * math.log((i_s - i_inf) / (level * I0 - i_inf))
    return math.inf


def max_amplitude_T(d: CoilDriver, frequency_Hz: float, level: float = 0.95, max_rise_fraction: float = 0.25,
                    duty: float = 0.5) -> tuple[float, str]:
    """The largest amplitude (T, at ``d.tesla_per_amp``) whose square wave reaches ``level`` of itself
    within ``max_rise_fraction`` of each stroke, and the limit that sets it ("current", "voltage" (DC,
    R I), "rise time")."""
    cap_i = d.current_limit_A
    which = "current"
    if d.voltage_limit_V / d.resistance_ohm < cap_i:
        cap_i, which = d.voltage_limit_V / d.resistance_ohm, "voltage"
    allowed = max_rise_fraction * duty / frequency_Hz
    if rise_time_s(d, cap_i, frequency_Hz, level, duty) <= allowed:
        return cap_i * d.tesla_per_amp, which
    if rise_time_s(d, 1e-9 * cap_i, frequency_Hz, level, duty) > allowed:
        return 0.0, "rise time"
    lo, hi = 1e-9 * cap_i, cap_i  # the rise time grows with the current (longer saturation)
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if rise_time_s(d, mid, frequency_Hz, level, duty) <= allowed:
            lo = mid
        else:
            hi = mid
    return lo * d.tesla_per_amp, "rise time"


def waveform_samples(field: Field, n: int = 400) -> dict[str, np.ndarray]:
    """One period of the realized wave sampled at ``n`` points: time (s), field (T), current (A),
    voltage (V), and the ideal field (T)."""

    segs = realized_segments(field)
    t = np.linspace(0.0, field.period_s, n, endpoint=False)
    ideal = value_at_phase(waveform_segments("square", field.amplitude_T, field.frequency_Hz, field.duty),
                           t * field.frequency_Hz)
    return {"time": t, "field": value_at_phase(segs, t * field.frequency_Hz),
            "current": segment_current(segs, t, field.driver.tesla_per_amp),
            "voltage": segment_voltage(segs, t, field.driver), "ideal": ideal}


def period_segments(field: Field) -> np.ndarray:
    """Segment table (k, N_COLUMNS) for one period of ``field``: the ideal wave, or with
    ``field.driver`` the square wave that coil and driver realize (:func:`realized_segments`)."""
    if field.driver is not None:
        return realized_segments(field)
    return waveform_segments(field.waveform, field.amplitude_T, field.frequency_Hz, field.duty)


def field_value(field: Field, t_s: np.ndarray) -> np.ndarray:
    """B_x(t) in T for times (s) measured from a period start (any t, periodic)."""
    return value_at_phase(period_segments(field), np.asarray(t_s, dtype=float) * field.frequency_Hz)
