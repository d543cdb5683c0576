"""The closed loop under a coil system: realized waves at local amplitudes in the plant,
the envelope in the controller, the [coils] section of a request. Coarse model (tests/test_closed_loop.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from paddlebot.coils.config import AXES, load_coils
from paddlebot.coils.planning import CoilLimitError, playable
from paddlebot.configfiles import load_robot
from paddlebot.control.closedloop.coil_loop import LoopCoils
from paddlebot.control.closedloop.montecarlo import (
    Case,
    problem_from_request,
    run_trial,
    trial_seed,
)
from paddlebot.control.closedloop.plant import SimulatedPlant
from paddlebot.control.closedloop.twin import RobotSet
from paddlebot.control.openloop.plan import Phase
from paddlebot.params import Field, SolverSettings
from paddlebot.simulation import steady_state
from paddlebot.studies.speedmap import speed_map

EX = Path(__file__).resolve().parents[1] / "examples"
COARSE = SolverSettings(accuracy="fixed", segments=16, steps_per_stroke=16)
COILS = EX / "coils" / "helmholtz_10cm.toml"


def _request(tmp_path: Path) -> Path:
    """tests/test_closed_loop_cli.py's small request, on the 10 cm triad."""
    r1, r3 = (EX / "robots" / "robot1.toml").as_posix(), (EX / "robots" / "robot3.toml").as_posix()
    req = tmp_path / "small_coils.toml"
    req.write_text(
        f'[[robots]]\nname = "A"\nconfig = "{r1}"\nstart_mm = [0.0, 0.0, 0.0]\ntarget_mm = [0.1, 0.06, 0.0]\n'
        f'[[robots]]\nname = "B"\nconfig = "{r3}"\nstart_mm = [1.0, 0.0, 0.0]\ntarget_mm = [1.05, 0.1, 0.0]\n'
        '[planner]\ndirections = "signed-axes"\nwhole_cycles = true\nposition_tol_m = 10e-6\n'
        '[planner.frequencies_Hz]\nmin = 0.5\nmax = 20.0\ncount = 8\n'
        '[export]\nsample_rate_Hz = 400.0\n'
        f'[coils]\nconfig = "{COILS.as_posix()}"\nlocal_amplitude = true\n'
    )
    return req


@pytest.fixture(scope="module")
def coils():
    return LoopCoils(load_coils(COILS))


@pytest.fixture(scope="module")
def robots():
    return [load_robot(EX / "robots" / "robot3.toml"), load_robot(EX / "robots" / "robot1.toml")]


def test_two_fields_differing_only_in_the_driver_do_not_share_a_cache_entry(coils, robots):
    ideal = Field(frequency_Hz=7.0)
    real = coils.reference_field(7.0, 7e-3)
    assert real.model_dump(exclude={"driver"}) == ideal.model_dump() and real.driver is not None
    rs = RobotSet(robots[:1], COARSE)
    a, b = rs.solved(0, ideal), rs.solved(0, real)
    assert len(rs._orbits) == 2 and a[1].displacement_m != b[1].displacement_m
    assert RobotSet._key(ideal) != RobotSet._key(real)


def test_the_plant_under_coils_moves_the_robots_by_the_realized_maps(coils, robots):
    """Same true robots, same phase: the difference between the coil plant and the ideal plant is
    (U_realized - U_ideal) x duration, U at the robot's local amplitude (robot 2 sits 8 mm off axis)."""
    starts = np.array([[0.0, 0.0, 0.0], [8e-3, 0.0, 0.0]])
    ph = Phase(axis="-z", frequency_Hz=7.0, n_cycles=14000)  # 2000 s, within every axis's envelope
    moved = {}
    for name, c in (("ideal", None), ("coils", coils)):
        plant = SimulatedPlant(robots, starts, settings=COARSE, coils=c)
        plant.initial()
        plant.apply(ph)
        moved[name] = plant.true_positions_m - starts
    for i, r in enumerate(robots):
        local = coils.true_field(ph, starts[i])
        predicted = -(steady_state(r, local, COARSE).mean_speed_m_s
                      - steady_state(r, Field(frequency_Hz=7.0), COARSE).mean_speed_m_s) * ph.duration_s
        got = moved["coils"][i, 2] - moved["ideal"][i, 2]
        assert abs(predicted) > 4e-6  # the realized wave matters here (robot 3: ~30 %)
        # what is left is the first cycles' transients under the two waves (< 1 um)
        assert abs(got - predicted) <= 0.05 * abs(predicted) + 1e-6, (r.name, got, predicted)
    assert coils.true_field(ph, starts[1]).amplitude_T != coils.true_field(ph, starts[0]).amplitude_T


def test_the_plant_refuses_a_phase_beyond_the_drivers(coils, robots):
    plant = SimulatedPlant(robots, np.zeros((2, 3)), settings=COARSE, coils=coils)
    plant.initial()
    with pytest.raises(CoilLimitError, match="axis \\+z, 20 Hz: .* ms to reach 95%"):
        plant.apply(Phase(axis="z", frequency_Hz=20.0, n_cycles=10))


