"""Commands that plan field programs and design robot sets: ``plan``, ``coils``, ``design``."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.table import Table
from rich.text import Text

from .. import units
from ..errors import ConfigError
from .common import app, checked_dir, cluster_errors, cluster_options, console, fail, one_line_warnings


@app.command()
def plan(
    request_toml: Path = typer.Argument(..., help="plan request (TOML)"),
    out: Path = typer.Option(Path("out/plan"), "--out", help="output directory"),
    verify: bool = typer.Option(True, "--verify/--no-verify", help="simulate the whole plan"),
    strict: bool = typer.Option(False, "--strict", help="exit 1 when the simulated plan misses the request's tolerance"),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Dask scheduler address"),
    workers: Optional[int] = typer.Option(None, "--workers", help="local worker processes"),
) -> None:
    """Plan independent control of several robots; write the plan, field program, figures, verification."""
    from ..cluster import dask_client
    from ..control.openloop.planner import InfeasiblePlanError
    from ..control.openloop.request import load_plan_request
    from ..studies.speedmap import SpeedMapError
    from ..workflows import hydro
    from ..workflows.plan import plan_and_verify

    cluster_options(scheduler, workers)
    try:
        load_plan_request(request_toml)
        robots = hydro.request_robots_checked(request_toml, "plan" if verify else "plan --no-verify")
    except ConfigError as e:
        fail(str(e))
    checked_dir(out, create=False)
    with cluster_errors(), one_line_warnings(), dask_client(scheduler, workers) as client:
        checked_dir(out)  # once the scheduler answered
        console.print(hydro.describe(robots), soft_wrap=True, markup=False)
        try:
            run = plan_and_verify(request_toml, out, client=client, verify=verify, progress=True,
                                  status=console.status, on_plan=lambda outcome: console.print(outcome["summary"]))
        except (InfeasiblePlanError, ConfigError, SpeedMapError) as e:
            fail(str(e))
    ver = run.verification
    if ver is not None:
        t = Table(title=f"verification by simulation (request tolerance {units.um(ver.tolerance_m):.3g} um)")
        for c in ("robot", "final (mm)", "error (um)", "met", "error / displacement"):
            t.add_column(c)
        for r in ver.rows(run.result.starts_m):
            t.add_row(r["robot"], ", ".join(f"{v:.3f}" for v in r["simulated_mm"]), f"{r['error_um']:.1f}",
                      "yes" if r["met"] else "[red]no[/red]", f"{r['error_over_displacement']:.2%}")
        console.print(t)
        if run.coils is not None:
            console.print(run.coils_text, soft_wrap=True, markup=False)
    console.print(f"wrote {out}")
    if ver is not None:
        if not ver.all_met:
            # a plan that misses in simulation is the model's result (the steady-speed plan does not see
            # the switch transients), not a failed command; --strict makes it one, for scripts
            why = "Exit 1 (--strict)." if strict else "Exit 0: the plan was made and verified; --strict exits 1."
            console.print(Text.assemble(("verification: tolerance missed: ", "red"), ver.verdict(), f" {why}"),
                          soft_wrap=True, highlight=False)
            if strict:
                raise typer.Exit(1)
            return
        console.print(ver.verdict(), soft_wrap=True, markup=False)


@app.command()
def coils(
    coils_toml: Path = typer.Argument(..., help="coil system (TOML, examples/coils)"),
    out: Path = typer.Option(Path("out/coils"), "--out", help="output directory"),
    amplitude_mt: float = typer.Option(7.0, "--field-mT", help="amplitude for the realized waveforms (mT)"),
) -> None:
    """A coil system: |B| and non-uniformity over the workspace, each axis's frequency-amplitude envelope, realized waveforms."""
    from ..coils.config import amplitude_limit, load_coils
    from ..coils.figures import coil_report

    if not (0 < amplitude_mt <= 1000):
        fail(f"--field-mT = {amplitude_mt:g} is outside the allowed range (0, 1000] mT")
    try:
        system = load_coils(coils_toml)
        why = amplitude_limit(system, units.from_mT(amplitude_mt))
        if why:
            fail(f"--field-mT = {amplitude_mt:g} ({coils_toml}): {why}")
        checked_dir(out)
        res = coil_report(system, out, amplitude_T=units.from_mT(amplitude_mt))
    except (ConfigError, ValueError) as e:
        fail(" ".join(str(e).split()))
    console.print(res["summary"], markup=False, soft_wrap=True)
    console.print(f"wrote {out}")


@app.command()
def design(
    spec_toml: Path = typer.Argument(..., help="design space (a TOML file with a \\[design] table)"),
    out: Path = typer.Option(Path("out/design"), "--out", help="output directory"),
    verify: bool = typer.Option(True, "--verify/--no-verify", help="simulate the chosen set's whole plan"),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Dask scheduler address"),
    workers: Optional[int] = typer.Option(None, "--workers", help="local worker processes"),
    seed: Optional[int] = typer.Option(None, "--seed", help="override design.search.seed (the library and the "
                                       "optimisers' seed: the search's result depends on it, docs/design.md)"),
) -> None:
    """Design robots for independent control: fastest single design and a co-designed set (resumable)."""
    from ..cluster import dask_client
    from ..design.space import load_design_space
    from ..params import SEED_MAX
    from ..studies.store import StoreError
    from ..workflows import hydro
    from ..workflows.design import run_design

    cluster_options(scheduler, workers)
    if seed is not None and not 0 <= seed <= SEED_MAX:
        fail(f"--seed {seed}: must lie in [0, {SEED_MAX}] (2**32 - 1)")
    try:
        space = load_design_space(spec_toml)
        hydro.check([(space.robot, str(spec_toml))], "design" if verify else "design --no-verify",
                    hydro.design_points(space))
    except ConfigError as e:
        fail(str(e))
    if seed is not None:
        space = space.model_copy(update={"search": space.search.model_copy(update={"seed": seed})})
    checked_dir(out, create=False)
    with cluster_errors(), one_line_warnings(), dask_client(scheduler, workers) as client:
        checked_dir(out)  # once the scheduler answered
        console.print(hydro.describe([space.robot]), soft_wrap=True, markup=False)
        try:
            res = run_design(space, out, client=client, verify=verify, progress=True, log=lambda m: console.log(m))
        except (ConfigError, StoreError, ValueError, RuntimeError) as e:
            fail(str(e))
    s, p = res["single"], res["plan"]
    console.print(f"fastest single design: {units.um(s.speed_m_s):.4g} um/s at {s.frequency_Hz:.3g} Hz "
                  f"({s.body_lengths_per_s:.3g} body lengths/s)", soft_wrap=True)
    if p.get("feasible"):
        from ..workflows.design_md import directions_label

        line = f"co-designed set: plan {p['time_s'] / 3600:.3g} h along {directions_label(res['space'])} ({p['phases']} phases)"
        if "verification" in p:
            line += "; " + p["verification"].verdict()
        console.print(line, soft_wrap=True, markup=False)
    else:
        console.print(f"co-designed set: the plan request is infeasible: {p.get('reason', '')}", soft_wrap=True,
                      markup=False)
    if res["space"].targets.paper and len(res["robots"]) == 3:
        from ..workflows.design_md import scatter_line

        console.print("co-designed set: " + scatter_line(res["space"], res["scatter"]), soft_wrap=True, markup=False)
    console.print(f"wrote {res['files']['design_md']} (robot files, maps, plan request and figures beside it)",
                  soft_wrap=True)
