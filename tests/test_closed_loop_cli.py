"""`paddlebot control`: a small request end to end, and user mistakes in one line."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
from typer.testing import CliRunner

from paddlebot.cli import app
from paddlebot.control.closedloop.plant import ReplayPlant

EX = Path(__file__).resolve().parents[1] / "examples"
runner = CliRunner()


def _request(tmp_path: Path, directions: str = "signed-axes") -> Path:
    r1, r3 = (EX / "robots" / "robot1.toml").as_posix(), (EX / "robots" / "robot3.toml").as_posix()
    req = tmp_path / "small.toml"
    req.write_text(
        f'[[robots]]\nname = "A"\nconfig = "{r1}"\nstart_mm = [0.0, 0.0, 0.0]\ntarget_mm = [0.1, 0.06, 0.0]\n'
        f'[[robots]]\nname = "B"\nconfig = "{r3}"\nstart_mm = [1.0, 0.0, 0.0]\ntarget_mm = [1.05, 0.1, 0.0]\n'
        f'[planner]\ndirections = "{directions}"\nwhole_cycles = true\nposition_tol_m = 10e-6\n'
        '[planner.frequencies_Hz]\nmin = 0.5\nmax = 20.0\ncount = 8\n'
        '[export]\nsample_rate_Hz = 400.0\n'
    )
    return req


def test_control_command_writes_the_table_figures_and_logs(tmp_path, monkeypatch):
    monkeypatch.setenv("PADDLEBOT_CACHE_DIR", str(tmp_path / "cache"))
    out = tmp_path / "out"
    res = runner.invoke(app, ["control", str(_request(tmp_path)), "--trials", "1", "--scatter", "0.1",
                              "--oracle-frequencies", "0", "--serial", "--out", str(out)])
    assert res.exit_code == 0, res.output
    rows = list(csv.DictReader((out / "montecarlo.csv").read_text().splitlines()))
    assert {(r["loop"], r["robot"]) for r in rows} == {(lp, r) for lp in ("closed", "open") for r in ("A", "B", "all")}
    closed = next(r for r in rows if r["loop"] == "closed" and r["robot"] == "all")
    # 50-100 um moves with 10 % scatter: the trial ends every robot within the 10 um tolerance
    assert float(closed["all_within_tol"]) == 1.0 and float(closed["max_um"]) <= 10.0
    for name in ("control.md", "trials.csv", "error_vs_time.png", "final_errors.png", "speed_maps_learned.png",
                 "trajectories.png", "trajectories.html", "montecarlo.nc"):
        assert (out / name).stat().st_size > 0, name
    assert "| scatter 10% | closed | 100% |" in (out / "control.md").read_text()
    # the example's logs are the lab protocol's files: the replay plant reads them back
    replay = ReplayPlant(out / "example_log" / "phase_table.csv", out / "example_log" / "positions.csv")
    assert replay.robots == ["A", "B"] and replay.logged and replay.initial().n_frames == 10


@pytest.mark.parametrize("extra, pattern", [
    (["--scatter", "0.1,x"], "--scatter '0.1,x': give coefficients of variation"),
    (["--scatter", "-0.1"], "each coefficient of variation must lie in"),
    (["--trials", "0"], "--trials 0: must be >= 1"),
    (["--noise-um", "-1"], "--noise-um -1: must lie in"),
    (["--frame-rate", "0"], "--frame-rate 0: must lie in"),
])
def test_bad_options_end_in_one_line(tmp_path, extra, pattern):
    res = runner.invoke(app, ["control", str(_request(tmp_path)), "--serial", "--out", str(tmp_path / "o"), *extra])
    assert res.exit_code == 2
    lines = [ln for ln in res.output.splitlines() if ln.startswith("error: ")]
    assert len(lines) == 1 and pattern in lines[0] and "Traceback" not in res.output


def test_requests_the_loop_cannot_play_end_in_one_line(tmp_path):
    res = runner.invoke(app, ["control", str(_request(tmp_path, "any")), "--serial", "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "planner.directions = 'any'" in res.output and "Traceback" not in res.output
    res = runner.invoke(app, ["control", str(tmp_path / "missing.toml"), "--serial", "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "no such file" in res.output


def test_control_computes_speed_maps_at_the_requests_amplitude(tmp_path, monkeypatch):
    """Regression: `paddlebot control` computed the nominal speed maps at 7 mT whatever
    planner.amplitude_T said (the plant played the request's amplitude)."""
    import numpy as np

    import paddlebot.workflows.closed_loop as rcl
    import paddlebot.workflows.plan as wplan
    from paddlebot.control.closedloop.montecarlo import ControlRequestError
    from paddlebot.speedmap_format import make_speed_map

    seen = []

    def fake_map(robot, freqs, field=None, **kw):
        seen.append(field)
        return make_speed_map(robot.name, freqs, 1e-6 * np.ones(len(freqs)))

    def fake_problem(request_path, speed_map_fn, *args, **kw):
        speed_map_fn(Path(EX / "robots" / "robot1.toml"), np.array([1.0, 2.0]))
        raise ControlRequestError("stopped after the maps")

    monkeypatch.setattr(wplan, "speed_map", fake_map)  # what request_speed_map_fn computes with
    monkeypatch.setattr(rcl, "problem_from_request", fake_problem)
    cfg = (EX / "robots" / "robot1.toml").as_posix()
    req = tmp_path / "amp.toml"
    req.write_text(
        f'[[robots]]\nname = "A"\nconfig = "{cfg}"\nstart_mm = [0.0, 0.0, 0.0]\ntarget_mm = [0.05, 0.02, 0.0]\n'
        '[planner]\nwhole_cycles = true\namplitude_T = 12e-3\ndirections = "signed-axes"\n'
        '[planner.frequencies_Hz]\nmin = 0.5\nmax = 5.0\ncount = 4\n')
    res = runner.invoke(app, ["control", str(req), "--out", str(tmp_path / "out"), "--trials", "1", "--serial"])
    assert res.exit_code == 2 and "stopped after the maps" in res.output, res.output
    assert seen and all(f is not None and f.amplitude_T == 12e-3 for f in seen)
