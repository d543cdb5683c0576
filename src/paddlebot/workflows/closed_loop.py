"""`paddlebot control`: the closed-loop Monte Carlo of a PLAN_REQUEST, its figures, table and control.md.

:func:`run_control_request` loads the request (:func:`paddlebot.control.closedloop.montecarlo.problem_from_request`),
runs the cases' trials (:func:`~paddlebot.control.closedloop.montecarlo.run_montecarlo`), replays trial 0 of the
last case in this process for the figures and the lab-protocol logs, and writes into ``out``:
``montecarlo.csv`` (one row per case, loop and robot), ``trials.csv`` (one row per trial and robot),
``montecarlo.nc``, ``trials/`` (one record per finished trial: a re-run resumes), ``error_vs_time.png``, ``final_errors.png``, ``trajectories.png/.html``,
``speed_maps_learned.png``, ``example_log/`` (phase_table.csv, positions.csv) and ``control.md``.
:func:`closed_loop_section` is the `paddlebot reproduce` section.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any, Callable, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import xarray as xr  # noqa: E402

from .. import units
from .._version import VERSION_STAMP  # noqa: E402
from ..control.closedloop.montecarlo import (
    PAPER_CASES,
    Case,
    Problem,
    problem_from_request,
    run_montecarlo,
    run_trial,
    summarize,
    trial_seed,
)
from ..control.openloop.coil_export import write_coil_phase_table
from ..control.openloop.figures import plot_trajectories_3d  # noqa: E402
from ..control.openloop.plan import Plan
from ..control.openloop.request import load_plan_request
from ..resources import EXAMPLES
from ..speedmap_format import (
    SpeedMapFn,  # noqa: E402
    read_speed_map,  # noqa: E402
)
from .plan import quick_request, request_speed_map_fn

__all__ = ["run_control_request", "closed_loop_section", "plot_error_vs_time", "plot_final_errors",
           "plot_learned_maps", "write_tables", "control_markdown"]

_LEARNED_MAP_POINTS = 40  # true speed maps for the learned-vs-true figure: this many frequencies
_MAP_COLUMNS = 5  # the learned-vs-true figure's panels per row (ten robots: two rows)


def robot_color(i: int) -> str:
    """Robot i's colour in every figure: tab10's ten, then tab20's light partners (20 robots apart)."""
    return plt.get_cmap("tab10")(i % 10) if i % 20 < 10 else plt.get_cmap("tab20")(2 * (i % 10) + 1)


