"""Periodic steady state of the driven paddle: shooting (Newton-Krylov on the period map), march fallback.

The one-period map y0 -> y(T) (y = link angles + disk angle) has a few slow modes (the cilium
loaded by the disk relaxes over ~1 s) and many fast ones that die within a period. Newton on
G(y) = P(y) - y with GMRES for the linear systems needs only about as many Jacobian-vector products
(each one period, by finite differences) as there are slow modes, so a steady state costs ~10
periods where plain marching needs up to hundreds (design.md 5).

Steady state is declared only when both the state at the period start repeats (to
``state_tol`` times the tip swing) and the per-period mean speed repeats (``speed_rtol``).

Failures: a diverged integration (a non-finite state, or a link turned a full circle from the
clamp: stepper.MAX_TURN_RAD) raises :class:`DivergenceError`; :func:`solve_orbit` then retries
with more steps per stroke (``REFINEMENTS``). A failed shooting (divergence, or a singular
Newton-Picard system) falls back to marching. What cannot be solved ends as a
:class:`SimulationError` whose message says what to change.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..drive import period_segments
from ..field import prebend_segment, segment_steps
from ..params import Field, Robot, SolverSettings
from ..physics import geometry, packing
from ..physics.forces import stiffness_matrix
from . import shooting, stepper


class SimulationError(RuntimeError):
    """The integration failed (non-finite state) or the steady state was not reached."""


class DivergenceError(SimulationError):
    """The integration diverged: a non-finite state or a link turned a full circle from the clamp."""


#: Factors on ``solver.steps_per_stroke`` tried in turn when the integration diverges.
REFINEMENTS = (2, 4, 8, 16)
_MAX_STEPS = next(c.le for c in SolverSettings.model_fields["steps_per_stroke"].metadata if hasattr(c, "le"))

#: What a DivergenceError says happened.
DIVERGED = ("integration diverged: a non-finite state, or a link angle more than 360 deg from the clamp "
             "(the step is too coarse for this design, or the field too strong)")


@dataclass
class PaddleSystem:
    """Compiled-kernel inputs for one robot under one field.

    ``magnetized``: links on the magnetized part of a zoned mesh (packing.link_lengths); None takes
    ``settings.mesh`` (zoned: packing.magnetized_links for ``settings.segments``; uniform: 0).
    ``speed_floor_m``: the per-period displacement (m) below which the speed test of the steady
    state is absolute (speed_rtol times this), e.g. a fraction of an accuracy tolerance.
    """

    robot: Robot
    field: Field
    settings: SolverSettings
    magnetized: int | None = None
    speed_floor_m: float = 0.0
    P: np.ndarray = field(init=False)
    K: np.ndarray = field(init=False)
    b: np.ndarray = field(init=False)
    ell: np.ndarray = field(init=False)
    segs: np.ndarray = field(init=False)
    periods_integrated: int = field(init=False, default=0)
    _last_record: tuple | None = field(init=False, default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        n = self.settings.segments
        if self.magnetized is None:
            self.magnetized = packing.magnetized_links(self.robot, n) if self.settings.mesh == "zoned" else 0
        self.P = packing.pack(self.robot, n, self.magnetized)
        self.K, self.b = stiffness_matrix(self.P)
        self.ell = geometry.magnetized_lengths(self.P)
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
        return float(self.P[packing.I_SMIN])

    @property
    def hi(self) -> float:
        return float(self.P[packing.I_SMAX])

    def initial_state(self) -> np.ndarray:
        """Straight cilium at the clamp angle, disk edge-on (the lower stop), or the locked angle."""
        y = np.empty(self.n + 1)
        y[: self.n] = self.P[packing.I_ALPHA0]
        y[self.n] = self.P[packing.I_LOCKED] if self.P[packing.I_DMODE] == packing.DISK_LOCKED else self.lo
        return y

    def run(self, y: np.ndarray, segs: np.ndarray) -> tuple[np.ndarray, float]:
        """Integrate through ``segs`` from state y; returns (y_end, body displacement in m)."""
        th, phi, X, ok = stepper.integrate_segments(
            self.P, y[: self.n].copy(), float(y[self.n]), 0.0, segs,
            self.settings.steps_per_stroke, self.settings.grading, self.K, self.b, self.ell,
            self.method,
        )
        if not ok:
            raise DivergenceError(f"{DIVERGED}; refine solver.steps_per_stroke")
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
        rec, ms, starts = _record_arrays(segs, self.settings.steps_per_stroke, self.n)
        _, _, ok = shooting.record_period(self.P, self.K, self.b, self.ell, segs, ms, starts, self.settings.grading,
                                          self.method, np.asarray(y, dtype=float), rec["t"], rec["theta"],
                                          rec["phi"], rec["X"])
        if not ok:
            raise DivergenceError(f"{DIVERGED}, while recording; refine solver.steps_per_stroke")
        return rec


def _record_arrays(segs: np.ndarray, steps: int, n: int) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """Empty record rows for one pass through ``segs`` (``shooting.record_period`` fills them), the
    steps per segment and each segment's first row."""
    ms = segment_steps(segs, steps)  # per segment (field.S_W)
    starts = np.concatenate([[0], np.cumsum(ms)])
    rows = 1 + int(starts[-1])
    seg_index = np.concatenate([[0], np.repeat(np.arange(segs.shape[0]), ms)])
    rec = {"t": np.zeros(rows), "theta": np.zeros((rows, n)), "phi": np.zeros(rows), "X": np.zeros(rows),
           "segment": seg_index}
    return rec, np.ascontiguousarray(ms, dtype=np.int64), np.ascontiguousarray(starts[:-1], dtype=np.int64)


