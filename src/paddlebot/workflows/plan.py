"""Plan and verify: plan a request, simulate the whole plan, draw what was simulated.

:func:`plan_and_verify` is the one home of "plan -> reload the request -> verify by simulation ->
draw", used by the ``plan`` command, ``reproduce``, the coil report and the design run;
:func:`request_speed_map_fn` is the one speed-map function a request's robots are planned on.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..coils.config import CoilSystem
from ..coils.planning import CoilDrive, explain_verification, load_request_coils
from .. import units
from ..configfiles import load_robot
from ..control.openloop.figures import plot_trajectories_3d
from ..control.openloop.planner import PlanResult
from ..control.openloop.request import (
    PlanRequest,
    load_plan_request,
    request_field,
    request_robots,
    run_plan_request,
    without_drive_points,
)
from ..control.openloop.verify import Verification, verify_plan
from ..params import Field, Robot
from ..resources import EXAMPLES
from ..speedmap_format import SpeedMapFn
from ..studies.speedmap import speed_map

__all__ = ["PlanRun", "plan_and_verify", "request_speed_map_fn", "quick_request", "MAX_REPLANS"]


@dataclass
class PlanRun:
    """What :func:`plan_and_verify` did: the request, the plan, its verification (None when not
    verified) and, with a ``[coils]`` section, the coil system and its part of the verdict."""

    request: PlanRequest
    configs: list[Path]
    robots: list[Robot]
    outcome: dict[str, Any]
    verification: Verification | None = None
    coils: CoilSystem | None = None
    coils_text: str = ""
    coils_facts: dict[str, Any] = field(default_factory=dict)
    excluded: list[tuple[float, float, float]] = field(default_factory=list)  # drive points re-planned without

    @property
    def result(self) -> PlanResult:
        return self.outcome["result"]


def request_speed_map_fn(request: PlanRequest, client: Any = None, progress: bool = False) -> SpeedMapFn:
    """``fn(config_path, frequencies_Hz, field=None)``: the robot's cached speed map in ``field``, by
    default the request's drive (its waveform and amplitude; a ``[coils]`` plan passes each axis's
    realized field)."""
    drive = request_field(request)

    def fn(config_path: Path, frequencies_Hz: np.ndarray, field: Field | None = None):
        return speed_map(load_robot(config_path), frequencies_Hz, field=field or drive, client=client,
                         progress=progress)

    return fn


def plan_and_verify(request_path: str | Path, out: str | Path, *, speed_map_fn: SpeedMapFn | None = None,
                    client: Any = None, verify: bool = True, progress: bool = False,
                    trajectories_title: str = "simulated trajectories",
                    status: Callable[[str], Any] | None = None,
                    on_plan: Callable[[dict[str, Any]], None] | None = None) -> PlanRun:
    """Plan ``request_path`` into ``out`` (control.openloop.request.run_plan_request) and, with
    ``verify``, simulate the whole plan (with a ``[coils]`` section: the realized waves at each
    robot's amplitude, and the non-uniformity's part of the verdict in ``coils_verification.md``),
    then draw the simulated trajectories. ``speed_map_fn`` defaults to :func:`request_speed_map_fn`;
    ``client``: a Dask client, None (local) or "serial". ``status(text)``: a context manager shown
    while verifying (e.g. rich's ``console.status``); ``on_plan(outcome)`` is called once the plan
    is made, before the verification starts. Raises InfeasiblePlanError, ConfigError,
    SpeedMapError as run_plan_request does.

    A verified phase in which some robot never settles onto a periodic stroke (its speed is not the
    map's: ``Verification.unsettled``) has its drive point (frequency, amplitude, duty) removed from
    every robot's map and the request is planned and verified again, up to :data:`MAX_REPLANS`
    times; ``PlanRun.excluded`` lists the points and summary.md says so."""
    request_path, out = Path(request_path), Path(out)
    req, configs = load_plan_request(request_path)
    fn = speed_map_fn or request_speed_map_fn(req, client, progress)
    excluded: list[tuple[float, float, float]] = []
    for rounds in range(MAX_REPLANS + 1):
        run = _plan_and_verify_once(request_path, out, req, configs, without_drive_points(fn, excluded, request_field(req)),
                                    client, verify, trajectories_title, status, on_plan)
        bad = run.verification.unsettled() if run.verification is not None else []
        if not bad or rounds == MAX_REPLANS or run.coils is not None:
            break
        excluded += [(p.frequency_Hz, p.amplitude_T, p.duty) for p in (run.result.plan.phases[k] for k, _ in bad)]
    run.excluded = excluded
    if excluded:
        pts = "; ".join(f"{f:.4g} Hz, {units.mT(b):.3g} mT, duty {d:.2g}" for f, b, d in excluded)
        note = (f"\nRe-planned without {len(excluded)} drive point(s) at which a robot never settled onto a periodic "
                f"stroke in the first verification (its speed there depends on the previous phase): {pts}.\n")
        for name in ("summary.md", "verification.md"):
            if (out / name).is_file():
                (out / name).write_text((out / name).read_text() + note)
    return run


#: How many times :func:`plan_and_verify` re-plans without drive points where a robot never settled.
MAX_REPLANS = 2


def _plan_and_verify_once(request_path: Path, out: Path, req: PlanRequest, configs: list[Path], fn: SpeedMapFn,
                          client: Any, verify: bool, trajectories_title: str, status: Callable[[str], Any] | None,
                          on_plan: Callable[[dict[str, Any]], None] | None) -> PlanRun:
    outcome = run_plan_request(request_path, out, fn)
    run = PlanRun(request=req, configs=configs, robots=request_robots(req, configs), outcome=outcome)
    if on_plan is not None:
        on_plan(outcome)
    if not verify:
        return run
    result = run.result
    sim_client = None if isinstance(client, str) else client  # "serial": simulate in this process
    field_fn = None
    if req.coils is not None:  # realized waves at each robot's local amplitude
        run.coils = load_request_coils(request_path, req.coils.config)
        field_fn = CoilDrive(run.coils, req.coils.local_amplitude)
    with _shown(status, "verifying: simulating the whole plan..."):
        run.verification = verify_plan(result, run.robots, req.planner.position_tol_m, out=out, client=sim_client,
                                       field_fn=field_fn)
    if run.coils is not None:  # what a coil system adds to (or explains of) the verdict
        with _shown(status, "verifying: the non-uniformity's part..."):
            run.coils_text, run.coils_facts = explain_verification(run.coils, result, run.verification, run.robots)
        (out / "coils_verification.md").write_text("# Coil system and the verification\n\n" + run.coils_text)
    plot_trajectories_3d(run.verification.execution.trajectories(), out / "trajectories_simulated.png",
                         out / "trajectories_simulated.html",
                         targets_m={r: result.targets_m[i] for i, r in enumerate(result.robots)},
                         title=trajectories_title)
    return run


def _shown(status: Callable[[str], Any] | None, text: str) -> Any:
    return status(text) if status is not None else contextlib.nullcontext()


def quick_request(req_path: Path, plan_dir: Path) -> Path:
    """A copy of a request with a coarser frequency grid and absolute robot configs (quick runs)."""
    text = req_path.read_text().replace("count = 200", "count = 40")
    text = text.replace('config = "../robots/', f'config = "{(EXAMPLES / "robots").as_posix()}/')
    quick_path = plan_dir / f"{req_path.stem}_quick.toml"
    quick_path.write_text(text)
    return quick_path
