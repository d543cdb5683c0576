"""Command line: ``paddlebot simulate | sweep | reproduce | plan | coils | control | design | lab | examples``.

Each command parses and checks its options, calls one job of :mod:`paddlebot.workflows` (or the
library function that is that job) and prints the result. Imports of the heavy layers stay inside
the commands so that ``paddlebot --help`` starts fast.
"""

from __future__ import annotations

import contextlib
import math
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import List, Optional

import typer
from rich.console import Console
from rich.table import Table
from rich.text import Text

from . import units
from .errors import ConfigError

# no_args_is_help: `paddlebot` alone prints the help (exit 2, as typer and click do for a missing command)
app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Simulate magnetic paddle microrobots and plan their control.")
console = Console()


def _print_version(value: bool) -> None:
    if value:
        from ._version import MODEL_REVISION, __version__

        console.print(f"paddlebot {__version__} (model revision {MODEL_REVISION})", highlight=False)
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_print_version, is_eager=True,
                                 help="print the version and exit"),
) -> None:
    """paddlebot: magnetic paddle microrobots."""


def _fail(msg: str) -> None:
    # soft_wrap: the message stays one line however long (paths, value lists); no markup parsing of it
    console.print(Text.assemble(("error: ", "red"), msg), soft_wrap=True, highlight=False)
    raise typer.Exit(2)


def _writable_error(directory: Path) -> str | None:
    """Why no file can be created in ``directory`` (the OS's reason), or None. Found by creating (and
    removing) a file: permission bits alone do not tell (root ignores them; read-only mounts, ACLs)."""
    import os
    import tempfile

    try:
        fd, name = tempfile.mkstemp(dir=directory, prefix=".paddlebot-write-check-")
    except OSError as err:
        return err.strerror or str(err)
    os.close(fd)
    os.unlink(name)
    return None


def _out_dir(out: Path, option: str = "--out", create: bool = True) -> Path:
    """Check the output directory before any computing and create it (``create``; a command that
    connects to a scheduler first checks, then creates it once connected): a path that is (or lies
    under) a file, that cannot be created, or where no file can be written ends the command in one line."""
    for p in [out, *out.parents]:
        if p.exists():
            if not p.is_dir():
                what = "is a file" if p == out else f"lies under {p}, which is a file"
                _fail(f"{option} {out}: {what}; give a directory")
            why = _writable_error(p)
            if why and p == out:
                _fail(f"{option} {out}: cannot write files into the directory ({why}); give a directory you can write")
            if why:
                _fail(f"{option} {out}: cannot create the directory ({why} in {p})")
            break
    if create:
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            _fail(f"{option} {out}: cannot create the directory ({err.strerror})")
    return out


def _cluster_options(scheduler: Optional[str], workers: Optional[int]) -> None:
    """Check --scheduler's form and --workers (>= 1; None: one per core) before any work: one line."""
    from .cluster import ClusterError, check_scheduler, check_workers

    try:
        check_scheduler(scheduler)
        check_workers(workers)
    except ClusterError as err:
        _fail(f"--{err}")


@contextlib.contextmanager
def _cluster_errors() -> Iterator[None]:
    """A scheduler that does not answer (paddlebot.cluster.ClusterError) ends the command in one line."""
    from .cluster import ClusterError

    try:
        yield
    except ClusterError as err:
        _fail(f"--{err}")


@contextlib.contextmanager
def _scheduler_client(scheduler: Optional[str]) -> Iterator[object]:
    """A client connected to --scheduler (None without one), so that a scheduler that does not answer
    ends the command before any output folder is made; use inside :func:`_cluster_errors`."""
    if scheduler is None:
        yield None
        return
    from .cluster import dask_client

    with dask_client(scheduler) as client:
        yield client


@contextlib.contextmanager
def _one_line_warnings() -> Iterator[None]:
    """Print store repairs (studies.store.StoreRepairWarning) as one line each, ``warning: <message>``,
    not as Python's ``file:line: Category: message`` plus a source line; other warnings as before."""
    from .studies.store import StoreRepairWarning

    shown = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):  # noqa: ANN001
        if issubclass(category, StoreRepairWarning):
            text = " ".join(str(message).split())
            console.print(Text.assemble(("warning: ", "yellow"), text), soft_wrap=True, highlight=False)
        else:
            shown(message, category, filename, lineno, file, line)

    with warnings.catch_warnings():
        warnings.filterwarnings("always", category=StoreRepairWarning)
        warnings.showwarning = show
        yield


