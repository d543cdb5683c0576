"""Sweep-store integrity: axis order on reload, corrupt metadata, record checksums, a damaged Zarr
export, and the one-driver lock."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import warnings
from pathlib import Path

import pytest
import xarray as xr
from typer.testing import CliRunner

from paddlebot.cli import app
from paddlebot.studies import (
    StoreError,
    StoreLockedError,
    StoreMismatchError,
    StoreRepairWarning,
    SweepSpec,
    load_sweep,
    run_sweep,
)
from paddlebot.studies.store import record_checksum
from paddlebot.testing import SyntheticPoint

AXES_3 = {
    "robot.disk.time_constant_s": [0.02, 0.08],            # not in sorted order: the stored config sorts them
    "field.frequency_Hz": [0.5, 1.0, 2.0],
    "robot.disk.radius_m": [5e-6, 15e-6, 25e-6, 35e-6],
}


def _spec(axes: dict | None = None, name: str = "s") -> SweepSpec:
    return SweepSpec(name=name, axes=axes or {"field.frequency_Hz": [0.5, 1.0, 2.0], "robot.disk.radius_m": [5e-6, 25e-6]})


def _markers(d: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in d.glob("*.json")]


def _run(spec: SweepSpec, store: Path, **kw) -> xr.Dataset:
    return run_sweep(spec, store=store, client="serial", progress=False, **kw)


@pytest.fixture
def markers(tmp_path):
    d = tmp_path / "markers"
    d.mkdir()
    return d


# ------------------------------------------------------------------------------------------
# axis order (load_sweep used to renumber the points of a grid whose axes are not sorted)
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("n_axes", [2, 3])
def test_load_sweep_keeps_the_axis_order(tmp_path, n_axes):
    axes = dict(list(AXES_3.items())[:n_axes])
    assert list(axes) != sorted(axes)
    spec = _spec(axes)
    store = tmp_path / "g.zarr"
    ds = _run(spec, store, point_fn=SyntheticPoint())
    loaded = load_sweep(store)
    assert loaded.mean_speed.dims == tuple(axes) == ds.mean_speed.dims
    xr.testing.assert_identical(loaded, ds)
    for name in axes:  # the values vary along every axis, so renumbered points would show
        assert (ds.mean_speed.diff(name) != 0).all()
    assert json.loads((store / ".sweep" / "sweep.json").read_text())["axis_order"] == list(axes)


def test_same_axes_in_another_order_are_refused(tmp_path):
    store = tmp_path / "g.zarr"
    _run(_spec(), store, point_fn=SyntheticPoint())
    swapped = _spec({"robot.disk.radius_m": [5e-6, 25e-6], "field.frequency_Hz": [0.5, 1.0, 2.0]})
    with pytest.raises(StoreMismatchError, match=r"axes are in the order \['field.frequency_Hz', 'robot.disk.radius_m'\]"):
        _run(swapped, store, point_fn=SyntheticPoint())


# ------------------------------------------------------------------------------------------
# corrupt metadata
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("text, problem", [
    ("{\"format\": ", r"JSONDecodeError"),
    ("[1, 2]", r"a JSON list, not an object"),
    ('{"format": "paddlebot-sweep/1"}', r"missing field\(s\) config, paddlebot_version, created"),
])
def test_corrupt_metadata_is_one_clear_line(tmp_path, text, problem):
    spec = SweepSpec(name="c", axes={"field.frequency_Hz": [0.5, 1.0]})
    store = tmp_path / "c.zarr"
    _run(spec, store, point_fn=SyntheticPoint())
    meta_file = store / ".sweep" / "sweep.json"
    meta_file.write_text(text)
    for call in (lambda: _run(spec, store, point_fn=SyntheticPoint()), lambda: load_sweep(store)):
        with pytest.raises(StoreError, match=rf"^{meta_file}: corrupt sweep metadata \(.*{problem}.*--overwrite") as exc:
            call()
        assert "\n" not in str(exc.value)
    ds = _run(spec, store, point_fn=SyntheticPoint(), overwrite=True)  # overwrite starts it again
    assert ds.attrs["n_ok"] == 2 and json.loads(meta_file.read_text())["complete"] is True


def test_cli_shows_corrupt_metadata_as_an_error(tmp_path):
    study = tmp_path / "c.toml"
    study.write_text('[sweep]\nname = "c"\n[sweep.axes]\n"field.frequency_Hz" = [0.5]\n')
    meta_file = tmp_path / "c.zarr" / ".sweep" / "sweep.json"
    meta_file.parent.mkdir(parents=True)
    meta_file.write_text("not json")
    res = CliRunner().invoke(app, ["sweep", str(study), "--out", str(tmp_path)])
    assert res.exit_code == 2, res.output
    text = " ".join(res.output.split())
    assert text.startswith("error: ") and "corrupt sweep metadata" in text and "sweep.json" in text
    assert "Traceback" not in res.output and isinstance(res.exception, SystemExit)


# ------------------------------------------------------------------------------------------
# record checksums
# ------------------------------------------------------------------------------------------


def test_edited_record_is_recomputed_with_a_warning(tmp_path, markers):
    spec = _spec()
    store = tmp_path / "e.zarr"
    ref = _run(spec, store, point_fn=SyntheticPoint())
    rec_file = store / ".sweep" / "points" / "p000000003.json"
    rec = json.loads(rec_file.read_text())
    true_speed = rec["result"]["mean_speed_m_s"]
    rec["result"]["mean_speed_m_s"] = 42.0  # wrong but valid
    rec_file.write_text(json.dumps(rec))
    old = store / ".sweep" / "points" / "p000000004.json"  # a record from a store before checksums
    rec4 = json.loads(old.read_text())
    del rec4["checksum"]
    old.write_text(json.dumps(rec4))

    # reading: the edited value is not used, the points count as missing
    with pytest.warns(StoreRepairWarning, match=r"2 point record\(s\) fail their checksum.*p000000003.json, p000000004.json"):
        part = load_sweep(store)
    assert part.status.values.ravel().tolist().count("missing") == 2 and 42.0 not in part.mean_speed.values

    # resuming: exactly those two points are recomputed, and the values are right again
    with pytest.warns(StoreRepairWarning, match=r"are recomputed: p000000003.json, p000000004.json"):
        ds = _run(spec, store, point_fn=SyntheticPoint(marker_dir=str(markers)))
    assert sorted((m["frequency_Hz"], m["radius_m"]) for m in _markers(markers)) == [(1.0, 25e-6), (2.0, 5e-6)]
    assert ds.mean_speed.values.ravel()[3] == true_speed
    xr.testing.assert_equal(ds.drop_vars("compute_time_s"), ref.drop_vars("compute_time_s"))
    xr.testing.assert_equal(xr.open_zarr(store).load(), ds)
    with warnings.catch_warnings():  # and the store is clean again
        warnings.simplefilter("error", StoreRepairWarning)
        xr.testing.assert_identical(load_sweep(store), ds)


# ------------------------------------------------------------------------------------------
# damaged Zarr export
# ------------------------------------------------------------------------------------------


def test_corrupt_chunk_is_re_exported_on_resume(tmp_path, markers):
    spec = _spec()
    store = tmp_path / "z.zarr"
    ds = _run(spec, store, point_fn=SyntheticPoint())
    chunks = [p for p in (store / "mean_speed" / "c").rglob("*") if p.is_file()]
    assert len(chunks) == 1
    chunks[0].write_bytes(b"\x00garbage\xff" * 5)
    with pytest.raises(Exception):  # really unreadable
        xr.open_zarr(store).load()
    with pytest.warns(StoreRepairWarning, match=r"z.zarr.*Zarr export does not read back.*re-exporting"):
        again = _run(spec, store, point_fn=SyntheticPoint(marker_dir=str(markers)))
    assert _markers(markers) == []  # nothing recomputed: the records were fine
    xr.testing.assert_identical(again, ds)
    xr.testing.assert_equal(xr.open_zarr(store).load(), ds)


def test_export_that_differs_from_the_records_is_re_exported_on_load(tmp_path):
    spec = _spec()
    store = tmp_path / "z.zarr"
    ds = _run(spec, store, point_fn=SyntheticPoint())
    wrong = xr.open_zarr(store).load()
    wrong["mean_speed"][0, 0] = 42.0  # readable, but not what the records say
    wrong[["mean_speed"]].to_zarr(store, mode="r+")
    assert xr.open_zarr(store).mean_speed.values[0, 0] == 42.0
    with pytest.warns(StoreRepairWarning, match=r"does not match the point records"):
        loaded = load_sweep(store)
    xr.testing.assert_identical(loaded, ds)
    xr.testing.assert_equal(xr.open_zarr(store).load(), ds)


# ------------------------------------------------------------------------------------------
# one driver per store
# ------------------------------------------------------------------------------------------


def _write_lock(store: Path, pid: int, host: str | None = None) -> Path:
    lock = store / ".sweep" / "lock"
    lock.parent.mkdir(parents=True, exist_ok=True)
    lock.write_text(json.dumps({"pid": pid, "host": host or socket.gethostname(), "since": "2026-01-01T00:00:00+00:00",
                                "token": "other"}))
    return lock


def test_second_driver_is_refused(tmp_path, markers):
    spec = _spec()
    store = tmp_path / "l.zarr"
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        lock = _write_lock(store, other.pid)
        with pytest.raises(StoreLockedError, match=rf"store '{store}' is in use by another driver \(pid {other.pid} on"):
            _run(spec, store, point_fn=SyntheticPoint(marker_dir=str(markers)))
        assert _markers(markers) == [] and lock.exists()
        # the CLI says so in one line
        study = tmp_path / "l.toml"
        study.write_text('[sweep]\nname = "l"\n[sweep.axes]\n"field.frequency_Hz" = [0.5]\n')
        _write_lock(tmp_path / "l.zarr", other.pid)
        res = CliRunner().invoke(app, ["sweep", str(study), "--out", str(tmp_path)])
        assert res.exit_code == 2 and " ".join(res.output.split()).startswith(f"error: store '{tmp_path / 'l.zarr'}' is in use")
    finally:
        other.kill()
        other.wait()
    # that driver is gone: its lock is stale and taken over; released at the end
    ds = _run(spec, store, point_fn=SyntheticPoint(marker_dir=str(markers)))
    assert ds.attrs["n_ok"] == spec.n_points and len(_markers(markers)) == spec.n_points
    assert not lock.exists()


def test_lock_of_another_host_is_not_taken_over(tmp_path):
    spec = _spec()
    store = tmp_path / "h.zarr"
    _write_lock(store, os.getpid(), host="some-other-host")
    with pytest.raises(StoreLockedError, match=r"on 'some-other-host'.*delete .*h.zarr/.sweep/lock if that driver is gone"):
        _run(spec, store, point_fn=SyntheticPoint())


def _mark_failed(store: Path, index: int) -> None:
    """Turn a stored point into a failed one (re-checksummed, as the engine writes it)."""
    f = store / ".sweep" / "points" / f"p{index:09d}.json"
    rec = json.loads(f.read_text())
    rec.update(status="failed", error="RuntimeError: x", result={})
    rec["checksum"] = record_checksum(rec)
    f.write_text(json.dumps(rec))


def test_finished_store_is_read_without_the_lock(tmp_path, markers):
    spec = _spec()
    store = tmp_path / "r.zarr"
    ds = _run(spec, store, point_fn=SyntheticPoint())
    lock = _write_lock(store, os.getpid())  # held by a live process (this one, as another driver would)
    with warnings.catch_warnings():
        warnings.simplefilter("error", StoreRepairWarning)
        again = _run(spec, store, point_fn=SyntheticPoint(marker_dir=str(markers)))  # intact: only read
    xr.testing.assert_identical(again, ds)
    assert _markers(markers) == [] and lock.exists()
    _mark_failed(store, 0)
    with pytest.raises(StoreLockedError, match=r"\(this process\)"):  # retrying failed points writes: refused
        _run(spec, store, point_fn=SyntheticPoint(), retry_failed=True)


def test_lock_is_released_when_the_run_is_interrupted(tmp_path):
    class Stop(BaseException):
        pass

    def stop(robot, field, settings):
        raise Stop

    store = tmp_path / "t.zarr"
    with pytest.raises(Stop):
        _run(_spec(), store, point_fn=stop)
    assert (store / ".sweep" / "sweep.json").is_file() and not (store / ".sweep" / "lock").exists()
