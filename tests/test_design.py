"""Design for independent control (issue 9): the optimiser, the constraints, co-design, the CLI, resume."""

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
from paddlebot.design.coset import choose_subset, set_objective, target_sets
from paddlebot.design.evaluate import evaluate_designs
from paddlebot.design.report import design_section, run_design
from paddlebot.design.single import fastest_design
from paddlebot.design.space import DesignSpace, Drive, Limits, Search, Targets, load_design_space
from paddlebot.params import load_robot
from paddlebot.speedmap_format import read_speed_map
from paddlebot.testing import SyntheticPoint, synthetic_speed_maps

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
    for name in ("design.md", "speed_maps.png", "history.png", "library.png", "plan_request.toml", "speed_maps.csv"):
        assert (tmp_path / "out1" / name).is_file(), name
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


def test_design_section_reports_beside_the_paper_plan(tmp_path, monkeypatch):
    import paddlebot.design.report as rep

    real = rep.run_design

    def fake(space, out, client=None, **kw):
        small = space.model_copy(update={"vary": VARY, "drive": Drive(frequency_min_Hz=1.0, frequency_max_Hz=10.0,
                                                                      frequency_count=6),
                                         "search": space.search.model_copy(update={"library_size": 16})})
        return real(small, out, client="serial", cache_dir=tmp_path / "c", point_fn=SyntheticPoint(),
                    final_point_fn=SyntheticPoint(), verify=False)

    monkeypatch.setattr(rep, "run_design", fake)
    md, res = design_section(tmp_path, client=None, quick=True)
    assert md.startswith("## Co-designed robots") and "63.3 h" in md
    assert (tmp_path / "design" / "speed_maps.png").is_file()
    assert len(res["robots"]) == 3


def test_a_co_designed_set_is_feasible_and_its_simulated_plan_meets_the_tolerance(tmp_path, monkeypatch):
    """Real physics, coarse: a 2-robot set from a small library, planned along +x/+y/+z and simulated whole."""
    monkeypatch.setenv("PADDLEBOT_CACHE_DIR", str(tmp_path / "cache"))
    space = DesignSpace(n_robots=2, drive=Drive(frequency_min_Hz=1.0, frequency_max_Hz=10.0, frequency_count=8),
                        search=Search(library_size=64, single_popsize=1, single_maxiter=0, refine_maxiter=0,
                                      search_sets=2, candidates=10),
                        targets=Targets(paper=False, random_sets=3, box_mm=0.5))
    res = run_design(space, tmp_path / "out", client="serial", cache_dir=tmp_path / "cache")
    assert res["final"].valid.all()
    p = res["plan"]
    assert p["feasible"], p.get("reason")
    final = p.get("corrected", p)
    assert final["simulated_error_m"].max() <= space.planner.position_tol_m
    assert (tmp_path / "out" / "plan" / "verification.csv").is_file()
