"""Sweep engine: spec validation, cluster == serial, failures, store mismatch, kill-and-resume."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from paddlebot._version import VERSION_STAMP
from paddlebot.studies import (
    StoreMismatchError,
    SweepSpec,
    SweepSpecError,
    load_sweep,
    run_sweep,
)
from paddlebot.testing import SyntheticPoint

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_TOML = ROOT / "examples" / "robots" / "default.toml"


@pytest.fixture(scope="module")
def client():
    from paddlebot.cluster import dask_client

    with dask_client(workers=2) as c:
        yield c


def _markers(d: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in d.glob("*.json")]


def _grid_spec(name: str = "g") -> SweepSpec:
    return SweepSpec(
        name=name,
        base=DEFAULT_TOML,
        axes={"robot.disk.radius_m": [5e-6, 15e-6, 25e-6], "field.frequency_Hz": [0.5, 1.0, 2.0]},
    )


def _values(ds: xr.Dataset) -> xr.Dataset:
    return ds.drop_vars("compute_time_s").load()


# ------------------------------------------------------------------------------------------
# spec
# ------------------------------------------------------------------------------------------


def test_spec_points_and_identity():
    spec = _grid_spec()
    assert spec.shape == (3, 3) and spec.n_points == 9 and spec.dims == ("robot.disk.radius_m", "field.frequency_Hz")
    assert spec.point_coords(5) == {"robot.disk.radius_m": 15e-6, "field.frequency_Hz": 2.0}
    cfg = spec.point_config(5)
    assert cfg["robot"]["disk"]["radius_m"] == 15e-6 and cfg["field"]["frequency_Hz"] == 2.0
    assert cfg["robot"]["cilium"]["length_m"] == 60e-6
    lst = SweepSpec(name="l", mode="list", axes={"robot.disk.radius_m": [5e-6, 25e-6], "field.frequency_Hz": [0.5, 3.0]})
    assert lst.shape == (2,) and lst.point_coords(1) == {"robot.disk.radius_m": 25e-6, "field.frequency_Hz": 3.0}
    assert _grid_spec().config_hash() == spec.config_hash() != lst.config_hash()


def test_spec_from_toml(tmp_path):
    study = tmp_path / "studies" / "radius.toml"
    study.parent.mkdir()
    robots = tmp_path / "robots"
    robots.mkdir()
    (robots / "r3.toml").write_text((ROOT / "examples" / "robots" / "robot3.toml").read_text())
    study.write_text(textwrap.dedent("""
        [sweep]
        name = "radius"
        base = "../robots/r3.toml"
        mode = "grid"
        description = "disk radius vs frequency"
        [sweep.axes]
        "robot.disk.radius_m" = [10e-6, 20e-6]
        "field.frequency_Hz" = {start = 0.1, stop = 10.0, num = 3, spacing = "log"}
        [solver]
        segments = 30
        [robot.disk]
        time_constant_s = 0.05
    """))
    spec = SweepSpec.from_toml(study)
    assert spec.axes["field.frequency_Hz"] == pytest.approx([0.1, 1.0, 10.0])
    assert spec.robot.name == "robot3" and spec.robot.cilium.magnetized_length_m == 7.5e-6
    assert spec.robot.disk.time_constant_s == 0.05  # inline table merged over the base
    assert spec.solver.segments == 30
    assert spec.n_points == 6


@pytest.mark.parametrize(
    "kwargs, expected",
    [
        ({"axes": {"robot.disk.radius": [1e-6]}}, r"axis 'robot.disk.radius': unknown parameter.*radius_m"),
        ({"axes": {"disk.radius_m": [1e-6]}}, r"axis 'disk.radius_m': .*must start with robot\., field\. or solver\."),
        ({"axes": {"robot.disk": [1e-6]}}, r"axis 'robot.disk': names a table"),
        ({"axes": {"robot.disk.radius_m": [15e-6, -1.0]}},
         r"point 1 \(robot.disk.radius_m=-1.0\).*robot.disk.radius_m = -1.0 is outside the allowed range"),
        ({"axes": {"field.frequency_Hz": [0.5, 1e9]}}, r"field.frequency_Hz=1000000000.0.*outside the allowed range"),
        ({"axes": {"solver.segments": [10, 12.5]}}, r"solver.segments"),
        ({"axes": {"robot.cilium.length_m": [60e-6, 2e-6]}}, r"point 1 .*magnetized_length_m"),
        ({"axes": {"robot.disk.mode": ["lag", "sideways"]}}, r"robot.disk.mode.*sideways"),
        ({"axes": {"robot.disk.radius_m": [1e-6, 1e-6]}}, r"appears twice"),
        ({"axes": {"robot.disk.radius_m": []}}, r"empty list"),
        ({"axes": {"field.frequency_Hz": {"start": 1, "stop": 2}}}, r"range needs keys start, stop, num"),
        ({"axes": {"field.frequency_Hz": {"start": 0, "stop": 2, "num": 3, "spacing": "log"}}}, r"log spacing"),
        ({"mode": "list", "axes": {"robot.disk.radius_m": [1e-6, 2e-6], "field.frequency_Hz": [1.0]}}, r"equal lengths"),
        ({"axes": {}}, r"at least one axis"),
        ({"base": "/nonexistent/robot.toml", "axes": {"field.frequency_Hz": [1.0]}}, r"not found"),
        ({"axes": {"field.frequency_Hz": [1.0]}, "robot": {"disk": {"radius": 1}}}, r"robot.disk.radius: unknown key"),
    ],
)
def test_spec_errors_are_clear(kwargs, expected):
    with pytest.raises(SweepSpecError, match=expected):
        SweepSpec(name="bad", **kwargs)


def test_spec_toml_errors_name_the_file(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('[sweep]\nname = "s"\n[sweep.axes]\n"field.frequency_Hz" = [0.5, -2.0]\n')
    with pytest.raises(SweepSpecError, match=r"s\.toml.*field\.frequency_Hz=-2\.0.*outside the allowed range"):
        SweepSpec.from_toml(p)
    p.write_text('[sweep]\nname = "s"\n[sweep.axes]\n"field.frequency_Hz" = [1.0]\n[oops]\nx = 1\n')
    with pytest.raises(SweepSpecError, match=r"unknown top-level key.*oops"):
        SweepSpec.from_toml(p)
    p.write_text('[sweep\nname = "s"\n')
    with pytest.raises(SweepSpecError, match=r"^.*s\.toml: invalid TOML: .*line 1, column 7"):
        SweepSpec.from_toml(p)
    with pytest.raises(SweepSpecError, match=r"^.*nope\.toml: no such file$"):
        SweepSpec.from_toml(tmp_path / "nope.toml")


# ------------------------------------------------------------------------------------------
# execution
# ------------------------------------------------------------------------------------------


def test_cluster_equals_serial(client, tmp_path):
    spec = _grid_spec()
    fn = SyntheticPoint(sleep_s=0.02)
    store = tmp_path / "g.zarr"
    ds = run_sweep(spec, store=store, client=client, point_fn=fn, progress=False)
    ref = run_sweep(spec, client="serial", point_fn=fn, progress=False)
    xr.testing.assert_identical(_values(ds).drop_attrs(), _values(ref).drop_attrs())
    assert (ds.status == "ok").all() and ds.sizes == {"robot.disk.radius_m": 3, "field.frequency_Hz": 3}
    # values are really a function of the coordinates (not just equal garbage)
    direct = fn(spec.robot.model_copy(update={"disk": spec.robot.disk.model_copy(update={"radius_m": 25e-6})}),
                spec.field.model_copy(update={"frequency_Hz": 0.5}), spec.solver)
    assert ds.mean_speed.sel({"robot.disk.radius_m": 25e-6, "field.frequency_Hz": 0.5}).item() == direct["mean_speed_m_s"]
    # metadata
    assert ds.mean_speed.attrs["units"] == "m/s" and ds.tip_swing_deg.attrs["units"] == "deg"
    assert ds["robot.disk.radius_m"].attrs["units"] == "m" and ds["field.frequency_Hz"].attrs["units"] == "Hz"
    assert json.loads(ds.attrs["sweep_config"]) == json.loads(json.dumps(spec.config_dict()))
    assert ds.attrs["paddlebot_version"] == VERSION_STAMP and ds.attrs["created"]
    # the store holds one point file per point and the consolidated result
    assert len(list((store / ".sweep" / "points").glob("p*.json"))) == 9
    on_disk = xr.open_zarr(store).load()
    xr.testing.assert_equal(_values(on_disk), _values(ds))
    assert on_disk.status.values.tolist() == ds.status.values.tolist()


def test_scheduler_address_list_mode(client):
    spec = SweepSpec(
        name="lst", mode="list",
        axes={"robot.disk.time_constant_s": [0.02, 0.12, 0.08], "field.frequency_Hz": [0.7, 1.5, 3.0]},
    )
    ds = run_sweep(spec, scheduler=client.scheduler.address, point_fn=SyntheticPoint(), progress=False)
    ref = run_sweep(spec, client="serial", point_fn=SyntheticPoint(), progress=False)
    xr.testing.assert_identical(_values(ds).drop_attrs(), _values(ref).drop_attrs())
    assert ds.mean_speed.dims == ("point",)
    assert ds["field.frequency_Hz"].values.tolist() == [0.7, 1.5, 3.0]


def test_two_sweeps_of_one_name_in_one_batch_keep_their_own_results(client):
    """Dask task keys once came from the sweep's name and point index only: a second sweep of the
    same name got the first one's futures (and results)."""
    from paddlebot.studies.engine import run_batch

    a = SweepSpec(name="same", base=DEFAULT_TOML, axes={"robot.disk.radius_m": [5e-6, 10e-6]})
    b = SweepSpec(name="same", base=DEFAULT_TOML, axes={"robot.disk.radius_m": [20e-6, 25e-6]})
    got = run_batch([(a, None), (b, None)], client=client, point_fn=SyntheticPoint(), progress=False)
    ref = [run_sweep(spec, client="serial", point_fn=SyntheticPoint(), progress=False) for spec in (a, b)]
    for ds, r in zip(got, ref):
        np.testing.assert_array_equal(ds.mean_speed.values, r.mean_speed.values)
    assert not np.array_equal(got[0].mean_speed.values, got[1].mean_speed.values)