def _in_range_of(model: type, field_name: str, value: float, scale: float, option: str, unit: str) -> None:
    """Check a CLI value given in the user's unit (value * scale is SI) against the model field's range."""
    from .params import range_of

    lo, hi = range_of(model, (field_name,))
    if not (lo <= value * scale <= hi):  # also rejects NaN
        _fail(f"{option} = {value:g} is outside the allowed range [{lo / scale:g}, {hi / scale:g}] {unit}")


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

    from .params import Field, SolverSettings
    from .simulation import SimulationError
    from .workflows.simulate import load_simulation, simulate_robot

    if field_mt is not None:
        _in_range_of(Field, "amplitude_T", field_mt, 1e-3, "--field-mT", "mT")
    if frequency is not None:
        _in_range_of(Field, "frequency_Hz", frequency, 1.0, "--frequency", "Hz")
    allowed = typing.get_args(Field.model_fields["waveform"].annotation)
    if waveform is not None and waveform not in allowed:
        _fail(f"--waveform {waveform!r}: allowed " + ", ".join(allowed))
    if segments is not None:
        _in_range_of(SolverSettings, "segments", segments, 1.0, "--segments", "links")
    _out_dir(out)
    field_T = None if field_mt is None else units.from_mT(field_mt)
    try:
        robot, field, solver, defaulted = load_simulation(robot_toml, frequency, field_T, waveform, segments)
    except ConfigError as e:
        if segments is not None:  # the file alone may be fine: then --segments broke the solver's own check
            with contextlib.suppress(ConfigError):
                solver = load_simulation(robot_toml, frequency, field_T, waveform)[2]
                _fail(f"--segments {segments}: with solver.accuracy = {solver.accuracy!r} ({robot_toml}) the first mesh "
                      f"must not exceed solver.max_segments = {solver.max_segments} links")
        _fail(str(e))
    with console.status(f"simulating {robot.name} at {field.frequency_Hz:g} Hz to its periodic steady state..."):
        try:
            run = simulate_robot(robot, field, solver, out)
        except SimulationError as e:
            _fail(str(e))
    st = run.result.steady
    t = Table(title=f"{robot.name}: periodic steady state")
    t.add_column("quantity")
    t.add_column("value", justify="right")
    err = ("not estimated (solver.accuracy = fixed)" if math.isnan(st.mean_speed_error_m_s)
           else f"+- {units.um(st.mean_speed_error_m_s):.2g} um/s (estimated error)")
    t.add_row("mean speed", f"{units.um(st.mean_speed_m_s):.5g} um/s ({st.direction}) {err}")
    t.add_row("resolution", f"{st.segments} segments, {st.steps_per_stroke} steps per stroke")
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

    from .studies.spec import SweepSpec
    from .studies.store import StoreError
    from .studies.sweep import run_sweep

    def fmt(v: object) -> str:
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    _cluster_options(scheduler, workers)
    try:
        spec = SweepSpec.from_toml(study_toml)
    except ConfigError as e:
        _fail(str(e))
    out_dir = _out_dir(out or Path("out"), create=False)
    with _cluster_errors(), _one_line_warnings(), _scheduler_client(scheduler) as client:
        store = _out_dir(out_dir) / f"{spec.name}.zarr"
        try:
            t0 = time.perf_counter()
            ds = run_sweep(spec, store=store, client=client, workers=workers, overwrite=overwrite,
                           retry_failed=retry_failed)
            wall = time.perf_counter() - t0
        except (ConfigError, StoreError) as e:
            _fail(str(e))

    summary = Table(title=f"sweep {spec.name}", show_header=False)
    for k, v in [
        ("store", str(store)), ("mode", spec.mode),
        ("axes", ", ".join(f"{n} ({len(v)})" for n, v in spec.axes.items())),
        ("points", ds.attrs["n_points"]), ("ok", ds.attrs["n_ok"]), ("failed", ds.attrs["n_failed"]),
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
) -> None:
    """Reproduce the paper: Figs 3-8, Table 2, the Sec 2.5 plan, a co-designed robot set, the closed loop and
    real coils; writes figures and report.md."""
    from .workflows.reproduce import reproduce as run

    if not (0 <= control_trials <= 1000):
        _fail(f"--control-trials {control_trials}: must lie in [0, 1000]")
    _cluster_options(scheduler, workers)
    _out_dir(out, create=False)
    with _cluster_errors():
        with _scheduler_client(scheduler):  # it answers before the folders are made (the run connects again)
            pass
    _out_dir(out)
    with _cluster_errors(), _one_line_warnings():
        path = run(out, quick=quick, scheduler=scheduler, workers=workers, log=lambda m: console.log(m),
                   control_trials=control_trials)
    console.print(f"[green]done:[/green] {path} (figures beside it)")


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
    from .cluster import dask_client
    from .control.openloop.planner import InfeasiblePlanError
    from .control.openloop.request import load_plan_request
    from .studies.speedmap import SpeedMapError
    from .workflows.plan import plan_and_verify

    _cluster_options(scheduler, workers)
    try:
        load_plan_request(request_toml)
    except ConfigError as e:
        _fail(str(e))
    _out_dir(out, create=False)
    with _cluster_errors(), _one_line_warnings(), dask_client(scheduler, workers) as client:
        _out_dir(out)  # once the scheduler answered
        try:
            run = plan_and_verify(request_toml, out, client=client, verify=verify, progress=True,
                                  status=console.status, on_plan=lambda outcome: console.print(outcome["summary"]))
        except (InfeasiblePlanError, ConfigError, SpeedMapError) as e:
            _fail(str(e))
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
    from .coils.config import amplitude_limit, load_coils
    from .coils.figures import coil_report

    if not (0 < amplitude_mt <= 1000):
        _fail(f"--field-mT = {amplitude_mt:g} is outside the allowed range (0, 1000] mT")
    try:
        system = load_coils(coils_toml)
        why = amplitude_limit(system, units.from_mT(amplitude_mt))
        if why:
            _fail(f"--field-mT = {amplitude_mt:g} ({coils_toml}): {why}")
        _out_dir(out)
        res = coil_report(system, out, amplitude_T=units.from_mT(amplitude_mt))
    except (ConfigError, ValueError) as e:
        _fail(" ".join(str(e).split()))
    console.print(res["summary"], markup=False, soft_wrap=True)
    console.print(f"wrote {out}")


