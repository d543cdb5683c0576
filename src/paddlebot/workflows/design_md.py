"""The markdown of a design run: ``design.md`` and the reproduce report's section."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .. import units

__all__ = ["design_markdown", "section_markdown", "directions_label", "scatter_line"]

#: The paper robots' Sec 2.5 plan (signed axes, whole cycles, 200 frequencies at 7 mT): 226032 s at
#: MODEL_REVISION m9 (`paddlebot plan examples/plans/paper_sec25_signed.toml`).
PAPER_SIGNED_PLAN_H = 62.8


def _h(s: float) -> str:
    return f"{s / 3600:.3g} h" if math.isfinite(s) else "infeasible"


def directions_label(sp: Any) -> str:
    """How the design's plans steer: ``"+x/+y/+z only"`` or the signed axes."""
    return "+x/+y/+z only" if sp.planner.directions == "axes" else "+-x/+-y/+-z (signed axes: the robots may be turned round)"


def _drive(sp: Any) -> str:
    """``"7 mT"``, or the plans' drive grid: ``"5 / 10 / 20 mT x duty 0.5"``."""
    if sp.drive.grid is None:
        return f"{units.mT(sp.drive.amplitude_T):g} mT"
    amps, duties = sp.drive.grid
    return " / ".join(f"{units.mT(a):g}" for a in amps) + " mT x duty " + " / ".join(f"{d:g}" for d in duties)


def _search_line(sp: Any, s: Any) -> str:
    """How the fastest design was searched (one run, or restarts within a budget)."""
    S = sp.search
    if S.single_budget is None:
        how = (f"{s.evaluations} designs in {S.single_maxiter} generations of differential evolution "
               f"(population {S.single_popsize} x {sp.dim}, seed {S.seed})")
    else:
        runs = ", ".join(f"{r['population']} x {r['generations']} ({r['ended']})"
                         for r in s.restarts) or "none"
        how = (f"{s.evaluations} of a budget of {S.single_budget} designs by restarted differential evolution "
               f"(seed {S.seed}; restarts, members x generations: {runs})")
    return (f"- search: {how}: the best found, not a bound; a larger budget (`search.single_budget`) or other seeds "
            "can find faster designs (docs/design.md)")


def _plan_lines(r: dict[str, Any]) -> list[str]:
    p, tol = r["plan"], r["space"].planner.position_tol_m
    if not p.get("feasible"):
        return [f"The plan request (plan_request.toml) is **infeasible** on the final maps: {p.get('reason', 'maps incomplete')}"]
    ratio = PAPER_SIGNED_PLAN_H / (p['time_s'] / 3600)
    lines = [f"Plan for the request ({directions_label(r['space'])}, whole cycles): **{_h(p['time_s'])}** in {p['phases']} phases, "
             + (f"{ratio:.1f}x shorter than" if ratio >= 1 else f"{1 / ratio:.1f}x longer than")
             + f" the paper robots' {PAPER_SIGNED_PLAN_H} h signed-axes plan."]
    if "verification" in p:
        errs = ", ".join(f"{units.um(e):.1f}" for e in p["simulated_error_m"])
        lines.append(f"Verified by simulating the whole plan: final errors {errs} um against the request's "
                     f"{units.um(tol):.3g} um tolerance: " + ("**met** by every robot." if p["all_met"] else
                                                          "**not met** (switch transients; see plan/verification.md)."))
    else:
        lines.append("Not verified by simulation (verify=False).")
    c = p.get("corrected")
    if c and c.get("feasible"):
        errs = ", ".join(f"{units.um(e):.1f}" for e in c["simulated_error_m"])
        lines.append(f"Transient-compensated plan (plan/corrected/: the same request re-planned aiming at target minus "
                     f"the first plan's simulated offset, then simulated whole): {_h(c['time_s'])}, final errors {errs} um: "
                     + ("**within the tolerance** for every robot." if c["all_met"] else "still outside the tolerance.")
                     + " The compensation uses the model's own transients: a fabricated robot's differ with its scatter, "
                     "so on hardware this needs the closed loop.")
    return lines


