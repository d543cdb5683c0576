"""What a coil system can play: the drivers' limits per phase and the field each robot feels.

:func:`playable` keeps the grid frequencies at which an axis's driver makes the commanded amplitude
(drive.max_amplitude_T: current limit, R I <= V, and the rise within the envelope);
:func:`check_phase` / :func:`check_plan` check phases against those limits (a one-line
CoilLimitError naming the axis, the frequency and the limit). :class:`CoilDrive` gives
execute/verify the field each robot feels in each phase: the realized wave scaled to the robot's
local amplitude at the midpoint of its path through the phase. Planning through a coil system is
control.openloop.coil_plan (this package sits below control and never imports it).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .. import units
from ..drive import max_amplitude_T, rise_time_s
from ..params import ConfigError, Field, SolverSettings
from ..simulation import steady_state
from .config import AXES, CoilSystem, load_coils
from .field import amplitude_factor
from .speeds import realized_field

__all__ = ["CoilLimitError", "CoilDrive", "playable", "check_phase", "check_plan",
           "load_request_coils"]


class CoilLimitError(ConfigError):
    """A phase the coil system cannot play; the message names the axis, the frequency and the limit."""


def load_request_coils(request_path: Path, config: str) -> CoilSystem:
    """The coil system a plan request's ``[coils] config`` names (relative to the request)."""
    p = (Path(request_path).parent / config).resolve()
    if not p.is_file():
        raise ConfigError(f"{request_path}: coils.config = {config!r}: no such file {p} (paths are relative to the "
                          f"request file)")
    return load_coils(p)


def limit_text(system: CoilSystem, axis: str, f: float, B0: float) -> str | None:
    """Why ``axis`` cannot play ``B0`` at ``f`` (None: it can)."""
    d = system.driver(axis)
    env = system.envelope
    bmax, why = max_amplitude_T(d, f, env.rise_level, env.max_rise_fraction)
    if B0 <= bmax * (1 + 1e-9):
        return None
    I0 = B0 / d.tesla_per_amp
    if why == "current":
        return f"{units.mT(B0):.4g} mT needs {I0:.4g} A, above the current limit of {d.current_limit_A:g} A"
    if why == "voltage":
        return (f"{units.mT(B0):.4g} mT needs R I = {I0 * d.resistance_ohm:.4g} V, above the voltage limit of "
                f"{d.voltage_limit_V:g} V")
    tr = rise_time_s(d, min(I0, d.current_limit_A, d.voltage_limit_V / d.resistance_ohm), f, env.rise_level)
    return (f"{units.mT(B0):.4g} mT takes {units.ms(tr):.3g} ms to reach {env.rise_level:.0%} of itself with the "
            f"{d.voltage_limit_V:g} V limit ({d.mode} mode), more than {env.max_rise_fraction:.0%} of the "
            f"{0.5e3 / f:.3g} ms half period (envelope.max_rise_fraction); at most {units.mT(bmax):.3g} mT there")


def playable(system: CoilSystem, axis: str, frequencies_Hz: np.ndarray, amplitude_T: float) -> np.ndarray:
    """Which frequencies ``axis`` can play at ``amplitude_T`` (bool array)."""
    return np.array([limit_text(system, axis, float(f), amplitude_T) is None for f in frequencies_Hz])


def check_phase(system: CoilSystem, phase: Any) -> None:
    """CoilLimitError (one line) when ``phase`` is beyond its axis's driver."""
    axis = axis_of(phase)
    why = limit_text(system, axis, phase.frequency_Hz, phase.amplitude_T)
    if why is not None:
        raise CoilLimitError(f"axis {phase.label}, {phase.frequency_Hz:.4g} Hz: {why} ({system.name})")


def check_plan(system: CoilSystem, plan: Any) -> None:
    for p in plan.phases:
        check_phase(system, p)


def axis_of(phase: Any) -> str:
    label = phase.label
    if label.strip("+-") not in AXES:
        raise CoilLimitError(f"phase along {label}: a coil plan drives one axis at a time (x, y or z, either sign)")
    return label.strip("+-")


@dataclass
class CoilDrive:
    """The field a robot feels in a phase (execute/verify ``field_fn``): the phase axis's realized
    wave, at the robot's local amplitude when ``local``."""

    system: CoilSystem
    local: bool = True

    def __call__(self, phase: Any, position_m: np.ndarray | None) -> Field:
        pos = position_m if self.local else None
        return realized_field(self.system, axis_of(phase), phase.frequency_Hz, phase.amplitude_T, pos)



