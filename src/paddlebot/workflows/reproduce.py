"""`paddlebot reproduce`: every result of the paper, its figures and a report.md that compares them.

Steps: (1) the default robot's steady cycle (Figs 3-4) and N = 1 vs 40; (2) Table 2 and the
Fig 5-7 sweeps; (3) the Fig 8 speed maps; (4) the Sec 2.5 control plan from those maps, verified
by simulating the whole plan; ... (9) the hydrodynamic models (workflows.hydro_report). Sweeps and maps run in parallel on a Dask cluster (local processes
by default) and are stored/cached, so a re-run (or an interrupted run) only computes what is missing.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np

from .. import units
from .._version import VERSION_STAMP
from ..cluster import dask_client
from ..control.openloop.planner import InfeasiblePlanError, plan_motion
from ..control.openloop.request import load_plan_request, request_frequencies
from ..params import Field, Robot, set_dotted
from ..resources import EXAMPLES
from ..simulation import simulate, steady_state
from ..studies import paper
from .closed_loop import closed_loop_section
from .coils import coils_section
from .design import design_section
from .time_to_target import time_to_target_section
from .figures import plot_cycle, plot_shapes
from .hydro_report import hydro_section
from .paper import plot_fig8, plot_studies, report_sections
from .plan import plan_and_verify, quick_request, request_speed_map_fn

PAPER_PLAN = {  # Sec 2.5 as printed: axis -> [(frequency Hz, duration s)]
    "x": [(3.2, 2.80), (17.6, 2.60), (19.4, 1.51)],
    "y": [(4.9, 1.12), (10.2, 22.90), (11.7, 13.32)],
    "z": [(2.32, 2.32), (15.69, 15.69), (22.16, 22.16)],
}


def single_robot(out: Path) -> tuple[str, dict]:
    """Figs 3-4 of the default robot and the N = 1 / N = 40 speeds."""

    robot, field = Robot(), Field()
    res = simulate(robot, field)
    plot_cycle(res.dataset, out / "fig3_cycle.png", f"default robot, 0.7 Hz: mean speed {units.um(res.mean_speed_m_s):.3g} um/s")
    plot_shapes(res.dataset, out / "fig4_shapes.png", "default robot, 0.7 Hz: cilium shapes")
    st = res.steady
    one = steady_state(set_dotted(robot, "n_paddles", 1), field)
    proj = steady_state(set_dotted(robot, "disk.drag_law", "projected"), field)
    proj1 = steady_state(set_dotted(robot, {"disk.drag_law": "projected", "n_paddles": 1}), field)
    facts = {"v40": st.mean_speed_m_s, "v1": one.mean_speed_m_s, "st": st}
    md = [
        "## Default robot (Sec 2.4, Figs 3-4)", "",
        "| quantity | paper | model |", "|---|---|---|",
        f"| cilium end angle swing | 130 <-> 100 deg | {st.tip_angle_max_deg:.1f} <-> {st.tip_angle_min_deg:.1f} deg |",
        f"| disk angle range | 5 <-> 85 deg (stops) | {st.disk_angle_min_deg:.1f} <-> {st.disk_angle_max_deg:.1f} deg |",
        f"| mean speed, N = 1 | 13 (13.13) um/s | {units.um(one.mean_speed_m_s):.3f} um/s |",
        f"| mean speed, N = 40 | 520 um/s | {units.um(st.mean_speed_m_s):.3f} um/s |",
        f"| steady state | 'initial periods ignored' | {st.method}, {st.periods} periods, residual {st.residual:.1g} |",
        f"| heuristic `projected` disk law, N = 1 / 40 | 13.13 / 520 um/s | {units.um(proj1.mean_speed_m_s):.3f} / "
        f"{units.um(proj.mean_speed_m_s):.3f} um/s |",
        "",
        "- The swing **differs**: a straight cilium clamped at 90 deg straddles 90 deg (the +B equilibrium "
        "turns the magnetization toward +x, the -B one toward -x), so 130 <-> 100 deg would need a tilted clamp "
        "(alpha0 ~ 117 deg) or rest curvature, which the paper does not give (design.md 6).",
        f"- The speeds **differ** by {13.13e-6 / one.mean_speed_m_s:.0f}x (N = 1) and {520e-6 / st.mean_speed_m_s:.0f}x "
        "(N = 40): the exact Stokes drag of a thin disk is only 1.5x larger broadside "
        "(16 mu r_d) than edgewise (32/3 mu r_d) and the shaft does not feather, which bounds the net displacement "
        f"per cycle to ~10 % of the tip travel (here {units.um(st.displacement_per_cycle_m):.2f} um per cycle). "
        "The paper's 520 = 40 x 13 counts N twice (Eqs 26 + 29): the force balance has N on both the thrust and "
        f"the paddles' own drag, so 40 paddles are only {st.mean_speed_m_s / one.mean_speed_m_s:.1f}x faster "
        "than one, not 40x. The heuristic `projected` disk law (design.md 3: only the blade-normal force, scaled by "
        "the projected area) raises speeds ~5x; it is an option, labelled as a heuristic, not the default.",
        "", "![Fig 3](fig3_cycle.png) ![Fig 4](fig4_shapes.png)", "",
    ]
    return "\n".join(md), facts


def plan_section(out: Path, client: Any, quick: bool) -> tuple[str, dict]:
    """Plan the Sec 2.5 example from the cached speed maps and verify it by simulation.

    The paper's request (+x/+y/+z only, ``examples/plans/paper_sec25.toml``) is tried first; when
    it is infeasible on the model's maps the shipped signed-axes request (``paper_sec25_signed.toml``)
    is planned instead. Returns the report's markdown and a dict with the plan result, the
    verification, each robot's final error relative to its displacement and the infeasibility
    preface (empty if none)."""
    plan_dir = out / "plan"
    plan_dir.mkdir(parents=True, exist_ok=True)

    def request(name: str) -> Path:
        path = EXAMPLES / "plans" / name
        return quick_request(path, plan_dir) if quick else path

    title = "simulated trajectories (whole plan through the simulator)"
    preface = []
    req_path = request("paper_sec25.toml")
    try:
        run = plan_and_verify(req_path, plan_dir, client=client, trajectories_title=title)
    except InfeasiblePlanError as err:
        # the paper steers along +x, +y, +z only; on the model's maps that cone is too narrow, so
        # re-plan with the robots turned round when needed (design.md 4: the body direction steers)
        preface = [f"With the paper's +x/+y/+z phases only, the request is **infeasible** on the model's speed "
                   f"maps: {err}", "", "So the robots are also turned round (signed axes, "
                   "`examples/plans/paper_sec25_signed.toml`): a -y phase moves every robot backward along y by "
                   "its own speed.", ""]
        req_path = request("paper_sec25_signed.toml")
        try:
            run = plan_and_verify(req_path, plan_dir, client=client, trajectories_title=title)
        except InfeasiblePlanError as err2:
            return "\n".join(["## Sec 2.5 control plan", "", *preface, f"Still infeasible: {err2}", ""]), {}
    result, plan, ver = run.result, run.outcome["plan"], run.verification
    disp = np.linalg.norm(result.targets_m - result.starts_m, axis=1)
    lines = ["## Sec 2.5: independent control of three robots (Figs 9-11)", "", *preface,
             f"Plan from the model's speed maps ({len(result.plan.phases)} phases, whole cycles, "
             f"{result.total_time_s / 3600:.2f} h of robot time; heterogeneity index {result.heterogeneity_index:.3g}).", "",
             "| axis | f (Hz) | cycles | duration (s) |", "|---|---|---|---|"]
    for p in plan.phases:
        lines.append(f"| {p.label} | {p.frequency_Hz:.3g} | {p.n_cycles} | {p.duration_s:.1f} |")
    lines += ["", "The paper's printed phases, for comparison (its z durations equal its z frequencies, a slip; "
              "its durations are not whole cycles):", "", "| axis | f (Hz) | duration (s) |", "|---|---|---|"]
    for ax, rows in PAPER_PLAN.items():
        for f, d in rows:
            lines.append(f"| {ax} | {f:g} | {d:g} |")
    lines += ["", "Ours last hours, not seconds: the paper's durations would need speeds of ~1 mm/s, 100x its own "
              "13 um/s; ours follow from the model's ~0.1-1.5 um/s speed maps.", "",
              "Verification by simulating the whole plan (transients at every phase switch included), against the "
              "request's own tolerance (`position_tol_m`; table also in `plan/verification.csv`):", "",
              ver.markdown(result.starts_m), "",
              "![field program](plan/field_program.png) ![trajectories](plan/trajectories_simulated.png)", ""]
    lines += _any_direction_line(req_path, client, result)
    info = {"result": result, "verification": ver, "execution": ver.execution,
            "relative_errors": ver.errors_m / disp, "preface": preface}
    return "\n".join(lines), info


def _any_direction_line(req_path: Path, client: Any, result: Any) -> list[str]:
    """How much time steering along arbitrary directions (all 3 coordinates together) saves."""
    req, configs = load_plan_request(req_path)
    freqs = request_frequencies(req)
    maps_of = request_speed_map_fn(req, client)
    maps = [maps_of(c, freqs) for c in configs]
    try:
        axes = plan_motion(maps, result.starts_m, result.targets_m, directions="signed-axes")
        anyd = plan_motion(maps, result.starts_m, result.targets_m, directions="any")
    except InfeasiblePlanError as err:
        return [f"Arbitrary directions: infeasible ({err}).", ""]
    return [f"Steering along arbitrary directions (one LP over all three coordinates, continuous durations) "
            f"takes {anyd.total_time_s / 3600:.2f} h against {axes.total_time_s / 3600:.2f} h axis by axis "
            f"(signed axes): it saves {1 - anyd.total_time_s / axes.total_time_s:.0%}.", ""]


def reproduce(out: Path, quick: bool = False, scheduler: str | None = None, workers: int | None = None,
              progress: bool = True, log=print, control_trials: int = 1, reference: bool = False) -> Path:
    """Run everything and write ``out/report.md``; returns its path.

    ``control_trials``: seeded closed-loop trials per case in the closed-loop section (0 skips it;
    default 1: ``make demo`` then takes ~4-4.5 min on 2 cores after the install, README; 2 per
    case added about 40 s at m7; the full evaluation of docs/closed_loop.md is
    ``paddlebot control ... --trials 20``). ``reference``: the hydrodynamic-models section also
    solves the full-Stokes reference (minutes per point)."""
    out.mkdir(parents=True, exist_ok=True)
    warnings.filterwarnings("ignore", category=RuntimeWarning, message=".*leaves.*")
    log("1/9 default robot: steady cycle (Figs 3-4)")
    single_md, _ = single_robot(out)
    with dask_client(scheduler, workers) as client:
        log("2/9 Table 2 and Figs 5-7 sweeps" + (" (quick grids)" if quick else ""))
        results = paper.run_studies(out, quick=quick, client=client, progress=progress)
        plot_studies(results, out)
        log("3/9 Fig 8 speed maps")
        maps = paper.fig8_maps(quick=quick, client=client, progress=progress)
        plot_fig8(maps, out)
        log("4/9 Sec 2.5 control plan, verified by simulation")
        plan_md, plan_info = plan_section(out, client, quick)
        # the co-design is always the quick one (96 library designs, no optimiser generations):
        # the full one is `paddlebot design examples/design/paper_targets.toml` (minutes)
        log("5/9 robot-set co-design for the Sec 2.5 targets (quick library)")
        design_md, design_res = design_section(out, client, quick=True)
        log("6/9 time to target: the paper robots over amplitude and duty grids, beside the co-designed set")
        # 32 frequencies (the request has 64; benchmarks/bench_drive_grid.py): ~45 s cold instead of ~95 s
        ttt_md = time_to_target_section(out, client, design_res, plan_info, count=24 if quick else 32)
        control_md = ""
        if control_trials > 0:
            log(f"7/9 closed-loop control: {control_trials} trial(s) per case")
            control_md, _ = closed_loop_section(out, client, quick, trials=control_trials)
        # the coil case is always the quick one (10 plan frequencies, 6 map frequencies): its full
        # version, 200 realized-wave frequencies per axis, is minutes from a cold cache
        # (`paddlebot plan examples/plans/paper_sec25_coils10.toml`, benchmarks/bench_coils.py)
        log("8/9 real coils: the 10 cm and 5 cm triads, the Sec 2.5 plan on the 10 cm one")
        coils_md, _ = coils_section(out, client, quick=True)
        log("9/9 hydrodynamic models: robots in bulk and at a wall, the sets re-planned on each model's maps"
            + (" (with the full-Stokes reference)" if reference else ""))
        hydro_md, _ = hydro_section(out, client, quick, reference=reference)
    text = "\n".join([
        f"# paddlebot {VERSION_STAMP}: the paper's results, reproduced", "",
        "Each section puts the paper's value or trend beside the model's and says whether they match and why. "
        "Model decisions: ../shared/design.md and docs/model.md. " + ("**Quick run (coarse grids).**" if quick else ""), "",
        single_md, report_sections(results, maps), "",
        "![Table 2](table2.png) ![Fig 5](fig5.png) ![Fig 6](fig6.png) ![Fig 7](fig7.png) ![Fig 8](fig8.png)", "",
        plan_md, "", design_md, "", ttt_md, "", control_md, "", coils_md, "", hydro_md,
    ])
    path = out / "report.md"
    path.write_text(text)
    return path