def bound_lines(r: dict[str, Any]) -> list[str]:
    """The ideal set's bound (design.bound): what any set of the explored designs could reach."""
    env, ideal, sp = r["envelope"], r["ideal_time_s"], r["space"]
    signed = sp.planner.directions == "signed-axes"
    fw, bw = env.fastest(signed)
    k = int(np.nanargmax(np.maximum(np.nan_to_num(env.forward_m_s), np.nan_to_num(env.backward_m_s))))
    grid = sp.drive.grid is not None
    at = f"{env.f[k]:.3g} Hz" + (f", {units.mT(env.B[k]):.3g} mT, duty {env.D[k]:.2g}" if grid else "")
    plan_s = r["plan"].get("time_s", math.nan) if r["plan"].get("feasible") else math.nan
    lines = ["## Bound: the ideal set", "",
             f"No design of the {env.n_designs} simulated (library and search on the search's coarse maps, ~10-20 % "
             f"speed error; the final maps error-controlled) swims faster than "
             f"{units.um(max(fw, bw)):.3g} um/s (at {at}). An ideal set whose robots could each take any speed up to "
             f"that at every drive point plans the paper's targets in **{_h(ideal[0])}**"
             f" and the worst of the {len(ideal)} target sets in {_h(float(np.max(ideal)))}: no set of these designs "
             "is faster (design.bound; a bound as explored, lowered only by a faster design)."]
    if math.isfinite(plan_s) and math.isfinite(ideal[0]) and ideal[0] > 0:
        lines.append(f"The co-designed set's plan ({_h(plan_s)}) is {plan_s / ideal[0]:.3g}x the bound: the rest is the "
                     "price of separability (the robots' speed maps are not independent).")
    lines.append("")
    return lines