# ----------------------------------------------------------------------------- figures
def plot_error_vs_time(example: dict, targets_m: np.ndarray, nominal_time_s: float, tolerance_m: float,
                       path: Path, title: str) -> Path:
    """Each robot's true distance from its target against time (h, log scale): closed loop (solid,
    at every chunk's end) and the open-loop plan on the same robots (dashed, at its phase ends)."""
    ds = example["dataset"]
    fig, ax = plt.subplots(figsize=(8.5, 4.2), constrained_layout=True)
    t = ds.time.values / 3600
    to = np.asarray(example["open_time"]) / 3600
    eo = np.linalg.norm(np.asarray(example["open_track"]) - targets_m[None], axis=2)
    for i, r in enumerate(ds.robot.values):  # one legend entry per robot (its colour), one per line style (grey)
        ax.semilogy(t, units.um(np.maximum(ds.true_error.sel(robot=r).values, 1e-8)), color=robot_color(i), label=str(r))
        ax.semilogy(to, units.um(np.maximum(eo[:, i], 1e-8)), color=robot_color(i), ls="--", lw=1)
    ax.plot([], [], color="gray", label="closed loop")
    ax.plot([], [], color="gray", ls="--", lw=1, label="open loop")
    ax.axhline(units.um(tolerance_m), color="k", ls=":", lw=1, label="tolerance")
    ax.axvline(nominal_time_s / 3600, color="gray", ls=":", lw=1, label="nominal plan's end")
    ax.set_xlabel("robot time (h)")
    ax.set_ylabel("distance from target (um)")
    ax.set_title(title)
    n = ds.sizes["robot"] + 4
    ax.legend(fontsize=7, ncol=max(1, math.ceil(n / 8)), loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def plot_final_errors(ds: xr.Dataset, path: Path) -> Path:
    """Final errors of every trial and robot (um, log scale), closed against open loop, per case."""
    tol = ds.attrs["tolerance_m"]
    fig, ax = plt.subplots(figsize=(7.5, 4.0), constrained_layout=True)
    rng = np.random.default_rng(0)  # jitter only
    for c, case in enumerate(ds.case.values):
        for k, (loop, color) in enumerate((("closed", "C0"), ("open", "C3"))):
            e = units.um(ds[f"{loop}_error"].sel(case=case).values.ravel())
            x = c + (k - 0.5) * 0.35 + rng.uniform(-0.08, 0.08, e.size)
            ax.scatter(x, np.maximum(e, 1e-3), s=9, color=color, alpha=0.7, label=f"{loop} loop" if c == 0 else None)
    ax.axhline(units.um(tol), color="k", ls=":", lw=1, label="tolerance")
    ax.set_yscale("log")
    ax.set_xticks(range(ds.sizes["case"]), [str(c) for c in ds.case.values], fontsize=8)
    ax.set_ylabel("final distance from target (um)")
    ax.set_title(f"{ds.sizes['trial']} trials per case, every robot")
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def plot_learned_maps(nominal: Sequence[xr.DataArray], learned: Sequence[xr.DataArray], true: Sequence[xr.DataArray],
                      visited_Hz: np.ndarray, path: Path, title: str) -> Path:
    """Per robot: nominal, true and learned speed maps (um/s; learned +- 2 sd), the frequencies played marked."""
    cols = min(len(nominal), _MAP_COLUMNS)
    rows = math.ceil(len(nominal) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.6 * rows), constrained_layout=True, squeeze=False)
    for ax in axes.ravel()[len(nominal):]:
        ax.set_visible(False)
    for ax, nm, lm, tm in zip(axes.ravel(), nominal, learned, true):
        n, lrn, tr = read_speed_map(nm), read_speed_map(lm), read_speed_map(tm)
        ax.plot(n.frequencies_Hz, units.um(n.speeds_m_s), color="gray", ls="--", label="nominal (model)")
        ax.plot(tr.frequencies_Hz, units.um(tr.speeds_m_s), color="k", label="true")
        ax.plot(lrn.frequencies_Hz, units.um(lrn.speeds_m_s), color="C0", label="learned")
        ax.fill_between(lrn.frequencies_Hz, units.um(lrn.speeds_m_s - 2 * lrn.errors_m_s),
                        units.um(lrn.speeds_m_s + 2 * lrn.errors_m_s), color="C0", alpha=0.2, lw=0, label="learned +- 2 sd")
        for f in visited_Hz:
            ax.axvline(f, color="C1", lw=0.5, alpha=0.5)
        ax.axhline(0, color="k", lw=0.5)
        ax.set_xscale("log")
        ax.set_xlabel("frequency (Hz)")
        ax.set_ylabel("speed (um/s)")
        ax.set_title(n.robot)
    axes[0][0].legend(fontsize=7)
    fig.suptitle(title + " (orange: frequencies played)")
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


# ----------------------------------------------------------------------------- tables
_SUMMARY_COLUMNS = ["case", "loop", "robot", "trials", "median_um", "p95_um", "max_um", "median_bl", "p95_bl", "max_bl",
                    "within_tol", "all_within_tol", "all_within_tol_in_time", "all_within_tol_in_oracle_time",
                    "time_target", "time_ratio_median", "time_ratio_p95", "time_ratio_max", "oracle_ratio_median",
                    "closed_over_oracle_median", "converged", "wall_median_s"]


def write_tables(ds: xr.Dataset, out: Path) -> tuple[Path, Path]:
    """montecarlo.csv (:func:`summarize`) and trials.csv (every trial and robot)."""
    summary, trials = out / "montecarlo.csv", out / "trials.csv"
    with open(summary, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=_SUMMARY_COLUMNS)
        w.writeheader()
        for row in summarize(ds):
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
    T0 = ds.attrs["nominal_time_s"]
    with open(trials, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["case", "trial", "seed", "robot", "closed_error_um", "estimated_error_um", "open_error_um",
                    "status", "time_ratio", "oracle_ratio", "steps", "wall_s"])
        for c in ds.case.values:
            for k in ds.trial.values:
                d = ds.sel(case=c, trial=k)
                for r in ds.robot.values:
                    w.writerow([c, int(k), int(d.seed), r, f"{units.um(float(d.closed_error.sel(robot=r))):.6g}",
                                f"{units.um(float(d.estimated_error.sel(robot=r))):.6g}",
                                f"{units.um(float(d.open_error.sel(robot=r))):.6g}", str(d.status.values),
                                f"{float(d.closed_time) / T0:.6g}", f"{float(d.oracle_time) / T0:.6g}",
                                int(d.steps), f"{float(d.wall):.3g}"])
    return summary, trials


