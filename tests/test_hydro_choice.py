"""The hydrodynamic model of a robot file's [hydrodynamics] reaches every command: each command
refuses what it cannot run in one line, prints the model it runs, and keys its caches on it.

The commands' heavy jobs are replaced by a stub that records what it was given and stops the
command (the physics of each model is tested on its own); the caches' keys are computed by the
functions the commands use.
"""

from __future__ import annotations

import contextlib
import socket
from pathlib import Path
from types import SimpleNamespace

import pytest
from typer.testing import CliRunner

from paddlebot import simulation
from paddlebot.cli import app
from paddlebot.errors import ConfigError
from paddlebot.params import Hydrodynamics, Robot, set_dotted

EX = Path(__file__).resolve().parents[1] / "examples"
runner = CliRunner()
CAL = '\n[hydrodynamics]\nmodel = "calibrated"\n'
WALL = '\n[hydrodynamics]\nmodel = "calibrated"\nwall_height_m = 250e-6\n'
REF = '\n[hydrodynamics]\nmodel = "stokeslet"\n'


class Stop(ConfigError, simulation.SimulationError):
    """Raised by the stubbed job: the command ends in its one-line error after printing the model."""


@pytest.fixture
def files(tmp_path: Path) -> dict[str, Path]:
    """Robot files (rft / calibrated / calibrated at a wall / stokeslet), a plan request, a study and a
    design space on each."""
    out = {}
    for tag, extra in (("rft", ""), ("cal", CAL), ("wall", WALL), ("ref", REF)):
        d = tmp_path / tag
        (d / "robots").mkdir(parents=True)
        for name in ("robot1", "robot2", "robot3"):
            (d / "robots" / f"{name}.toml").write_text((EX / "robots" / f"{name}.toml").read_text() + extra)
        (d / "robots" / "default.toml").write_text((EX / "robots" / "default.toml").read_text() + extra)
        (d / "plans").mkdir()
        (d / "plans" / "p.toml").write_text((EX / "plans" / "paper_sec25.toml").read_text())
        (d / "s.toml").write_text(f'[sweep]\nname = "s"\nbase = "robots/default.toml"\n'
                                  '[sweep.axes]\n"field.frequency_Hz" = [1.0, 2.0]\n')
        text = (EX / "design" / "paper_targets.toml").read_text()
        (d / "plans" / "d.toml").write_text(text.replace("../robots/default.toml", "../robots/default.toml"))
        out[tag] = d
    return out


@pytest.fixture
def available(monkeypatch: pytest.MonkeyPatch) -> None:
    """This build's solver as if it ran every model (the commands' side only)."""
    monkeypatch.setattr(simulation, "HYDRO_MODELS", ("rft", "calibrated", "stokeslet"), raising=False)


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _stub(seen: list, command: str):
    def job(*args, **kwargs):
        seen.append((args, kwargs))
        if command == "simulate":  # it prints the model in its result's table: a result of the robot's
            st = simulation.SteadyState(1e-6, 1e-9, 8, 8, 60.0, 30.0, 90.0, 5.0, 85.0, 0.0, 0.0, 2, "shooting", 1e-6)
            return SimpleNamespace(robot=args[0], result=SimpleNamespace(steady=st), files=[])
        raise Stop("stub: stopped before computing")
    return job


#: command -> (the module attribute its job is, the CLI arguments for a case directory d)
COMMANDS = {
    "simulate": ("paddlebot.workflows.simulate.simulate_robot", lambda d: ["simulate", str(d / "robots" / "default.toml"),
                                                                        "--out", str(d / "o")]),
    "sweep": ("paddlebot.studies.sweep.run_sweep", lambda d: ["sweep", str(d / "s.toml"), "--out", str(d / "o")]),
    "plan": ("paddlebot.workflows.plan.plan_and_verify", lambda d: ["plan", str(d / "plans" / "p.toml"),
                                                                    "--out", str(d / "o")]),
    "control": ("paddlebot.workflows.closed_loop.run_control_request",
                lambda d: ["control", str(d / "plans" / "p.toml"), "--serial", "--out", str(d / "o")]),
    "lab": ("paddlebot.lab.serve.build_lab", lambda d: ["lab", str(d / "plans" / "p.toml"), "--log", str(d / "lab"),
                                                       "--port", str(_free_port())]),
    "design": ("paddlebot.workflows.design.run_design", lambda d: ["design", str(d / "plans" / "d.toml"),
                                                                   "--out", str(d / "o")]),
}