def design_markdown(r: dict[str, Any]) -> str:
    sp, s = r["space"], r["single"]
    K = len(r["robots"])
    L = ["# Design study " + sp.name, "",
         f"Design space: {sp.dim} parameters ({', '.join(sp.names)}); drive {_drive(sp)} "
         f"{sp.drive.waveform}, band {sp.drive.frequency_min_Hz:g}-{sp.drive.frequency_max_Hz:g} Hz "
         f"({sp.drive.frequency_count} frequencies); tip within ({sp.limits.tip_margin_deg:g}, "
         f"{180 - sp.limits.tip_margin_deg:g}) deg at every band frequency; E in "
         f"[{sp.limits.youngs_modulus_Pa[0]:g}, {sp.limits.youngs_modulus_Pa[1]:g}] Pa, M <= "
         f"{sp.limits.max_magnetization_A_per_m:g} A/m, L/d in [{sp.limits.aspect_ratio[0]:g}, {sp.limits.aspect_ratio[1]:g}].",
         f"Library: {int(r['library'].valid.sum())} of {len(r['library'].values)} designs within the limits; search "
         f"seed {sp.search.seed} (the library and the optimisers: the optimum found depends on it, compare a few with "
         f"`paddlebot design SPEC --seed N`, docs/design.md). "
         f"Wall time {r['wall_s']:.0f} s (" + ", ".join(f"{k} {v:.0f} s" for k, v in r["timings"].items()) + ").", "",
         "## Fastest single design", "",
         f"**{units.um(s.speed_m_s):.4g} um/s** (+- {units.um(s.speed_error_m_s):.2g}) at {s.frequency_Hz:.3g} Hz and "
         f"{units.mT(s.amplitude_T):g} mT" + (f", duty {s.duty:g}" if s.duty != 0.5 else "") + f" = {s.body_lengths_per_s:.3g} body lengths/s (body diameter "
         f"{units.um(2 * s.robot.body.radius_m):.0f} um); file fastest.toml.",
         f"- active bounds: {', '.join(s.active_bounds) or 'none'}; tip {s.tip_min_deg:.1f} <-> {s.tip_max_deg:.1f} deg "
         f"over the band" + (" (the tip margin binds)" if s.tip_limit_active else ""),
         f"- the same cilium without its disk: {units.um(s.no_disk_speed_m_s):.4g} um/s (best over the band, at "
         f"{s.no_disk_frequency_Hz:.3g} Hz)" + (f"; that design breaks a limit: {s.no_disk_reason}" if s.no_disk_reason else "")
         + f"; the disk multiplies the speed by {s.disk_gain:.3g}",
         f"- final (error-controlled) check: {s.valid_final or 'within every limit'}",
         _search_line(sp, s), "",
         "| parameter | value |", "|---|---|"] + [f"| {k} | {v:.4g} |" for k, v in s.values.items()]
    L += ["", f"## Co-designed set (K = {K}, objective: {sp.objective} planned time)", "",
          f"Target sets: {r['sets']} (" + ("the paper's Sec 2.5 targets + " if sp.targets.paper and K == 3 else "")
          + f"{sp.targets.random_sets} seeded random sets, {sp.targets.mode} in a {sp.targets.box_mm:g} mm box). "
          f"On the final maps (continuous LP): {r['sets'] - r['sets_infeasible']} feasible, {sp.objective} time "
          f"{_h(r['objective_time_s'])}" + (f"; the paper's targets {_h(r['paper_time_s'])}" if math.isfinite(r.get("paper_time_s", math.nan)) else "") + ".",
          "", box_line(r), ""]
    names = sorted({k for v in r["values"] for k in v})
    L += ["| robot | " + " | ".join(names) + " | best speed (um/s) | tip range (deg) | valid (final maps) |",
          "|---" * (len(names) + 4) + "|"]
    fin = r["final"]
    for i, v in enumerate(r["values"]):
        L.append(f"| design{i + 1} | " + " | ".join(f"{v[n]:.4g}" for n in names)
                 + f" | {units.um(np.nanmax(fin.U[i])):.3g} | {np.nanmin(fin.tip_min_deg[i]):.0f}-{np.nanmax(fin.tip_max_deg[i]):.0f} "
                 f"| {fin.reasons[i] or 'yes'} |")
    L += [""] + _plan_lines(r) + [""]
    if "envelope" in r:
        L += bound_lines(r)
    sc = r["scatter"]
    mg = r.get("margin", {})
    exact = sp.targets.exact
    what = {2: "the search's target sets" + (" and the whole box of displacements" if exact else "") + " feasible",
            1: "the search's target sets feasible (not the whole box)", 0: "not even the search's target sets feasible"}
    margin_line = ""
    if mg.get("tried"):
        sub = mg.get("subset_level", mg.get("level", 0))
        margin_line = (f"Selection with margin: of the {mg['tried']} best planned subsets, "
                       + (f"subset {mg.get('rank', 1)} is the best that keeps {what[sub]} with every robot at every corner "
                          "of the scatter box" if sub > 0 else
                          "**none** keeps the search's target sets feasible at every corner of the scatter box; the best was "
                          "taken") + ".")
        if "refined_steps" in mg:
            margin_line += (f" Its refinement ({mg['refined_steps']} improving steps kept) keeps {what[mg['level']]} there."
                            if mg["refined_steps"] else " No refinement step keeps that margin and is valid on the final maps: "
                            "the set is unrefined.")
    if "final_fallback" in mg:
        margin_line += (f" That set is infeasible on the final (error-controlled) maps; planned subset {mg['final_fallback']} "
                        "of the ranking (the chosen one skipped) is the first feasible there, and replaces it unrefined."
                        if mg["final_fallback"] else " That set is **infeasible on the final (error-controlled) maps**, "
                        f"and so is every other planned subset tried (up to search.candidates = {sp.search.candidates}).")
    if mg.get("final_steps"):
        margin_line += (f" Then {mg['final_steps']} improving step(s) of the refinement on the final (error-controlled) "
                        "maps, with the margin on those maps in its objective, are kept.")
    L += ["## Fabrication scatter", "", margin_line, "",
          f"Every robot at the corners of +-{sc.relative:.0%} in {', '.join(sc.parameters)} ({sc.combinations} "
          f"combinations: the same corner for all, and seeded mixes); the {sc.sets} target sets feasible at nominal "
          f"re-planned on the final (error-controlled) maps: {sc.infeasible} (combination, set) pairs became infeasible; "
          f"{sp.objective} time {_h(sc.worst_objective_s)} at worst vs {_h(sc.nominal_objective_s)} nominal"
          + (f"; the paper's targets {_h(sc.first_worst_s)} at worst vs {_h(sc.first_nominal_s)}"
             if sp.targets.paper and K == 3 else "") + "."
          + (f" The whole box of displacements (feasible at nominal on these maps) became infeasible at {sc.box_lost} of "
             f"the {sc.combinations} combinations" + (f"; its worst-case time where it holds: {_h(sc.box_worst_s)}"
                                                      if math.isfinite(sc.box_worst_s) and sc.box_worst_s > 0 else "") + "."
             if sc.box_nominal is not None and sc.box_nominal.feasible else "")
          + (f" Perturbed designs breaking a limit: {'; '.join(sc.invalid_designs[:4])}." if sc.invalid_designs else ""),
          ""] + scatter_table(r) + ["## Trade-offs", "",
          "- Speed against the tip margin: the fastest cilia are long, soft and strongly magnetized, and their tip swings "
          "past 180 deg at the low end of the band (it would hit the body); the margin at the band's lowest frequency is "
          "what bounds the speed, so a coil system that need not go below ~1 Hz allows faster robots.",
          "- Speed against separability: along +x/+y/+z only (and, less, along signed axes) each robot must have frequencies where it moves while the "
          "others barely move or go backward; the fastest designs all peak at similar frequencies, so the chosen set "
          "trades top speed for maps that cross and reverse (library.png).",
          "- Plan time against switch transients: fewer, longer phases leave fewer transients; the open-loop plan's "
          "simulated error is set by the phase switches, not by the plan's length (docs/control.md).",
          "- Search accuracy: the search uses one coarse resolution (~10-20 % speed error); the chosen designs are "
          "re-simulated with the error-controlled solver, and the plan and its verification use those maps.", "",
          "## Files", ""] + [f"- {k}: {v.name}" for k, v in r["files"].items()] + [
          "", "![speed maps](speed_maps.png) ![history](history.png) ![library](library.png) ![trade-off](tradeoff.png)", ""]
    return "\n".join(L)


