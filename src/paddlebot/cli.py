"""Command line: ``paddlebot simulate | sweep | reproduce | plan``."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.table import Table

from .params import ConfigError, Field, load_config, set_dotted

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


def main() -> None:  # pragma: no cover
    app()
