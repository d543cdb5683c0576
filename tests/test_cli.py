"""The command line: simulate writes its figures and dataset; bad input exits with the message."""

from pathlib import Path

from typer.testing import CliRunner

from paddlebot.cli import app

EX = Path(__file__).resolve().parents[1] / "examples"
runner = CliRunner()


def test_simulate_writes_fig3_fig4_and_netcdf(tmp_path):
    res = runner.invoke(app, ["simulate", str(EX / "robots" / "default.toml"), "--frequency", "2", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    assert "mean speed" in res.output and "um/s" in res.output
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["fig3_cycle_default_2Hz.png", "fig4_shapes_default_2Hz.png", "simulation_default_2Hz.nc"]


def test_simulate_rejects_bad_values_with_the_allowed_range(tmp_path):
    res = runner.invoke(app, ["simulate", str(EX / "robots" / "default.toml"), "--field-mT", "-3", "--out", str(tmp_path)])
    assert res.exit_code == 2
    # reported in the unit the user typed (mT), not in the SI value it becomes
    assert "--field-mT = -3 is outside the allowed range [0, 1000] mT" in res.output


def test_sweep_command_resumes_an_interrupted_study(tmp_path):
    import json
    import os

    import pytest
    import xarray as xr

    from paddlebot.simulation import steady_state
    from paddlebot.studies import SweepSpec, run_sweep

    study = tmp_path / "s.toml"
    study.write_text(
        f'[sweep]\nname = "tiny"\nbase = "{(EX / "robots" / "default.toml").as_posix()}"\n'
        '[sweep.axes]\n"field.frequency_Hz" = [2.0, 3.0, 4.0]\n'
    )
    spec = SweepSpec.from_toml(study)
    store = tmp_path / "tiny.zarr"
    points = store / ".sweep" / "points"

    class Interrupt(BaseException):  # like Ctrl-C: not recorded as a failed point
        pass

    def until_4hz(robot, field, settings):
        if field.frequency_Hz == 4.0:
            raise Interrupt
        return steady_state(robot, field, settings)

    with pytest.raises(Interrupt):  # the same study, stopped before its last point
        run_sweep(spec, store=store, client="serial", point_fn=until_4hz, progress=False)
    before = {p.name: p.read_text() for p in points.glob("p*.json")}
    assert sorted(before) == ["p000000000.json", "p000000001.json"]

    res = runner.invoke(app, ["sweep", str(study), "--out", str(tmp_path), "--workers", "1"])
    assert res.exit_code == 0, res.output
    after = {p.name: p.read_text() for p in points.glob("p*.json")}
    assert sorted(after) == ["p000000000.json", "p000000001.json", "p000000002.json"]
    assert all(after[name] == text for name, text in before.items())  # stored points are not recomputed
    assert json.loads(after["p000000002.json"])["pid"] != os.getpid()  # the missing one: by the CLI's worker
    assert "tiny" in res.output and "ok" in res.output

    resumed = xr.open_zarr(store).load()
    uninterrupted = run_sweep(spec, client="serial", progress=False)
    assert (resumed.status == "ok").all()
    xr.testing.assert_equal(resumed.drop_vars("compute_time_s"), uninterrupted.drop_vars("compute_time_s"))


def test_simulate_says_which_defaults_it_used(tmp_path):
    text = (EX / "robots" / "default.toml").read_text()
    robot = tmp_path / "r.toml"
    robot.write_text(text[: text.index("[field]")].replace('drag_law = "paper"\n', ""))  # no [field], no drag law
    res = runner.invoke(app, ["simulate", str(robot), "--frequency", "2", "--out", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    line = next(ln for ln in res.output.splitlines() if ln.startswith("defaults used"))
    assert "body.drag_law = 'paper'" in line and "[field]: the paper's base case" in line


def test_help_imports_no_heavy_library():
    """`paddlebot --help` stays fast: the CLI imports the simulator and the plotting, cluster and
    data libraries only inside the commands that use them."""
    import subprocess
    import sys

    code = ("import sys, paddlebot.cli; heavy = ('numba', 'xarray', 'dask', 'matplotlib', 'plotly', 'scipy'); "
            "print(' '.join(m for m in heavy if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == ""