def scatter_line(sp: Any, sc: Any) -> str:
    """One line: the first set's (the paper's) time nominal and at the worst scatter combination."""
    return (f"+-{sc.relative:.0%} scatter: the paper's targets {_h(sc.first_nominal_s)} nominal, "
            f"{_h(sc.first_worst_s)} at the worst of {sc.combinations} combinations (continuous LP, final maps; "
            f"the search's scatter objective: {sp.scatter.objective}"
            + (f", weight {sp.scatter.weight:g}" if sp.scatter.objective == "worst" else "") + ")")


def scatter_table(r: dict[str, Any]) -> list[str]:
    """Nominal and scattered times side by side (final maps), and the trade-off the search saw."""
    sp, sc = r["space"], r["scatter"]
    K = len(r["robots"])
    L = ["| on the final maps (continuous LP) | nominal | worst scatter combination | ratio |", "|---|---|---|---|"]
    if sp.targets.paper and K == 3:
        ratio = sc.first_worst_s / sc.first_nominal_s if math.isfinite(sc.first_worst_s) and sc.first_nominal_s > 0 else math.nan
        L.append(f"| the paper's targets | {_h(sc.first_nominal_s)} | {_h(sc.first_worst_s)} | {ratio:.3g} |")
    if sp.objective != "first" or len(L) == 2:  # "first" is the paper's targets' row
        L.append(f"| {sp.objective} time over the {sc.sets} sets | {_h(sc.nominal_objective_s)} | "
                 f"{_h(sc.worst_objective_s)} | "
                 f"{sc.worst_objective_s / sc.nominal_objective_s if sc.nominal_objective_s > 0 else math.nan:.3g} |")
    if sc.box_nominal is not None and sc.box_nominal.feasible:
        L.append(f"| the box's worst case | {_h(sc.box_nominal.worst_s)} | {_h(sc.box_worst_s)} | "
                 f"{sc.box_worst_s / sc.box_nominal.worst_s if sc.box_nominal.worst_s > 0 else math.nan:.3g} |")
    tr = r.get("margin", {}).get("tradeoff", [])
    L += ["", f"Each combination's time: scatter.csv. The search's objective: {sp.scatter.objective}"
          + (f" (the objective's time plus {sp.scatter.weight:g} x its time at the worst combination checked)"
             if sp.scatter.objective == "worst" else " (the combinations lost counted, not their time)")
          + (f"; the {len(tr)} candidate subsets it re-planned under scatter (search maps): tradeoff.csv and tradeoff.png."
             if tr else "."), ""]
    return L