@app.command()
def control(
    request_toml: Path = typer.Argument(..., help="plan request (TOML)"),
    trials: int = typer.Option(20, "--trials", help="seeded trials per case"),
    scatter: str = typer.Option("0.2", "--scatter", help="fabrication scatter (cv), one case per comma-separated value"),
    noise_um: float = typer.Option(2.0, "--noise-um", help="tracker noise, sd per coordinate (um)"),
    systematic: bool = typer.Option(False, "--systematic", help="add a case: each robot's speed x a smooth factor in [0.6, 2]"),
    frame_rate: float = typer.Option(0.1, "--frame-rate", help="tracker frames per second (phase-locked)"),
    seed: int = typer.Option(0, "--seed", help="base seed of the trials"),
    margin_mm: float = typer.Option(10.0, "--workspace-margin-mm", help="workspace box: the nominal path +- this"),
    oracle: int = typer.Option(50, "--oracle-frequencies", help="plan on the true maps at this many frequencies (0: no)"),
    out: Path = typer.Option(Path("out/control"), "--out", help="output directory"),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Dask scheduler address"),
    workers: Optional[int] = typer.Option(None, "--workers", help="local worker processes"),
    serial: bool = typer.Option(False, "--serial", help="run the trials in this process (no Dask)"),
) -> None:
    """Closed-loop control in simulation: Monte Carlo of closed against open loop; writes figures, a table, control.md."""
    import sys

    from .cluster import dask_client
    from .control.closedloop.montecarlo import Case, ControlRequestError, load_closed_loop_request
    from .control.openloop.planner import InfeasiblePlanError
    from .studies.speedmap import SpeedMapError
    from .workflows.closed_loop import run_control_request

    try:
        levels = [float(v) for v in scatter.split(",")]
    except ValueError:
        _fail(f"--scatter {scatter!r}: give coefficients of variation, e.g. 0.2 or 0,0.1,0.2")
    if any(not (0 <= v <= 2) for v in levels):
        _fail(f"--scatter {scatter}: each coefficient of variation must lie in [0, 2]")
    if trials < 1:
        _fail(f"--trials {trials}: must be >= 1")
    if not (0 <= noise_um <= 1e4):
        _fail(f"--noise-um {noise_um:g}: must lie in [0, 10000] um")
    if not (0 < frame_rate <= 1e3):
        _fail(f"--frame-rate {frame_rate:g}: must lie in (0, 1000] frames per second")
    if not (0 <= margin_mm <= 1e3):
        _fail(f"--workspace-margin-mm {margin_mm:g}: must lie in [0, 1000] mm")
    if not (oracle == 0 or 2 <= oracle <= 1000):
        _fail(f"--oracle-frequencies {oracle}: 0 (no oracle) or 2-1000")
    if seed < 0:
        _fail(f"--seed {seed}: must be >= 0")
    _cluster_options(scheduler, workers)
    try:  # the request and every robot (and coil) file it names, before a cluster is started
        load_closed_loop_request(request_toml)
    except (ConfigError, ControlRequestError) as e:
        _fail(str(e))
    cases = [Case(f"scatter {v:.0%}", v, units.from_um(noise_um), frame_rate_Hz=frame_rate) for v in levels]
    if systematic:
        cases.append(Case("systematic factor 0.6-2", 0.0, units.from_um(noise_um), factor_range=(0.6, 2.0),
                          frame_rate_Hz=frame_rate, time_target=2.0))
    _out_dir(out, create=False)
    cluster = contextlib.nullcontext(None) if serial else dask_client(scheduler, workers)
    with _cluster_errors(), _one_line_warnings(), cluster as client:
        _out_dir(out)  # once the scheduler answered
        try:
            res = run_control_request(request_toml, out, None,
                                      cases=cases, trials=trials, seed=seed, client=client, oracle_frequencies=oracle,
                                      workspace_margin_m=units.from_mm(margin_mm), command="paddlebot " + " ".join(sys.argv[1:]),
                                      log=lambda m: console.log(m))
        except (ConfigError, ControlRequestError, InfeasiblePlanError, SpeedMapError) as e:
            _fail(str(e))
    t = Table(title=f"closed against open loop ({trials} trials per case)")
    for c in ("case", "loop", "all within tol", "in time", "in time x max(nominal, oracle)",
              "median / 95th / max error (um)", "time / nominal (median)"):
        t.add_column(c)
    for r in res["rows"]:
        if r["robot"] == "all":
            closed = r["loop"] == "closed"
            t.add_row(r["case"], r["loop"], f"{r['all_within_tol']:.0%}",
                      f"{r['all_within_tol_in_time']:.0%}" if closed else "-",
                      f"{r['all_within_tol_in_oracle_time']:.0%}" if closed else "-",
                      f"{r['median_um']:.3g} / {r['p95_um']:.3g} / {r['max_um']:.3g}", f"{r['time_ratio_median']:.2f}")
    console.print(t)
    console.print(f"wrote {res['files']['control_md']} (figures and tables beside it)")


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
    from .cluster import dask_client
    from .design.space import load_design_space
    from .params import SEED_MAX
    from .studies.store import StoreError
    from .workflows.design import run_design

    _cluster_options(scheduler, workers)
    if seed is not None and not 0 <= seed <= SEED_MAX:
        _fail(f"--seed {seed}: must lie in [0, {SEED_MAX}] (2**32 - 1)")
    try:
        space = load_design_space(spec_toml)
    except ConfigError as e:
        _fail(str(e))
    if seed is not None:
        space = space.model_copy(update={"search": space.search.model_copy(update={"seed": seed})})
    _out_dir(out, create=False)
    with _cluster_errors(), _one_line_warnings(), dask_client(scheduler, workers) as client:
        _out_dir(out)  # once the scheduler answered
        try:
            res = run_design(space, out, client=client, verify=verify, progress=True, log=lambda m: console.log(m))
        except (ConfigError, StoreError, ValueError, RuntimeError) as e:
            _fail(str(e))
    s, p = res["single"], res["plan"]
    console.print(f"fastest single design: {units.um(s.speed_m_s):.4g} um/s at {s.frequency_Hz:.3g} Hz "
                  f"({s.body_lengths_per_s:.3g} body lengths/s)", soft_wrap=True)
    if p.get("feasible"):
        from .workflows.design_md import directions_label

        line = f"co-designed set: plan {p['time_s'] / 3600:.3g} h along {directions_label(res['space'])} ({p['phases']} phases)"
        if "verification" in p:
            line += "; " + p["verification"].verdict()
        console.print(line, soft_wrap=True, markup=False)
    else:
        console.print(f"co-designed set: the plan request is infeasible: {p.get('reason', '')}", soft_wrap=True,
                      markup=False)
    console.print(f"wrote {res['files']['design_md']} (robot files, maps, plan request and figures beside it)",
                  soft_wrap=True)