def test_failing_points_recorded_and_resume_skips_them(client, tmp_path):
    spec = _grid_spec("fail")
    store = tmp_path / "fail.zarr"
    m1, m2, m3 = (tmp_path / f"m{i}" for i in (1, 2, 3))
    for m in (m1, m2, m3):
        m.mkdir()
    fn = SyntheticPoint(marker_dir=str(m1), fail_when={"field.frequency_Hz": [2.0]})
    ds = run_sweep(spec, store=store, client=client, point_fn=fn, progress=False)
    bad = ds.sel({"field.frequency_Hz": 2.0})
    good = ds.sel({"field.frequency_Hz": [0.5, 1.0]})
    assert (bad.status == "failed").all() and bad.mean_speed.isnull().all() and (bad.periods == -1).all()
    assert all("SyntheticFailure: synthetic failure at field.frequency_Hz=2.0" == e for e in bad.error.values)
    assert (good.status == "ok").all() and good.mean_speed.notnull().all() and (good.error == "").all()
    assert ds.attrs["n_failed"] == 3 and ds.attrs["n_ok"] == 6
    assert len(_markers(m1)) == 9
    # resume: failed points count as done, nothing is recomputed
    again = run_sweep(spec, store=store, client=client, point_fn=SyntheticPoint(marker_dir=str(m2)), progress=False)
    assert _markers(m2) == []
    xr.testing.assert_identical(_values(again).drop_attrs(), _values(ds).drop_attrs())
    # retry_failed recomputes only the failed points
    fixed = run_sweep(spec, store=store, client="serial", point_fn=SyntheticPoint(marker_dir=str(m3)),
                      progress=False, retry_failed=True)
    assert sorted(m["frequency_Hz"] for m in _markers(m3)) == [2.0, 2.0, 2.0]
    assert (fixed.status == "ok").all()
    assert (xr.open_zarr(store).status == "ok").all()


