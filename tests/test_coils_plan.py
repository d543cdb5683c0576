"""Coil systems in plans (issue 11): `paddlebot coils`, `paddlebot plan` with [coils] for the paper's
robots and the 10 cm triad (realized waves, local amplitudes), limits as one-line errors, exports."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from paddlebot.cli import app
from paddlebot.coils.config import load_coils
from paddlebot.coils.planning import CoilDrive, CoilLimitError, check_phase
from paddlebot.control.openloop.execute import execute
from paddlebot.control.openloop.plan import Phase, Plan
from paddlebot.params import Robot

EX = Path(__file__).resolve().parents[1] / "examples"
runner = CliRunner()


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("PADDLEBOT_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "coils-plan-cache"))


def _request(path: Path, amplitude_T: float = 7e-3, count: int = 16, directions: str = "signed-axes") -> Path:
    robots = "".join(
        f'[[robots]]\nname = "robot{i}"\nconfig = "{(EX / "robots" / f"robot{i}.toml").as_posix()}"\n'
        f"start_mm = {s}\ntarget_mm = {t}\n"
        for i, s, t in ((1, [0.0, 1.0, 0.0], [7.0, 11.0, 15.0]), (2, [1.0, 0.0, 3.0], [3.0, 10.0, 13.0]),
                        (3, [1.0, 3.0, 0.0], [1.0, 5.0, 10.0])))
    path.write_text(
        robots + f'[planner]\ndirections = "{directions}"\nwhole_cycles = true\nposition_tol_m = 10e-6\nmax_phases = 3\n'
        f"amplitude_T = {amplitude_T!r}\n"
        f"[planner.frequencies_Hz]\nmin = 0.3\nmax = 25.0\ncount = {count}\n"
        '[export]\nsample_rate_Hz = 500.0\nwrite_samples = false\n'
        f'[coils]\nconfig = "{(EX / "coils" / "helmholtz_10cm.toml").as_posix()}"\n')
    return path


def test_paper_plan_with_the_10cm_triad_lands_within_tolerance_or_says_which_limit_prevents_it(tmp_path):
    req = _request(tmp_path / "req.toml")
    res = runner.invoke(app, ["plan", str(req), "--out", str(tmp_path / "out"), "--workers", "2"])
    assert res.exit_code == 0, res.output
    out = tmp_path / "out"
    # per-axis realized speed maps, only playable frequencies (the 10 cm z axis stops near 11 Hz at 7 mT)
    zmap = list(csv.DictReader((out / "speed_maps_z.csv").read_text().splitlines()))
    assert max(float(r["frequency_Hz"]) for r in zmap) < 11.3
    # the program as currents and voltages, within the drivers' limits
    rows = list(csv.DictReader((out / "coil_phase_table.csv").read_text().splitlines()))
    assert rows and all(float(r["current_A"]) <= float(r["current_limit_A"]) for r in rows)
    assert all(float(r["peak_voltage_V"]) <= float(r["voltage_limit_V"]) + 1e-9 for r in rows)
    assert all(float(r["rise_ms"]) <= 0.25 * 500.0 / float(r["frequency_Hz"]) * (1 + 1e-9) for r in rows)
    # verified with the realized waves at local amplitudes: met, or the reason is named per robot
    ver = list(csv.DictReader((out / "verification.csv").read_text().splitlines()))
    text = (out / "coils_verification.md").read_text()
    for r in ver:
        line = next(ln for ln in text.splitlines() if ln.startswith(f"| {r['robot']} |"))
        if r["met"] == "yes":
            assert "within the tolerance" in line
        else:
            assert any(k in line for k in ("non-uniformity", "error bound", "switch transients"))
    assert "every phase plays within the drivers'" in text


def test_an_amplitude_beyond_the_drivers_is_one_line_naming_axis_frequency_and_limit(tmp_path):
    req = _request(tmp_path / "req.toml", amplitude_T=30e-3, count=4)
    res = runner.invoke(app, ["plan", str(req), "--out", str(tmp_path / "out"), "--workers", "1"])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.startswith("error: ")]
    assert len(lines) == 1 and "Traceback" not in res.output
    assert "axis x, 0.3 Hz" in lines[0] and "voltage limit of 48 V" in lines[0]


def test_any_direction_with_coils_is_refused(tmp_path):
    req = _request(tmp_path / "req.toml", count=4, directions="any")
    res = runner.invoke(app, ["plan", str(req), "--out", str(tmp_path / "out"), "--workers", "1"])
    assert res.exit_code == 2
    assert "'any'" in [ln for ln in res.output.splitlines() if ln.startswith("error: ")][0]


def test_check_phase_names_the_rise_limit():
    s = load_coils(EX / "coils" / "helmholtz_10cm.toml")
    check_phase(s, Phase(axis="z", frequency_Hz=5.0, n_cycles=1))
    with pytest.raises(CoilLimitError, match=r"axis -z, 20 Hz: 7 mT takes .* ms to reach 95%"):
        check_phase(s, Phase(axis="-z", frequency_Hz=20.0, n_cycles=1))


def test_execute_feels_the_field_fn_and_local_amplitude():
    s = load_coils(EX / "coils" / "helmholtz_5cm.toml")
    plan = Plan(phases=[Phase(axis="x", frequency_Hz=2.0, n_cycles=3)], robots=["a"])
    starts = np.array([[0.0, 0.0, 0.0]])
    ideal = execute(plan, [Robot(name="a")], starts)
    same = execute(plan, [Robot(name="a")], starts, field_fn=lambda p, pos: p.drive)
    np.testing.assert_array_equal(ideal.final_positions_m, same.final_positions_m)
    d = CoilDrive(s)
    assert d(plan.phases[0], np.zeros(3)).amplitude_T == pytest.approx(7e-3, rel=1e-12)
    far = d(plan.phases[0], np.array([0.0, 0.016, 0.0]))
    assert far.amplitude_T != pytest.approx(7e-3, rel=1e-4)  # the 5 cm pair at 16 mm off axis
    assert far.amplitude_T / far.driver.tesla_per_amp == pytest.approx(7e-3 / s.centre_T_per_A["x"])  # same current


def test_coils_command_writes_the_field_map_envelope_and_waveforms(tmp_path):
    res = runner.invoke(app, ["coils", str(EX / "coils" / "helmholtz_5cm.toml"), "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    for f in ("field_map.png", "envelope.png", "envelope.csv", "waveforms.png", "coils.md"):
        assert (tmp_path / f).is_file()
    assert "highest f at B0" in (tmp_path / "coils.md").read_text()


def test_coils_command_mistakes_are_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[axes.x]\nradius_m = 0.1\nturns = 10\nresistance_ohm = 1.0\ninductance_H = 0.01\n')
    res = runner.invoke(app, ["coils", str(bad), "--out", str(tmp_path / "o")])
    lines = [ln for ln in res.output.splitlines() if ln.startswith("error: ")]
    assert res.exit_code == 2 and len(lines) == 1 and "axes.y" in lines[0] and str(bad) in lines[0]
