"""`paddlebot plan` as the README shows it: plans, verifies by simulation, reports against the tolerance."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
from typer.testing import CliRunner

from paddlebot.cli import app

EX = Path(__file__).resolve().parents[1] / "examples"
runner = CliRunner()


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    # one cache for this module: the signed and the paper request share their speed maps
    monkeypatch.setenv("PADDLEBOT_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "plan-cli-cache"))


@pytest.mark.slow
def test_readme_plan_command_succeeds_and_reports_against_the_request_tolerance(tmp_path):
    res = runner.invoke(app, ["plan", str(EX / "plans" / "paper_sec25_signed.toml"), "--out", str(tmp_path),
                              "--workers", "2"])
    assert res.exit_code == 0, res.output
    rows = list(csv.DictReader((tmp_path / "verification.csv").read_text().splitlines()))
    assert [r["robot"] for r in rows] == ["robot1", "robot2", "robot3"]
    assert all(float(r["tolerance_um"]) == pytest.approx(10.0) for r in rows)  # the request's position_tol_m
    for r in rows:  # "met" says what the error says
        assert (r["met"] == "yes") == (float(r["error_um"]) <= 10.0)
    summary = (tmp_path / "summary.md").read_text()
    assert "not verified" not in summary and "Verified by simulating the whole plan" in summary
    assert "tolerance (um)" in summary and (tmp_path / "verification.md").is_file()
    assert "request tolerance 10 um" in res.output


@pytest.mark.slow
def test_paper_axes_only_request_is_the_documented_infeasible_case(tmp_path):
    res = runner.invoke(app, ["plan", str(EX / "plans" / "paper_sec25.toml"), "--out", str(tmp_path), "--workers", "2"])
    assert res.exit_code == 2
    line = [ln for ln in res.output.splitlines() if ln.startswith("error: ")]
    assert len(line) == 1 and "along y" in line[0] and "Traceback" not in res.output
    assert "infeasible" in (tmp_path / "summary.md").read_text()


def test_two_robots_sharing_one_config_are_verified_under_their_request_names(tmp_path):
    """Regression: verification used the names inside the robot TOMLs and crashed on 'A'/'B'."""
    cfg = (EX / "robots" / "robot1.toml").as_posix()
    req = tmp_path / "twins.toml"
    req.write_text(
        f'[[robots]]\nname = "A"\nconfig = "{cfg}"\nstart_mm = [0.0, 0.0, 0.0]\ntarget_mm = [0.05, 0.0, 0.0]\n'
        f'[[robots]]\nname = "B"\nconfig = "{cfg}"\nstart_mm = [1.0, 0.0, 0.0]\ntarget_mm = [1.05, 0.0, 0.0]\n'
        '[planner]\nwhole_cycles = true\nposition_tol_m = 20e-6\n'
        '[planner.frequencies_Hz]\nmin = 0.5\nmax = 5.0\ncount = 6\n'
        '[export]\nsample_rate_Hz = 100.0\n'
    )
    from paddlebot.control import PlannerWarning

    with pytest.warns(PlannerWarning, match="nearly proportional"):  # identical robots, by design
        res = runner.invoke(app, ["plan", str(req), "--out", str(tmp_path / "out"), "--workers", "1"])
    assert res.exit_code == 0, res.output
    rows = list(csv.DictReader((tmp_path / "out" / "verification.csv").read_text().splitlines()))
    assert [r["robot"] for r in rows] == ["A", "B"]
    # the same robot under the same program moves the same way: equal simulated errors
    assert float(rows[0]["error_um"]) == pytest.approx(float(rows[1]["error_um"]), abs=1e-6)


def test_plan_computes_speed_maps_at_the_requests_amplitude(tmp_path, monkeypatch):
    """Regression: `paddlebot plan` computed every speed map at 7 mT whatever planner.amplitude_T said."""
    import numpy as np

    import paddlebot.studies.speedmap as sm
    import paddlebot.workflows.plan as wplan
    from paddlebot.configfiles import load_robot
    from paddlebot.params import Field
    from paddlebot.speedmap_format import make_speed_map

    seen = []

    def fake(robot, freqs, field=None, **kw):
        seen.append(field)
        return make_speed_map(robot.name, freqs, 1e-6 * np.ones(len(freqs)))

    monkeypatch.setattr(wplan, "speed_map", fake)  # what request_speed_map_fn computes with
    cfg = (EX / "robots" / "robot1.toml").as_posix()
    req = tmp_path / "amp.toml"
    req.write_text(
        f'[[robots]]\nname = "A"\nconfig = "{cfg}"\nstart_mm = [0.0, 0.0, 0.0]\ntarget_mm = [0.05, 0.02, 0.0]\n'
        '[planner]\nwhole_cycles = true\namplitude_T = 12e-3\nwaveform = "sine"\n'
        '[planner.frequencies_Hz]\nmin = 0.5\nmax = 5.0\ncount = 4\n[export]\nsample_rate_Hz = 100.0\n')
    res = runner.invoke(app, ["plan", str(req), "--out", str(tmp_path / "out"), "--no-verify", "--workers", "1"])
    assert res.exit_code == 0, res.output
    assert seen and all(f.amplitude_T == 12e-3 and f.waveform == "sine" for f in seen)
    # the cache key of a map includes the field's amplitude: 7 mT and 12 mT maps are different stores
    robot, f = load_robot(cfg), np.array([0.5, 5.0])
    assert sm.speed_map_key(robot, f, Field(amplitude_T=12e-3)) != sm.speed_map_key(robot, f, Field(amplitude_T=7e-3))
    assert sm.speed_map_key(robot, f, Field()) == sm.speed_map_key(robot, f, Field(amplitude_T=7e-3))
