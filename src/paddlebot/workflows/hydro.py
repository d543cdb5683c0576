"""The hydrodynamic model each command runs (a robot file's ``[hydrodynamics]``): what a command can
run, what a refused combination would cost, and the line that names the model beside a result.

A model is *runnable* by a command when this build implements what the command needs of it
(:data:`NEEDS`): a steady mean speed (``steady``), a marched time series or a plan's switch
transients (``march``: ``simulate``'s figures, a plan's verification, the closed loop's twin), or a
cost low enough to solve many points (``many``: speed maps, a design search). Anything else is
refused before computing, in one line naming the file, the model, the command and, where cost is
the reason, the estimated cost (:func:`check`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from ..errors import ConfigError
from .. import simulation
from ..control.openloop.request import load_plan_request, request_frequencies, request_robots
from ..params import HYDRO_MODELS, Robot, validate
from ..physics import calibrated
from ..solver.stokes_robot import estimated_cost_s

__all__ = ["NEEDS", "capabilities", "check", "refusal", "describe", "reference_cost_s"]

#: What each command needs of a model (see the module docstring).
NEEDS: dict[str, frozenset[str]] = {
    "simulate": frozenset({"steady", "march"}),
    "sweep": frozenset({"steady"}),
    "plan": frozenset({"steady", "march", "many"}),
    "plan --no-verify": frozenset({"steady", "many"}),
    "control": frozenset({"steady", "march", "many"}),
    "lab": frozenset({"steady", "march", "many"}),
    "design": frozenset({"steady", "march", "many"}),
    "design --no-verify": frozenset({"steady", "many"}),
    "reproduce": frozenset({"steady", "many"}),
}

#: What a model has to offer once implemented: the reference is too slow for ``many`` points; the
#: calibrated model corrects steady speeds (its speed factor), not marched time series.
_OFFERS = {"rft": frozenset({"steady", "march", "many"}), "calibrated": frozenset({"steady", "many"}),
           "stokeslet": frozenset({"steady"})}

#: The solver's parts that implement each model; a model is runnable once they exist (this build).
_IMPLEMENTED_BY = {"calibrated": "a fit in paddlebot/physics/data/calibration.json",
                   "stokeslet": "paddlebot.simulation calling paddlebot.solver.stokes_robot.stokeslet_steady"}


def _implemented(model: str) -> bool:
    """Whether this build's solver runs ``model`` (``paddlebot.simulation.HYDRO_MODELS`` lists the
    models its steady solve dispatches on; rft alone before the others were wired)."""
    if model == "rft":
        return True
    if model == "calibrated" and model in getattr(simulation, "HYDRO_MODELS", ()):
        return math.isfinite(calibrated.residual())  # the data file holds a fit
    return model in getattr(simulation, "HYDRO_MODELS", ("rft",))


def capabilities(model: str) -> frozenset[str]:
    """What ``model`` offers in this build (empty: not implemented)."""
    return _OFFERS[model] if _implemented(model) else frozenset()


def reference_cost_s(robot: Robot) -> float:
    """Estimated CPU seconds of one steady solve of the reference (``stokeslet``) for ``robot``."""
    return float(estimated_cost_s(robot, robot.hydrodynamics.wall_height_m))


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "unknown"
    if seconds < 120:
        return f"~{seconds:.0f} s"
    if seconds < 2 * 3600:
        return f"~{seconds / 60:.0f} min"
    return f"~{seconds / 3600:.3g} h"


def refusal(robot: Robot, command: str, points: int | None = None) -> str | None:
    """Why ``paddlebot <command>`` cannot run ``robot``'s model (one line, without the file), or None.
    ``points``: the steady solves the command needs for this robot (for the cost of a refused
    reference)."""
    h = robot.hydrodynamics
    lacking = NEEDS[command] - capabilities(h.model)
    if not lacking:
        return None
    head = f"[hydrodynamics] model = {h.model!r}"
    if not _implemented(h.model):
        return (f"{head}: this build does not implement it yet (it needs {_IMPLEMENTED_BY[h.model]}); "
                f"use model = 'rft' (allowed: {', '.join(HYDRO_MODELS)})")
    per = reference_cost_s(robot)
    if lacking == {"march"}:
        hint = (f"its steady speeds run in `paddlebot sweep`" + (" and with --no-verify" if f"{command} --no-verify"
                                                                   in NEEDS else ""))
        cost = f" ({_duration(per)} of CPU per point)" if h.model == "stokeslet" else ""
        return (f"{head}: `paddlebot {command}` marches time series (figures, a plan's verification, the closed "
                f"loop's twin), which this model does not (it corrects steady speeds only); {hint}{cost}")
    n = f"at least {points} steady solves" if points else "many steady solves"
    total = f", {_duration(per * points)} in all" if points else ""
    return (f"{head}: `paddlebot {command}` needs {n} and the reference costs {_duration(per)} of CPU "
            f"each{total}; use model = 'calibrated' (RFT cost, fitted to the reference) and check the result "
            f"with the reference in `paddlebot sweep`")


def check(robots: Sequence[tuple[Robot, str]], command: str, points: int | None = None) -> None:
    """Raise :class:`ConfigError` (one line: ``<where>: <why>``) for the first robot whose model
    ``command`` cannot run; ``robots``: (robot, where it came from, e.g. its file)."""
    for robot, where in robots:
        why = refusal(robot, command, points)
        if why:
            raise ConfigError(f"{where}: {why}")


def describe(robots: Sequence[Robot]) -> str:
    """``hydrodynamics: rft`` (one model for all) or ``hydrodynamics: robot1 rft, robot2 calibrated``."""
    labels = [r.hydrodynamics.label() for r in robots]
    if len(set(labels)) <= 1:
        return f"hydrodynamics: {labels[0] if labels else 'rft'}"
    return "hydrodynamics: " + ", ".join(f"{r.name} {lab}" for r, lab in zip(robots, labels))


def sweep_robots(spec: "SweepSpec") -> list[Robot]:  # noqa: F821 (studies.spec.SweepSpec)
    """One robot per distinct hydrodynamic model among a sweep's points (the base robot's, or each
    value of an axis under ``robot.hydrodynamics``), for :func:`check` and :func:`describe`."""
    if not any(name.startswith("robot.hydrodynamics") for name in spec.axes):
        return [spec.robot]
    seen: dict[str, Robot] = {}
    for i in range(spec.n_points):
        robot = validate(Robot, spec.point_config(i)["robot"], "robot.")
        seen.setdefault(robot.hydrodynamics.label(), robot)
    return list(seen.values())


def request_robots_checked(request_toml: "str | Path", command: str) -> list[Robot]:  # noqa: F821
    """A plan request's robots (named as in the request) after :func:`check` for ``command``, each
    needing one steady solve per drive point of the request's grid."""
    req, configs = load_plan_request(request_toml)
    robots = request_robots(req, configs)
    amps, duties = req.planner.drive_grid or ((req.planner.amplitude_T,), (0.5,))
    points = len(request_frequencies(req)) * len(amps) * len(duties)
    check([(r, f"{request_toml}: robots[{i}] ({r.name}), config {cp}") for i, (r, cp) in
           enumerate(zip(robots, configs))], command, points)
    return robots


def design_points(space: "DesignSpace") -> int:  # noqa: F821 (design.space.DesignSpace)
    """A lower bound on a design search's steady solves: its library at every drive column."""
    return int(space.search.library_size * len(space.drive.columns()[0]))


def cost_note(robots: Sequence[Robot], points: int) -> str | None:
    """For a sweep with the reference: ``the reference costs ~X of CPU per point: ~Y for N points``."""
    ref = [r for r in robots if r.hydrodynamics.model == "stokeslet"]
    if not ref:
        return None
    per = max(reference_cost_s(r) for r in ref)
    return (f"the full-Stokes reference costs {_duration(per)} of CPU per point: {_duration(per * points)} "
            f"for {points} point{'s' * (points != 1)} (at most)")
