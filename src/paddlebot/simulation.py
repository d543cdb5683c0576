"""The entry point: simulate a robot under a field and report its periodic steady motion.

Sign convention (design.md 6): the robot's forward axis points against the tip's motion in the
+B (propulsive) stroke. With the clamp at 90 deg and any magnetization angle in (-90, 90) deg a +x
field turns the cilium toward +x, so forward is -x in the body frame; every reported position and
speed is along forward, and a negative speed means the robot swims backward.
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import asdict, dataclass, replace
from typing import Sequence

import numpy as np
import xarray as xr

from ._version import VERSION_STAMP
from .field import segment_value
from .params import Field, Hydrodynamics, Robot, SolverSettings
from .physics import geometry
from .physics.drag import disk_tensor
from .physics.forces import rates
from .physics.packing import I_TIPW
from .solver.accuracy import displacement_tolerance, solve_controlled
from .solver.batch import process_map
from .solver.orbits import tip_touches_body
from .solver.periodic import PaddleSystem, PeriodicOrbit, SimulationError, solve_orbit
from .physics import calibrated
from .solver import stokes_robot

__all__ = ["simulate", "steady_state", "solve_batch", "mean_speed", "SteadyState", "Result", "SimulationError",
           "FORWARD", "tip_touches_body"]


#: Forward axis of the robot in body coordinates (the swim direction of a positive speed).
FORWARD = -1.0


@dataclass(frozen=True)
class SteadyState:
    """Summary of the periodic steady state (SI; angles in degrees).

    ``mean_speed_error_m_s``: the estimated error of the mean speed (>= 0, m/s) with
    ``solver.accuracy = "controlled"``, NaN with ``"fixed"`` (not estimated); ``segments`` and
    ``steps_per_stroke``: the finest resolution solved (the stroke summary is that level's);
    ``periods``: periods integrated over all resolutions. ``orbit_consistent``: False when the
    resolutions of a controlled (or screening) solve settled on different periodic orbits
    (``orbit_note`` says which, and a RuntimeWarning was raised; docs/model.md, *More than one
    orbit*); always True with ``"fixed"``. These two are not in :meth:`as_dict` (the stores' records).
    """

    mean_speed_m_s: float
    mean_speed_error_m_s: float
    segments: int
    steps_per_stroke: int
    tip_swing_deg: float
    tip_angle_min_deg: float
    tip_angle_max_deg: float
    disk_angle_min_deg: float
    disk_angle_max_deg: float
    residual: float
    speed_change: float
    periods: int
    method: str
    displacement_per_cycle_m: float
    orbit_consistent: bool = True
    orbit_note: str = ""

    @property
    def direction(self) -> str:
        """``forward``, ``backward``, or ``none`` when the net motion is below the solver's resolution."""
        if self.mean_speed_m_s == 0.0:
            return "none"
        return "forward" if self.mean_speed_m_s > 0 else "backward"

    def as_dict(self) -> dict[str, float | int | str]:
        d = asdict(self)
        for key in _NOT_STORED:
            del d[key]
        return d


#: SteadyState fields kept out of ``as_dict`` (the sweep and speed-map records keep their keys).
_NOT_STORED = ("orbit_consistent", "orbit_note")


@dataclass
class Result:
    """A simulation: the steady-state summary and its time series as an ``xarray.Dataset``, with
    the orbit and system (the finest resolution solved) the series were recorded from."""

    steady: SteadyState
    dataset: xr.Dataset
    orbit: PeriodicOrbit
    system: PaddleSystem

    @property
    def mean_speed_m_s(self) -> float:
        return self.steady.mean_speed_m_s

    def to_netcdf(self, path: str) -> None:
        self.dataset.to_netcdf(path, engine="h5netcdf")


@dataclass
class _Solved:
    """A solved steady state: the system and orbit whose period is recorded, the displacement per
    period (m, body x) and its error estimate (m, NaN: not estimated), periods integrated."""

    system: PaddleSystem
    orbit: PeriodicOrbit
    displacement_m: float
    error_m: float
    periods: int
    orbit_consistent: bool = True
    orbit_note: str = ""


#: The hydrodynamic models (``robot.hydrodynamics.model``) the steady solve implements in this build;
#: ``workflows.hydro`` lets a command run a model only once it is here.
HYDRO_MODELS = ("rft", "calibrated", "stokeslet")


def _solve(robot: Robot, field: Field, settings: SolverSettings) -> _Solved:
    if robot.hydrodynamics.model != "rft":  # never RFT's numbers under another model's name (and cache key)
        raise SimulationError(f"robot {robot.name!r}: hydrodynamics.model = {robot.hydrodynamics.model!r} is not "
                              f"implemented by this solve (implemented: {', '.join(HYDRO_MODELS)})")
    if settings.accuracy == "fixed":
        system, orbit = solve_orbit(robot, field, settings)
        return _Solved(system, orbit, orbit.displacement_m, math.nan, orbit.periods)
    c = solve_controlled(robot, field, settings)
    return _Solved(c.system, c.orbit, c.displacement_m, c.error_m, c.periods, c.orbit_consistent, c.orbit_note)


def _net_displacement(sol: _Solved, tol_m: float) -> tuple[float, float]:
    """Forward displacement per period and its error: a displacement the solver does not resolve
    (PeriodicOrbit.resolution_m) is no net motion, 0, when zero is within the tolerance ``tol_m``
    (controlled) or always (fixed); the discarded displacement joins the error."""
    d, err = sol.displacement_m, sol.error_m
    if abs(d) < sol.orbit.resolution_m and (math.isnan(err) or abs(d) + err <= tol_m):
        return 0.0, err + abs(d)
    return FORWARD * d, err


def _summarize(sol: _Solved, rec: dict) -> SteadyState:
    system, orbit = sol.system, sol.orbit
    tip = np.degrees(geometry.end_angles(system.P, rec["theta"]))
    phi = np.degrees(rec["phi"])
    f = system.field.frequency_Hz
    s = system.settings
    disp, err = _net_displacement(sol, displacement_tolerance(s, f, sol.displacement_m))
    if tip_touches_body(tip.min(), tip.max()):
        warnings.warn(
            f"robot {system.robot.name!r}: the cilium tip leaves (0, 180) deg "
            f"({tip.min():.1f} to {tip.max():.1f} deg), so it would touch the body; contact is not modelled",
            RuntimeWarning,
            stacklevel=3,
        )
    return SteadyState(
        mean_speed_m_s=disp * f,
        mean_speed_error_m_s=err * f,
        segments=system.n,
        steps_per_stroke=s.steps_per_stroke,
        tip_swing_deg=float(tip.max() - tip.min()),
        tip_angle_min_deg=float(tip.min()),
        tip_angle_max_deg=float(tip.max()),
        disk_angle_min_deg=float(phi.min()),
        disk_angle_max_deg=float(phi.max()),
        residual=float(orbit.residual),
        speed_change=float(orbit.speed_change),
        periods=int(sol.periods),
        method=orbit.method,
        displacement_per_cycle_m=disp,
        orbit_consistent=sol.orbit_consistent,
        orbit_note=sol.orbit_note,
    )


def steady_state(robot: Robot, field: Field, settings: SolverSettings | None = None) -> SteadyState:
    """Periodic steady state of ``robot`` under ``field``: mean speed (m/s), its error estimate and
    the stroke summary. ``settings.accuracy`` (SolverSettings): controlled (default), the speed is
    within the tolerance by its estimate (solver.accuracy); fixed, one resolution, no estimate.

    Raises SimulationError (and no other error) when it cannot be found or the tolerance cannot be
    met within the resolution limits; a diverging integration is first retried with more steps.

    ``robot.hydrodynamics.model = "stokeslet"``: the full-Stokes reference
    (:func:`paddlebot.solver.stokes_robot.stokeslet_steady`, on its own mesh, ``settings`` unused):
    the mean speed and its discretization error; the stroke summary is not computed (NaN).
    ``"calibrated"``: :func:`_calibrated_steady`.
    """
    if robot.hydrodynamics.model == "stokeslet":
        return _reference_steady(robot, field)
    if robot.hydrodynamics.model == "calibrated":
        return _calibrated_steady(robot, field, settings or SolverSettings())
    sol = _solve(robot, field, settings or SolverSettings())
    return _summarize(sol, sol.system.record(sol.orbit.y0))


def _reference_steady(robot: Robot, field: Field) -> SteadyState:
    """The ``stokeslet`` model's steady state as a :class:`SteadyState` (no stroke summary: NaN)."""

    try:
        ref = stokes_robot.stokeslet_steady(robot, field)
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as err:  # one error type, as for RFT
        raise SimulationError(f"robot {robot.name!r} at {field.frequency_Hz:g} Hz (stokeslet): {err}") from err
    nan = math.nan
    return SteadyState(ref.mean_speed_m_s, ref.mean_speed_error_m_s, stokes_robot.REFERENCE_SETTINGS.segments,
                       stokes_robot.REFERENCE_SETTINGS.steps_per_stroke, nan, nan, nan, nan, nan, nan, nan, 0, "stokeslet",
                       ref.mean_speed_m_s * field.period_s)


def _calibrated_steady(robot: Robot, field: Field, settings: SolverSettings) -> SteadyState:
    """The ``calibrated`` model's steady state: the RFT stroke (the calibration's resistance factors
    are 1; another fit is refused here until the solve applies them) with the mean speed times the
    calibration's speed factor at this drive, and the fit's RMS residual against the reference added
    to the error estimate in quadrature (physics.calibrated)."""

    wall, f = robot.hydrodynamics.wall_height_m, field.frequency_Hz
    rms = calibrated.residual(robot, wall)
    if not math.isfinite(rms):
        raise SimulationError(f"robot {robot.name!r}: the calibration data (physics/data/calibration.json) holds no "
                              f"fit; use model = 'rft' or 'stokeslet'")
    if not np.allclose(calibrated.factors(robot, wall, f), 1.0):
        raise SimulationError(f"robot {robot.name!r}: the calibration's resistance factors are not 1, and this "
                              f"solve applies its speed factor only")
    rft = steady_state(robot.model_copy(update={"hydrodynamics": Hydrodynamics()}), field, settings)
    c = calibrated.speed_factor(robot, wall, f)
    u = c * rft.mean_speed_m_s
    return replace(rft, mean_speed_m_s=u, mean_speed_error_m_s=math.hypot(c * rft.mean_speed_error_m_s, rms * u),
                   displacement_per_cycle_m=c * rft.displacement_per_cycle_m)


def _steady_point(point: tuple[Robot, Field, SolverSettings]) -> SteadyState | SimulationError:
    """One point of :func:`solve_batch` (in a worker): its steady state, or the SimulationError."""
    try:
        return steady_state(*point)
    except SimulationError as err:
        return err


def solve_batch(points: Sequence[tuple[Robot, Field] | tuple[Robot, Field, SolverSettings]],
                settings: SolverSettings | None = None,
                workers: int | None = None) -> list[SteadyState | SimulationError]:
    """The steady states of many (robot, field) points on ``workers`` processes (default: one per
    core; 1: in this process), in the order given: each is :func:`steady_state` of its point, bit for
    bit as one by one. A point may carry its own settings (robot, field, settings), else
    ``settings`` (default SolverSettings()). A point that cannot be solved gives its SimulationError
    in its place (the others go on); warnings are not carried back from workers."""
    s = settings or SolverSettings()
    pts = [(p[0], p[1], p[2] if len(p) > 2 else s) for p in points]
    return process_map(_steady_point, pts, workers)


def mean_speed(robot: Robot, frequency_Hz: float, field: Field | None = None,
               settings: SolverSettings | None = None) -> float:
    """Steady mean speed (m/s, forward positive) of ``robot`` at ``frequency_Hz``."""
    field = (field or Field()).model_copy(update={"frequency_Hz": float(frequency_Hz)})
    field = Field.model_validate(field.model_dump())
    return steady_state(robot, field, settings).mean_speed_m_s


def _series(system: PaddleSystem, rec: dict, t_offset: float, x_offset: float) -> dict[str, np.ndarray]:
    """Derived quantities at every recorded step: forward speed, disk drag, field."""
    P, K, b, ell = system.P, system.K, system.b, system.ell
    n_rows = rec["t"].shape[0]
    U = np.zeros(n_rows)
    drag = np.zeros((n_rows, 2))
    # the field of the step that starts at each row (the right limit at a switch; the last row
    # closes the last step)
    seg_of_row = np.append(rec["segment"][1:], rec["segment"][-1])
    bx = segment_value(system.segs[seg_of_row], rec["t"])
    for i in range(n_rows):
        th = rec["theta"][i]
        thd, _phd, u = rates(P, th, rec["phi"][i], bx[i], K, b, ell)
        U[i] = u
        v = geometry.tip_velocity(P, th, thd, u)
        Kd = disk_tensor(P, geometry.end_angle(th, P[I_TIPW]), rec["phi"][i])
        drag[i] = -(Kd @ v)
    return {
        "time": rec["t"] + t_offset,
        "position": FORWARD * rec["X"] + x_offset,
        "speed": FORWARD * U,
        "drag": drag,
        "field": bx,
    }


def simulate(
    robot: Robot,
    field: Field,
    settings: SolverSettings | None = None,
    periods: int = 1,
    shapes_per_stroke: int = 8,
    shape_times_s: Sequence[float] | None = None,
) -> Result:
    """Simulate ``robot`` under ``field`` and return ``periods`` cycles of its periodic steady state.

    The dataset holds, against time (s, from the start of a steady period): body position and
    speed along the forward axis, tip angle alpha(L), disk angle, disk drag (in-plane, N) and the
    field; and cilium shapes (relative to the base) at ``shapes_per_stroke`` instants of each stroke.
    The steady summary (``Result.steady``, the attrs ``mean_speed_m_s``, ``mean_speed_error_m_s``)
    is that of :func:`steady_state`; the time series are those of the finest resolution solved
    (attrs ``segments``, ``steps_per_stroke``), so with controlled accuracy their mean speed (attr
    ``series_mean_speed_m_s``) carries that mesh's error, which the reported speed extrapolates away.
    """
    settings = settings or SolverSettings()
    if shape_times_s is not None:
        st = np.asarray(shape_times_s, dtype=float)
        if st.ndim != 1 or np.any(st < 0) or np.any(st > field.period_s):
            raise ValueError(f"shape_times_s must lie in [0, {field.period_s:g}] s (one period), got {shape_times_s!r}")
    if periods < 1:
        raise ValueError(f"periods = {periods} must be >= 1")
    sol = _solve(robot, field, settings)
    system, orbit = sol.system, sol.orbit
    recs = []
    y = orbit.y0
    x0 = 0.0
    for k in range(periods):
        rec = system.record(y)
        recs.append(_series(system, rec, k * field.period_s, x0) | {"rec": rec})
        x0 = recs[-1]["position"][-1]
        y = np.concatenate([rec["theta"][-1], [rec["phi"][-1]]])
    steady = _summarize(sol, recs[0]["rec"])

    def cat(key: str) -> np.ndarray:
        parts = [r[key] if i == 0 else r[key][1:] for i, r in enumerate(recs)]
        return np.concatenate(parts)

    theta = np.concatenate([r["rec"]["theta"] if i == 0 else r["rec"]["theta"][1:] for i, r in enumerate(recs)])
    phi = np.concatenate([r["rec"]["phi"] if i == 0 else r["rec"]["phi"][1:] for i, r in enumerate(recs)])
    t = cat("time")
    drag = cat("drag")
    ds = xr.Dataset(
        {
            "body_position": ("time", cat("position"), {"units": "m", "long_name": "body displacement along forward axis"}),
            "body_speed": ("time", cat("speed"), {"units": "m/s", "long_name": "body speed along forward axis"}),
            "tip_angle": ("time", np.degrees(geometry.end_angles(system.P, theta)), {"units": "deg", "long_name": "cilium end angle alpha(L) from +x"}),
            "disk_angle": ("time", np.degrees(phi), {"units": "deg", "long_name": "disk angle (85 square, 5 edge-on)"}),
            "disk_drag_x": ("time", drag[:, 0], {"units": "N", "long_name": "disk drag force, x component (body frame)"}),
            "disk_drag_y": ("time", drag[:, 1], {"units": "N", "long_name": "disk drag force, y component (body frame)"}),
            "disk_drag": ("time", np.hypot(drag[:, 0], drag[:, 1]), {"units": "N", "long_name": "disk drag force magnitude"}),
            "field": ("time", cat("field"), {"units": "T", "long_name": "applied field B_x"}),
        },
        coords={"time": ("time", t, {"units": "s"})},
    )
    ds = ds.merge(_shapes(system, recs[0]["rec"], shapes_per_stroke, shape_times_s))
    ds.attrs.update(
        {
            "mean_speed_m_s": steady.mean_speed_m_s,
            "mean_speed_error_m_s": steady.mean_speed_error_m_s,
            "series_mean_speed_m_s": FORWARD * orbit.displacement_m * field.frequency_Hz,
            "segments": steady.segments,
            "steps_per_stroke": steady.steps_per_stroke,
            "direction": steady.direction,
            "residual": steady.residual,
            "speed_change": steady.speed_change,
            "periods_integrated": steady.periods,
            "method": steady.method,
            "frequency_Hz": field.frequency_Hz,
            "robot": json.dumps(robot.model_dump()),
            "field_config": json.dumps(field.model_dump()),
            "solver": json.dumps(settings.model_dump()),  # as given; segments/steps_per_stroke: as used
            "paddlebot_version": VERSION_STAMP,
            "forward_axis": "-x (body frame)",
        }
    )
    return Result(steady=steady, dataset=ds, orbit=orbit, system=system)


def _shapes(system: PaddleSystem, rec: dict, per_stroke: int, times: Sequence[float] | None = None) -> xr.Dataset:
    """Cilium shapes at evenly spaced instants of the propulsive (+B) and recovery (-B) strokes,
    or at the given instants (s from the period start)."""
    t = rec["t"]
    T = system.field.period_s
    duty = system.field.duty if system.field.waveform == "square" else 0.5
    if times is None:
        inst = np.concatenate([
            np.linspace(0.0, duty * T, per_stroke, endpoint=False),
            np.linspace(duty * T, T, per_stroke, endpoint=False),
        ])
    else:
        inst = np.asarray(times, dtype=float)
    stroke = np.where(np.mod(inst, T) < duty * T, "propulsive", "recovery")
    n = system.n
    xs = np.zeros((inst.size, n + 1))
    ys = np.zeros((inst.size, n + 1))
    for i, ti in enumerate(inst):
        j = int(np.clip(np.searchsorted(t, ti), 1, t.size - 1))
        w = (ti - t[j - 1]) / max(t[j] - t[j - 1], 1e-300)
        th = (1 - w) * rec["theta"][j - 1] + w * rec["theta"][j]
        xy = geometry.shape(system.P, th)
        xs[i], ys[i] = xy[:, 0], xy[:, 1]
    s = geometry.joint_positions(system.P)
    return xr.Dataset(
        {
            "shape_x": (("instant", "node"), xs, {"units": "m", "long_name": "cilium x (body frame, from base)"}),
            "shape_y": (("instant", "node"), ys, {"units": "m", "long_name": "cilium y (body frame, from base)"}),
        },
        coords={
            "instant": ("instant", inst, {"units": "s"}),
            "stroke": ("instant", stroke),
            "arc_length": ("node", s, {"units": "m"}),
        },
    )