@pytest.fixture(scope="module")
def problem(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("coil_loop")
    cache = tmp / "cache"
    pb = problem_from_request(_request(tmp), lambda cp, f, field=None: speed_map(
        load_robot(cp), f, field=field, settings=COARSE, client="serial", cache_dir=cache), oracle_frequencies=0)
    pb.solver = COARSE
    return pb


def test_a_request_with_coils_sets_up_the_envelope_and_realized_maps(problem):
    f_all = np.geomspace(0.5, 20.0, 8)
    ok = problem.coils.playable(f_all, 7e-3)
    assert 0 < ok.sum() < ok.size  # the 10 cm triad's z axis plays up to ~11 Hz at 7 mT
    np.testing.assert_allclose(problem.maps[0].frequency.values, f_all[ok])
    assert problem.coils.axis == "y"  # the median L/R
    assert "helmholtz-10cm" in problem.notes[0] and "dropped" in problem.notes[0]
    assert all(p.frequency_Hz <= f_all[ok].max() for p in problem.nominal_plan.plan.phases)


CASE = Case("scatter 10 %", 0.1)


@pytest.fixture(scope="module")
def trial(problem):
    return run_trial(problem, CASE, trial_seed(0, 0, 0), keep=True)


def test_a_short_closed_loop_under_coils_ends_within_tolerance_inside_the_envelope(problem, trial):
    res = trial
    assert res["status"] == "converged"
    assert np.all(res["closed_error"] <= problem.controller.tolerance_m), res["closed_error"]
    played = res["plant"].phases
    assert played
    for ph in played:  # every chunk is one every axis's driver plays (the plant would have refused it)
        assert all(playable(problem.coils.system, a, np.array([ph.frequency_Hz]), ph.amplitude_T)[0] for a in AXES)
    assert max(res["dataset"].frequency.values) <= problem.maps[0].frequency.values.max()


def test_control_command_with_coils_says_the_coil_system_and_envelope(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    from paddlebot.cli import app
    from paddlebot.control.closedloop.plant import ReplayPlant

    monkeypatch.setenv("PADDLEBOT_CACHE_DIR", str(tmp_path / "cache"))
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["control", str(_request(tmp_path)), "--trials", "1", "--scatter", "0.1",
                                   "--oracle-frequencies", "0", "--serial", "--out", str(out)])
    assert res.exit_code == 0, res.output
    md = (out / "control.md").read_text()
    assert "Coil system helmholtz-10cm" in md and "Envelope at 7 mT" in md and "6 of 8 grid frequencies" in md
    assert "| scatter 10% | closed | 100% |" in md
    log = out / "example_log"
    rows = (log / "coil_phase_table.csv").read_text().splitlines()
    replay = ReplayPlant(log / "phase_table.csv", log / "positions.csv")  # the lab files stay the ideal table
    assert len(rows) == len(replay.logged) + 1 and rows[0].startswith("index,axis,sign,frequency_Hz")


def test_a_coil_run_replays_from_its_lab_files(problem, trial, tmp_path):
    """The phase table stays the ideal command: the replay makes the same decisions."""
    from dataclasses import replace

    from paddlebot.control.closedloop.controller import run_closed_loop
    from paddlebot.control.closedloop.plant import ReplayPlant

    files = trial["plant"].write_log(tmp_path)
    controller = replace(problem.controller, noise_m=CASE.noise_m)  # as run_trial
    again = run_closed_loop(ReplayPlant(files["phase_table"], files["positions"]), problem.robots, problem.maps,
                            problem.targets_m, controller, solver=COARSE, twin_field=problem.coils.centre_field)
    assert again.executed.phases == trial["result"].executed.phases and again.status == trial["status"]
    np.testing.assert_array_equal(again.dataset.estimate.values, trial["dataset"].estimate.values)


def test_a_lab_session_under_coils_commands_currents_the_drivers_make(problem, tmp_path):
    """`paddlebot lab` on a [coils] request: each play command carries the axis's current and peak
    voltage (control.openloop.coil_export), within the driver's limits; the session converges."""
    import time

    from paddlebot.lab.serve import SimulationOptions, build_lab

    lab = build_lab(tmp_path / "unused.toml", tmp_path / "log", problem=problem,
                    simulate=SimulationOptions(scatter=0.1, speedup=0, seed=1))
    lab.start()
    seen = []
    deadline = time.monotonic() + 120
    while not lab.session.over and time.monotonic() < deadline:
        cmd = lab.session.command()
        if cmd["command"] == "play" and (not seen or seen[-1]["index"] != cmd["index"]):
            seen.append(cmd)
        time.sleep(0.001)
    assert lab.session.wait(120) and lab.session.status == "converged", lab.session.state()
    assert seen
    for cmd in seen:
        c = cmd["coils"]
        assert c["axis"] == cmd["axis"][-1] and c["sign"] == (-1 if cmd["axis"].startswith("-") else 1)
        driver = problem.coils.system.driver(c["axis"])
        assert 0 < c["current_A"] <= c["current_limit_A"] and 0 < c["peak_voltage_V"] <= c["voltage_limit_V"] + 1e-9
        assert c["current_A"] == pytest.approx(cmd["amplitude_T"] / driver.tesla_per_amp, rel=1e-12)
    lab.session.close()