@pytest.mark.parametrize("command", list(COMMANDS))
def test_each_command_prints_keys_and_refuses_the_files_model(command, files, monkeypatch):
    """One per command: a model the build lacks is refused in one line before any work; a model it
    runs is printed and keys the caches (rft, calibrated, calibrated at a wall); what the model
    cannot do for the command (a time series, many points of the reference) is refused in one line,
    with the reference's cost."""
    from paddlebot.physics import calibrated
    from paddlebot.workflows import hydro

    target, args = COMMANDS[command]
    seen: list = []
    monkeypatch.setattr("paddlebot.cluster.dask_client", lambda *a, **k: contextlib.nullcontext())  # no cluster
    monkeypatch.setattr(target, _stub(seen, command))
    monkeypatch.setattr(calibrated, "residual", lambda *a, **k: 0.1)  # a fitted calibration file
    # not implemented in this build: refused in one line, nothing run
    monkeypatch.setattr(simulation, "HYDRO_MODELS", ("rft",))
    res = runner.invoke(app, args(files["cal"]))
    assert res.exit_code == 2 and not seen, res.output
    line = res.output.strip()
    assert "\n" not in line and "model = 'calibrated'" in line and "does not implement it yet" in line
    # a model that runs here: the printed model and the cache key follow the file's
    monkeypatch.setattr(simulation, "HYDRO_MODELS", ("rft", "calibrated", "stokeslet"))
    offers = hydro._OFFERS
    monkeypatch.setattr(hydro, "_OFFERS", {m: offers["rft"] for m in offers})  # as if every model did everything
    for tag, label in (("rft", "hydrodynamics: rft"), ("cal", "hydrodynamics: calibrated"),
                       ("wall", "hydrodynamics: calibrated (wall at 250 um)")):
        res = runner.invoke(app, args(files[tag]))
        if command == "simulate":
            row = [ln for ln in res.output.splitlines() if "hydrodynamics" in ln]
            assert res.exit_code == 0 and len(row) == 1 and label.removeprefix("hydrodynamics: ") + " " in row[0]
            continue
        assert res.exit_code == 2 and "stub: stopped before computing" in res.output, res.output
        if command == "sweep" and tag == "rft":  # the default is named in the summary only (not run here)
            assert "hydrodynamics" not in res.output, res.output
        else:
            assert label + "\n" in res.output, res.output
    assert len(seen) == 3
    keys = [_cache_key(command, args_) for args_, _ in seen]  # what the job was given keys its caches
    assert len(set(keys)) == 3, keys
    # what each model really offers: the reference one steady point at a time, calibrated steady speeds
    monkeypatch.setattr(hydro, "_OFFERS", offers)
    res = runner.invoke(app, args(files["ref"]))
    if command == "sweep":
        assert "hydrodynamics: stokeslet" in res.output and "of CPU per point" in res.output and len(seen) == 4
    else:
        line = res.output.strip()
        assert res.exit_code == 2 and "\n" not in line and "model = 'stokeslet'" in line and len(seen) == 3
        assert ("of CPU each" in line and " in all" in line) if command != "simulate" else "time series" in line
    res = runner.invoke(app, args(files["cal"]))
    if command == "sweep":
        assert "hydrodynamics: calibrated" in res.output and len(seen) == 5
        return
    line = res.output.strip()
    assert res.exit_code == 2 and "\n" not in line and "marches time series" in line, res.output
    assert ("--no-verify" in line) == (command in ("plan", "design"))
    if command in ("plan", "design"):
        res = runner.invoke(app, args(files["cal"]) + ["--no-verify"])
        assert "hydrodynamics: calibrated\n" in res.output and "stub: stopped" in res.output, res.output


def _cache_key(command: str, args: tuple) -> str:
    """The key of the cache the stubbed job would have used, from what it was given: the netCDF's
    robot record (simulate), the store's identity (sweep), the robots' speed-map keys (the rest)."""
    import json

    from paddlebot.control.openloop.request import load_plan_request, request_robots
    from paddlebot.studies.speedmap import speed_map_key

    if command == "simulate":
        return json.dumps(args[0].model_dump())
    if command == "sweep":
        return args[0].config_hash()
    if command == "design":
        return speed_map_key(args[0].robot, args[0].drive.frequencies())
    return " ".join(speed_map_key(r, [1.0]) for r in request_robots(*load_plan_request(args[0])))