@app.command()
def lab(
    request_toml: Path = typer.Argument(..., help="plan request (TOML)"),
    simulate: bool = typer.Option(False, "--simulate", help="a simulated rig plays the coil driver and the tracker"),
    scatter: float = typer.Option(0.2, "--scatter", help="simulated robots: fabrication scatter (cv)"),
    noise_um: float = typer.Option(2.0, "--noise-um", help="tracker noise, sd per coordinate (um): the simulated "
                                   "tracker's, and what the estimator assumes"),
    speedup: float = typer.Option(1000.0, "--speedup", help="simulated rig: x real time (0: as fast as it goes)"),
    frame_rate: float = typer.Option(0.1, "--frame-rate", help="simulated tracker: frames per second (phase-locked)"),
    seed: int = typer.Option(0, "--seed", help="simulated robots and noise"),
    outliers: float = typer.Option(0.0, "--outliers", help="simulated tracker: fraction of robot-frames mis-detected "
                                   "300 um off"),
    missing: float = typer.Option(0.0, "--missing", help="simulated tracker: fraction of robot-frames lost (bursts of 3)"),
    drift_um_s: float = typer.Option(0.0, "--drift-um-s", help="simulated fluid: a common drift of every robot (um/s; "
                                     "0.002 is slow)"),
    host: str = typer.Option("127.0.0.1", "--host", help="bind address (beyond the loopback every request needs the "
                             "token)"),
    port: int = typer.Option(8050, "--port", help="TCP port"),
    token: Optional[str] = typer.Option(None, "--token", envvar="PADDLEBOT_LAB_TOKEN", show_default=False,
                                        help="the session token (default: a fresh random one, printed at the start)"),
    allow_host: Optional[List[str]] = typer.Option(None, "--allow-host", help="another name of this server that "
                                                   "requests may give as Host (repeatable)"),
    max_body_mb: float = typer.Option(2.0, "--max-body-mb", help="the largest request body (MB; 413 beyond)"),
    max_rows: int = typer.Option(10_000, "--max-rows", help="the most rows one POST /frames may carry (413 beyond)"),
    log: Path = typer.Option(Path("out/lab"), "--log", help="session log directory (an existing one is resumed)"),
    autostart: Optional[bool] = typer.Option(None, "--autostart/--no-autostart",
                                             help="start once every robot is seen at rest (default: with --simulate)"),
    margin_mm: float = typer.Option(10.0, "--workspace-margin-mm", help="workspace box: the nominal path +- this"),
    exit_when_done: bool = typer.Option(False, "--exit-when-done", help="stop serving once the session is over "
                                        "(exit 0 when it converged, 1 otherwise)"),
) -> None:
    """A live closed-loop session: tracker and coil driver over HTTP, a browser dashboard, a resumable log."""
    from .control.closedloop.montecarlo import ControlRequestError
    from .control.openloop.planner import InfeasiblePlanError
    from .lab.guard import Limits
    from .lab.serve import SimulationOptions, build_lab, serve
    from .lab.session import LogMismatchError, check_log_dir
    from .studies.speedmap import SpeedMapError

    if not (0 <= scatter <= 2):
        _fail(f"--scatter {scatter:g}: a coefficient of variation in [0, 2]")
    if not (0 <= noise_um <= 1e4):
        _fail(f"--noise-um {noise_um:g}: must lie in [0, 10000] um")
    if not (speedup == 0 or 0 < speedup <= 1e7):
        _fail(f"--speedup {speedup:g}: x real time in (0, 1e7], or 0 (as fast as it goes)")
    if not (0 < frame_rate <= 1e3):
        _fail(f"--frame-rate {frame_rate:g}: must lie in (0, 1000] frames per second")
    if seed < 0:
        _fail(f"--seed {seed}: must be >= 0")
    if not (0 < port < 65536):
        _fail(f"--port {port}: must lie in 1-65535")
    import re

    if token is not None and not re.fullmatch(r"[A-Za-z0-9._~-]{16,200}", token):
        _fail("--token: 16-200 characters of A-Z, a-z, 0-9 and . _ ~ - (the value is not shown)")
    for name in allow_host or []:
        if not re.fullmatch(r"[A-Za-z0-9.-]{1,253}|\[[0-9A-Fa-f:.]+\]", name):
            _fail(f"--allow-host {name!r}: a host name (letters, digits, '.', '-') or a bracketed IPv6 address")
    if not (0.001 <= max_body_mb <= 1000):
        _fail(f"--max-body-mb {max_body_mb:g}: must lie in [0.001, 1000] MB")
    if not (1 <= max_rows <= 10_000_000):
        _fail(f"--max-rows {max_rows}: must lie in 1-10000000")
    if not (0 <= margin_mm <= 1e3):
        _fail(f"--workspace-margin-mm {margin_mm:g}: must lie in [0, 1000] mm")
    from .control.closedloop.montecarlo import load_closed_loop_request

    try:  # the request and every robot file it names, before any computing
        load_closed_loop_request(request_toml)
    except (ConfigError, ControlRequestError) as e:
        _fail(str(e))
    import socket

    try:  # the address, before the speed maps are computed
        with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as sock:
            sock.bind((host, port))
    except OSError as e:
        _fail(f"--host {host} --port {port}: cannot serve there ({e.strerror or e})")
    _out_dir(log, "--log")
    try:  # a log that is not a session's (before the speed maps are computed)
        check_log_dir(log)
    except LogMismatchError as e:
        _fail(str(e))
    for name, v in (("--outliers", outliers), ("--missing", missing)):
        if not (0 <= v < 0.5):
            _fail(f"{name} {v:g}: a fraction of robot-frames in [0, 0.5)")
    if not (0 <= drift_um_s < 10):
        _fail(f"--drift-um-s {drift_um_s:g}: must lie in [0, 10) um/s")
    from .control.closedloop.tracks import TrackFaults

    faults = TrackFaults(outlier_frac=outliers, missing_frac=missing, drift_m_s=units.from_um(drift_um_s))
    sim = (SimulationOptions(scatter, units.from_um(noise_um), frame_rate, seed, speedup, None if faults.none else faults)
           if simulate else None)
    with _one_line_warnings():
        try:
            console.log("speed maps and the nominal plan")
            built = build_lab(request_toml, log, simulate=sim, host=host, autostart=autostart,
                              workspace_margin_m=units.from_mm(margin_mm), noise_m=units.from_um(noise_um),
                              token=token, allow_hosts=tuple(allow_host or ()),
                              limits=Limits(max_body_bytes=int(max_body_mb * 1e6), max_rows=max_rows))
        except (ConfigError, ControlRequestError, InfeasiblePlanError, SpeedMapError, LogMismatchError) as e:
            _fail(str(e))
        if built.session.resumed:
            console.print(f"resuming the session in {log}: {len(built.session.store)} frames, "
                          f"{len(built.session.logged)} phases logged", soft_wrap=True, markup=False)
        try:
            status = serve(built, host, port, say=lambda m: console.print(m, soft_wrap=True, markup=False),
                           exit_when_done=exit_when_done)
        except OSError as e:
            _fail(f"--host {host} --port {port}: {e.strerror or e}")
    st = built.session.state()
    errs = ", ".join(f"{n} {units.um(e):.3g}" for n, e in st["errors_m"].items() if e is not None)
    console.print(f"session {status} ({st['reason']}) after {st['program_end_s'] / 3600:.3g} h of drive, "
                  f"{st['phases_commanded']} phases; estimated errors (um): {errs}; log: {log}", soft_wrap=True,
                  markup=False)
    if exit_when_done and status != "converged":
        raise typer.Exit(1)


@app.command()
def examples(
    dest: Path = typer.Argument(..., help="directory to copy the example configs into (created)"),
) -> None:
    """Copy the example robot, study, plan, coil and design configs out of the package, for editing."""
    from .resources import copy_examples

    for p in [dest, *dest.parents]:
        if p.exists():
            if not p.is_dir():
                _fail(f"{dest}: {'is' if p == dest else f'lies under {p}, which is'} a file; give a directory")
            break
    try:
        written = copy_examples(dest)
    except OSError as err:
        _fail(f"{dest}: cannot copy the examples there ({err.strerror})")
    kept = "" if written else " (every file was already there: nothing overwritten)"
    console.print(f"copied {len(written)} example files to {dest}{kept}; try: paddlebot simulate "
                  f"{dest / 'robots' / 'default.toml'}", soft_wrap=True, markup=False)


def main() -> None:  # pragma: no cover
    app()