@dataclass
class PeriodicOrbit:
    """The periodic orbit: start state, body displacement per period (m, body x) and how it was found.

    ``resolution_m``: the displacement per period is resolved to this (see
    :func:`displacement_resolution`); a smaller one is reported as no net motion. ``basis``: the
    shooting's last Newton-Picard subspace (V, AV), V orthonormal with (M - I) V ~ AV (None after a
    march), for warm-starting a nearby system (:func:`periodic_orbit`).
    """

    y0: np.ndarray
    displacement_m: float
    residual: float
    speed_change: float
    method: str
    periods: int
    newton_iterations: int
    swing_rad: float
    resolution_m: float = 0.0
    basis: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False, compare=False)


#: The per-period displacement is resolved to this fraction of the tip's travel per stroke.
DISPLACEMENT_FLOOR = 1e-6
_RATE_WINDOW = 11  # periods over which a march's contraction rate is estimated (for its error message)


def displacement_resolution(system: PaddleSystem, scale: float) -> float:
    """DISPLACEMENT_FLOOR times the tip's travel L x swing (m; the swing ``scale`` in rad, floored at
    1e-3 rad). The speed test is relative to max(|d|, this), so digits of a smaller displacement are
    not resolved: it is the displacement a state error of state_tol = 1e-6 of the swing makes."""
    return DISPLACEMENT_FLOOR * system.robot.cilium.length_m * scale


def _speed_floor(system: PaddleSystem, scale: float) -> float:
    """The floor (m) of the relative speed change's denominator: the displacement resolution, so a
    robot with no net motion (a scallop) still converges, and ``system.speed_floor_m``."""
    return max(displacement_resolution(system, scale), system.speed_floor_m)


def _speed_change(system: PaddleSystem, d_new: float, d_old: float, scale: float) -> float:
    """Relative change of the per-period displacement, floored at :func:`_speed_floor`."""
    return abs(d_new - d_old) / max(abs(d_new), _speed_floor(system, scale))


def periodic_orbit(system: PaddleSystem, y_start: np.ndarray | None = None,
                   basis: tuple[np.ndarray, np.ndarray] | None = None) -> PeriodicOrbit:
    """Find the periodic steady state of ``system`` from its pre-bent initial state, or warm from
    ``y_start`` (a nearby orbit's start: no transient periods) and optionally ``basis`` (a nearby
    system's Krylov basis, :attr:`PeriodicOrbit.basis`: the first Newton steps reuse it)."""
    s = system.settings
    y = system.prebend(system.initial_state()) if y_start is None else y_start.copy()
    for _ in range(max(s.transient_periods - 1, 0) if y_start is None else 0):
        y, _ = system.period(y)
    # one recorded transient period gives the tip swing that scales the state tolerance
    rec = system.record(y)
    system.periods_integrated += 1
    tip = geometry.end_angles(system.P, rec["theta"])
    scale = max(float(tip.max() - tip.min()), 1e-3)
    y_rec = np.concatenate([rec["theta"][-1], [rec["phi"][-1]]])
    tol = s.state_tol * scale
    n_newton = 0
    y_start_march = y_rec
    if s.method == "shooting":
        # the recorded period is Newton's first evaluation of the period map
        orbit, y_best = _shoot(system, y, tol, scale, first=(y_rec, float(rec["X"][-1])), basis=basis)
        if orbit is not None:
            return orbit
        y_start_march = y_best  # fall back to plain time marching from the best state found
    y = y_start_march
    prev_disp = None
    res = math.inf
    history: list[float] = []
    while system.periods_integrated < s.max_periods:
        y1, disp = system.period(y)
        res = np.max(np.abs(y1 - y)) / scale
        history = history[-(_RATE_WINDOW - 1):] + [float(res)]
        if prev_disp is not None:
            dchange = _speed_change(system, disp, prev_disp, scale)
            if res <= s.state_tol and dchange <= s.speed_rtol:
                return PeriodicOrbit(y, disp, res, dchange, "march", system.periods_integrated, n_newton, scale,
                                     displacement_resolution(system, scale))
        prev_disp = disp
        y = y1
    raise SimulationError(
        f"robot {system.robot.name!r} at {system.field.frequency_Hz:g} Hz, {system.field.amplitude_T:g} T: "
        f"no periodic steady state after {system.periods_integrated} periods "
        f"(state residual {res:.3g} x swing > solver.state_tol = {s.state_tol:g}); "
        + _march_advice(history, s.state_tol, system.periods_integrated)
    )