def _robot(tag: str) -> Robot:
    h = {"rft": Hydrodynamics(), "cal": Hydrodynamics(model="calibrated"),
         "wall": Hydrodynamics(model="calibrated", wall_height_m=250e-6),
         "ref": Hydrodynamics(model="stokeslet")}[tag]
    return Robot(hydrodynamics=h)


def test_the_default_model_leaves_every_key_as_it_was():
    """rft in unbounded fluid dumps as a robot did before the choice existed (every stored key and
    cache stays valid); any other choice is in the dump and loads back."""
    assert "hydrodynamics" not in Robot().model_dump() and "hydrodynamics" not in Robot().model_dump(mode="json")
    for tag in ("cal", "wall", "ref"):
        r = _robot(tag)
        assert r.model_dump(mode="json")["hydrodynamics"]["model"] == r.hydrodynamics.model
        assert Robot.model_validate(r.model_dump()) == r
    assert set_dotted(_robot("wall"), "cilium.length_m", 50e-6).hydrodynamics == _robot("wall").hydrodynamics


def test_speed_map_keys_follow_the_model():
    """plan, control, lab, design and reproduce read speed maps through this key."""
    from paddlebot.studies.speedmap import speed_map_key

    keys = {tag: speed_map_key(_robot(tag), [1.0, 2.0]) for tag in ("rft", "cal", "wall", "ref")}
    assert len(set(keys.values())) == 4


def test_sweep_and_design_store_keys_follow_the_model():
    """sweep's store identity (and the design search's library stores, built on it)."""
    from paddlebot.design.evaluate import batch_key
    from paddlebot.studies.spec import SweepSpec

    specs = {tag: SweepSpec(name="s", mode="grid", robot=_robot(tag), axes={"field.frequency_Hz": [1.0, 2.0]})
             for tag in ("rft", "cal", "wall", "ref")}
    assert len({s.config_hash() for s in specs.values()}) == 4
    assert len({batch_key(s) for s in specs.values()}) == 4
    rebuilt = SweepSpec.from_config(specs["wall"].config_dict())
    assert rebuilt.robot.hydrodynamics == _robot("wall").hydrodynamics


def test_a_sweep_over_the_model_itself():
    from paddlebot.studies.spec import SweepSpec

    spec = SweepSpec(name="m", mode="grid", robot=Robot(),
                     axes={"robot.hydrodynamics.model": ["rft", "calibrated"], "field.frequency_Hz": [1.0]})
    models = [Robot.model_validate(spec.point_config(i)["robot"]).hydrodynamics.model for i in range(2)]
    assert models == ["rft", "calibrated"]


def test_hydrodynamics_table_errors_are_one_line(tmp_path):
    from paddlebot.configfiles import load_robot

    base = (EX / "robots" / "default.toml").read_text()
    cases = {
        '\n[hydrodynamics]\nmodel = "bem"\n': "hydrodynamics.model: Input should be 'rft', 'calibrated' or 'stokeslet'",
        '\n[hydrodynamics]\nmodle = "rft"\n': "hydrodynamics.modle: unknown key; did you mean model?",
        '\n[hydrodynamics]\nmodel = "calibrated"\nwall_height_m = 250\n':
            "hydrodynamics.wall_height_m = 250 is outside the allowed range [1e-07, 0.1] m",
        '\n[hydrodynamics]\nwall_height_m = 250e-6\n': "needs model = 'calibrated' or 'stokeslet'",
        '\n[hydrodynamics]\nmodel = "stokeslet"\nwall_height_m = 150e-6\n': "must exceed the robot's reach",
        '\n[robot.hydrodynamics]\nmodel = "calibrated"\n': "is a top-level table [hydrodynamics]",
    }
    for extra, message in cases.items():
        p = tmp_path / "r.toml"
        p.write_text(base + extra)
        with pytest.raises(ConfigError, match=None) as err:
            load_robot(p)
        assert message in str(err.value) and "\n" not in str(err.value) and str(err.value).startswith(str(p))