def test_store_mismatch_refused(tmp_path):
    store = tmp_path / "s.zarr"
    spec = SweepSpec(name="s", axes={"field.frequency_Hz": [0.5, 1.0]})
    run_sweep(spec, store=store, client="serial", point_fn=SyntheticPoint(), progress=False)
    other = SweepSpec(name="s", axes={"field.frequency_Hz": [0.5, 1.0]}, robot={"disk": {"radius_m": 20e-6}})
    with pytest.raises(StoreMismatchError, match=r"config differs.*robot.disk.radius_m: store 1.5e-05 vs spec 2e-05"):
        run_sweep(other, store=store, client="serial", point_fn=SyntheticPoint(), progress=False)
    ds = run_sweep(other, store=store, client="serial", point_fn=SyntheticPoint(), progress=False, overwrite=True)
    assert (ds.status == "ok").all() and json.loads(ds.attrs["sweep_config"])["robot"]["disk"]["radius_m"] == 20e-6
    # never take over (or delete) a directory that is not a sweep store
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "precious.txt").write_text("x")
    with pytest.raises(StoreMismatchError, match="not a paddlebot sweep store"):
        run_sweep(spec, store=foreign, client="serial", point_fn=SyntheticPoint(), progress=False, overwrite=True)
    assert (foreign / "precious.txt").exists()


