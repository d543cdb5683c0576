"""Command line: ``paddlebot simulate | sweep | reproduce | plan``."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.table import Table

from .params import ConfigError, load_config, set_dotted

app = typer.Typer(add_completion=False, help="Simulate magnetic paddle microrobots and plan their control.")
console = Console()


@app.callback()
def _root() -> None:
    """paddlebot: magnetic paddle microrobots."""


def _fail(msg: str) -> None:
    console.print(f"[red]error:[/red] {msg}")
    raise typer.Exit(2)


@app.command()
def simulate(
    robot_toml: Path = typer.Argument(..., exists=True, dir_okay=False, help="robot config (TOML)"),
    frequency: Optional[float] = typer.Option(None, "--frequency", help="drive frequency (Hz)"),
    field_mt: Optional[float] = typer.Option(None, "--field-mT", help="field amplitude (mT)"),
    waveform: Optional[str] = typer.Option(None, "--waveform", help="square | sine"),
    segments: Optional[int] = typer.Option(None, "--segments", help="cilium segments"),
    out: Path = typer.Option(Path("out/simulate"), "--out", help="output directory"),
) -> None:
    """Simulate one robot to its periodic steady state; print the mean speed, write Fig 3 and Fig 4."""
    from .report.figures import plot_cycle, plot_shapes
    from .simulate import SimulationError
    from .simulate import simulate as run

    try:
        robot, field, solver = load_config(robot_toml)
        changes = {}
        if frequency is not None:
            changes["frequency_Hz"] = frequency
        if field_mt is not None:
            changes["amplitude_T"] = field_mt * 1e-3
        if waveform is not None:
            changes["waveform"] = waveform
        if changes:
            field = set_dotted(field, changes)
        if segments is not None:
            solver = set_dotted(solver, "segments", segments)
    except ConfigError as e:
        _fail(str(e))
    with console.status(f"simulating {robot.name} at {field.frequency_Hz:g} Hz to its periodic steady state..."):
        try:
            res = run(robot, field, solver, periods=2)
        except SimulationError as e:
            _fail(str(e))
    out.mkdir(parents=True, exist_ok=True)
    st = res.steady
    tag = f"{robot.name}_{field.frequency_Hz:g}Hz"
    one = res.dataset.where(res.dataset.time <= field.period_s + 1e-12, drop=True)
    f3 = plot_cycle(one, out / f"fig3_cycle_{tag}.png", f"{robot.name}, {field.frequency_Hz:g} Hz: mean speed {st.mean_speed_m_s * 1e6:.4g} um/s")
    f4 = plot_shapes(res.dataset, out / f"fig4_shapes_{tag}.png", f"{robot.name}, {field.frequency_Hz:g} Hz: cilium shapes")
    res.to_netcdf(str(out / f"simulation_{tag}.nc"))
    t = Table(title=f"{robot.name}: periodic steady state")
    t.add_column("quantity")
    t.add_column("value", justify="right")
    t.add_row("mean speed", f"{st.mean_speed_m_s * 1e6:.5g} um/s ({st.direction})")
    t.add_row("tip angle", f"{st.tip_angle_min_deg:.1f} <-> {st.tip_angle_max_deg:.1f} deg (swing {st.tip_swing_deg:.1f})")
    t.add_row("disk angle", f"{st.disk_angle_min_deg:.1f} <-> {st.disk_angle_max_deg:.1f} deg")
    t.add_row("steady state", f"{st.method}, {st.periods} periods, residual {st.residual:.2g}, speed change {st.speed_change:.2g}")
    console.print(t)
    console.print(f"wrote {f3}, {f4}, {out / f'simulation_{tag}.nc'}")


@app.command()
def sweep(
    study_toml: Path = typer.Argument(..., exists=True, dir_okay=False, help="study config (TOML)"),
    out: Optional[Path] = typer.Option(None, "--out", help="directory of the store DIR/<name>.zarr (default out)"),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Dask scheduler address, e.g. tcp://host:8786"),
    workers: Optional[int] = typer.Option(None, "--workers", help="local worker processes (default: all cores)"),
    overwrite: bool = typer.Option(False, "--overwrite", help="discard a store holding a different sweep"),
    retry_failed: bool = typer.Option(False, "--retry-failed", help="recompute points stored as failed"),
) -> None:
    """Run a parameter sweep (resumable: re-run the same command to finish an interrupted sweep)."""
    from .studies.sweep import StoreMismatchError, sweep_command

    try:
        sweep_command(study_toml, out=out, scheduler=scheduler, workers=workers, overwrite=overwrite,
                      retry_failed=retry_failed)
    except (ConfigError, StoreMismatchError) as e:
        _fail(str(e))


@app.command()
def reproduce(
    out: Path = typer.Option(Path("out"), "--out", help="output directory"),
    quick: bool = typer.Option(False, "--quick", help="coarser grids (a few minutes on 2 cores)"),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Dask scheduler address"),
    workers: Optional[int] = typer.Option(None, "--workers", help="local worker processes"),
) -> None:
    """Reproduce the paper: Figs 3-8, Table 2 and the Sec 2.5 plan; writes figures and report.md."""
    from .report.reproduce import reproduce as run

    path = run(out, quick=quick, scheduler=scheduler, workers=workers, log=lambda m: console.log(m))
    console.print(f"[green]done:[/green] {path} (figures beside it)")


@app.command()
def plan(
    request_toml: Path = typer.Argument(..., exists=True, dir_okay=False, help="plan request (TOML)"),
    out: Path = typer.Option(Path("out/plan"), "--out", help="output directory"),
    verify: bool = typer.Option(True, "--verify/--no-verify", help="simulate the whole plan"),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Dask scheduler address"),
    workers: Optional[int] = typer.Option(None, "--workers", help="local worker processes"),
) -> None:
    """Plan independent control of several robots; write the plan, field program, figures, verification."""
    import numpy as np

    from .control.execute import execute
    from .control.figures import plot_trajectories_3d
    from .control.planner import InfeasiblePlanError
    from .control.request import load_plan_request, run_plan_request
    from .params import load_robot
    from .cluster import dask_client
    from .studies.speedmap import speed_map

    try:
        _, configs = load_plan_request(request_toml)
    except ConfigError as e:
        _fail(str(e))
    with dask_client(scheduler, workers) as client:
        try:
            outcome = run_plan_request(request_toml, out, lambda cp, f: speed_map(load_robot(cp), f, client=client,
                                                                                  progress=True))
        except (InfeasiblePlanError, ConfigError) as e:
            _fail(str(e))
        console.print(outcome["summary"])
        if verify:
            result = outcome["result"]
            with console.status("verifying: simulating the whole plan..."):
                ex = execute(outcome["plan"], [load_robot(c) for c in configs], result.starts_m, client=client)
            err = ex.errors_m(result.targets_m)
            disp = np.linalg.norm(result.targets_m - result.starts_m, axis=1)
            t = Table(title="verification by simulation")
            for c in ("robot", "final (mm)", "error (um)", "error / displacement"):
                t.add_column(c)
            for i, r in enumerate(result.robots):
                t.add_row(r, ", ".join(f"{v * 1e3:.3f}" for v in ex.final_positions_m[i]), f"{err[i] * 1e6:.1f}",
                          f"{err[i] / disp[i]:.2%}")
            console.print(t)
            plot_trajectories_3d(ex.trajectories(), out / "trajectories_simulated.png",
                                 out / "trajectories_simulated.html",
                                 targets_m={r: result.targets_m[i] for i, r in enumerate(result.robots)},
                                 title="simulated trajectories")
            ex.dataset.to_netcdf(out / "execution.nc", engine="h5netcdf")
    console.print(f"wrote {out}")


def main() -> None:  # pragma: no cover
    app()
