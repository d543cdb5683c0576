"""Periodic steady state of the driven paddle: shooting (Newton-Krylov on the period map), march fallback.

The one-period map y0 -> y(T) (y = link angles + disk angle) has a few slow modes (the cilium
loaded by the disk relaxes over ~1 s) and many fast ones that die within a period. Newton on
G(y) = P(y) - y with GMRES for the linear systems needs only about as many Jacobian-vector products
(each one period, by finite differences) as there are slow modes, so a steady state costs ~10
periods where plain marching needs up to hundreds (design.md 5).

Steady state is declared only when both the state at the period start repeats (to
``state_tol`` times the tip swing) and the per-period mean speed repeats (``speed_rtol``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse.linalg import LinearOperator, gmres

from ..field import period_segments, prebend_segment
from ..params import Field, Robot, SolverSettings
from ..physics import cilium as kern
from . import stepper


class SimulationError(RuntimeError):
    """The integration failed (non-finite state) or the steady state was not reached."""


@dataclass
class PaddleSystem:
    """Compiled-kernel inputs for one robot under one field."""

    robot: Robot
    field: Field
    settings: SolverSettings
    P: np.ndarray = field(init=False)
    K: np.ndarray = field(init=False)
    b: np.ndarray = field(init=False)
    ell: np.ndarray = field(init=False)
    segs: np.ndarray = field(init=False)
    periods_integrated: int = field(init=False, default=0)
    _last_record: tuple | None = field(init=False, default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        n = self.settings.segments
        self.P = kern.pack(self.robot, n)
        self.K, self.b = kern.stiffness_matrix(self.P)
        self.ell = kern.magnetized_lengths(self.P)
        self.segs = period_segments(self.field)

    @property
    def n(self) -> int:
        return self.settings.segments

    @property
    def method(self) -> int:
        """The compiled stepper's code for ``settings.stepper``."""
        return stepper.METHODS[self.settings.stepper]

    @property
    def lo(self) -> float:
        return float(self.P[kern.I_SMIN])

    @property
    def hi(self) -> float:
        return float(self.P[kern.I_SMAX])

    def initial_state(self) -> np.ndarray:
        """Straight cilium at the clamp angle, disk edge-on (the lower stop), or the locked angle."""
        y = np.empty(self.n + 1)
        y[: self.n] = self.P[kern.I_ALPHA0]
        d = self.robot.disk
        y[self.n] = math.radians(d.locked_angle_deg) if d.mode == "locked" else self.lo
        return y

    def run(self, y: np.ndarray, segs: np.ndarray) -> tuple[np.ndarray, float]:
        """Integrate through ``segs`` from state y; returns (y_end, body displacement in m)."""
        th, phi, X, ok = stepper.integrate_segments(
            self.P, y[: self.n].copy(), float(y[self.n]), 0.0, segs,
            self.settings.steps_per_stroke, self.settings.grading, self.K, self.b, self.ell,
            self.method,
        )
        if not ok:
            raise SimulationError(
                "integration produced a non-finite state (the configuration diverges; "
                "check the parameters or refine solver.steps_per_stroke)"
            )
        out = np.empty(self.n + 1)
        out[: self.n] = th
        out[self.n] = phi
        return out, float(X)

    def period(self, y: np.ndarray) -> tuple[np.ndarray, float]:
        self.periods_integrated += 1
        return self.run(y, self.segs)

    def prebend(self, y: np.ndarray) -> np.ndarray:
        """Apply -B0 for half a period (the paper's pre-bend to the start of the stroke)."""
        return self.run(y, prebend_segment(self.field, 0.5 * self.field.period_s))[0]

    def record(self, y: np.ndarray, segs: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Integrate one period (or ``segs``) from y and return every step's state.

        The last one-period record is kept: recording the same period again (the steady state
        recorded right after the shooting's check period) returns a copy without integrating.
        """
        if segs is None:
            cached = self._last_record
            if cached is not None and np.array_equal(cached[0], y):
                return {k: v.copy() for k, v in cached[1].items()}
            rec = self._record(y, self.segs)
            self._last_record = (np.array(y, dtype=float, copy=True), {k: v.copy() for k, v in rec.items()})
            return rec
        return self._record(y, segs)

    def _record(self, y: np.ndarray, segs: np.ndarray) -> dict[str, np.ndarray]:
        m = self.settings.steps_per_stroke
        rows = 1 + m * segs.shape[0]
        t = np.zeros(rows)
        th = np.zeros((rows, self.n))
        phi = np.zeros(rows)
        X = np.zeros(rows)
        t[0] = segs[0, stepper.S_T0]
        th[0] = y[: self.n]
        phi[0] = y[self.n]
        thc, phc, Xc = y[: self.n].copy(), float(y[self.n]), 0.0
        for k in range(segs.shape[0]):
            thc, phc, Xc, ok = stepper.integrate_segment(
                self.P, thc, phc, Xc, segs[k], m, self.settings.grading,
                self.K, self.b, self.ell, t, th, phi, X, k * m, self.method,
            )
            if not ok:
                raise SimulationError("integration produced a non-finite state while recording")
        seg_index = np.repeat(np.arange(segs.shape[0]), m)
        seg_index = np.concatenate([[0], seg_index])
        return {"t": t, "theta": th, "phi": phi, "X": X, "segment": seg_index}


def tip_angle(theta: np.ndarray) -> np.ndarray:
    """End tangent angle alpha(L) (rad), extrapolated from the last two link midpoints."""
    return 1.5 * theta[..., -1] - 0.5 * theta[..., -2]


@dataclass
class PeriodicOrbit:
    y0: np.ndarray
    displacement_m: float
    residual: float
    speed_change: float
    method: str
    periods: int
    newton_iterations: int
    swing_rad: float


def _speed_change(system: PaddleSystem, d_new: float, d_old: float, scale: float) -> float:
    """Relative change of the per-period displacement, floored at 1e-6 of the tip travel so a
    robot with no net motion (a scallop) still converges."""
    tip_travel = system.robot.cilium.length_m * scale
    return abs(d_new - d_old) / max(abs(d_new), 1e-6 * tip_travel)


def periodic_orbit(system: PaddleSystem, y_start: np.ndarray | None = None) -> PeriodicOrbit:
    """Find the periodic steady state of ``system`` from its pre-bent initial state (or ``y_start``)."""
    s = system.settings
    y = system.prebend(system.initial_state()) if y_start is None else y_start.copy()
    for _ in range(max(s.transient_periods - 1, 0)):
        y, _ = system.period(y)
    # one recorded transient period gives the tip swing that scales the state tolerance
    rec = system.record(y)
    system.periods_integrated += 1
    tip = tip_angle(rec["theta"])
    scale = max(float(tip.max() - tip.min()), 1e-3)
    y_rec = np.concatenate([rec["theta"][-1], [rec["phi"][-1]]])
    tol = s.state_tol * scale
    n_newton = 0
    y_start_march = y_rec
    if s.method == "shooting":
        try:
            # the recorded period is Newton's first evaluation of the period map
            orbit, y_best = _shoot(system, y, tol, scale, first=(y_rec, float(rec["X"][-1])))
            if orbit is not None:
                return orbit
            y_start_march = y_best  # fall back to plain time marching from the best state found
        except SimulationError:
            pass  # fall back to plain time marching from the transient state
    y = y_start_march
    prev_disp = None
    res = math.inf
    while system.periods_integrated < s.max_periods:
        y1, disp = system.period(y)
        res = np.max(np.abs(y1 - y)) / scale
        if prev_disp is not None:
            dchange = _speed_change(system, disp, prev_disp, scale)
            if res <= s.state_tol and dchange <= s.speed_rtol:
                return PeriodicOrbit(y, disp, res, dchange, "march", system.periods_integrated, n_newton, scale)
        prev_disp = disp
        y = y1
    raise SimulationError(
        f"no periodic steady state after {system.periods_integrated} periods "
        f"(state residual {res:.3g} x swing > solver.state_tol = {s.state_tol:g}); "
        "raise solver.max_periods or loosen the tolerances"
    )


def _shoot(system: PaddleSystem, y: np.ndarray, tol: float, scale: float, max_newton: int = 10,
           first: tuple[np.ndarray, float] | None = None) -> tuple[PeriodicOrbit | None, np.ndarray]:
    """Newton-GMRES on G(y) = P(y) - y.

    Returns (orbit or None, best state found). When the state repeats but the per-period
    displacement does not yet (a robot whose net motion is a tiny difference of large strokes),
    the state tolerance is tightened and Newton goes on instead of giving up.
    """
    s = system.settings
    y1, d1 = first if first is not None else system.period(y)
    best = y
    for it in range(1, max_newton + 1):
        G = y1 - y
        gnorm = float(np.max(np.abs(G)))
        if not np.isfinite(gnorm):
            raise SimulationError("shooting produced a non-finite state")
        best = y1
        if gnorm <= tol:
            # the state repeats; one more period checks that the mean speed repeats too. It is
            # recorded, so that recording the steady state afterwards costs nothing.
            rec = system.record(y1)
            system.periods_integrated += 1
            y2 = np.concatenate([rec["theta"][-1], [rec["phi"][-1]]])
            d2 = float(rec["X"][-1])
            res = max(gnorm, float(np.max(np.abs(y2 - y1)))) / scale
            dchange = _speed_change(system, d2, d1, scale)
            if res <= s.state_tol and dchange <= s.speed_rtol:
                return PeriodicOrbit(y1, d2, res, dchange, "shooting", system.periods_integrated, it - 1, scale), y1
            tol = max(tol * 1e-2, 1e-13 * scale)
            y, y1, d1 = y1, y2, d2
            continue
        base = y1

        def matvec(v: np.ndarray, y=y, base=base) -> np.ndarray:
            nv = float(np.linalg.norm(v))
            if nv == 0.0:
                return np.zeros_like(v)
            eps = 1e-7 / nv
            yp, _ = system.period(y + eps * v)
            return (yp - base) / eps - v

        op = LinearOperator((y.size, y.size), matvec=matvec, dtype=float)
        # solve to a fraction of the tolerance: more GMRES iterations are cheaper than another Newton step
        delta, _info = gmres(op, -G, rtol=1e-3, atol=0.05 * tol, restart=20, maxiter=1)
        y = y + delta
        y[-1] = min(max(y[-1], system.lo), system.hi)
        y1, d1 = system.period(y)
    return None, best
