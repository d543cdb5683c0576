"""`paddlebot reproduce`'s hydrodynamic-models section: the default robot and robots 1-3 under each
model this build runs, in bulk and at a wall, and whether the co-designed set's plan time and its
ranking against the paper's robots change when they are re-planned on calibrated speed maps.

The reference (``stokeslet``) is minutes per point, so it joins only on request
(``paddlebot reproduce --reference``). The wall is one body radius from the body's surface
(``wall_height_m`` = 2 body radii from its centre), or just clear of the robot's reach where the
paddles reach further.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from .. import units
from ..configfiles import load_robot
from ..control.openloop.planner import InfeasiblePlanError
from ..params import HYDRO_MODELS, Field, Hydrodynamics, Robot
from ..resources import EXAMPLES
from ..simulation import SimulationError, steady_state
from .hydro import capabilities, reference_cost_s
from .plan import plan_and_verify
from ..physics import calibrated

__all__ = ["hydro_section", "wall_height_m", "ROBOTS", "FREQUENCIES_HZ"]

#: The robots of the model table (example robot files) and the drive frequencies they are solved at.
ROBOTS = ("default", "robot1", "robot2", "robot3")
FREQUENCIES_HZ = (0.7, 3.0)

#: The two robot sets whose plans are compared: (label, plan request, its robot files' stems).
SETS = (("co-designed set", "codesigned_sec25.toml"), ("paper robots 1-3", "paper_sec25_signed.toml"))


def wall_height_m(robot: Robot) -> float:
    """A wall one body radius from the body's surface, or 5 % beyond the robot's reach if further."""
    reach = robot.body.radius_m + robot.cilium.length_m + robot.disk.radius_m
    return max(2.0 * robot.body.radius_m, 1.05 * reach)


def _with(robot: Robot, model: str, wall: bool) -> Robot:
    h = Hydrodynamics(model=model, wall_height_m=wall_height_m(robot) if wall else None)
    return Robot.model_validate({**robot.model_dump(), "hydrodynamics": h.model_dump()})  # the wall checked


def _cases(reference: bool) -> list[tuple[str, bool]]:
    """(model, at a wall) columns this build runs: rft in bulk, then each other model in bulk and at the wall."""
    out = [("rft", False)]
    for m in HYDRO_MODELS[1:]:
        if "steady" in capabilities(m) and (m != "stokeslet" or reference):
            out += [(m, False), (m, True)]
    return out


def _speed(robot: Robot, f_Hz: float) -> float:
    try:
        return steady_state(robot, Field(frequency_Hz=f_Hz)).mean_speed_m_s
    except SimulationError:
        return math.nan


def _model_table(reference: bool) -> tuple[list[str], dict]:
    cases = _cases(reference)
    head = ["robot", "f (Hz)", "rft (um/s)"] + [f"{m}{' at a wall' if w else ''} (x rft)" for m, w in cases[1:]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    speeds: dict = {}
    for name in ROBOTS:
        robot = load_robot(EXAMPLES / "robots" / f"{name}.toml")
        for f in FREQUENCIES_HZ:
            row = {case: _speed(_with(robot, *case), f) for case in cases}
            speeds[(name, f)] = row
            rft = row[("rft", False)]
            cells = [name, f"{f:g}", f"{units.um(rft):.4g}"] + [f"{row[c] / rft:.3f}" if rft else "-" for c in cases[1:]]
            lines.append("| " + " | ".join(cells) + " |")
    return lines, speeds


def _set_request(request: str, model: str, work: Path, quick: bool) -> Path:
    """A copy of a shipped plan request whose robot files (copied beside it) carry ``model``."""
    src = EXAMPLES / "plans" / request
    d = work / model
    (d / "robots").mkdir(parents=True, exist_ok=True)
    (d / "plans").mkdir(exist_ok=True)
    text = src.read_text()
    for line in text.splitlines():
        if line.strip().startswith("config = "):
            stem = Path(line.split("=", 1)[1].strip().strip('"')).name
            body = (EXAMPLES / "robots" / stem).read_text()
            extra = "" if model == "rft" else f'\n[hydrodynamics]\nmodel = "{model}"\n'
            (d / "robots" / stem).write_text(body + extra)
    path = d / "plans" / request
    path.write_text(text.replace("count = 200", "count = 40") if quick else text)  # plan.quick_request's grid
    return path


def _plan_time_s(request: Path, client: Any) -> float:
    try:
        run = plan_and_verify(request, request.parent / f"{request.stem}_out", client=client, verify=False)
    except InfeasiblePlanError:
        return math.nan
    return float(run.result.total_time_s)


def _plans(out: Path, client: Any, quick: bool) -> tuple[list[str], dict]:
    models = [m for m in ("rft", "calibrated") if "many" in capabilities(m)]
    times = {(label, m): _plan_time_s(_set_request(req, m, out / "hydro", quick), client)
             for label, req in SETS for m in models}
    lines = ["| robot set | " + " | ".join(f"plan on {m} maps (h)" for m in models) + " |",
             "|---|" + "---|" * len(models)]
    for label, _ in SETS:
        lines.append(f"| {label} | " + " | ".join(f"{times[(label, m)] / 3600:.3g}" for m in models) + " |")
    return lines, times


def hydro_section(out: Path, client: Any, quick: bool, reference: bool = False) -> tuple[str, dict]:
    """The report's section (see the module docstring) and its numbers: ``speeds[(robot, f)][(model,
    wall)]`` (m/s) and ``plan_times_s[(set, model)]``."""
    table, speeds = _model_table(reference)
    plan_lines, times = _plans(out, client, quick)
    missing = [m for m in HYDRO_MODELS[1:] if not capabilities(m)]
    md = ["## Hydrodynamic models (docs/model.md, *Which hydrodynamic model to trust when*)", "",
          "Mean speeds under resistive-force theory (`rft`, the model of every section above) and, as ratios to "
          "it, under the other models this build runs, in bulk and at a no-slip wall one body radius from the "
          "body's surface (`[hydrodynamics] wall_height_m`).", "", *table, ""]
    if missing:
        md += [f"Not in this build: {', '.join(missing)} (the commands refuse it in one line).", ""]
    if "steady" in capabilities("calibrated"):

        if not calibrated.load()["residuals"].get("wall"):
            md += ["The calibration holds no reference points at a wall: its wall column is the bulk fit "
                   "(its error bar too).", ""]
    if not reference and "steady" in capabilities("stokeslet"):
        cost = reference_cost_s(Robot())
        md += [f"The full-Stokes reference (`stokeslet`) joins with `paddlebot reproduce --reference` "
               f"(~{cost / 60:.0f} CPU min per point for the default robot).", ""]
    md += ["Plan time of the Sec 2.5 targets for the shipped co-designed set and the paper's robots, each "
           "re-planned on speed maps of each model (no verification):", "", *plan_lines, ""]
    if ("co-designed set", "calibrated") in times:
        r = {m: times[("co-designed set", m)] / times[("paper robots 1-3", m)] for m in ("rft", "calibrated")}
        same = (r["rft"] < 1) == (r["calibrated"] < 1)
        md += [f"Co-designed / paper plan time: {r['rft']:.3g} on rft maps, {r['calibrated']:.3g} on calibrated "
               f"maps: the ranking {'holds' if same else '**flips**'} under the calibrated model; the co-designed "
               f"set's own plan time changes by {times[('co-designed set', 'calibrated')] / times[('co-designed set', 'rft')] - 1:+.0%}.", ""]
    return "\n".join(md), {"speeds": speeds, "plan_times_s": times}