def nonuniformity_displacement(system: CoilSystem, plan: Any, robots: Sequence[Any], positions_m: np.ndarray) -> np.ndarray:
    """(n_robots, 3) m: how far each robot's final position moves because it feels its local
    amplitude instead of the centre's, to first order: sum_p (U(B_local,p) - U(B_centre)) t_p axis_p,
    with B_local at the midpoint of the robot's path through phase p (``positions_m``: (n, phases + 1,
    3) positions at the phase boundaries) and both speeds at one fixed resolution (48 links, 32 steps
    per stroke), so that their difference is the amplitude's effect and not the controlled
    accuracy's choice of meshes."""

    fixed = SolverSettings(accuracy="fixed")
    out = np.zeros((len(robots), 3))
    for i, robot in enumerate(robots):
        for k, p in enumerate(plan.phases):
            mid = 0.5 * (positions_m[i, k] + positions_m[i, k + 1])
            f_loc = CoilDrive(system, True)(p, mid)
            f_cen = CoilDrive(system, False)(p, None)
            if f_loc.amplitude_T == f_cen.amplitude_T:
                continue
            with warnings.catch_warnings():  # the contact warning was given when the maps were made
                warnings.filterwarnings("ignore", category=RuntimeWarning, message=".*leaves.*")
                du = steady_state(robot, f_loc, fixed).mean_speed_m_s - steady_state(robot, f_cen, fixed).mean_speed_m_s
            out[i] += du * p.duration_s * p.axis_vector
    return out


def explain_verification(system: CoilSystem, result: Any, verification: Any, robots: Sequence[Any]
                         ) -> tuple[str, dict[str, Any]]:
    """What keeps a coil plan's simulated robots from the request's tolerance, as markdown.

    The plan plays within every driver limit (check_plan; the envelope dropped the frequencies it
    could not play, listed in the plan's warnings; the realized waves are in the speed maps), so
    what is left is (a) the non-uniformity (:func:`nonuniformity_displacement`), (b) the speed maps'
    own error bound, (c) the switch transients (the rest, as for an ideal field: docs/control.md).
    """

    check_plan(system, result.plan)
    pos = verification.execution.dataset.position.values
    d_nonuni = np.linalg.norm(nonuniformity_displacement(system, result.plan, robots, pos), axis=1)
    # the amplitude each robot felt: the phase axis's factor at the midpoints of its path
    span = []
    for i in range(len(robots)):
        fac = [float(amplitude_factor(system, axis_of(p), 0.5 * (pos[i, k] + pos[i, k + 1]).reshape(1, 3))[0])
               for k, p in enumerate(result.plan.phases)]
        span.append((min(fac), max(fac)))
    err = verification.errors_m
    bound = (result.position_error_bound_m if result.position_error_bound_m is not None
             else np.full(len(err), np.nan))
    tol = verification.tolerance_m
    lines = [f"Coil system {system.name}: every phase plays within the drivers' current, voltage and rise limits "
             f"(coil_phase_table.csv); the speed maps are those of the realized waves.", "",
             "| robot | error (um) | amplitude on its path (% of the centre's) | from the non-uniformity (um) "
             "| speed-map error bound (um) | what keeps it from the tolerance |", "|---|---|---|---|---|---|"]
    why_all = []
    for i, r in enumerate(verification.robots):
        if err[i] <= tol:
            why = "nothing: within the tolerance"
        elif d_nonuni[i] > 0.5 * err[i]:
            why = "the field's non-uniformity over its path (a smaller workspace or larger coils)"
        elif np.isfinite(bound[i]) and bound[i] >= err[i]:
            why = "the speed maps' error bound (tighten solver.accuracy_rtol) and the switch transients"
        else:
            why = "the switch transients (not a coil limit; closing the loop removes them)"
        why_all.append(why)
        lo, hi = span[i]
        lines.append(f"| {r} | {units.um(err[i]):.1f} | {100 * lo:.3f} - {100 * hi:.3f} | {units.um(d_nonuni[i]):.3g} "
                     f"| {units.um(bound[i]):.3g} | {why} |")
    lines.append("")
    half = system.workspace_half_m()
    for i, r in enumerate(verification.robots):
        reach = np.max(np.abs(pos[i]), axis=0)  # the path is straight between phase boundaries
        out = [f"|{a}| = {units.mm(reach[c]):.3g} mm" for c, a in enumerate(AXES) if reach[c] > half[c]]
        if out:
            lines.append(f"- {r}'s path leaves the workspace (+-{', '.join(f'{units.mm(h):g}' for h in half)} mm): it "
                         f"reaches {', '.join(out)} (the signed phases swim out and back)")
    dropped = [w for w in result.warnings if "grid frequencies dropped" in w]
    if dropped:
        lines += [""] + [f"- {w}" for w in dropped]
    return "\n".join(lines) + "\n", {"errors_m": err, "nonuniformity_m": d_nonuni, "why": why_all,
                                     "amplitude_span": span,
                                     "all_met": bool(np.all(err <= tol))}
