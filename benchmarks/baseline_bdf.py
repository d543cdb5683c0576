"""Baseline for the benchmark: the same discretization integrated by scipy's solve_ivp (BDF) with
plain time marching to the periodic steady state (no shooting). Kept as the reference the package's
stepper and periodic-orbit solver are measured against."""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from paddlebot.drive import period_segments
from paddlebot.field import S_SGN, S_T0, S_T1, prebend_segment, segment_value
from paddlebot.params import Field, Robot, SolverSettings
from paddlebot.physics import drag, forces, geometry, packing
from paddlebot.simulation import FORWARD


def steady_speed_bdf(robot: Robot, field: Field, settings: SolverSettings | None = None,
                     rtol: float = 1e-6, max_periods: int = 2000, kernel: str = "dense") -> tuple[float, int]:
    """Mean forward speed (m/s) and periods marched, by solve_ivp(BDF) through each half period.

    ``kernel="dense"`` evaluates the right-hand side with a dense LU of the resistance matrix (the
    plain implementation); ``"fast"`` with the package's O(n) structured solve."""
    rates = forces.rates_dense if kernel == "dense" else forces.rates
    s = settings or SolverSettings()
    n = s.segments
    P = packing.pack(robot, n)
    K, b = forces.stiffness_matrix(P)
    ell = geometry.magnetized_lengths(P)
    lo, hi = P[packing.I_SMIN], P[packing.I_SMAX]

    def rhs_for(seg):
        def rhs(t, y):
            bx = float(segment_value(seg, t))
            phi = min(max(y[n], lo), hi)
            th = np.ascontiguousarray(y[:n])
            thd, _, U = rates(P, th, phi, bx, K, b, ell)
            # lag-mode disk target from the segment's sign, as in the package
            phd, _ = drag.disk_rate(P, geometry.end_angle(th), phi, bx if P[packing.I_DMODE] == packing.DISK_TORQUE else seg[S_SGN])
            out = np.empty(n + 2)
            out[:n] = thd
            out[n] = phd
            out[n + 1] = U
            return out
        return rhs

    def run(y, segs):
        for seg in segs:
            sol = solve_ivp(rhs_for(seg), (seg[S_T0], seg[S_T1]), y, method="BDF", rtol=rtol, atol=rtol * 1e-3)
            if not sol.success:
                raise RuntimeError(sol.message)
            y = sol.y[:, -1].copy()
            y[n] = min(max(y[n], lo), hi)
        return y

    y = np.zeros(n + 2)
    y[:n] = P[packing.I_ALPHA0]
    y[n] = lo
    y = run(y, prebend_segment(field, 0.5 * field.period_s))
    segs = period_segments(field)
    prev = None
    swing = None
    for k in range(1, max_periods + 1):
        y0 = y.copy()
        y0[n + 1] = 0.0
        y = run(y0, segs)
        disp = y[n + 1]
        if swing is None:
            swing = 1.0  # rad scale for the state test, as the package floors it
        res = np.max(np.abs(y[: n + 1] - y0[: n + 1])) / swing
        if prev is not None and res < s.state_tol and abs(disp - prev) <= s.speed_rtol * abs(disp):
            return FORWARD * disp * field.frequency_Hz, k
        prev = disp
    return FORWARD * disp * field.frequency_Hz, max_periods
