"""The ``stokeslet`` model's periodic solve: the elastic, magnetic cilium of the RFT model driven
through the whole robot's regularized-Stokeslet resistance (:mod:`paddlebot.physics.stokes_robot`).

Cost is the point of the design. One Stokeslet resistance costs a dense factorization (0.05 s for
the default N = 40 robot in bulk, ~0.5 s for N = 1, whose unit is the whole body; ~4 s above a
wall, where the N^2 image sum dominates), while a periodic solve evaluates the resistance ~10^4
times. But the resistance changes slowly along the stroke, so it is evaluated only at ``samples``
states of the current orbit, and between them the solve uses
    R(y, t) = R_rft(y) + dR(t),   a(y, t) = a_rft(y) + da(t),
dR, da the Stokeslet-minus-RFT corrections at the samples, interpolated linearly in time
(periodic). The orbit of this system is found (dense ROS2 steps on the RFT mesh, Newton shooting on
the period map), the corrections are re-evaluated on it, and so on until the speed changes by less
than ``tol``: a fixed point is an orbit of the Stokeslet dynamics itself (up to the interpolation
between samples). 2-4 such passes are typical. The discretization error is estimated by solving at
two resolutions and extrapolating (first order, docs/stokes.md).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field

import numba as nb
import numpy as np

from ..params import Field, Robot, SolverSettings
from ..field import S_SGN, S_T0, S_T1
from ..physics import geometry
from ..physics.drag import disk_rate, resistance_matrix
from ..physics.forces import generalized_forces
from ..physics.packing import DISK_TORQUE, I_BFIXED, I_DMODE, I_SMAX, I_SMIN, I_TIPW
from ..physics.stokes_robot import Layout, Resolution, discretize, eliminate_body, generalized_resistance
from ..physics.stokeslet import richardson_first_order
from .periodic import PaddleSystem, SimulationError
from .stepper import R2_A, R2_C, R2_GAMMA, R2_M, field_at, seg_steps
from ..physics.calibrated import TERMS

__all__ = ["StokesSteady", "stokeslet_steady", "estimated_cost_s", "solve_corrected", "corrected_rft_speed"]

FORWARD = -1.0  # simulation.FORWARD: the robot's forward axis points against +x


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def _corr(tq, dR, da, period, t):
    """The correction (dR, da) at time t: linear between samples tq (sorted, in [0, period)), periodic."""
    m = tq.shape[0]
    tt = t % period
    j = np.searchsorted(tq, tt)  # tq[j-1] <= tt < tq[j]
    i0 = (j - 1) % m
    i1 = j % m
    t0 = tq[i0] if j > 0 else tq[m - 1] - period
    t1 = tq[i1] if j < m else tq[0] + period
    w = (tt - t0) / (t1 - t0) if t1 > t0 else 0.0
    return (1.0 - w) * dR[i0] + w * dR[i1], (1.0 - w) * da[i0] + w * da[i1]


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def _resist(P, th, phi, t, tq, dR, da, period):
    R, a = resistance_matrix(P, th, phi)
    if tq.shape[0] > 0:
        cR, ca = _corr(tq, dR, da, period, t)
        R += cR
        a += ca
    return R, a


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def _disk(P, th, phi, bx, sgn):
    return disk_rate(P, geometry.end_angle(th, P[I_TIPW]), phi, bx if P[I_DMODE] == DISK_TORQUE else sgn)


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def march(P, K, b, ell, segs, steps, grading, y0, tq, dR, da, period, rec_t, rec_y, rec_X):
    """One pass through ``segs`` from y0 with dense ROS2 steps (the transformed form of
    solver.stepper.ros2_step_into) on the corrected resistance; rows of rec_* are filled when
    rec_t has any. Returns (y_end, X, ok)."""
    n = y0.shape[0] - 1
    th = y0[:n].copy()
    phi = y0[n]
    lo_s = P[I_SMIN]
    hi_s = P[I_SMAX]
    X = 0.0
    row = 0
    rec = rec_t.shape[0] > 0
    if rec:
        rec_t[0] = segs[0, S_T0]
        rec_y[0, :n] = th
        rec_y[0, n] = phi
        rec_X[0] = 0.0
    c21 = R2_C[1, 0]
    for k in range(segs.shape[0]):
        seg = segs[k]
        m = seg_steps(seg, steps)
        t0 = seg[S_T0]
        dur = seg[S_T1] - t0
        sgn = seg[S_SGN]
        t = t0
        for i in range(1, m + 1):
            t_next = t0 + dur * (i / m) ** grading
            h = t_next - t
            c = R2_GAMMA * h
            bx0 = field_at(seg, t)
            R, a = _resist(P, th, phi, t, tq, dR, da, period)
            Q, dmag = generalized_forces(P, th, phi, bx0, K, b, ell)
            W = R + c * K
            for j in range(n):
                W[j, j] += c * dmag[j]
            k1 = np.linalg.solve(W, Q)
            r1, d1 = _disk(P, th, phi, bx0, sgn)
            k1p = r1 / (1.0 - c * d1)
            th2 = th + R2_A[1, 0] * h * k1
            phi2 = min(max(phi + R2_A[1, 0] * h * k1p, lo_s), hi_s)
            bx1 = field_at(seg, t + h)
            R2, _ = _resist(P, th2, phi2, t + R2_A[1, 0] * h, tq, dR, da, period)
            Q2, _ = generalized_forces(P, th2, phi2, bx1, K, b, ell)
            f2 = np.linalg.solve(R2, Q2)
            k2 = np.linalg.solve(W, R @ (f2 + c21 * k1))
            r2, _ = _disk(P, th2, phi2, bx1, sgn)
            k2p = (r2 + c21 * k1p) / (1.0 - c * d1)
            dth = h * (R2_M[0] * k1 + R2_M[1] * k2)
            phi_new = min(max(phi + h * (R2_M[0] * k1p + R2_M[1] * k2p), lo_s), hi_s)
            _, am = _resist(P, th + 0.5 * dth, 0.5 * (phi + phi_new), t + 0.5 * h, tq, dR, da, period)
            if P[I_BFIXED] == 0.0:
                X += am @ dth
            th = th + dth
            phi = phi_new
            t = t_next
            if not (np.all(np.isfinite(th)) and math.isfinite(X)):
                return np.concatenate((th, np.array([phi]))), X, False
            row += 1
            if rec:
                rec_t[row] = t
                rec_y[row, :n] = th
                rec_y[row, n] = phi
                rec_X[row] = X
    return np.concatenate((th, np.array([phi]))), X, True


@dataclass
class _Problem:
    system: PaddleSystem
    steps: int
    period: float
    tq: np.ndarray
    dR: np.ndarray
    da: np.ndarray

    def rows(self) -> int:
        return 1 + int(sum(seg_steps(s, self.steps) for s in self.system.segs))

    def period_map(self, y: np.ndarray, record: bool = False):
        s = self.system
        r = self.rows() if record else 0
        rt, ry, rX = np.zeros(r), np.zeros((r, y.size)), np.zeros(r)
        y1, X, ok = march(s.P, s.K, s.b, s.ell, s.segs, self.steps, s.settings.grading, np.asarray(y, float),
                          self.tq, self.dR, self.da, self.period, rt, ry, rX)
        if not ok:
            raise SimulationError(f"robot {s.robot.name!r}: the Stokeslet-coupled integration diverged; "
                                  "raise solver.steps_per_stroke")
        return (y1, X, rt, ry, rX) if record else (y1, X)


def _periodic(prob: _Problem, y: np.ndarray, tol: float = 1e-9, max_newton: int = 12) -> tuple[np.ndarray, float, int]:
    """Newton on G(y) = Phi(y) - y with a finite-difference Jacobian (n + 1 periods per iteration;
    the dense path's state is small). Returns (y0, displacement per period, periods used)."""
    periods = 0
    for _ in range(2):
        y, _ = prob.period_map(y)
        periods += 1
    scale = 1.0
    for _ in range(max_newton):
        y1, d = prob.period_map(y)
        periods += 1
        g = y1 - y
        if np.max(np.abs(g)) <= tol * scale:
            return y, d, periods
        J = np.empty((y.size, y.size))
        hstep = 1e-7
        for j in range(y.size):
            yp = y.copy()
            yp[j] += hstep
            J[:, j] = (prob.period_map(yp)[0] - y1) / hstep
        periods += y.size
        J -= np.eye(y.size)
        y = y - np.linalg.lstsq(J, g, rcond=None)[0]
        y[-1] = min(max(y[-1], prob.system.lo), prob.system.hi)
    y1, d = prob.period_map(y)
    return y1, d, periods + 1


@dataclass
class StokesSteady:
    """The ``stokeslet`` model's mean speed (m/s, forward positive) with its discretization error
    estimate, the same robot's RFT speed on the same mesh, and what it cost."""

    mean_speed_m_s: float
    mean_speed_error_m_s: float
    rft_speed_m_s: float
    levels: list  # (points per unit, raw speed m/s) per resolution
    passes: int
    resistance_evaluations: int
    cpu_s: float
    wall_height_m: float | None
    n_paddles: int
    detail: dict | None = field(default=None, repr=False)

    @property
    def ratio(self) -> float:
        """Stokeslet / RFT speed (same cilium mesh and time steps)."""
        return self.mean_speed_m_s / self.rft_speed_m_s if self.rft_speed_m_s else math.nan

    def as_dict(self) -> dict:
        d = asdict(self)
        d.pop("detail")
        d["ratio"] = self.ratio
        return d


def solve_corrected(robot: Robot, field: Field, settings: SolverSettings, resolution: Resolution,
                    layout: Layout | None = None, wall_height_m: float | None = None, samples: int = 24,
                    tol: float = 2e-3, max_passes: int = 6, start: tuple | None = None) -> dict:
    """One resolution: the fixed-point passes of the module docstring. ``start`` = (y0, tq, dR, da) of
    a previous solve (a coarser resolution) to begin from. Returns a dict with speed_m_s (forward),
    rft_speed_m_s, y0, tq, dR, da, passes, evaluations and the per-pass speeds."""
    system = PaddleSystem(robot, field, settings, magnetized=0)
    n = system.n
    period = field.period_s
    steps = settings.steps_per_stroke
    disc = discretize(robot, resolution, layout, wall_height_m)
    fixed = bool(system.P[I_BFIXED])
    empty = (np.zeros(0), np.zeros((0, n, n)), np.zeros((0, n)))
    prob = _Problem(system, steps, period, *empty)
    y = system.prebend(system.initial_state())
    y, d_rft, _ = _periodic(prob, y)
    if start is not None:
        y, prob.tq, prob.dR, prob.da = start[0].copy(), *start[1:]
        y, d, _ = _periodic(prob, y)
    else:
        d = d_rft
    speeds = [FORWARD * d / period]
    evals = 0
    passes = 0
    for passes in range(1, max_passes + 1):
        _, _, rt, ry, _ = prob.period_map(y, record=True)
        idx = np.unique(np.linspace(0, len(rt) - 1, samples, endpoint=False).round().astype(int))
        tq = (rt[idx] - rt[0]) % period
        order = np.argsort(tq)
        idx, tq = idx[order], tq[order]
        dR = np.empty((len(idx), n, n))
        da = np.empty((len(idx), n))
        gens = []
        for q, i in enumerate(idx):
            th, phi = ry[i, :n], float(ry[i, n])
            Rg = generalized_resistance(system.P, disc, th, phi)
            Rs, a_s = eliminate_body(Rg, fixed)
            Rr, a_r = resistance_matrix(system.P, th, phi)
            gens.append(Rg)
            dR[q], da[q] = Rs - Rr, a_s - a_r
            evals += 1
        prob.tq, prob.dR, prob.da = np.ascontiguousarray(tq), dR, da
        states, gen = ry[idx], np.array(gens)
        y, d, _ = _periodic(prob, y)
        speeds.append(FORWARD * d / period)
        if abs(speeds[-1] - speeds[-2]) <= tol * max(abs(speeds[-1]), 1e-15):
            break
    return {"speed_m_s": speeds[-1], "rft_speed_m_s": FORWARD * d_rft / period, "y0": y, "tq": prob.tq,
            "dR": prob.dR, "da": prob.da, "passes": passes, "evaluations": evals, "speeds": speeds,
            "points": disc.points, "states": states, "generalized": gen, "P": system.P}


#: The reference's solver mesh: uniform cilium links and ROS2 steps per half period (the RFT speed on
#: this mesh is reported beside it, so the ratio is free of the mesh's own error to first order).
REFERENCE_SETTINGS = SolverSettings(accuracy="fixed", segments=24, steps_per_stroke=48, stepper="ros2",
                                    mesh="uniform")


def stokeslet_steady(robot: Robot, field: Field, settings: SolverSettings | None = None,
                     wall_height_m: float | None = None, layout: Layout | None = None,
                     resolution: Resolution | None = None, refine: float = math.sqrt(2.0),
                     samples: int = 24) -> StokesSteady:
    """The ``stokeslet`` model's steady mean speed of ``robot`` under ``field``: solved at
    ``resolution`` and at it refined by ``refine``, extrapolated to zero spacing (first order);
    the error estimate is the fine level's distance from the extrapolation. ``wall_height_m``
    defaults to the robot's ``[hydrodynamics]`` wall. ``detail`` of the result holds the fine
    level's samples and, extrapolated the same way, their generalized resistances (the
    calibration's input)."""
    if wall_height_m is None:
        wall_height_m = robot.hydrodynamics.wall_height_m
    s = settings or REFERENCE_SETTINGS
    res = resolution or default_resolution(robot)
    t0 = time.process_time()
    coarse = solve_corrected(robot, field, s, res, layout, wall_height_m, samples)
    fine = solve_corrected(robot, field, s, res.refined(refine), layout, wall_height_m, samples,
                           start=(coarse["y0"], coarse["tq"], coarse["dR"], coarse["da"]))
    ext = float(richardson_first_order(np.array(coarse["speed_m_s"]), np.array(fine["speed_m_s"]), refine))
    disc = discretize(robot, res, layout, wall_height_m)
    n = fine["states"].shape[1] - 1
    gc = np.array([generalized_resistance(fine["P"], disc, y[:n], float(y[n])) for y in fine["states"]])
    fine["generalized"] = richardson_first_order(gc, fine["generalized"], refine)
    out = StokesSteady(ext, abs(fine["speed_m_s"] - ext), fine["rft_speed_m_s"],
                       [(coarse["points"], coarse["speed_m_s"]), (fine["points"], fine["speed_m_s"])],
                       coarse["passes"] + fine["passes"], coarse["evaluations"] + fine["evaluations"] + len(gc),
                       time.process_time() - t0, wall_height_m, robot.n_paddles)
    out.detail = fine
    return out


def corrected_rft_speed(robot: Robot, field: Field, factors: np.ndarray,
                        settings: SolverSettings | None = None) -> float:
    """RFT's mean speed (m/s, forward) with the five calibration factors (physics.calibrated.TERMS)
    on the reference's own mesh and stepper (the calibration's residuals compare like with like)."""

    s = settings or REFERENCE_SETTINGS
    system = PaddleSystem(robot, field, s, magnetized=0)
    for (_, slot), k in zip(TERMS, factors):
        system.P[slot] *= k
    n = system.n
    prob = _Problem(system, s.steps_per_stroke, field.period_s, np.zeros(0), np.zeros((0, n, n)), np.zeros((0, n)))
    _, d, _ = _periodic(prob, system.prebend(system.initial_state()))
    return FORWARD * d / field.period_s


def default_resolution(robot: Robot) -> Resolution:
    """The coarse level: a few thousand unknowns per unit (N = 1's unit is the whole body, so its
    body is coarser relative to the paddle; the refinement study of docs/stokes.md)."""
    return Resolution(body_spacing=0.12 if robot.n_paddles > 1 else 0.2)


def estimated_cost_s(robot: Robot, wall_height_m: float | None = None) -> float:
    """Rough CPU seconds (one core) of one :func:`stokeslet_steady`: ~360 coarse-level resistance
    evaluations' worth (two levels, 2-3 passes of 24 samples, a fine evaluation costing ~4 coarse
    ones) plus ~15 s of stroke integration. One evaluation: the factorization (3m)^3 / 3 flops at
    ~10 GFlop/s, m^2 N free-space kernel blocks at ~30 ns and, above a wall, m_c^2 N^2 image blocks
    at ~40 ns (m points per unit, m_c image clusters), as measured (docs/stokes.md)."""
    disc = discretize(robot, default_resolution(robot), None, wall_height_m)
    m = disc.points
    n = robot.n_paddles
    per = (3 * m) ** 3 / 3.0 / 1e10 + m * m * n * 30e-9
    if wall_height_m is not None:
        mc = m if disc.clusters is None else len(np.unique(disc.clusters))
        per += mc * mc * n * n * 40e-9
    return 360.0 * per + 15.0