def _f(v: float, fmt: str = ".3g") -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, fmt)


def control_markdown(ds: xr.Dataset, problem: Problem, cases: Sequence[Case], request: str, example_case: str,
                     command: str) -> str:
    """control.md: the setup, the table (closed beside open loop), the figures and what they mean."""
    rows = summarize(ds)
    tol = ds.attrs["tolerance_m"]
    T0 = ds.attrs["nominal_time_s"]
    bl = float(ds.body_length.max())
    grid = problem.drive_grid
    drive = "" if grid is None else (f" x {grid[0].size} amplitude{'s' * (grid[0].size > 1)} x {grid[1].size} "
                                     f"dut{'ies' if grid[1].size > 1 else 'y'}")
    c = problem.controller
    n_trials = ds.sizes["trial"]
    lines = [f"# Closed-loop control of {request} (paddlebot {VERSION_STAMP})", "",
             f"Command: `{command}`", "",
             f"{len(problem.robots)} robots, nominal (open-loop) plan {T0 / 3600:.1f} h with "
             f"{len(problem.nominal_plan.plan.phases)} phases; tolerance {units.um(tol):.3g} um "
             f"({tol / bl:.3g} body lengths of {units.um(bl):.0f} um); {n_trials} seeded trial{'s' * (n_trials != 1)} per case "
             f"(base seed {ds.attrs['base_seed']}). Each trial draws true robots, plays the closed loop on them and "
             f"the nominal plan on the same robots (open loop). The *oracle* is the plan made on the true robots' own "
             f"speed maps ({ds.attrs['oracle_frequencies']} frequencies{drive}): what a controller that knew them exactly "
             f"would need, transients aside.", "",
             "| case | scatter (cv) | noise (um) | systematic factor | frames/s | time target |", "|---|---|---|---|---|---|"]
    for cs in cases:
        fr = "-" if cs.factor_range is None else f"{cs.factor_range[0]:g}-{cs.factor_range[1]:g}"
        lines.append(f"| {cs.name} | {cs.scatter} | {units.um(cs.noise_m):g} | {fr} | {cs.frame_rate_Hz:g} | "
                     f"{cs.time_target:g} x nominal |")
    box = c.workspace_m
    lines += ["", "Workspace box (mm): " + ("none" if box is None else
              " x ".join(f"[{units.mm(lo):.1f}, {units.mm(hi):.1f}]" for lo, hi in zip(*box))) + ".", "",
              *[ln for n in problem.notes for ln in (n, "")],
              "## Final error and time, every robot", "",
              "| case | loop | all robots within tol | ... and in the time target | ... in the target x max(nominal, "
              "oracle) | median (um) | 95th pct (um) | max (um) | max (body lengths) | time / nominal: median, 95th pct, "
              "max | oracle / nominal (median) | closed / oracle (median) |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["robot"] != "all":
            continue
        closed = r["loop"] == "closed"
        lines.append(
            f"| {r['case']} | {r['loop']} | {r['all_within_tol']:.0%} | "
            f"{(format(r['all_within_tol_in_time'], '.0%') if closed else '-')} | "
            f"{(format(r['all_within_tol_in_oracle_time'], '.0%') if closed else '-')} | {_f(r['median_um'])} | "
            f"{_f(r['p95_um'])} | {_f(r['max_um'])} | {_f(r['max_bl'])} | "
            + (f"{r['time_ratio_median']:.2f}, {r['time_ratio_p95']:.2f}, {r['time_ratio_max']:.2f} | "
               f"{_f(r['oracle_ratio_median'], '.2f')} | {_f(r['closed_over_oracle_median'], '.2f')} |" if closed
               else "1 (the plan) | - | - |"))
    lines += ["", "Per robot (closed loop; all numbers in `montecarlo.csv`, every trial in `trials.csv`):", "",
              "| case | robot | median (um) | 95th pct (um) | max (um) | within tol |", "|---|---|---|---|---|---|"]
    for r in rows:
        if r["loop"] == "closed" and r["robot"] != "all":
            lines.append(f"| {r['case']} | {r['robot']} | {_f(r['median_um'])} | {_f(r['p95_um'])} | "
                         f"{_f(r['max_um'])} | {r['within_tol']:.0%} |")
    status = {str(cs): {s: int((ds.status.sel(case=cs).values == s).sum()) for s in np.unique(ds.status.sel(case=cs).values)}
              for cs in ds.case.values}
    lines += ["", "Ends: " + "; ".join(f"{k}: " + ", ".join(f"{n} {s}" for s, n in v.items()) for k, v in status.items())
              + f". Median wall time of a closed-loop trial: {float(np.median(ds.wall.values)):.1f} s.", "",
              "## Figures", "",
              f"Example: trial 0 of '{example_case}'.", "",
              "![error against time](error_vs_time.png)", "", "![final errors](final_errors.png)", "",
              "![learned against true speed maps](speed_maps_learned.png)", "",
              "![trajectories](trajectories.png) (interactive: trajectories.html)", "",
              "The example's lab-protocol logs (commanded phase table, tracked positions) are in `example_log/`; "
              "`paddlebot.control.closedloop.plant.ReplayPlant` replays them (docs/closed_loop.md)."
              + (" Beside them `coil_phase_table.csv`: each commanded phase as coil current, peak voltage and rise "
                 "time (control.openloop.coil_export)." if problem.coils is not None else ""), "",
              "## Reading the numbers", "",
              "- The time target is set against the nominal plan, but the true robots' best plan (oracle) varies "
              "with their scatter: slower or nearly proportional true speed maps make any plan longer than the "
              "nominal one, and no controller can beat the oracle (transients aside). 'closed / oracle' is the "
              "controller's own cost (probes, extra switches, the end game); the column 'in the target x max(nominal, "
              "oracle)' applies the time target to the longer of the two plans.",
              f"- The loop stops when every estimated error plus 2 sd is within {c.stop_frac:g} x the tolerance; "
              f"'max' is the true error, which the controller never sees.",
              "- Open loop misses by the switch transients (tens of um) even on the nominal robots, and by "
              "mm once the speeds are off (errors grow like sum t_k dU_k).", ""]
    return "\n".join(lines)


# ----------------------------------------------------------------------------- the command
def run_control_request(request_path: str | Path, out: str | Path, speed_map_fn: SpeedMapFn | None = None,
                        cases: Sequence[Case] = PAPER_CASES, trials: int = 20, seed: int = 0, client: Any = None,
                        oracle_frequencies: int = 50, workspace_margin_m: float | None = 10e-3,
                        command: str = "", log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """The whole `paddlebot control` run (module docstring). Returns {"dataset", "rows", "files", "markdown"}.

    ``speed_map_fn`` defaults to the request's cached speed maps (workflows.plan.request_speed_map_fn),
    computed on ``client`` (a Dask client; None: in this process)."""
    out = Path(out)
    if speed_map_fn is None:
        speed_map_fn = request_speed_map_fn(load_plan_request(request_path)[0], client or "serial", progress=log is not None)
    out.mkdir(parents=True, exist_ok=True)
    say = log or (lambda m: None)
    say("speed maps and the nominal plan")
    pb = problem_from_request(request_path, speed_map_fn, workspace_margin_m, oracle_frequencies)
    say(f"Monte Carlo: {len(cases)} case(s) x {trials} trial(s)" + (" on the cluster" if client is not None else ""))
    ds = run_montecarlo(pb, cases, trials, seed, client=client, log=say, record_dir=out / "trials")
    files: dict[str, Path] = {}
    ds.to_netcdf(out / "montecarlo.nc", engine="h5netcdf")
    files["montecarlo_nc"] = out / "montecarlo.nc"
    files["montecarlo_csv"], files["trials_csv"] = write_tables(ds, out)
    files["final_errors_png"] = plot_final_errors(ds, out / "final_errors.png")
    case = cases[-1]
    say(f"example: trial 0 of '{case.name}' again, for the figures and logs")
    ex = run_trial(pb, case, trial_seed(seed, len(cases) - 1, 0), keep=True)
    title = f"{case.name}, trial 0: {ex['status']}"
    files["error_vs_time_png"] = plot_error_vs_time(ex, pb.targets_m, pb.nominal_plan.total_time_s, pb.controller.tolerance_m,
                                                    out / "error_vs_time.png", title)
    f = pb.maps[0].frequency.values
    sub = f[np.unique(np.linspace(0, f.size - 1, min(_LEARNED_MAP_POINTS, f.size)).round().astype(int))]
    dset = ex["dataset"]
    nominal, learned, amp, duty, played = pb.maps, ex["learned_maps"], pb.controller.amplitude_T, 0.5, dset.frequency.values
    if pb.drive_grid is not None:  # a speed surface: the slice the loop played longest
        drives = list(zip(dset.amplitude.values.tolist(), dset.duty.values.tolist()))
        amp, duty = max(set(drives), key=lambda d: sum(t for t, x in zip(dset.duration.values, drives) if x == d))
        nominal, learned = ([m.sel(amplitude=amp, duty=duty) for m in maps] for maps in (nominal, learned))
        played = np.array([fk for fk, x in zip(played, drives) if x == (amp, duty)])
        title += f" ({units.mT(amp):.3g} mT, duty {duty:.2g})"
    true = ex["plant"].true_speed_maps(sub, pb.controller.waveform, amp, duty)
    files["speed_maps_learned_png"] = plot_learned_maps(nominal, learned, true, np.unique(played),
                                                        out / "speed_maps_learned.png", title)
    traj = {str(r): ex["dataset"].true_position.sel(robot=r).values for r in ex["dataset"].robot.values}
    png, html = plot_trajectories_3d(traj, out / "trajectories.png", out / "trajectories.html",
                                     targets_m={r: pb.targets_m[i] for i, r in enumerate(pb.names)},
                                     title=f"closed loop, true trajectories ({title})")
    files["trajectories_png"], files["trajectories_html"] = png, html
    files.update({f"example_{k}": v for k, v in ex["plant"].write_log(out / "example_log").items()})
    if pb.coils is not None:  # beside the (ideal) phase table: each phase's coil current, voltage, rise

        files["example_coil_phase_table"] = write_coil_phase_table(
            Plan(phases=ex["plant"].phases, robots=pb.names), pb.coils.system, out / "example_log" / "coil_phase_table.csv")
    md = control_markdown(ds, pb, cases, Path(request_path).name, case.name, command)
    files["control_md"] = out / "control.md"
    files["control_md"].write_text(md)
    return {"dataset": ds, "rows": summarize(ds), "files": files, "markdown": md}


def closed_loop_section(out: Path, client: Any, quick: bool, trials: int = 2) -> tuple[str, dict]:
    """The `paddlebot reproduce` section: the Sec 2.5 signed-axes request in closed loop, 20 % scatter
    and the systematic factor, ``trials`` trials each (quick: on the coarse frequency grid). The
    full evaluation (four cases, 20 trials) is `paddlebot control`. Writes into ``out/control``;
    returns (markdown, run_control_request's dict)."""

    ctl = out / "control"
    ctl.mkdir(parents=True, exist_ok=True)
    req = EXAMPLES / "plans" / "paper_sec25_signed.toml"
    if quick:
        req = quick_request(req, ctl)
    res = run_control_request(req, ctl, request_speed_map_fn(load_plan_request(req)[0], client),
                              cases=(PAPER_CASES[2], PAPER_CASES[3]), trials=trials,
                              client=None if isinstance(client, str) else client,
                              command="paddlebot reproduce" + (" --quick" if quick else "")
                              + f" --control-trials {trials}")
    body = res["markdown"].split("\n", 1)[1].replace("](", "](control/")
    body = body.replace("interactive: trajectories.html", "interactive: control/trajectories.html")
    body = body.replace("`example_log/`", "`control/example_log/`")
    body = body.replace("\n## ", "\n### ")  # subsections of the report's section
    return "## Closed-loop control\n" + body, res
