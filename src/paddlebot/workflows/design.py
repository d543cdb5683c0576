"""A design run end to end, its files and figures, and the reproduce report's section.

:func:`run_design` (what ``paddlebot design SPEC.toml`` runs): library -> fastest single design ->
K-subset -> local refinement -> final error-controlled maps (constraints re-checked) -> robot TOML
files, speed maps, a plan request for the paper's targets (the space's directions and drive grid), the plan verified by
simulating it whole, the fabrication-scatter check, figures and ``design.md``. Every simulation
batch is a sweep store in the cache, so a re-run (or a run after an interruption) recomputes only
what is missing.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import qmc  # noqa: E402

from .. import units
from ..configfiles import load_robot, toml_table
from ..control.openloop.execute import execute
from ..control.openloop.planner import InfeasiblePlanError, plan_motion
from ..control.openloop.verify import Verification
from ..design.coset import (
    PAPER_STARTS_MM,
    PAPER_TARGETS_MM,
    box_check,
    choose_subset,
    scale_set,
    set_objective,
    set_times,
    space_box,
    target_sets,
)
from ..design.refine import refine_set
from ..design.scatter import REPORT_MIXES, SEARCH_MIXES, scatter_check
from ..design.bound import ideal_set_time, speed_envelope  # noqa: E402
from ..design.evaluate import Evaluated, evaluate_designs  # noqa: E402
from ..design.single import fastest_design, final_space  # noqa: E402
from ..design.space import DesignSpace, load_design_space  # noqa: E402
from ..params import Field, Robot, SolverSettings, get_dotted
from ..resources import EXAMPLES
from ..speedmap_format import write_speed_maps_csv  # noqa: E402
from .design_figures import plot_history, plot_library, plot_maps, plot_tradeoff, write_scatter_csv, write_tradeoff_csv
from .design_figures import read_tradeoff_csv
from .design_md import design_markdown, directions_label, section_markdown
from .plan import plan_and_verify  # noqa: E402

__all__ = ["run_design", "write_robot_toml", "design_section"]

LIBRARY_CHUNK = 32  # library designs per sweep store


def write_robot_toml(robot: Robot, path: Path, comment: str = "", field: Field | None = None) -> Path:
    """A robot file in the format of examples/robots (every physical key, and the drive as [field]),
    usable by simulate/plan."""
    d = robot.model_dump(mode="json")
    d["cilium"] = {k: v for k, v in d["cilium"].items() if v is not None}
    hydro = d.pop("hydrodynamics", None)  # a top-level table of the file; absent for the default model
    lines = [f"# {line}" for line in comment.splitlines()] + [""] if comment else []
    toml_table(lines, "robot", d)
    if hydro is not None:
        toml_table(lines, "hydrodynamics", {k: v for k, v in hydro.items() if v is not None})
    if field is not None:
        toml_table(lines, "field", field.model_dump(mode="json"))
    path.write_text("\n".join(lines) + "\n")
    load_robot(path)  # it must load as it is
    return path


def _library(space: DesignSpace) -> list[dict[str, float]]:
    # scrambled Halton: a sequence, so a smaller library is a prefix of a larger one (and shares its stores)
    u = qmc.Halton(space.dim, seed=space.search.seed).random(max(2, space.search.library_size))
    base = {k: float(get_dotted(space.robot, k)) for k in space.names}
    return [space.decode(space.encode(base))] + [space.decode(x) for x in u[: space.search.library_size - 1]]


def run_design(space: DesignSpace | str | Path, out: str | Path, *, client: Any = None,
               cache_dir: str | Path | None = None, point_fn: Callable[..., Any] | None = None,
               final_point_fn: Callable[..., Any] | None = None, verify: bool = True, progress: bool = False,
               log: Callable[[str], None] = lambda m: None) -> dict[str, Any]:
    """Run a design study and write its outputs into ``out`` (see the module docstring).

    ``point_fn`` / ``final_point_fn``: the search's and the final maps' point functions (default the
    simulator; tests pass synthetic ones, and ``verify=False`` since a synthetic map has no plan to
    simulate). Returns a dict of results and file paths.
    """
    t0 = time.perf_counter()
    if not isinstance(space, DesignSpace):
        space = load_design_space(space)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    kw = dict(client=client, cache_dir=cache_dir, point_fn=point_fn, progress=progress)
    history: list[dict[str, Any]] = []
    timings: dict[str, float] = {}

    def lap(name: str, t: float) -> None:
        timings[name] = time.perf_counter() - t

    t = time.perf_counter()
    lib = evaluate_designs(space, _library(space), label="design library", chunk=LIBRARY_CHUNK, **kw)
    lap("library", t)
    log(f"library: {int(lib.valid.sum())} of {len(lib.values)} designs within the limits")
    t = time.perf_counter()
    single = fastest_design(space, library=lib, final_point_fn=final_point_fn, log=log, **kw)
    lap("fastest design", t)
    history += single.history
    log(f"fastest design: {units.um(single.speed_m_s):.4g} um/s at {single.frequency_Hz:.3g} Hz")
    best_single = evaluate_designs(space, [single.values], **kw)
    extra = [single.evaluated] if single.evaluated is not None and space.search.pool_optimiser else []
    pool = _dedup(Evaluated.concat([lib, best_single] + extra))
    log(f"co-design pool: {len(pool.values)} designs (library, fastest design"
        + (" and every design its search simulated)" if extra else ")"))
    search_sets = target_sets(space, space.search.search_sets)
    all_sets = target_sets(space)
    K = space.n_robots
    cand = [i for i in np.flatnonzero(pool.valid) if np.nanmax(pool.U[i]) > 0]
    t = time.perf_counter()
    if K == 1:
        chosen = [int(np.nanargmax(np.where(pool.valid, pool.best_speed_m_s, -np.inf)))]
    else:
        ranked: list = []
        chosen, _ = choose_subset(pool.U, cand, K, search_sets, space.objective, space.search.candidates,
                                  seed=space.search.seed, history=history, log=log, ranked=ranked,
                                  box=space_box(space))
    lap("subset", t)
    t = time.perf_counter()
    margin = {"tried": 0, "held": None}
    if K > 1 and space.scatter.relative > 0 and space.search.scatter_candidates > 0:
        chosen, margin = _with_margin(space, pool, ranked, search_sets, chosen, kw, log)
    lap("scatter margin", t)
    t = time.perf_counter()
    states: list = []
    unrefined = [pool.values[i] for i in chosen]
    refine_set(space, unrefined, pool.U[chosen], search_sets, history=history, log=log, states=states, **kw)
    # final maps with the default, error-controlled settings: those `paddlebot plan` computes
    fs = final_space(space)

    def final_maps(v: list[dict[str, float]]) -> Evaluated:
        return evaluate_designs(fs, v, client=client, cache_dir=cache_dir, point_fn=final_point_fn, progress=progress,
                                label="chosen designs: final maps")

    # the last refined state that keeps the subset's margin and whose designs are valid on the final
    # maps too (a coarse search map can converge where the error-controlled solve finds no steady state)
    for j, (v, _, _) in enumerate(reversed(states)):
        level = (_margin_level(scatter_check(space, v, search_sets, n_random=SEARCH_MIXES, **kw))
                 if margin["held"] is not None else None)
        if level is not None and level < margin["level"]:
            continue
        final = final_maps(v)
        if not final.valid.all():
            log(f"co-design: refinement step {len(states) - j} is not valid on the final maps ("
                + "; ".join(f"robot {i + 1}: {r}" for i, r in enumerate(final.reasons) if r is not None)[:300] + ")")
            continue
        values = v
        if j:
            log(f"co-design: kept refinement step {len(states) - j} of {len(states)} (the later ones lose the scatter "
                "margin or are not valid on the final maps)")
        margin["refined_steps"] = len(states) - j
        if level is not None:
            margin.update(level=level, held=level > 0, subset_level=margin["level"])
        break
    else:
        values = unrefined
        margin["refined_steps"] = 0
        if states:
            log("co-design: no refined state keeps the scatter margin and is valid on the final maps; kept the "
                "unrefined set")
    if K > 1 and not _nominal_ok(space, final_maps(values), search_sets):
        values = _feasible_on_final_maps(space, pool, ranked, values, final_maps, search_sets, margin, log)
    if space.search.refine_final > 0 and K > 1:
        values = _refine_on_final_maps(space, fs, values, final_maps, search_sets, margin, history, log, kw,
                                       final_point_fn)
    lap("refine", t)
    t = time.perf_counter()
    final = final_maps(values)
    lap("final maps", t)
    box = space_box(space) or space_box(space.model_copy(update={"targets": space.targets.model_copy(
        update={"exact": True})}))  # reported even when the search did not use it
    usable = np.isfinite(final.U).all(axis=0)  # the planner drops frequencies with an unknown speed, so does the LP
    if not usable.all():
        log(f"final maps: no error-controlled speed at {', '.join(f'{x:.3g}' for x in final.f[~usable])} Hz for some "
            "robot; those frequencies are not used")
    final_box = box_check(final.U, box, cone=True) if usable.any() else None
    _, agg, _ = set_objective(final.U, all_sets, space.objective, space_box(space))
    n_inf = int(np.sum(~np.isfinite(set_times(final.U, all_sets))))  # the sampled sets (the box: final_box)
    robots = [space.robot_of(v, f"design{i + 1}") for i, v in enumerate(values)]
    files: dict[str, Path] = {}
    for i, r in enumerate(robots):
        files[f"robot{i + 1}"] = write_robot_toml(
            r, out / f"design{i + 1}.toml",
            f"Co-designed robot {i + 1} of {K} (paddlebot design, space {space.name!r}).\n"
            + "\n".join(f"{k} = {v:.6g}" for k, v in values[i].items()),
            field=_best_field(space, final, i))
    fsingle = write_robot_toml(single.robot, out / "fastest.toml", "The fastest single design (paddlebot design).",
                               field=space.drive.field().model_copy(update={"frequency_Hz": single.frequency_Hz,
                                                                            "amplitude_T": single.amplitude_T,
                                                                            "duty": single.duty}))
    files["fastest"] = fsingle
    maps = [final.speed_map(i, r.name, space.drive) for i, r in enumerate(robots)]
    files["speed_maps_csv"] = write_speed_maps_csv(maps, out / "speed_maps.csv")
    req = _write_request(space, out, robots, final)
    files["plan_request"] = req
    plan_info: dict[str, Any] = {"feasible": False}
    t = time.perf_counter()
    if usable.any():
        plan_info = _plan_and_verify(req, out / "plan", final, robots, space, client, verify)
    lap("plan and verify", t)
    t = time.perf_counter()
    scatter = scatter_check(fs, values, all_sets, **{**kw, "point_fn": final_point_fn})  # on the final maps
    lap("scatter", t)
    png = plot_maps(maps, out / "speed_maps.png", plan_info.get("plan"))
    if png is not None:
        files["speed_maps_png"] = png
    files["history_png"] = plot_history(history, out / "history.png")
    files["library_png"] = plot_library(pool, chosen, out / "library.png")
    files["scatter_csv"] = write_scatter_csv(scatter, out / "scatter.csv")
    files["tradeoff_csv"] = write_tradeoff_csv(margin.get("tradeoff", []), out / "tradeoff.csv", {
        "level": _margin_level(scatter), "nominal_s": scatter.nominal_objective_s, "worst_s": scatter.worst_objective_s})
    files["tradeoff_png"] = plot_tradeoff({space.name: read_tradeoff_csv(files["tradeoff_csv"])}, out / "tradeoff.png")
    explored = Evaluated.concat([lib, final] + ([single.evaluated] if single.evaluated is not None else []))
    env = speed_envelope(explored)
    result = {
        "space": space, "single": single, "envelope": env, "ideal_time_s": ideal_set_time(env, all_sets), "values": values, "robots": robots, "final": final, "library": pool,
        "chosen": chosen, "sets_infeasible": n_inf, "sets": len(all_sets), "objective_time_s": agg, "box": final_box,
        "paper_time_s": (float(set_objective(final.U, all_sets[:1], "worst")[1]) if space.targets.paper and K == 3
                         else math.nan),
        "plan": plan_info, "scatter": scatter, "margin": margin, "history": history, "files": files, "timings": timings,
        "wall_s": time.perf_counter() - t0,
    }
    (out / "history.json").write_text(json.dumps(history, default=float))
    files["history_json"] = out / "history.json"
    files["design_md"] = out / "design.md"
    files["design_md"].write_text(design_markdown(result))
    return result


def _refine_on_final_maps(space: DesignSpace, fs: DesignSpace, values: list[dict[str, float]], final_maps: Callable,
                          sets: list, margin: dict[str, Any], history: list, log: Callable[[str], None], kw: dict,
                          final_point_fn: Callable[..., Any] | None) -> list[dict[str, float]]:
    """``search.refine_final`` more refinement passes on the error-controlled maps (the coarse search
    maps are ~10-20 % off, which the first refinement over-fits), with the scatter margin in the
    objective on those maps and the final report's combinations; its last state is kept when it
    keeps the margin there (it does by construction: checked again)."""
    fsp = fs.model_copy(update={"search": fs.search.model_copy(update={
        "refine_rounds": space.search.refine_final, "refine_scatter": space.scatter.relative > 0})})
    fkw = {**kw, "point_fn": final_point_fn}
    states: list = []
    refine_set(fsp, values, final_maps(values).U, sets, history=history, log=log, states=states, mixes=REPORT_MIXES,
               **fkw)
    for j, (v, _, _) in enumerate(reversed(states)):
        # nominal feasibility first: with no set feasible at nominal the margin holds vacuously
        if not _nominal_ok(space, final_maps(v), sets) or (margin["held"] is not None and _margin_level(
                scatter_check(fs, v, sets, n_random=REPORT_MIXES, **fkw)) < 2):
            continue
        margin["final_steps"] = len(states) - j
        log(f"co-design: refinement on the final maps: kept step {len(states) - j} of {len(states)}")
        return v
    margin["final_steps"] = 0
    return values


def _nominal_ok(space: DesignSpace, final: Evaluated, sets: list) -> bool:
    """Every design valid on the maps ``final``, and the target sets ``sets`` and (``targets.exact``)
    the whole box of displacements feasible on them (frequencies without a speed dropped, as the
    planner does)."""
    if not final.valid.all():
        return False
    usable = np.isfinite(final.U).all(axis=0)
    if not usable.any():
        return False
    U = final.U[:, usable]
    box = space_box(space)
    return bool(np.all(np.isfinite(set_times(U, sets)))) and (box is None or box_check(U, box, complete=False).feasible)


def _feasible_on_final_maps(space: DesignSpace, pool: Evaluated, ranked: list, values: list[dict[str, float]],
                            final_maps: Callable, sets: list, margin: dict[str, Any],
                            log: Callable[[str], None]) -> list[dict[str, float]]:
    """The set chosen on the coarse search maps is infeasible (or invalid) on the error-controlled
    ones (seen: the example with library seed 1): the planned subsets of the ranking, best first,
    up to ``search.candidates``, each with its final maps, until one keeps the search's target sets
    (and the box) feasible on them; ``values`` if none does."""
    tried = 0
    for J, S in ranked[: space.search.candidates]:
        if J >= 1e9:  # infeasible already on the search maps
            break
        v = [pool.values[i] for i in S]
        if v == values:
            continue
        tried += 1
        if _nominal_ok(space, final_maps(v), sets):
            log(f"co-design: the chosen set is infeasible on the final maps; the planned subset {tried} of the ranking "
                "(the chosen one skipped) is feasible there and replaces it (unrefined)")
            margin.update(final_fallback=tried, refined_steps=0)
            return v
    log(f"co-design: the chosen set is infeasible on the final maps, and so are the {tried} other planned subsets "
        "tried")
    margin["final_fallback"] = 0
    return values


def _dedup(ev: Evaluated) -> Evaluated:
    """The designs once each (the optimiser's population repeats its library seeds), first kept."""
    seen, keep = set(), []
    for i, v in enumerate(ev.values):
        key = tuple(sorted((k, float(f"{x:.12g}")) for k, x in v.items()))
        if key not in seen:
            seen.add(key)
            keep.append(i)
    return ev.subset(keep)


def _margin_level(sc: Any) -> int:
    """2: every set and the whole box stay feasible under the scatter; 1: the sets only; 0: neither."""
    return 2 if sc.holds else 1 if sc.infeasible == 0 else 0


def _with_margin(space: DesignSpace, pool: Evaluated, ranked: list, sets: list, chosen: list[int], kw: dict,
                 log: Callable[[str], None]) -> tuple[list[int], dict[str, Any]]:
    """The best planned subset that keeps every search set, and the whole box of displacements
    (``targets.exact``), feasible with each robot at the corners of the scatter box (perturbed
    designs that break a limit are reported, not refused); if none does, the best that keeps the
    search sets (the box feasible at nominal only); the best subset if none does that either.
    "Best": the first in the ranking, or with ``scatter.objective = "worst"`` the least objective
    plus the weighted time at the worst combination, over every subset tried (``tradeoff``: each
    one's nominal and worst time, the trade-off curve)."""
    risk = space.scatter.objective == "worst"
    tried, found, tradeoff = 0, {}, []
    for J, S in ranked[: space.search.scatter_candidates]:
        if J >= 1e9:  # infeasible already at nominal
            break
        tried += 1
        sc = scatter_check(space, [pool.values[i] for i in S], sets, n_random=SEARCH_MIXES, **kw)
        level = _margin_level(sc)
        tradeoff.append({"rank": tried, "level": level, "nominal_s": sc.nominal_objective_s,
                         "worst_s": sc.worst_objective_s if level else math.inf})
        total = J + (space.scatter.weight * sc.worst_objective_s if risk else 0.0)
        if level and (level not in found or total < found[level][0]):
            found[level] = (total, list(S), tried)
        if level == 2 and not risk:
            break
    info: dict[str, Any] = {"tried": tried, "tradeoff": tradeoff}
    for level, what in ((2, "keeps its targets (and the box) feasible under scatter"),
                        (1, "keeps the search's target sets under scatter (not the whole box)")):
        if level in found:
            total, S, rank = found[level]
            log(f"co-design: subset {rank} of the {tried} tried {what}"
                + (f"; the least objective with the worst combination's time, {total / 3600:.3g} h" if risk else ""))
            return S, {**info, "held": True, "level": level, "rank": rank}
    log(f"co-design: none of the best {tried} subsets keeps its targets under scatter; kept the best")
    return chosen, {**info, "held": False, "level": 0, "rank": 1}


def _best_field(space: DesignSpace, ev: Evaluated, i: int) -> Field:
    """The drive of design ``i``'s fastest column (its robot file's ``[field]``)."""
    k = int(np.argmax(np.nan_to_num(ev.U[i], nan=-np.inf)))
    update: dict[str, float] = {"frequency_Hz": float(ev.f[k])}
    if space.drive.grid is not None:
        update.update(amplitude_T=float(ev.B[k]), duty=float(ev.D[k]))
    return space.drive.field().model_copy(update=update)


def _write_request(space: DesignSpace, out: Path, robots: list[Robot], final: Evaluated | None = None) -> Path:
    """plan_request.toml: the paper's Sec 2.5 targets (K = 3; else the first random set), along the
    space's ``planner.directions``."""
    K = len(robots)
    if K == 3:
        starts, targets, what = PAPER_STARTS_MM, PAPER_TARGETS_MM, "the paper's Sec 2.5 targets"
    elif space.targets.scale_mm is not None:  # the seeded set of the paper's scale (coset.scale_set)
        ts = scale_set(K, space.targets.scale_mm, space.targets.box_mm, space.targets.seed)
        starts, targets, what = units.mm(ts.starts_m), units.mm(ts.targets_m), f"the target set {ts.name!r}"
    else:
        ts = target_sets(space.model_copy(update={"targets": space.targets.model_copy(update={"paper": False})}), 1)[0]
        starts, targets, what = units.mm(ts.starts_m), units.mm(ts.targets_m), "the first random target set"
    D, P = space.drive, space.planner
    lines = [f"# PLAN_REQUEST: the co-designed robots ({space.name}) steered to {what} along {directions_label(space)}.", ""]
    for i, r in enumerate(robots):
        lines += ["[[robots]]", f'name = "{r.name}"', f'config = "design{i + 1}.toml"',
                  f"start_mm = [{', '.join(repr(float(v)) for v in starts[i])}]",
                  f"target_mm = [{', '.join(repr(float(v)) for v in targets[i])}]", ""]
    lines += ["[planner]", f'directions = "{P.directions}"', "whole_cycles = true", f"position_tol_m = {P.position_tol_m!r}"]
    if P.max_phases is not None:
        lines.append(f"max_phases = {P.max_phases}")
    lines += [f'waveform = "{D.waveform}"', f"amplitude_T = {D.amplitude_T!r}", f"max_amplitude_T = {D.max_amplitude_T!r}"]
    if D.grid is not None:
        lines += [f"amplitudes_T = [{', '.join(repr(float(a)) for a in D.grid[0])}]",
                  f"duties = [{', '.join(repr(float(d)) for d in D.grid[1])}]"]
    if final is not None and not np.isfinite(final.U).all():  # the drive points some robot of the set cannot use
        bad = np.flatnonzero(~np.isfinite(final.U).all(axis=0))
        pts = ", ".join(f"[{float(final.f[k])!r}, {float(final.B[k] if final.B is not None else D.amplitude_T)!r}, "
                        f"{float(final.D[k] if final.D is not None else 0.5)!r}]" for k in bad)
        lines += ["# drive points [frequency_Hz, amplitude_T, duty] where some robot's tip leaves the margin or its",
                  "# error-controlled speed is unknown: the design's plan does not use them, nor may this one",
                  f"exclude = [{pts}]"]
    lines += ["",
              "[planner.frequencies_Hz]", f"min = {D.frequency_min_Hz!r}", f"max = {D.frequency_max_Hz!r}",
              f"count = {D.frequency_count}", 'spacing = "log"', "",
              "[export]", f"sample_rate_Hz = {max(500.0, 20 * D.frequency_max_Hz)!r}", "write_samples = false", ""]
    path = out / "plan_request.toml"
    path.write_text("\n".join(lines))
    return path


def _plan_and_verify(req: Path, plan_dir: Path, final: Evaluated, robots: list[Robot], space: DesignSpace,
                     client: Any, verify: bool) -> dict[str, Any]:
    by_name = {r.name: i for i, r in enumerate(robots)}

    def maps(cp: Path, f: np.ndarray, field: Field | None = None):  # the final error-controlled maps, not a recomputation
        i = by_name[load_robot(cp).name]
        m = final.speed_map(i, robots[i].name, space.drive)
        return m if field is None else m.sel(amplitude=field.amplitude_T, duty=field.duty)  # one slice of the surface

    try:
        run = plan_and_verify(req, plan_dir, speed_map_fn=maps, client=client, verify=verify)
    except InfeasiblePlanError as err:
        return {"feasible": False, "reason": str(err)}
    res = run.result
    info = {"feasible": True, "result": res, "plan": run.outcome["plan"], "time_s": float(res.total_time_s),
            "phases": len(res.plan.phases), "predicted_error_m": res.error_norms_m}
    if run.verification is not None:
        ver = run.verification
        info.update(verification=ver, simulated_error_m=ver.errors_m, all_met=ver.all_met)
        if not ver.all_met:
            sim_client = None if isinstance(client, str) else client  # "serial": simulate in this process
            info["corrected"] = _corrected_plan(res, ver, run.robots, final, robots, run.request, space,
                                                plan_dir / "corrected", sim_client)
    return info


def _corrected_plan(res: Any, ver: Any, rob: list[Robot], final: Evaluated, robots: list[Robot], rq: Any, space: DesignSpace,
                    out: Path, client: Any) -> dict[str, Any]:
    """Pre-compensate the switch transients: re-plan aiming at target - (simulated - target) of the
    first plan, simulate the whole new plan and compare with the true targets (model-based: the
    transients of a fabricated robot differ by its scatter)."""

    offset = ver.simulated_m - res.targets_m
    maps = [final.speed_map(i, r.name, space.drive) for i, r in enumerate(robots)]
    P = rq.planner
    try:
        res2 = plan_motion(maps, res.starts_m, res.targets_m - offset, directions=P.directions, whole_cycles=True,
                           position_tol_m=P.position_tol_m, max_phases=P.max_phases, waveform=P.waveform,
                           amplitude_T=P.amplitude_T, time_limit_s=P.time_limit_s)
    except InfeasiblePlanError as err:
        return {"feasible": False, "reason": str(err)}
    ex = execute(res2.plan, rob, res.starts_m, client=client)
    v2 = Verification(robots=list(res2.robots), targets_m=res.targets_m, predicted_m=res2.predicted_final_m + offset,
                      simulated_m=ex.final_positions_m, tolerance_m=ver.tolerance_m, execution=ex,
                      error_bound_m=res2.position_error_bound_m)
    out.mkdir(parents=True, exist_ok=True)
    res2.plan.to_toml(out / "plan.toml")
    v2.write(out, res.starts_m)
    return {"feasible": True, "time_s": float(res2.total_time_s), "phases": len(res2.plan.phases), "verification": v2,
            "simulated_error_m": v2.errors_m, "all_met": v2.all_met, "offset_m": offset}


def _um(v: float) -> str:
    return f"{units.um(v):.4g}"


def design_section(out: Path, client: Any, quick: bool = True) -> tuple[str, dict]:
    """The reproduce report's section: co-design 3 robots for the paper's targets (the example's
    directions and drive grid), plan and verify by simulation, beside the paper robots' 62.8 h
    signed-axes plan. Figures go to
    ``out/design``. Quick: the first 96 designs of the example's library on the 24-link, 24-step
    fixed search maps (not ``paddlebot design``'s screening ones), no optimiser generations or
    refinement, 20 random target sets, no exact box constraint (reported, not enforced: see
    docs/design.md; < 90 s on 2 cores from a cold cache)."""

    spec = EXAMPLES / "design" / "paper_targets.toml"
    space = load_design_space(spec)
    if quick:
        space = space.model_copy(update={"search": space.search.model_copy(update={
            "library_size": 96, "single_maxiter": 0, "single_popsize": 2, "refine_maxiter": 0, "candidates": 30,
            "scatter_candidates": 6}),
            # the exact box needs the full library and the refinement (a 96-design library's best
            # all-feasible set takes ~116 h): quick plans the paper's targets, the box is reported
            "targets": space.targets.model_copy(update={"random_sets": 20, "exact": False}),
            # the coarse fixed maps of before (~3x cheaper than the search's screening default): a preview
            "solver": SolverSettings(accuracy="fixed", segments=24, steps_per_stroke=24)})
    res = run_design(space, out / "design", client=client)
    return section_markdown(res, "design"), res
