"""Simulate one robot: its periodic steady state, Fig 3 and Fig 4, and the time series as netCDF."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .. import units
from ..configfiles import defaults_used, load_config, load_robot_tables
from ..params import Field, Robot, SolverSettings, set_dotted
from ..simulation import Result, simulate
from .figures import plot_cycle, plot_shapes

__all__ = ["SimulateRun", "load_simulation", "simulate_robot"]


@dataclass
class SimulateRun:
    """A simulated robot: the result and the files written (Fig 3, Fig 4, netCDF)."""

    robot: Robot
    field: Field
    result: Result
    files: list[Path]


def load_simulation(robot_toml: Path, frequency_Hz: float | None = None, field_T: float | None = None,
                    waveform: str | None = None, segments: int | None = None
                    ) -> tuple[Robot, Field, SolverSettings, list[str]]:
    """The robot file's robot, field and solver with the given overrides, and the defaults it relied on
    (raises ConfigError naming the file and field)."""
    robot, field, solver = load_config(robot_toml)
    tables = load_robot_tables(robot_toml)
    defaulted = defaults_used(tables["robot"])
    if not tables["field"]:
        defaulted.append("[field]: the paper's base case (square, 7 mT, 50 % duty, 0.7 Hz) where no option is given")
    changes: dict[str, object] = {}
    if frequency_Hz is not None:
        changes["frequency_Hz"] = frequency_Hz
    if field_T is not None:
        changes["amplitude_T"] = field_T
    if waveform is not None:
        changes["waveform"] = waveform
    if changes:
        field = set_dotted(field, changes)
    if segments is not None:
        solver = set_dotted(solver, {"segments": segments, "accuracy_segments": segments})
    return robot, field, solver, defaulted


def simulate_robot(robot: Robot, field: Field, solver: SolverSettings, out: Path) -> SimulateRun:
    """Simulate to the periodic steady state (two periods recorded) and write Fig 3, Fig 4 and the netCDF
    time series into ``out``."""
    res = simulate(robot, field, solver, periods=2)
    st = res.steady
    tag = f"{robot.name}_{field.frequency_Hz:g}Hz"
    one = res.dataset.where(res.dataset.time <= field.period_s + 1e-12, drop=True)
    f3 = plot_cycle(one, out / f"fig3_cycle_{tag}.png", f"{robot.name}, {field.frequency_Hz:g} Hz: mean speed "
                    f"{units.um(st.mean_speed_m_s):.4g} +- {units.um(st.mean_speed_error_m_s):.2g} um/s")
    f4 = plot_shapes(res.dataset, out / f"fig4_shapes_{tag}.png", f"{robot.name}, {field.frequency_Hz:g} Hz: cilium shapes")
    nc = out / f"simulation_{tag}.nc"
    res.to_netcdf(str(nc))
    return SimulateRun(robot=robot, field=field, result=res, files=[f3, f4, nc])
