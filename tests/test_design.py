"""Design for independent control: the optimiser, the constraints, co-design, the CLI, resume."""

from __future__ import annotations

import itertools
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from paddlebot.cli import app
from paddlebot.configfiles import load_robot
from paddlebot.design.coset import (
    Box,
    TargetSet,
    axis_time,
    box_check,
    choose_subset,
    set_objective,
    set_times,
    target_sets,
)
from paddlebot.design.evaluate import evaluate_designs
from paddlebot.design.single import fastest_design
from paddlebot.design.space import (
    DesignSpace,
    Drive,
    Limits,
    Search,
    Targets,
    load_design_space,
)
from paddlebot.params import SolverSettings
from paddlebot.speedmap_format import read_speed_map
from paddlebot.testing import SyntheticPoint, synthetic_speed_maps
from paddlebot.workflows.design import design_section, run_design

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "design" / "paper_targets.toml"
runner = CliRunner()

# SyntheticPoint: U = 1e-6 (r/15 um) sin(2 pi min(f tau, 0.9)) exp(-f/5) + 1e-9 segments/50, tip swing
# 150 (L_m/2.5 um)^0.3 / (1 + 5 f tau). On a band starting at 1 Hz the best is r = r_max, tau = 0.25 s at 1 Hz.
VARY = {"disk.radius_m": (5e-6, 30e-6), "disk.time_constant_s": (0.01, 1.0), "cilium.magnetized_length_m": (2.5e-6, 20e-6)}


def _space(**kw) -> DesignSpace:
    base = dict(vary=VARY, drive=Drive(frequency_min_Hz=1.0, frequency_max_Hz=10.0, frequency_count=6),
                search=Search(library_size=12, single_popsize=5, single_maxiter=12, refine_maxiter=1, refine_popsize=2,
                              search_sets=3, candidates=10),
                targets=Targets(random_sets=6), n_robots=3)
    base.update(kw)
    return DesignSpace(**base)


def test_optimiser_recovers_the_known_optimum_and_its_designs_pass_the_constraints(tmp_path):
    space = _space()
    best = fastest_design(space, client="serial", cache_dir=tmp_path, point_fn=SyntheticPoint(),
                          final_point_fn=SyntheticPoint())
    optimum = 1e-6 * 2.0 * math.exp(-1.0 / 5.0) + 1e-9 * 48 / 50  # the final maps use 48 links
    assert best.speed_m_s == pytest.approx(optimum, rel=0.01)
    assert best.frequency_Hz == pytest.approx(1.0)
    assert best.values["disk.radius_m"] == pytest.approx(30e-6, rel=0.02)
    assert best.values["disk.time_constant_s"] == pytest.approx(0.25, rel=0.1)
    assert "disk.radius_m (upper)" in best.active_bounds
    assert "drive.frequency_min_Hz (band edge)" in best.active_bounds  # the optimum is at the band's 1 Hz
    assert not any("frequency_max" in a for a in best.active_bounds)
    assert best.valid_final is None
    # every evaluated valid design is within the bounds and its tip within (margin, 180 - margin)
    ev = evaluate_designs(space, [best.values], client="serial", cache_dir=tmp_path, point_fn=SyntheticPoint())
    assert ev.valid.all() and space.tip_ok(ev.tip_min_deg, ev.tip_max_deg).all()
    for k, (lo, hi) in VARY.items():
        assert lo <= best.values[k] <= hi


def test_constraint_from_the_simulation_rejects_a_tip_that_leaves_the_band(tmp_path):
    space = _space()
    ev = evaluate_designs(space, [{"cilium.magnetized_length_m": 20e-6, "disk.time_constant_s": 0.01},
                                  {"cilium.magnetized_length_m": 2.5e-6, "disk.time_constant_s": 0.25}],
                          client="serial", cache_dir=tmp_path, point_fn=SyntheticPoint())
    assert not ev.valid[0] and "tip leaves (10, 170) deg" in ev.reasons[0]
    assert ev.valid[1]
    bad = space.input_violation({"cilium.length_m": 400e-6, "cilium.diameter_m": 1e-6})
    assert bad and "aspect ratio" in bad


@pytest.mark.parametrize("k", [2, 3, 6])
def test_co_design_picks_a_feasible_set_of_k_on_synthetic_maps(k):
    f = np.geomspace(0.3, 25.0, 40)
    # Fig 8-like maps, and band-pass bumps (each moves at its own frequencies only): six of those make
    # every forward target set feasible
    maps = np.vstack([read_speed_map(m).speeds_m_s for m in synthetic_speed_maps(10, f, seed=1)])
    bumps = np.vstack([3e-6 * np.exp(-0.5 * (np.log(f / c) / 0.12) ** 2) for c in np.geomspace(0.5, 15, 6)])
    lib = np.vstack([maps, bumps])
    space = _space(n_robots=k, targets=Targets(random_sets=4))
    sets = target_sets(space)
    S, J = choose_subset(lib, range(len(lib)), k, sets, "worst", n_screen=10)
    assert len(set(S)) == k
    n_inf, agg, _ = set_objective(lib[S], sets, "worst")
    assert n_inf == 0 and math.isfinite(agg)
    if k == 2:  # the search reaches the brute-force optimum
        brute = min(set_objective(lib[list(c)], sets, "worst")[2] for c in itertools.combinations(range(len(lib)), 2))
        assert J == pytest.approx(brute, rel=1e-9)


