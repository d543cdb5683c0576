"""Commands that simulate robots and run studies: ``simulate``, ``sweep``, ``reproduce``, ``examples``."""

from __future__ import annotations

import contextlib
import math
from pathlib import Path
from typing import Optional

import typer
from rich.table import Table
from rich.text import Text

from .. import units
from ..errors import ConfigError
from .common import (app, checked_dir, cluster_errors, cluster_options, console, fail, in_range_of,
                     one_line_warnings, scheduler_client)


@app.command()
def simulate(
    robot_toml: Path = typer.Argument(..., help="robot config (TOML)"),
    frequency: Optional[float] = typer.Option(None, "--frequency", help="drive frequency (Hz)"),
    field_mt: Optional[float] = typer.Option(None, "--field-mT", help="field amplitude (mT)"),
    waveform: Optional[str] = typer.Option(None, "--waveform", help="square | sine"),
    segments: Optional[int] = typer.Option(None, "--segments", help="cilium links (fixed: the mesh; controlled: the finest first mesh)"),
    out: Path = typer.Option(Path("out/simulate"), "--out", help="output directory"),
) -> None:
    """Simulate one robot to its periodic steady state; print the mean speed, write Fig 3 and Fig 4."""
    import typing

    from ..params import Field, SolverSettings
    from ..simulation import SimulationError
    from ..workflows import hydro
    from ..workflows.simulate import load_simulation, simulate_robot

    if field_mt is not None:
        in_range_of(Field, "amplitude_T", field_mt, 1e-3, "--field-mT", "mT")
    if frequency is not None:
        in_range_of(Field, "frequency_Hz", frequency, 1.0, "--frequency", "Hz")
    allowed = typing.get_args(Field.model_fields["waveform"].annotation)
    if waveform is not None and waveform not in allowed:
        fail(f"--waveform {waveform!r}: allowed " + ", ".join(allowed))
    if segments is not None:
        in_range_of(SolverSettings, "segments", segments, 1.0, "--segments", "links")
    checked_dir(out)
    field_T = None if field_mt is None else units.from_mT(field_mt)
    try:
        robot, field, solver, defaulted = load_simulation(robot_toml, frequency, field_T, waveform, segments)
    except ConfigError as e:
        if segments is not None:  # the file alone may be fine: then --segments broke the solver's own check
            with contextlib.suppress(ConfigError):
                solver = load_simulation(robot_toml, frequency, field_T, waveform)[2]
                fail(f"--segments {segments}: with solver.accuracy = {solver.accuracy!r} ({robot_toml}) the first mesh "
                      f"must not exceed solver.max_segments = {solver.max_segments} links")
        fail(str(e))
    try:
        hydro.check([(robot, str(robot_toml))], "simulate")
    except ConfigError as e:
        fail(str(e))
    with console.status(f"simulating {robot.name} at {field.frequency_Hz:g} Hz to its periodic steady state..."):
        try:
            run = simulate_robot(robot, field, solver, out)
        except SimulationError as e:
            fail(str(e))
    st = run.result.steady
    t = Table(title=f"{robot.name}: periodic steady state")
    t.add_column("quantity")
    t.add_column("value", justify="right")
    err = ("not estimated (solver.accuracy = fixed)" if math.isnan(st.mean_speed_error_m_s)
           else f"+- {units.um(st.mean_speed_error_m_s):.2g} um/s (estimated error)")
    t.add_row("mean speed", f"{units.um(st.mean_speed_m_s):.5g} um/s ({st.direction}) {err}")
    t.add_row("resolution", f"{st.segments} segments, {st.steps_per_stroke} steps per stroke")
    t.add_row("hydrodynamics", robot.hydrodynamics.label())
    t.add_row("tip angle", f"{st.tip_angle_min_deg:.1f} <-> {st.tip_angle_max_deg:.1f} deg (swing {st.tip_swing_deg:.1f})")
    t.add_row("disk angle", f"{st.disk_angle_min_deg:.1f} <-> {st.disk_angle_max_deg:.1f} deg")
    t.add_row("steady state", f"{st.method}, {st.periods} periods, residual {st.residual:.2g}, speed change {st.speed_change:.2g}")
    console.print(t)
    if defaulted:
        console.print(f"defaults used (not in {robot_toml.name}): " + "; ".join(defaulted), soft_wrap=True, markup=False)
    console.print("wrote " + ", ".join(str(f) for f in run.files), soft_wrap=True)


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

    from ..studies.spec import SweepSpec
    from ..studies.store import StoreError
    from ..studies.sweep import run_sweep
    from ..workflows import hydro

    def fmt(v: object) -> str:
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    cluster_options(scheduler, workers)
    try:
        spec = SweepSpec.from_toml(study_toml)
        models = hydro.sweep_robots(spec)
        hydro.check([(r, str(study_toml)) for r in models], "sweep")
    except ConfigError as e:
        fail(str(e))
    out_dir = checked_dir(out or Path("out"), create=False)
    with cluster_errors(), one_line_warnings(), scheduler_client(scheduler) as client:
        store = checked_dir(out_dir) / f"{spec.name}.zarr"
        # a model other than the default is named before the run (the summary names it either way), so
        # that a store error on a default sweep is still the output's one line
        if any(r.hydrodynamics.model != "rft" for r in models):
            console.print(hydro.describe(models), soft_wrap=True, markup=False)
        note = hydro.cost_note(models, spec.n_points)
        if note:
            console.print(note, soft_wrap=True, markup=False)
        try:
            t0 = time.perf_counter()
            ds = run_sweep(spec, store=store, client=client, workers=workers, overwrite=overwrite,
                           retry_failed=retry_failed)
            wall = time.perf_counter() - t0
        except (ConfigError, StoreError) as e:
            fail(str(e))

    summary = Table(title=f"sweep {spec.name}", show_header=False)
    for k, v in [
        ("store", str(store)), ("mode", spec.mode),
        ("axes", ", ".join(f"{n} ({len(v)})" for n, v in spec.axes.items())),
        ("points", ds.attrs["n_points"]), ("ok", ds.attrs["n_ok"]), ("failed", ds.attrs["n_failed"]),
        ("hydrodynamics", hydro.describe(models).removeprefix("hydrodynamics: ")),
        ("ok, tip touches body", ds.attrs["n_tip_contact"]),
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
            status = str(p.status.item()) + (", tip touches body" if bool(p.tip_contact) else "")
            t.add_row(*[fmt(p[name].item()) for name in spec.axes], fmt(units.um(float(p.mean_speed))),
                      fmt(float(p.tip_swing_deg)), str(int(p.periods)), status)
        console.print(t)
    if ds.attrs["n_tip_contact"]:
        console.print(Text.assemble(("warning: ", "yellow"), f"{ds.attrs['n_tip_contact']} of {ds.attrs['n_ok']} ok points: "
                                    "the cilium tip leaves (0, 180) deg, so it would touch the body; contact is not "
                                    "modelled, their numbers are not physical (the store's 'tip_contact' variable)"),
                      soft_wrap=True, highlight=False)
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
    control_trials: int = typer.Option(1, "--control-trials",
                                       help="closed-loop trials per case (0: skip; the full study is `paddlebot control`)"),
    reference: bool = typer.Option(False, "--reference", help="the hydrodynamic-models section also solves the "
                                   "full-Stokes reference (minutes per point)"),
) -> None:
    """Reproduce the paper: Figs 3-8, Table 2, the Sec 2.5 plan, a co-designed robot set, the closed loop and
    real coils; writes figures and report.md."""
    from ..workflows.reproduce import reproduce as run

    if not (0 <= control_trials <= 1000):
        fail(f"--control-trials {control_trials}: must lie in [0, 1000]")
    cluster_options(scheduler, workers)
    checked_dir(out, create=False)
    with cluster_errors():
        with scheduler_client(scheduler):  # it answers before the folders are made (the run connects again)
            pass
    checked_dir(out)
    with cluster_errors(), one_line_warnings():
        path = run(out, quick=quick, scheduler=scheduler, workers=workers, log=lambda m: console.log(m),
                   control_trials=control_trials, reference=reference)
    console.print(f"[green]done:[/green] {path} (figures beside it)")


@app.command()
def examples(
    dest: Path = typer.Argument(..., help="directory to copy the example configs into (created)"),
) -> None:
    """Copy the example robot, study, plan, coil and design configs out of the package, for editing."""
    from ..resources import copy_examples

    for p in [dest, *dest.parents]:
        if p.exists():
            if not p.is_dir():
                fail(f"{dest}: {'is' if p == dest else f'lies under {p}, which is'} a file; give a directory")
            break
    try:
        written = copy_examples(dest)
    except OSError as err:
        fail(f"{dest}: cannot copy the examples there ({err.strerror})")
    kept = "" if written else " (every file was already there: nothing overwritten)"
    console.print(f"copied {len(written)} example files to {dest}{kept}; try: paddlebot simulate "
                  f"{dest / 'robots' / 'default.toml'}", soft_wrap=True, markup=False)