def test_calibrated_keys_carry_the_calibration_data(monkeypatch):
    """A new calibration file is a new cache for the calibrated model only."""
    from paddlebot.physics import calibrated
    from paddlebot.studies.spec import SweepSpec
    from paddlebot.studies.speedmap import speed_map_key

    def keys() -> dict:
        return {tag: (speed_map_key(_robot(tag), [1.0]),
                      SweepSpec(name="s", mode="grid", robot=_robot(tag), axes={"field.frequency_Hz": [1.0]}).config_hash())
                for tag in ("rft", "cal", "wall", "ref")}

    before = keys()
    monkeypatch.setattr(calibrated, "CALIBRATION_ID", "another-fit")
    after = keys()
    assert [before[t] == after[t] for t in ("rft", "cal", "wall", "ref")] == [True, False, False, True]
    assert all(a != b for a, b in zip(before["cal"], after["cal"]))


def test_reproduce_runs_the_models_this_build_runs(monkeypatch):
    """The report's wall is valid for every example robot (one body radius of gap, or clear of the
    reach), and its columns are the models the build runs (the reference only on request)."""
    from paddlebot.configfiles import load_robot
    from paddlebot.workflows import hydro_report as hr

    for name in hr.ROBOTS:
        robot = load_robot(EX / "robots" / f"{name}.toml")
        h = hr.wall_height_m(robot)
        assert h >= 2 * robot.body.radius_m
        assert hr._with(robot, "calibrated", True).hydrodynamics.wall_height_m == h
    from paddlebot.physics import calibrated

    monkeypatch.setattr(calibrated, "residual", lambda *a, **k: 0.1)  # a fitted calibration file
    monkeypatch.setattr(simulation, "HYDRO_MODELS", ("rft",), raising=False)
    assert hr._cases(reference=True) == [("rft", False)]
    monkeypatch.setattr(simulation, "HYDRO_MODELS", ("rft", "calibrated", "stokeslet"), raising=False)
    assert hr._cases(reference=False) == [("rft", False), ("calibrated", False), ("calibrated", True)]
    assert hr._cases(reference=True)[-2:] == [("stokeslet", False), ("stokeslet", True)]


def test_the_reference_is_a_steady_state_of_its_own(monkeypatch):
    """steady_state of a robot with model = "stokeslet" is the reference's solve (its speed and
    error, no stroke summary), never RFT's; a model this build does not implement is refused."""
    import math

    from paddlebot.params import Field
    from paddlebot.solver import stokes_robot

    calls = []

    def fake(robot, field, *a, **k):
        calls.append((robot.hydrodynamics, field.frequency_Hz))
        return SimpleNamespace(mean_speed_m_s=4.9e-7, mean_speed_error_m_s=2e-9)

    monkeypatch.setattr(stokes_robot, "stokeslet_steady", fake)
    st = simulation.steady_state(_robot("ref"), Field(frequency_Hz=2.0))
    assert calls == [(_robot("ref").hydrodynamics, 2.0)]
    assert (st.mean_speed_m_s, st.mean_speed_error_m_s, st.method) == (4.9e-7, 2e-9, "stokeslet")
    assert math.isnan(st.tip_swing_deg) and st.displacement_per_cycle_m == pytest.approx(4.9e-7 * 0.5)


def test_the_calibrated_speed_is_rfts_times_the_fitted_factor(monkeypatch):
    """calibrated = the RFT stroke, its speed times the fit's speed factor at this drive, and the fit's
    RMS residual joins the error bar (in quadrature); no fit in the data file: refused."""
    import math

    from paddlebot.params import Field
    from paddlebot.physics import calibrated

    field = Field(frequency_Hz=2.0)
    rft = simulation.steady_state(Robot(), field)
    monkeypatch.setattr(calibrated, "residual", lambda *a, **k: 0.1)
    monkeypatch.setattr(calibrated, "factors", lambda *a, **k: [1.0] * 5)
    monkeypatch.setattr(calibrated, "speed_factor", lambda robot, wall, f: 0.8 if wall is None else 0.7)
    for tag, c in (("cal", 0.8), ("wall", 0.7)):
        st = simulation.steady_state(_robot(tag), field)
        assert st.mean_speed_m_s == pytest.approx(c * rft.mean_speed_m_s, rel=1e-12)
        assert st.mean_speed_error_m_s == pytest.approx(math.hypot(c * rft.mean_speed_error_m_s,
                                                                   0.1 * c * rft.mean_speed_m_s), rel=1e-12)
        assert st.tip_swing_deg == rft.tip_swing_deg
    monkeypatch.setattr(calibrated, "residual", lambda *a, **k: math.nan)
    with pytest.raises(simulation.SimulationError, match="holds no fit"):
        simulation.steady_state(_robot("cal"), field)