def test_load_partial_store(tmp_path):
    store = tmp_path / "p.zarr"
    spec = SweepSpec(name="p", axes={"field.frequency_Hz": [0.5, 1.0, 2.0]})
    run_sweep(spec, store=store, client="serial", point_fn=SyntheticPoint(), progress=False)
    (store / ".sweep" / "points" / "p000000001.json").unlink()
    (store / ".sweep" / "points" / ".p000000002.json.dead.tmp").write_text("{")  # interrupted write
    part = load_sweep(store)
    assert part.status.values.tolist() == ["ok", "missing", "ok"] and part.attrs["n_missing"] == 1
    full = run_sweep(spec, store=store, client="serial", point_fn=SyntheticPoint(), progress=False)
    assert full.status.values.tolist() == ["ok", "ok", "ok"]
    assert not list((store / ".sweep" / "points").glob("*.tmp"))


def test_sweep_cli_with_scheduler(client, tmp_path, monkeypatch):
    from typer.testing import CliRunner

    import paddlebot.studies.engine as engine
    from paddlebot.cli import app

    study = tmp_path / "cmd.toml"
    study.write_text(f'[sweep]\nname = "cmd"\nbase = "{DEFAULT_TOML}"\n[sweep.axes]\n"field.frequency_Hz" = [0.5, 1.0]\n')
    # the CLI uses the real point function; check the wiring with a scheduler and the default store path
    monkeypatch.setattr(engine, "default_point_fn", SyntheticPoint())
    res = CliRunner().invoke(app, ["sweep", str(study), "--out", str(tmp_path / "out"),
                                   "--scheduler", client.scheduler.address])
    assert res.exit_code == 0, res.output
    ds = load_sweep(tmp_path / "out" / "cmd.zarr")
    assert (ds.status == "ok").all()
    assert "sweep cmd" in res.output and "points" in res.output and "mean_speed" in res.output


# ------------------------------------------------------------------------------------------
# kill and resume
# ------------------------------------------------------------------------------------------

DRIVER = """
import sys
from paddlebot.studies import SweepSpec, run_sweep
from paddlebot.testing import SyntheticPoint

if __name__ == "__main__":
    spec = SweepSpec.from_toml(sys.argv[1])
    run_sweep(spec, store=sys.argv[2], workers=2, progress=False,
              point_fn=SyntheticPoint(sleep_s=0.3, marker_dir=sys.argv[3]))
"""


def _point_of(spec: SweepSpec, marker: dict) -> int:
    for i in range(spec.n_points):
        c = spec.point_coords(i)
        if c["field.frequency_Hz"] == marker["frequency_Hz"] and c["robot.disk.radius_m"] == marker["radius_m"]:
            return i
    raise AssertionError(marker)


