"""Command line: ``paddlebot simulate | sweep | reproduce | plan``."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.table import Table
from rich.text import Text

from .params import ConfigError, load_config, set_dotted

app = typer.Typer(add_completion=False, help="Simulate magnetic paddle microrobots and plan their control.")
console = Console()


@app.callback()
def _root() -> None:
    """paddlebot: magnetic paddle microrobots."""


def _fail(msg: str) -> None:
    # soft_wrap: the message stays one line however long (paths, value lists); no markup parsing of it
    console.print(Text.assemble(("error: ", "red"), msg), soft_wrap=True, highlight=False)
    raise typer.Exit(2)


def _out_dir(out: Path, option: str = "--out") -> Path:
    """Create the output directory before any computing; a path that is (or lies under) a file,
    or cannot be created, ends the command with one line."""
    for p in [out, *out.parents]:
        if p.exists():
            if not p.is_dir():
                what = "is a file" if p == out else f"lies under {p}, which is a file"
                _fail(f"{option} {out}: {what}; give a directory")
            break
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        _fail(f"{option} {out}: cannot create the directory ({err.strerror})")
    return out


def _in_range_of(model: type, field_name: str, value: float, scale: float, option: str, unit: str) -> None:
    """Check a CLI value given in the user's unit (value * scale is SI) against the model field's range."""
    from .params import _range_of

    lo, hi = _range_of(model, (field_name,))
    if not (lo <= value * scale <= hi):  # also rejects NaN
        _fail(f"{option} = {value:g} is outside the allowed range [{lo / scale:g}, {hi / scale:g}] {unit}")


@app.command()
def simulate(
    robot_toml: Path = typer.Argument(..., help="robot config (TOML)"),
    frequency: Optional[float] = typer.Option(None, "--frequency", help="drive frequency (Hz)"),
    field_mt: Optional[float] = typer.Option(None, "--field-mT", help="field amplitude (mT)"),
    waveform: Optional[str] = typer.Option(None, "--waveform", help="square | sine"),
    segments: Optional[int] = typer.Option(None, "--segments", help="cilium segments"),
    out: Path = typer.Option(Path("out/simulate"), "--out", help="output directory"),
) -> None:
    """Simulate one robot to its periodic steady state; print the mean speed, write Fig 3 and Fig 4."""
    from .report.figures import plot_cycle, plot_shapes
    from .simulation import SimulationError
    from .simulation import simulate as run

    from .params import Field, defaults_used, load_robot_tables

    if field_mt is not None:
        _in_range_of(Field, "amplitude_T", field_mt, 1e-3, "--field-mT", "mT")
    if frequency is not None:
        _in_range_of(Field, "frequency_Hz", frequency, 1.0, "--frequency", "Hz")
    _out_dir(out)
    try:
        robot, field, solver = load_config(robot_toml)
        tables = load_robot_tables(robot_toml)
        defaulted = defaults_used(tables["robot"])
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
    st = res.steady
    tag = f"{robot.name}_{field.frequency_Hz:g}Hz"
    one = res.dataset.where(res.dataset.time <= field.period_s + 1e-12, drop=True)
    f3 = plot_cycle(one, out / f"fig3_cycle_{tag}.png", f"{robot.name}, {field.frequency_Hz:g} Hz: mean speed "
                    f"{st.mean_speed_m_s * 1e6:.4g} +- {st.mean_speed_error_m_s * 1e6:.2g} um/s")
    f4 = plot_shapes(res.dataset, out / f"fig4_shapes_{tag}.png", f"{robot.name}, {field.frequency_Hz:g} Hz: cilium shapes")
    res.to_netcdf(str(out / f"simulation_{tag}.nc"))
    t = Table(title=f"{robot.name}: periodic steady state")
    t.add_column("quantity")
    t.add_column("value", justify="right")
    err = ("not estimated (solver.accuracy = fixed)" if math.isnan(st.mean_speed_error_m_s)
           else f"+- {st.mean_speed_error_m_s * 1e6:.2g} um/s (estimated error)")
    t.add_row("mean speed", f"{st.mean_speed_m_s * 1e6:.5g} um/s ({st.direction}) {err}")
    t.add_row("resolution", f"{st.segments} segments, {st.steps_per_stroke} steps per stroke")
    t.add_row("tip angle", f"{st.tip_angle_min_deg:.1f} <-> {st.tip_angle_max_deg:.1f} deg (swing {st.tip_swing_deg:.1f})")
    t.add_row("disk angle", f"{st.disk_angle_min_deg:.1f} <-> {st.disk_angle_max_deg:.1f} deg")
    t.add_row("steady state", f"{st.method}, {st.periods} periods, residual {st.residual:.2g}, speed change {st.speed_change:.2g}")
    console.print(t)
    if defaulted or not tables["field"]:
        used = defaulted + ([] if tables["field"] else
                            ["[field]: the paper's base case (square, 7 mT, 50 % duty, 0.7 Hz) where no option is given"])
        console.print(f"defaults used (not in {robot_toml.name}): " + "; ".join(used), soft_wrap=True, markup=False)
    console.print(f"wrote {f3}, {f4}, {out / f'simulation_{tag}.nc'}", soft_wrap=True)


@app.command()
def sweep(
    study_toml: Path = typer.Argument(..., help="study config (TOML)"),
    out: Optional[Path] = typer.Option(None, "--out", help="directory of the store DIR/<name>.zarr (default out)"),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Dask scheduler address, e.g. tcp://host:8786"),
    workers: Optional[int] = typer.Option(None, "--workers", help="local worker processes (default: all cores)"),
    overwrite: bool = typer.Option(False, "--overwrite", help="discard a store holding a different sweep"),
    retry_failed: bool = typer.Option(False, "--retry-failed", help="recompute points stored as failed"),
) -> None:
    """Run a parameter sweep (resumable: re-run the same command to finish an interrupted sweep)."""
    import time

    from .studies.spec import SweepSpec
    from .studies.store import StoreError
    from .studies.sweep import run_sweep

    def fmt(v: object) -> str:
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    try:
        spec = SweepSpec.from_toml(study_toml)
        store = (out or Path("out")) / f"{spec.name}.zarr"
        t0 = time.perf_counter()
        ds = run_sweep(spec, store=store, scheduler=scheduler, workers=workers, overwrite=overwrite,
                       retry_failed=retry_failed)
        wall = time.perf_counter() - t0
    except (ConfigError, StoreError) as e:
        _fail(str(e))

    summary = Table(title=f"sweep {spec.name}", show_header=False)
    for k, v in [
        ("store", str(store)), ("mode", spec.mode),
        ("axes", ", ".join(f"{n} ({len(v)})" for n, v in spec.axes.items())),
        ("points", ds.attrs["n_points"]), ("ok", ds.attrs["n_ok"]), ("failed", ds.attrs["n_failed"]),
        ("wall time", f"{wall:.1f} s"), ("paddlebot", ds.attrs["paddlebot_version"]),
    ]:
        summary.add_row(k, str(v))
    console.print(summary)

    flat = ds.stack(_p=spec.dims) if spec.mode == "grid" and len(spec.dims) > 1 else ds
    dim = "_p" if "_p" in flat.dims else spec.dims[0]
    n = flat.sizes[dim]
    if n <= 40:
        t = Table(title="results")
        for name in spec.axes:
            t.add_column(name)
        for c in ("mean_speed (um/s)", "tip_swing_deg", "periods", "status"):
            t.add_column(c)
        for j in range(n):
            p = flat.isel({dim: j})
            t.add_row(*[fmt(p[name].item()) for name in spec.axes], fmt(float(p.mean_speed) * 1e6),
                      fmt(float(p.tip_swing_deg)), str(int(p.periods)), str(p.status.item()))
        console.print(t)
    failed = [flat.isel({dim: j}) for j in range(n) if flat.status.isel({dim: j}).item() == "failed"]
    for p in failed[:10]:
        coords = ", ".join(f"{name}={fmt(p[name].item())}" for name in spec.axes)
        console.print(f"[red]failed[/red] {coords}: {p.error.item()}")
    if len(failed) > 10:
        console.print(f"... and {len(failed) - 10} more failed points (see the 'error' variable)")


@app.command()
def reproduce(
    out: Path = typer.Option(Path("out"), "--out", help="output directory"),
    quick: bool = typer.Option(False, "--quick", help="coarser grids (a few minutes on 2 cores)"),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Dask scheduler address"),
    workers: Optional[int] = typer.Option(None, "--workers", help="local worker processes"),
) -> None:
    """Reproduce the paper: Figs 3-8, Table 2 and the Sec 2.5 plan; writes figures and report.md."""
    from .report.reproduce import reproduce as run

    _out_dir(out)
    path = run(out, quick=quick, scheduler=scheduler, workers=workers, log=lambda m: console.log(m))
    console.print(f"[green]done:[/green] {path} (figures beside it)")


@app.command()
def plan(
    request_toml: Path = typer.Argument(..., help="plan request (TOML)"),
    out: Path = typer.Option(Path("out/plan"), "--out", help="output directory"),
    verify: bool = typer.Option(True, "--verify/--no-verify", help="simulate the whole plan"),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Dask scheduler address"),
    workers: Optional[int] = typer.Option(None, "--workers", help="local worker processes"),
) -> None:
    """Plan independent control of several robots; write the plan, field program, figures, verification."""
    from .cluster import dask_client
    from .control.figures import plot_trajectories_3d
    from .control.planner import InfeasiblePlanError
    from .control.request import load_plan_request, request_robots, run_plan_request
    from .control.verify import verify_plan
    from .params import load_robot
    from .studies.speedmap import SpeedMapError, speed_map

    try:
        req, configs = load_plan_request(request_toml)
    except ConfigError as e:
        _fail(str(e))
    _out_dir(out)
    with dask_client(scheduler, workers) as client:
        try:
            outcome = run_plan_request(request_toml, out, lambda cp, f: speed_map(load_robot(cp), f, client=client,
                                                                                  progress=True))
        except (InfeasiblePlanError, ConfigError, SpeedMapError) as e:
            _fail(str(e))
        console.print(outcome["summary"])
        if verify:
            result = outcome["result"]
            with console.status("verifying: simulating the whole plan..."):
                ver = verify_plan(result, request_robots(req, configs), req.planner.position_tol_m, out=out,
                                  client=client)
            t = Table(title=f"verification by simulation (request tolerance {ver.tolerance_m * 1e6:.3g} um)")
            for c in ("robot", "final (mm)", "error (um)", "met", "error / displacement"):
                t.add_column(c)
            for r in ver.rows(result.starts_m):
                t.add_row(r["robot"], ", ".join(f"{v:.3f}" for v in r["simulated_mm"]), f"{r['error_um']:.1f}",
                          "yes" if r["met"] else "[red]no[/red]", f"{r['error_over_displacement']:.2%}")
            console.print(t)
            console.print(ver.verdict(), soft_wrap=True, markup=False)
            plot_trajectories_3d(ver.execution.trajectories(), out / "trajectories_simulated.png",
                                 out / "trajectories_simulated.html",
                                 targets_m={r: result.targets_m[i] for i, r in enumerate(result.robots)},
                                 title="simulated trajectories")
    console.print(f"wrote {out}")


def main() -> None:  # pragma: no cover
    app()