def box_line(r: dict[str, Any]) -> str:
    """The exact check over the whole target distribution, on the final maps."""
    bc = r.get("box")
    if bc is None:
        return "Exact check over the target distribution: not done (the final maps are incomplete)."
    lo, hi = bc.box.bounds()
    K = bc.vertices.shape[1]
    rng = f"[{units.mm(lo):g}, {units.mm(hi):g}] mm"
    head = (f"Exact over the whole distribution (every robot's displacement in {rng} along each of x, y, z: the "
            f"{len(bc.vertices)} vertices of the box planned; T(D) is convex, so they decide feasibility and the worst case): ")
    cone = ("" if bc.cone is None else f" Band-free criterion (each robot alone movable {'both ways' if lo < 0 else 'forward'}"
            f", +-e_i in the cone of the speed columns): {'yes' if bc.cone.all() else 'no'} for {int(bc.cone.all(axis=-1).sum() if bc.cone.ndim > 1 else bc.cone.sum())} of {K} robots.")
    if bc.feasible:
        v = ", ".join(f"{units.mm(x):g}" for x in bc.worst_vertex_m)
        return (head + f"**every target set of the distribution is feasible**; worst-case plan time **{_h(bc.worst_s)}** "
                f"(each axis at the vertex ({v}) mm, {_h(bc.worst_axis_s)} per axis); sampled: {r['sets'] - r['sets_infeasible']} "
                f"of {r['sets']} sets feasible." + cone)
    return (head + f"**{bc.n_infeasible} vertices infeasible**: some target sets of the distribution cannot be reached "
            f"along {directions_label(r['space'])}; sampled: {r['sets'] - r['sets_infeasible']} of {r['sets']} sets feasible." + cone)


def section_markdown(r: dict[str, Any], rel: str) -> str:
    """The reproduce report's section (figures under ``rel``)."""
    s = r["single"]
    sc = r["scatter"]
    L = ["## Co-designed robots", "",
         f"Three robots co-designed for the paper's Sec 2.5 targets along {directions_label(r['space'])} "
         f"(examples/design/paper_targets.toml, "
         f"quick settings: {len(r['library'].values)}-design library), beside the paper's robots, whose +x/+y/+z request is "
         f"infeasible and whose signed-axes plan takes {PAPER_SIGNED_PLAN_H} h.", ""]
    L += _plan_lines(r)
    quick = r["space"].search.single_maxiter == 0
    L += ["", ("Fastest library design (quick: no optimiser generations; `paddlebot design` on the example runs them)"
               if quick else "Fastest single design within the default limits")
          + f": {units.um(s.speed_m_s):.4g} um/s at {s.frequency_Hz:.3g} Hz, "
          f"{units.mT(s.amplitude_T):g} mT ({s.body_lengths_per_s:.3g} body lengths/s)."
          + ("" if r["space"].targets.exact else " Quick: the search plans the paper's targets without the exact box "
             "constraint (`paddlebot design` on the example enforces it: every target set of the box feasible).")
          + f" Random forward target sets feasible: {r['sets'] - r['sets_infeasible'] - 1} of {r['sets'] - 1}"
          + ("" if r.get("box") is None else
             f" (the whole {r['space'].targets.box_mm:g} mm box: " + (f"feasible, worst case {_h(r['box'].worst_s)}" if r["box"].feasible
                                                    else f"{r['box'].n_infeasible} vertices infeasible") + ")")
          + "; under "
          f"+-{sc.relative:.0%} scatter in E, M, tau_d the paper's targets "
          + (f"take {_h(sc.first_worst_s)} at worst" if math.isfinite(sc.first_worst_s) else
             "become infeasible at some combination")
          + f" ({sc.infeasible} (combination, set) pairs lost).", "",
          f"![co-designed speed maps]({rel}/speed_maps.png) ![library]({rel}/library.png)", ""]
    return "\n".join(L)