def _march_advice(history: list[float], state_tol: float, periods: int) -> str:
    """What to change after a march that did not converge, from its last residuals (x swing)."""
    if len(history) == _RATE_WINDOW and 0.0 < history[-1] < history[0]:
        rho = (history[-1] / history[0]) ** (1.0 / (_RATE_WINDOW - 1))
        more = math.log(state_tol / history[-1]) / math.log(rho)
        return (f"the state still contracts by {rho:.6f} per period (a slow mode), so about {more:.3g} more "
                f"periods are needed: raise solver.max_periods to ~{periods + more:.2g} or loosen solver.state_tol")
    return ("the state does not contract (the response may not repeat with the drive's period); "
            "raise solver.max_periods or loosen the tolerances")


def solve_orbit(robot: Robot, field: Field, settings: SolverSettings) -> tuple[PaddleSystem, PeriodicOrbit]:
    """The periodic orbit of ``robot`` under ``field``, and the system that found it.

    When the integration diverges at ``settings.steps_per_stroke`` the step count is multiplied by
    each of ``REFINEMENTS`` in turn (a RuntimeWarning names the count that worked); if every one
    diverges, a SimulationError says what to change.
    """
    m = settings.steps_per_stroke
    counts = [m] + [m * k for k in REFINEMENTS if m * k <= _MAX_STEPS]
    for steps in counts:
        s = settings if steps == m else settings.model_copy(update={"steps_per_stroke": steps})
        system = PaddleSystem(robot, field, s)
        try:
            orbit = periodic_orbit(system)
        except DivergenceError:
            continue
        if steps != m:
            warnings.warn(
                f"robot {robot.name!r} at {field.frequency_Hz:g} Hz, {field.amplitude_T:g} T: the integration "
                f"diverged at solver.steps_per_stroke = {m}; solved with {steps}",
                RuntimeWarning,
                stacklevel=3,
            )
        return system, orbit
    raise SimulationError(
        f"robot {robot.name!r} at {field.frequency_Hz:g} Hz, {field.amplitude_T:g} T: {DIVERGED}, at every "
        f"solver.steps_per_stroke in {counts}; reduce field.amplitude_T or cilium.magnetization_A_per_m "
        f"(the torque that flips the magnetized tip at each switch is too strong for the step), or raise "
        f"solver.steps_per_stroke above {counts[-1]}"
    )


def _shoot(system: PaddleSystem, y: np.ndarray, tol: float, scale: float, max_newton: int = 20,
           first: tuple[np.ndarray, float] | None = None,
           basis: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[PeriodicOrbit | None, np.ndarray]:
    """Newton-GMRES on G(y) = P(y) - y, with Newton-Picard steps that reuse the last Krylov basis
    (compiled: :func:`shooting.shoot`).

    The basis (V, AV) with A V = AV is the last GMRES solve's Krylov space, or the one given (a warm
    start); GMRES is redone when a Newton-Picard step contracts G by less than 5x and one more at
    that rate would not reach the tolerance, or when it does not reduce |G| at all. Returns (orbit
    or None, best state found); a GMRES-Newton step that still diverges after shooting.BACKTRACKS
    halvings, or a singular Newton-Picard system, ends it with None. When the state repeats but the
    per-period displacement does not yet (a robot whose net motion is a tiny difference of large
    strokes), the state tolerance is tightened and Newton goes on instead of giving up. The
    converged orbit's check period is recorded, so that recording the steady state afterwards costs
    nothing.
    """
    s = system.settings
    y1, d1 = first if first is not None else system.period(y)
    n = y.size
    if basis is None:
        Vt = AVt = np.zeros((0, n))
    else:
        Vt, AVt = np.ascontiguousarray(basis[0].T), np.ascontiguousarray(basis[1].T)
    rec, ms, starts = _record_arrays(system.segs, s.steps_per_stroke, system.n)
    status, y0, d, res, dchange, its, periods, Vt, AVt = shooting.shoot(
        system.P, system.K, system.b, system.ell, system.segs, s.steps_per_stroke, s.grading, system.method,
        system.lo, system.hi, np.asarray(y, dtype=float), np.asarray(y1, dtype=float), float(d1), float(tol),
        float(scale), s.state_tol, s.speed_rtol, _speed_floor(system, scale), max_newton, Vt, AVt, ms, starts,
        rec["t"], rec["theta"], rec["phi"], rec["X"])
    system.periods_integrated += periods
    if status != shooting.OK:
        return None, y0
    system._last_record = (y0.copy(), {k: v.copy() for k, v in rec.items()})
    basis_out = (Vt.T, AVt.T) if Vt.shape[0] else None
    orbit = PeriodicOrbit(y0, d, res, dchange, "shooting", system.periods_integrated, its, scale,
                          displacement_resolution(system, scale), basis_out)
    return orbit, y0