def test_kill_and_resume(tmp_path):
    study = tmp_path / "kr.toml"
    study.write_text(textwrap.dedent(f"""
        [sweep]
        name = "kr"
        base = "{DEFAULT_TOML}"
        [sweep.axes]
        "robot.disk.radius_m" = [5e-6, 15e-6, 25e-6]
        "field.frequency_Hz" = [0.5, 1.0, 2.0, 4.0]
    """))
    spec = SweepSpec.from_toml(study)
    n = spec.n_points
    driver = tmp_path / "driver.py"
    driver.write_text(DRIVER)
    store = tmp_path / "kr.zarr"
    m1, m2 = tmp_path / "m1", tmp_path / "m2"
    m1.mkdir()
    m2.mkdir()
    points = store / ".sweep" / "points"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}

    log = tmp_path / "run1.log"
    with open(log, "wb") as fh:
        proc = subprocess.Popen([sys.executable, str(driver), str(study), str(store), str(m1)],
                                start_new_session=True, env=env, stdout=fh, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            if points.is_dir() and len(list(points.glob("p*.json"))) >= 2:
                break
            time.sleep(0.01)
        assert proc.poll() is None, log.read_text()
        os.kill(proc.pid, signal.SIGKILL)  # the driver only, as a crash would
        proc.wait(10)
    finally:
        time.sleep(0.5)
        try:  # then clean up its orphaned worker processes
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    stored1 = {int(p.stem[1:]) for p in points.glob("p*.json")}
    assert 2 <= len(stored1) < n, stored1
    calls1 = [_point_of(spec, m) for m in _markers(m1)]
    assert all(calls1.count(i) == 1 for i in stored1)

    # the same command again, to completion
    out = subprocess.run([sys.executable, str(driver), str(study), str(store), str(m2)],
                         env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    calls2 = [_point_of(spec, m) for m in _markers(m2)]
    assert sorted(calls2) == sorted(set(range(n)) - stored1)  # only the missing ones, each once
    assert len(list(points.glob("p*.json"))) == n

    final = xr.open_zarr(store).load()
    ref = run_sweep(spec, client="serial", point_fn=SyntheticPoint(), progress=False)
    assert (final.status == "ok").all()
    xr.testing.assert_equal(_values(final)[list(ref.data_vars.keys() - {"compute_time_s"})], _values(ref))
    np.testing.assert_array_equal(final.mean_speed.values, ref.mean_speed.values)


def _warning_point(robot, field, settings):
    import warnings

    if field.frequency_Hz < 1.0:
        warnings.warn("the cilium tip leaves (0, 180) deg", RuntimeWarning)
    return SyntheticPoint()(robot, field, settings)


def test_point_warnings_recorded():
    spec = SweepSpec(name="w", axes={"field.frequency_Hz": [0.5, 2.0]})
    ds = run_sweep(spec, client="serial", point_fn=_warning_point, progress=False)
    assert ds.warnings.values.tolist() == ["RuntimeWarning: the cilium tip leaves (0, 180) deg", ""]
    assert (ds.status == "ok").all() and ds.displacement_per_cycle.isnull().all()  # synthetic: not provided


# ------------------------------------------------------------------------------------------
# points whose cilium tip would touch the body
# ------------------------------------------------------------------------------------------


def test_points_whose_tip_touches_the_body_are_marked(tmp_path):
    """A magnetized-length sweep at 0.1 Hz (synthetic stroke: swing = 136.4 deg x (L_m / 2.5 um)^0.3, centred
    on 90 deg): 10 and 20 um swing 207 and 254 deg, past 0 / 180 deg, where the cilium would touch the body.
    They are computed ('ok') but flagged, in the dataset, the store's export and the command's table."""
    from typer.testing import CliRunner

    from paddlebot.cli import app

    lengths = [2.5e-6, 5e-6, 10e-6, 20e-6]
    expected = [False, False, True, True]
    study = tmp_path / "lm.toml"
    study.write_text(f'[sweep]\nname = "lm"\nbase = "{DEFAULT_TOML}"\n[sweep.axes]\n'
                     f'"robot.cilium.magnetized_length_m" = {lengths}\n[field]\nfrequency_Hz = 0.1\n')
    spec = SweepSpec.from_toml(study)
    ds = run_sweep(spec, store=tmp_path / "out" / "lm.zarr", client="serial", point_fn=SyntheticPoint(), progress=False)
    assert (ds.status == "ok").all() and ds.attrs["n_ok"] == 4
    swing = ds.tip_swing_deg.values
    assert np.allclose(swing, [136.4, 167.9, 206.7, 254.5], atol=0.2)  # the synthetic stroke, as the docstring says
    assert ds.tip_contact.values.tolist() == expected
    assert ds.attrs["n_tip_contact"] == 2
    with xr.open_zarr(tmp_path / "out" / "lm.zarr") as on_disk:
        assert on_disk.tip_contact.values.tolist() == expected and on_disk.attrs["n_tip_contact"] == 2
    # every point is done: the command computes nothing and reports the stored flags
    res = CliRunner().invoke(app, ["sweep", str(study), "--out", str(tmp_path / "out")], terminal_width=200)
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    assert any(re.match(r"^│ ok, tip touches body +│ 2 +│$", ln) for ln in lines), res.output  # the summary's count
    status = {ln.split("│")[1].strip(): ln.split("│")[-2].strip() for ln in lines  # the results table (status may wrap)
              if ln.startswith("│ ") and ln.split("│")[1].strip() in ("2.5e-06", "5e-06", "1e-05", "2e-05")}
    assert status == {"2.5e-06": "ok", "5e-06": "ok", "1e-05": "ok, tip", "2e-05": "ok, tip"}, res.output
    warned = [ln for ln in res.output.splitlines() if ln.startswith("warning: ")]
    assert warned == ["warning: 2 of 4 ok points: the cilium tip leaves (0, 180) deg, so it would touch the body; "
                      "contact is not modelled, their numbers are not physical (the store's 'tip_contact' variable)"]


def _wide_stroke(robot, field, settings):
    """SyntheticPoint with a 1.6x wider tip swing (about 90 +- 130 deg at the longest magnetized lengths)."""
    d = SyntheticPoint()(robot, field, settings)
    w = 1.6 * d["tip_swing_deg"]
    d.update(tip_swing_deg=w, tip_angle_min_deg=90.0 - w / 2, tip_angle_max_deg=90.0 + w / 2)
    return d


def test_the_paper_figures_and_report_mark_points_whose_tip_touches_the_body(tmp_path, monkeypatch):
    import matplotlib.axes

    from paddlebot.studies.paper import STUDIES, load_study
    from paddlebot.testing import synthetic_speed_maps
    from paddlebot.workflows.paper import CONTACT_LABEL, plot_studies, report_sections

    results = {key: run_sweep(load_study(key, True), client="serial", point_fn=_wide_stroke, progress=False)
               for key in ["table2"] + [s.key for s in STUDIES]}
    touching = {k: int(ds.tip_contact.sum()) for k, ds in results.items() if ds.tip_contact.any()}
    for k, ds in results.items():  # the flag is the stroke leaving (0, 180) deg, nothing else
        assert ds.tip_contact.values.tolist() == ((ds.tip_angle_min_deg <= 0) | (ds.tip_angle_max_deg >= 180)).values.tolist()
    assert touching and "table2" not in touching  # the quick grids: some studies touch, Table 2's does not
    drawn = []
    plot = matplotlib.axes.Axes.plot

    def spy(self, *args, **kw):
        if kw.get("label") == CONTACT_LABEL:
            drawn.append(len(args[0]))
        return plot(self, *args, **kw)

    monkeypatch.setattr(matplotlib.axes.Axes, "plot", spy)
    plot_studies(results, tmp_path)
    assert sorted(drawn) == sorted(touching.values())  # one marker series per touching study, one marker a point
    report = report_sections(results, synthetic_speed_maps())
    for key, n in touching.items():
        section = report.split(f"## {key}:")[1].split("##")[0]
        assert f"; {n} point(s) where the cilium tip would touch the body (contact is not modelled)" in section