@dataclass
class _Interrupting:
    """SyntheticPoint that raises KeyboardInterrupt on its ``n``-th call (a killed run)."""

    n: int
    marker_dir: str

    def __call__(self, robot, field, settings):
        count = len(list(Path(self.marker_dir).glob("*.json")))
        if count >= self.n:
            raise KeyboardInterrupt
        return SyntheticPoint(marker_dir=self.marker_dir)(robot, field, settings)


@pytest.mark.slow  # synthetic points, three design runs (~35 s)
def test_design_run_writes_usable_files_and_resumes_after_an_interruption(tmp_path):
    space = _space(n_robots=2, search=Search(library_size=8, single_popsize=2, single_maxiter=2, refine_maxiter=1,
                                             refine_popsize=2, search_sets=3, candidates=5))
    clean = tmp_path / "clean"
    clean.mkdir()
    res = run_design(space, tmp_path / "out1", client="serial", cache_dir=tmp_path / "c1",
                     point_fn=SyntheticPoint(marker_dir=str(clean)), final_point_fn=SyntheticPoint(), verify=False)
    n_clean = len(list(clean.glob("*.json")))
    for v in res["values"]:
        assert space.input_violation(v) is None
        assert all(lo <= v[k] <= hi for k, (lo, hi) in VARY.items())
    assert res["final"].valid.all()
    for i in (1, 2):
        assert load_robot(tmp_path / "out1" / f"design{i}.toml").name == f"design{i}"
    for name in ("design.md", "speed_maps.png", "history.png", "library.png", "plan_request.toml", "speed_maps.csv",
                 "scatter.csv", "tradeoff.csv", "tradeoff.png"):
        assert (tmp_path / "out1" / name).is_file(), name
    md = (tmp_path / "out1" / "design.md").read_text()
    assert "| on the final maps (continuous LP) | nominal | worst scatter combination | ratio |" in md
    sc = res["scatter"]  # scatter.csv: one row per combination, its time beside the nominal
    rows = (tmp_path / "out1" / "scatter.csv").read_text().splitlines()
    assert len(rows) == 1 + sc.combinations == 1 + len(sc.first_times_s)
    assert "search seed 0 (" in md  # which seed made it
    assert "the best found, not a bound" in md  # the fastest design is an optimiser's result
    # interrupted, then resumed: the resumed run computes only what the first did not store
    first, second = tmp_path / "m1", tmp_path / "m2"
    first.mkdir()
    second.mkdir()
    with pytest.raises(KeyboardInterrupt):
        run_design(space, tmp_path / "out2", client="serial", cache_dir=tmp_path / "c2",
                   point_fn=_Interrupting(n_clean // 2, str(first)), final_point_fn=SyntheticPoint(), verify=False)
    done = len(list(first.glob("*.json")))
    res2 = run_design(space, tmp_path / "out2", client="serial", cache_dir=tmp_path / "c2",
                      point_fn=SyntheticPoint(marker_dir=str(second)), final_point_fn=SyntheticPoint(), verify=False)
    assert len(list(second.glob("*.json"))) <= n_clean - done + 16  # at most one chunk in flight lost
    assert res2["values"] == res["values"]
    # a third run recomputes nothing
    third = tmp_path / "m3"
    third.mkdir()
    run_design(space, tmp_path / "out2", client="serial", cache_dir=tmp_path / "c2",
               point_fn=SyntheticPoint(marker_dir=str(third)), final_point_fn=SyntheticPoint(), verify=False)
    assert not list(third.glob("*.json"))


def test_example_loads_and_defaults_are_the_documented_limits():
    space = load_design_space(EXAMPLE)
    assert space.n_robots == 3 and space.limits == Limits()
    assert space.drive.amplitude_T == 7e-3 and space.drive.max_amplitude_T == 20e-3
    assert space.limits.youngs_modulus_Pa == (5e4, 3e6) and space.limits.max_magnetization_A_per_m == 1e5


def _write(tmp: Path, text: str) -> str:
    p = tmp / "spec.toml"
    p.write_text(text)
    return str(p)


EX = EXAMPLE.read_text().replace('base = "../robots/default.toml"',
                                 f'base = "{(ROOT / "examples" / "robots" / "default.toml").as_posix()}"')
CASES = [
    ("missing file", lambda t: str(t / "nope.toml"), r"nope\.toml: no such file"),
    ("no design table", lambda t: _write(t, "[solver]\n"), r"spec\.toml: no \[design\] table"),
    ("unknown parameter", lambda t: _write(t, EX.replace('"disk.radius_m" = [5e-6, 50e-6]', '"disk.size" = [1, 2]')),
     r"spec\.toml: .*vary\.disk\.size: not a design parameter; allowed: "),
    ("bounds reversed", lambda t: _write(t, EX.replace("[0.01, 0.5]", "[0.5, 0.01]")),
     r"vary\.disk\.time_constant_s = \[0\.5, 0\.01\] must be \[min, max\]"),
    ("magnetization above the limit", lambda t: _write(t, EX.replace("[1e4, 1e5]", "[1e4, 5e5]")),
     r"vary\.cilium\.magnetization_A_per_m = \[10000, 500000\] exceeds limits\.max_magnetization_A_per_m = 100000"),
    ("field above the coil limit", lambda t: _write(t, EX.replace("amplitude_T = 7e-3", "amplitude_T = 30e-3")),
     r"amplitude_T = 0\.03 exceeds max_amplitude_T = 0\.02 T"),
    ("unknown key", lambda t: _write(t, EX.replace("n_robots = 3", "n_robots = 3\nrobots = 3")),
     r"design\.robots: unknown key"),
    ("string number", lambda t: _write(t, EX.replace("n_robots = 3", 'n_robots = "3"')),
     r"design\.n_robots = '3' must be a whole number"),
    ("base missing", lambda t: _write(t, EX.replace("default.toml", "nope.toml")), r"design\.base = .*no such file"),
    ("malformed TOML", lambda t: _write(t, "[design\n"), r"spec\.toml: invalid TOML: .*line \d+"),
    ("unknown scatter objective", lambda t: _write(t, EX.replace('objective = "worst"', 'objective = "mean90"')),
     r"spec\.toml: design\.scatter\.objective: Input should be 'worst' or 'feasibility' \(value 'mean90'\)"),
    ("scatter weight not positive", lambda t: _write(t, EX.replace("weight = 1.0", "weight = 0.0")),
     r"spec\.toml: design\.scatter\.weight: .*greater than 0"),
    ("unknown optimiser", lambda t: _write(t, EX.replace('single_optimiser = "de"', 'single_optimiser = "nelder-mead"')),
     r"spec\.toml: design\.search\.single_optimiser: Input should be 'de' or 'cma' \(value 'nelder-mead'\)"),
]


@pytest.mark.parametrize("argv, pattern", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_cli_design_errors_are_one_line(tmp_path, argv, pattern):
    res = runner.invoke(app, ["design", argv(tmp_path), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), res.output
    assert re.search(pattern, lines[0]), lines[0]


def test_cli_design_out_is_a_file_is_one_line(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("")
    res = runner.invoke(app, ["design", str(EXAMPLE), "--out", str(afile)])
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert res.exit_code == 2 and len(lines) == 1 and re.search(r"error: --out .*afile: is a file", lines[0]), res.output


def test_cli_design_seed_overrides_the_spec_and_a_negative_one_is_one_line(tmp_path, monkeypatch):
    import paddlebot.workflows.design as rep

    seen = {}

    def stop(space, out, **kw):  # the CLI hands run_design the space it will search
        seen["seed"] = space.search.seed
        raise RuntimeError("stopped after reading the space")

    monkeypatch.setattr(rep, "run_design", stop)
    res = runner.invoke(app, ["design", str(EXAMPLE), "--out", str(tmp_path / "o"), "--seed", "3", "--workers", "1"])
    assert seen == {"seed": 3} and load_design_space(EXAMPLE).search.seed == 0
    assert res.exit_code == 2 and "stopped after reading the space" in res.output
    res = runner.invoke(app, ["design", str(EXAMPLE), "--out", str(tmp_path / "o"), "--seed", "-1"])
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert res.exit_code == 2 and lines == ["error: --seed -1: must lie in [0, 4294967295] (2**32 - 1)"], res.output


def test_design_section_reports_beside_the_paper_plan(tmp_path, monkeypatch):
    import paddlebot.workflows.design as rep

    real = rep.run_design

    def fake(space, out, client=None, **kw):
        small = space.model_copy(update={"vary": VARY, "drive": Drive(frequency_min_Hz=1.0, frequency_max_Hz=10.0,
                                                                      frequency_count=6),
                                         "search": space.search.model_copy(update={"library_size": 16})})
        return real(small, out, client="serial", cache_dir=tmp_path / "c", point_fn=SyntheticPoint(),
                    final_point_fn=SyntheticPoint(), verify=False)

    monkeypatch.setattr(rep, "run_design", fake)
    md, res = design_section(tmp_path, client=None, quick=True)
    assert md.startswith("## Co-designed robots")
    assert (tmp_path / "design" / "speed_maps.png").is_file()
    assert len(res["robots"]) == 3
    # the plan line quotes the plan written to design/plan/plan.toml, and its ratio to the paper
    # robots' signed-axes plan is recomputed from those hours (not the constant formatted back)
    from paddlebot.control import Plan
    from paddlebot.workflows.design_md import PAPER_SIGNED_PLAN_H

    plan = Plan.from_toml(tmp_path / "design" / "plan" / "plan.toml")
    hours = plan.total_duration_s / 3600
    pat = (r"\*\*([0-9.]+) h\*\* in (\d+) phases, ([0-9.]+)x (shorter|longer) than the paper robots' "
           r"([0-9.]+) h signed-axes plan\.")
    m = re.search(pat, md)
    assert m, md
    assert float(m[1]) == pytest.approx(hours, rel=5e-3) and int(m[2]) == plan.n_phases == res["plan"]["phases"]
    assert float(m[5]) == PAPER_SIGNED_PLAN_H
    ratio = PAPER_SIGNED_PLAN_H / hours
    assert m[4] == ("shorter" if ratio >= 1 else "longer")
    assert float(m[3]) == pytest.approx(ratio if ratio >= 1 else 1 / ratio, abs=0.05 + 1e-12)
    assert m[0] in (tmp_path / "design" / "design.md").read_text()  # design.md says the same


@pytest.mark.slow  # real physics: a 64-design library, plan simulated whole (~25 s)
def test_a_co_designed_set_is_feasible_and_its_simulated_plan_meets_the_tolerance(tmp_path, monkeypatch):
    """Real physics, coarse: a 2-robot set from a small library, planned along +x/+y/+z and simulated whole."""
    monkeypatch.setenv("PADDLEBOT_CACHE_DIR", str(tmp_path / "cache"))
    space = DesignSpace(n_robots=2, drive=Drive(frequency_min_Hz=1.0, frequency_max_Hz=10.0, frequency_count=8),
                        search=Search(library_size=64, single_popsize=1, single_maxiter=0, refine_maxiter=0,
                                      search_sets=2, candidates=10),
                        targets=Targets(paper=False, random_sets=3, box_mm=0.5),
                        solver=SolverSettings(accuracy="fixed", segments=24, steps_per_stroke=24))  # cheap search maps
    res = run_design(space, tmp_path / "out", client="serial", cache_dir=tmp_path / "cache")
    assert res["final"].valid.all()
    p = res["plan"]
    assert p["feasible"], p.get("reason")
    final = p.get("corrected", p)
    assert final["simulated_error_m"].max() <= space.planner.position_tol_m
    assert (tmp_path / "out" / "plan" / "verification.csv").is_file()


def _fig8_maps() -> np.ndarray:
    f = np.geomspace(0.3, 25.0, 40)
    return np.vstack([read_speed_map(m).speeds_m_s for m in synthetic_speed_maps(10, f, seed=1)])


@pytest.mark.parametrize("subset", [(0, 4, 7), (1, 4, 7)])
def test_box_worst_case_is_the_maximum_over_the_whole_forward_box(subset):
    """The exact worst case (at a vertex of [0, b]^K) bounds every sampled set's time and equals the
    brute-force maximum over a grid of the box (vertices included); every sampled set is feasible."""
    U = _fig8_maps()[list(subset)]
    box = Box(10e-3)
    bc = box_check(U, box, cone=True)
    assert bc.feasible and bc.cone.all() and bc.vertices.shape == (7, 3)
    g = np.linspace(0.0, 10e-3, 6)
    grid = np.array([axis_time(U, np.array(d))[0] for d in itertools.product(g, g, g)])
    assert np.isfinite(grid).all()
    assert grid.max() == pytest.approx(bc.worst_axis_s, rel=1e-9)  # attained at the maximizing vertex
    assert np.all(grid <= bc.worst_axis_s * (1 + 1e-9))
    sets = target_sets(_space(targets=Targets(paper=False, random_sets=60)))
    t = set_times(U, sets)
    assert np.isfinite(t).all() and np.all(t <= bc.worst_s * (1 + 1e-9))
    # "worst" takes the exact worst case; "first" keeps the first set's time with the box as constraint
    assert set_objective(U, sets, "worst", box)[1] == pytest.approx(bc.worst_s)
    assert set_objective(U, sets, "first", box)[:2] == (0, pytest.approx(t[0]))


def test_box_feasibility_criterion_agrees_with_sampled_sets():
    """Over the 3-subsets of a synthetic library that hold map 4: the box is feasible iff the cone criterion holds
    (every e_i in the cone of the speed columns); a feasible box makes every sampled forward set
    feasible; a sampled set that is infeasible means an infeasible box, and the infeasible vertex,
    as a target set, is infeasible."""
    maps = _fig8_maps()
    box = Box(10e-3)
    sets = target_sets(_space(targets=Targets(paper=False, random_sets=5)))
    n_feasible, n_sampled_infeasible = 0, 0
    for sub in [c for c in itertools.combinations(range(10), 3) if 4 in c]:
        U = maps[list(sub)]
        bc = box_check(U, box, cone=True)
        assert bc.feasible == bool(bc.cone.all()), sub
        if sub[0] == 0:  # the search's fast path (single-robot vertices first) decides the same
            assert box_check(U, box, complete=False).feasible == bc.feasible
        sampled_ok = np.isfinite(set_times(U, sets)).all()
        n_feasible += bc.feasible
        n_sampled_infeasible += not sampled_ok
        assert sampled_ok or not bc.feasible, sub
        if not bc.feasible:
            v = bc.vertices[int(np.flatnonzero(np.isinf(bc.times_s))[0])]
            vs = TargetSet("vertex", np.zeros((3, 3)), np.tile(v[:, None], (1, 3)))
            assert np.isinf(set_times(U, [vs])[0]), sub
    assert n_feasible == 2 and n_sampled_infeasible > 20  # a few random sets find most infeasible boxes
    U = maps[[2, 4, 7]]
    assert set_objective(U, sets, "first", box)[0] == int(np.sum(~np.isfinite(set_times(U, sets)))) + 1


def test_box_mode_checks_signed_vertices():
    f = np.geomspace(0.3, 25.0, 40)
    U = _fig8_maps()[[0, 4, 7]]
    bc = box_check(U, Box(10e-3, "box"), cone=True)
    assert bc.vertices.shape == (8, 3) and bc.cone.shape == (3, 2)
    assert bc.feasible == bool(bc.cone.all())
    # a map that reverses for every robot at its own frequency makes every signed displacement feasible
    bumps = np.vstack([3e-6 * np.exp(-0.5 * (np.log(f / c) / 0.12) ** 2) for c in (0.5, 1.5, 4.5)])
    rev = np.vstack([bumps[i] - 0.5 * 3e-6 * np.exp(-0.5 * (np.log(f / (c * 4)) / 0.12) ** 2)
                     for i, c in enumerate((0.5, 1.5, 4.5))])
    ok = box_check(np.vstack([rev, ]), Box(10e-3, "box"), cone=True)
    forward_only = box_check(bumps, Box(10e-3, "box"), cone=True)
    assert box_check(bumps, Box(10e-3), cone=True).feasible and not forward_only.feasible
    assert ok.feasible == bool(ok.cone.all())


def test_co_design_with_the_exact_box_finds_the_best_all_feasible_set():
    """The pairwise screen keeps the only two box-feasible triples of the synthetic library, and the
    search returns the better one (brute force over every assignment), feasible over the whole box."""
    maps = _fig8_maps()
    box = Box(10e-3)
    sets = target_sets(_space(targets=Targets(random_sets=2)))
    ranked: list = []
    S, J = choose_subset(maps, range(10), 3, sets, "first", n_screen=5, box=box, ranked=ranked)
    assert sorted(S) in ([0, 4, 7], [1, 4, 7])
    brute = min(set_objective(maps[list(p)], sets, "first", box)[2]
                for c in ((0, 4, 7), (1, 4, 7)) for p in itertools.permutations(c))
    assert J == pytest.approx(brute, rel=1e-9) and J < 1e9
    assert box_check(maps[S], box).feasible
    assert sum(Jv < 1e9 for Jv, _ in ranked) == 2  # only the two feasible triples score without a penalty


def test_axis_time_skips_a_frequency_with_an_unknown_speed():
    """A NaN speed (no error-controlled steady state at that frequency) drops that frequency from the
    LP, as the planner's stack_speed_maps does, instead of failing the whole study."""
    maps = _fig8_maps()[[0, 4, 7]]
    e = np.array([3e-3, 1e-3, 2e-3])
    holed = maps.copy()
    holed[1, 5] = np.nan
    assert axis_time(holed, e) == pytest.approx(axis_time(np.delete(maps, 5, axis=1), e), rel=1e-12)
    assert box_check(holed, Box(10e-3)).times_s == pytest.approx(box_check(np.delete(maps, 5, axis=1), Box(10e-3)).times_s)
    assert axis_time(np.full((3, 4), np.nan), e)[0] == math.inf


@pytest.mark.slow  # two refinements on a synthetic library (~25 s)
def test_scatter_aware_refinement_scores_the_margin_and_never_loses_it(tmp_path):
    """search.refine_scatter: each candidate is re-planned at the scatter corners (here +-30 % in tau_d,
    which the synthetic speed depends on); its objective is the nominal one plus 1e7 s per lost
    combination, and the refined set loses no more combinations than the set it started from."""
    from paddlebot.design.coset import space_box
    from paddlebot.design.refine import refine_set
    from paddlebot.design.scatter import SEARCH_MIXES, combos_lost, corner_rows, scatter_check
    from paddlebot.design.scatter import scatter_combos as _combos
    from paddlebot.design.space import Scatter

    space = _space(scatter=Scatter(relative=0.3, parameters=("disk.time_constant_s",), objective="feasibility"),
                   search=Search(library_size=12, refine_maxiter=2, refine_popsize=3, refine_scatter=True, search_sets=3))
    kw = dict(client="serial", cache_dir=tmp_path, point_fn=SyntheticPoint())
    lib = evaluate_designs(space, [space.decode(u) for u in np.random.default_rng(3).random((12, len(VARY)))], **kw)
    sets = target_sets(space, 3)
    S, _ = choose_subset(lib.U, list(np.flatnonzero(lib.valid)), 3, sets, "worst", n_screen=10)
    start = [lib.values[i] for i in S]
    combos = _combos(2, 3, space.search.seed, SEARCH_MIXES)
    box = space_box(space)  # the whole distribution, as the search's constraint (targets.exact)
    lost0 = combos_lost(corner_rows(space, start, **kw), combos, sets, box)
    values, U, J = refine_set(space, start, lib.U[S], sets, **kw)
    lost = combos_lost(corner_rows(space, values, **kw), combos, sets, box)
    assert J == pytest.approx(set_objective(U, sets, space.objective, box)[2] + 1e7 * lost, rel=1e-12)
    assert lost <= lost0
    J0 = set_objective(lib.U[S], sets, space.objective, box)[2] + 1e7 * lost0
    assert J <= J0
    assert lost == 0 < lost0  # on these maps the margin is found (the start loses 4 combinations)
    # the same combinations as the scatter check the search uses for its margin
    assert scatter_check(space, values, sets, n_random=SEARCH_MIXES, **kw).holds
    plain = space.model_copy(update={"search": space.search.model_copy(update={"refine_scatter": False})})
    v_plain = refine_set(plain, start, lib.U[S], sets, **kw)[0]
    assert combos_lost(corner_rows(space, v_plain, **kw), combos, sets, box) > 0  # the nominal objective alone loses it


def test_a_final_map_without_a_speed_at_one_frequency_still_plans(tmp_path):
    """The final (error-controlled) maps can fail where the coarse search maps did not: the study then
    drops that frequency, as the planner does, and says so (it raised a linprog ValueError before)."""
    space = _space(n_robots=2, search=Search(library_size=8, single_popsize=2, single_maxiter=1, refine_maxiter=0,
                                             search_sets=2, candidates=5, scatter_candidates=0))
    f_bad = float(space.drive.frequencies()[2])
    lines: list[str] = []
    res = run_design(space, tmp_path / "out", client="serial", cache_dir=tmp_path / "c", point_fn=SyntheticPoint(),
                     final_point_fn=SyntheticPoint(fail_when={"field.frequency_Hz": [f_bad]}), verify=False,
                     log=lines.append)
    assert np.isnan(res["final"].U[:, 2]).all() and np.isfinite(np.delete(res["final"].U, 2, axis=1)).all()
    assert res["box"] is not None and math.isfinite(res["objective_time_s"])
    assert any("no error-controlled speed at" in m and f"{f_bad:.3g}" in m for m in lines)


@pytest.mark.slow  # three design runs (~25 s)
def test_a_refined_state_invalid_on_the_final_maps_is_not_kept(tmp_path):
    """The refinement's last state is kept only when its designs are valid on the final
    (error-controlled) maps too; when the final solve fails for one of them, the run goes back to
    the last state that is (here the one before), and says why."""
    space = _space(n_robots=2, search=Search(library_size=8, single_popsize=2, single_maxiter=1, refine_maxiter=2,
                                             refine_popsize=2, search_sets=2, candidates=5, scatter_candidates=0))
    kw = dict(client="serial", point_fn=SyntheticPoint(), verify=False)
    first = run_design(space, tmp_path / "o1", cache_dir=tmp_path / "c1", final_point_fn=SyntheticPoint(), **kw)
    assert first["margin"]["refined_steps"] >= 2
    radius = first["values"][1]["disk.radius_m"]  # the last refinement step moved robot 2
    assert radius != first["library"].values[first["chosen"][1]]["disk.radius_m"]
    lines: list[str] = []
    second = run_design(space, tmp_path / "o2", cache_dir=tmp_path / "c2", log=lines.append,
                        final_point_fn=SyntheticPoint(fail_when={"robot.disk.radius_m": [radius]}), **kw)
    assert second["final"].valid.all()
    assert second["values"] != first["values"]
    assert second["margin"]["refined_steps"] < first["margin"]["refined_steps"]
    assert any("not valid on the final maps" in m for m in lines)
    # every final solve fails: the study still completes, says so, and draws no speed-map figure
    lines.clear()
    third = run_design(space, tmp_path / "o3", cache_dir=tmp_path / "c3", log=lines.append,
                       final_point_fn=SyntheticPoint(fail_when={"field.amplitude_T": [space.drive.amplitude_T]}), **kw)
    assert not third["final"].valid.any() and not third["plan"]["feasible"]
    assert "speed_maps_png" not in third["files"] and not (tmp_path / "o3" / "speed_maps.png").exists()
    assert any("kept the unrefined set" in m for m in lines)


def test_the_final_map_refinement_keeps_the_margin_on_the_final_maps(tmp_path):
    """search.refine_final: a pass on the error-controlled maps with the scatter margin (on those
    maps, the report's 24 combinations) in its objective; what it keeps holds in the final report,
    which re-plans on the final maps too. The synthetic final maps differ from the search maps (a
    speed offset proportional to the link count), so the two stages see different objectives."""
    from paddlebot.design.space import Scatter

    space = _space(n_robots=2, scatter=Scatter(relative=0.3, parameters=("disk.time_constant_s",)),
                   search=Search(library_size=8, single_popsize=2, single_maxiter=1, refine_maxiter=2, refine_popsize=2,
                                 search_sets=2, candidates=5, scatter_candidates=4, refine_final=1))
    res = run_design(space, tmp_path / "o", client="serial", cache_dir=tmp_path / "c", point_fn=SyntheticPoint(),
                     final_point_fn=SyntheticPoint(), verify=False)
    mg = res["margin"]
    assert mg["final_steps"] >= 1  # the final maps' objective differs, so the pass improves on the first stage's set
    assert res["scatter"].holds and res["scatter"].box_lost == 0  # what it keeps holds in the final report
    assert res["final"].valid.all()


def test_a_design_cache_of_another_model_revision_is_recomputed_not_an_error(tmp_path, monkeypatch):
    """The library's stores are a cache: after a MODEL_REVISION bump a re-run must compute afresh
    (seen: StoreMismatchError, 'made by paddlebot 0.1.0+m8, this is 0.1.0+m9', from a cache the user
    never named), and the old revision's store stays as it was."""
    import paddlebot.design.evaluate as evaluate
    import paddlebot.studies.store as store

    space = _space()
    designs = [{"disk.time_constant_s": 0.25}]
    first = evaluate_designs(space, designs, client="serial", cache_dir=tmp_path, point_fn=SyntheticPoint())
    monkeypatch.setattr(evaluate, "VERSION_STAMP", "0.1.0+m999")
    monkeypatch.setattr(store, "VERSION_STAMP", "0.1.0+m999")
    second = evaluate_designs(space, designs, client="serial", cache_dir=tmp_path, point_fn=SyntheticPoint())
    np.testing.assert_array_equal(first.U, second.U)
    assert len(list((tmp_path / "designs").glob("*.zarr"))) == 2


def test_a_set_infeasible_on_the_final_maps_gives_way_to_the_next_feasible_subset(tmp_path):
    """The search's coarse maps can make a set look feasible that the error-controlled maps do not
    (seen: the example with library seed 1, the paper's targets infeasible on the final maps). Here
    one chosen design's final solve fails, so the chosen set has no final map: the run takes the
    best planned subset that is feasible on the final maps instead, and says so; a final-map pass
    never keeps a state infeasible at nominal (its margin would hold vacuously)."""
    space = _space(n_robots=2, search=Search(library_size=8, single_popsize=2, single_maxiter=1, refine_maxiter=0,
                                             refine_popsize=2, search_sets=2, candidates=8, scatter_candidates=0))
    kw = dict(client="serial", point_fn=SyntheticPoint(), verify=False)
    first = run_design(space, tmp_path / "o1", cache_dir=tmp_path / "c1", final_point_fn=SyntheticPoint(), **kw)
    assert first["plan"]["feasible"] and "final_fallback" not in first["margin"]
    radius = first["values"][0]["disk.radius_m"]
    lines: list[str] = []
    second = run_design(space, tmp_path / "o2", cache_dir=tmp_path / "c2", log=lines.append,
                        final_point_fn=SyntheticPoint(fail_when={"robot.disk.radius_m": [radius]}), **kw)
    assert second["margin"]["final_fallback"] >= 1 and any("replaces it (unrefined)" in m for m in lines)
    assert second["final"].valid.all() and second["plan"]["feasible"]
    assert all(v["disk.radius_m"] != radius for v in second["values"])
    assert "is the first feasible there" in (tmp_path / "o2" / "design.md").read_text()


def test_the_scatter_risk_prefers_a_set_that_separates_on_large_differences():
    """scatter.objective = "worst": a set whose maps differ by 2 % (scaled to plan the paper's targets
    faster at nominal) against one whose maps differ by O(1), each robot's map perturbed by +-10 % of
    itself with a shape (as scatter in E, M, tau_d reshapes it). The nominal objective prefers the
    first (13.0 h against 15.3 h); the worst combination takes it to 45 h (3.5x) and the second to
    16 h (1.07x), so the nominal + worst objective prefers the second; "feasibility" adds nothing
    (no combination is lost)."""
    from paddlebot.design.coset import PAPER_STARTS_MM, PAPER_TARGETS_MM, TargetSet
    from paddlebot.design.scatter import combo_risk, risk_objective, scatter_combos
    from paddlebot.design.space import Scatter

    f = np.linspace(0.0, 1.0, 6)
    shape = np.cos(2 * np.pi * f)
    small = 10e-6 * np.vstack([(1 + f) * (1 + 0.02 * np.sin(2 * np.pi * (f + k / 3))) for k in range(3)])
    large = 1e-6 * np.array([[1, 0.1, 0.1, -0.3, 0.2, 0.5], [0.1, 1, 0.2, 0.4, -0.2, 0.3], [0.2, 0.1, 1, 0.1, 0.3, -0.4]])
    sets = [TargetSet("paper Sec 2.5", PAPER_STARTS_MM * 1e-3, PAPER_TARGETS_MM * 1e-3, signed=True)]
    combos = scatter_combos(2, 3, 0, 4)  # both corners for all robots, and 4 seeded mixes
    scored = {}
    for name, U in (("small", small), ("large", large)):
        rows = np.stack([U * (1 - 0.1 * shape), U * (1 + 0.1 * shape)], axis=1)  # (K, corners, F)
        lost, worst = combo_risk(rows, combos, sets, None)
        nominal = float(set_times(U, sets)[0])
        scored[name] = (nominal, lost, worst)
    (n_s, l_s, w_s), (n_l, l_l, w_l) = scored["small"], scored["large"]
    assert l_s == l_l == 0
    assert n_s < 0.9 * n_l  # the nominal objective picks the small differences
    assert w_s / n_s > 3.0 and w_l / n_l < 1.2  # scatter erases the small set's hour, not the large one's
    worst = _space(scatter=Scatter(objective="worst", weight=1.0))
    assert n_l + risk_objective(worst, l_l, w_l) < 0.6 * (n_s + risk_objective(worst, l_s, w_s))
    feas = _space(scatter=Scatter(objective="feasibility"))
    assert risk_objective(feas, l_s, w_s) == risk_objective(feas, l_l, w_l) == 0.0
    assert risk_objective(feas, 2, w_s) == pytest.approx(2e7)  # a lost combination weighs above any plan time



def test_the_shipped_codesigned_plan_request_loads_with_its_robots_from_any_directory(tmp_path, monkeypatch):
    """examples/plans/codesigned_sec25.toml (the example design's seed-0 set): its robot files exist
    (examples/robots/codesigned_sec25_design*.toml) exist, load, and the request validates from another
    working directory (its robot paths are relative to the request file)."""
    from paddlebot.control.openloop.request import load_plan_request

    req = ROOT / "examples" / "plans" / "codesigned_sec25.toml"
    monkeypatch.chdir(tmp_path)
    rq, configs = load_plan_request(req)  # validates the request and loads every robot file it names
    assert len(rq.robots) == len(configs) == 3
    for cp in configs:
        assert cp.is_file() and cp.parent == (ROOT / "examples" / "robots").resolve()
        assert cp.name.startswith("codesigned_sec25_design")
    assert rq.planner.directions == "signed-axes" and rq.planner.amplitudes_T is not None


def _band_pass_library(n: int, seed: int) -> np.ndarray:
    """(n, 32) speeds (m/s) of band-pass maps with random peaks, widths, heights and backward offsets."""
    rng = np.random.default_rng(seed)
    f = np.geomspace(1.0, 25.0, 32)
    peak, width, top = rng.uniform(0, 3.3, n), rng.uniform(0.3, 1.0, n), rng.uniform(5e-6, 40e-6, n)
    off = rng.uniform(0, 0.3, n)
    return top[:, None] * (np.exp(-(np.log(f)[None, :] - peak[:, None]) ** 2 / (2 * width[:, None] ** 2)) - off[:, None])


def test_greedy_subset_search_matches_enumeration_and_its_cost_grows_gently():
    """On a 7-design synthetic library the greedy construction and swaps (design/subsets.py) find
    the same best ordered triple as planning every triple in its best order, for the seeded 10-15 mm
    target set with the whole forward box feasible; at 5 of 10 designs it plans fewer sets than the
    C(10, 5) = 252 enumeration would."""
    from paddlebot.design.coset import scale_set

    U = _band_pass_library(10, 0)
    box = Box(10e-3, "forward", signed=True)
    sets = [scale_set(3, (10.0, 15.0), 10.0, 0, True)]
    d = np.linalg.norm(sets[0].displacements_m, axis=1)
    assert np.all(sets[0].displacements_m >= 0) and np.all((d >= 10e-3 - 1e-12) & (d <= 15e-3 + 1e-12))
    S_e, J_e = choose_subset(U, range(7), 3, sets, "first", 200, box=box, method="enumerate")
    S_g, J_g = choose_subset(U, range(7), 3, sets, "first", 10, box=box, method="greedy")
    assert J_e < 1e9 and J_g == pytest.approx(J_e, rel=1e-9) and sorted(S_g) == sorted(S_e)
    hist: list = []
    S5, J5 = choose_subset(U, range(10), 5, [scale_set(5, (10.0, 15.0), 10.0, 0, True)], "first", 10, box=box,
                           history=hist)
    assert len(set(S5)) == 5 and J5 < 1e9  # feasible, and its whole box
    assert len(hist) < math.comb(10, 5) / 4


def test_box_beyond_six_robots_samples_vertices_and_checks_the_cone():
    """Beyond VERTEX_MAX_K robots the box check plans 2K + 1 vertices and takes feasibility from the
    cone criterion: on 7-robot subsets of a synthetic library it agrees with the exact 127-vertex
    check, and its worst vertex is at most the exact worst (a sample of the same vertices)."""
    import paddlebot.design.coset as cs

    U = _band_pass_library(12, 1)
    U[11] = 1.5 * U[0]  # proportional to design 0: a subset with both cannot separate them
    box = Box(10e-3, "forward", signed=True)
    seen = set()
    for S in ([0, 1, 2, 3, 4, 5, 6], [5, 6, 7, 8, 9, 10, 11], [0, 2, 4, 6, 8, 10, 11], [1, 3, 5, 7, 9, 0, 11]):
        quick = box_check(U[S], box)
        assert not quick.exact and len(quick.vertices) == 15
        orig = cs.VERTEX_MAX_K
        try:
            cs.VERTEX_MAX_K = 7
            exact = box_check(U[S], box)
        finally:
            cs.VERTEX_MAX_K = orig
        assert exact.exact and len(exact.vertices) == 127
        assert quick.feasible == exact.feasible
        seen.add(exact.feasible)
        if exact.feasible:
            assert quick.worst_axis_s <= exact.worst_axis_s * (1 + 1e-9)
    assert seen == {True, False}  # both kinds of subset checked
