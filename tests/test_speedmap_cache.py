"""Speed maps: DataArray shape/metadata, on-disk cache hits, key changes, failures, batching."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from paddlebot.configfiles import load_robot
from paddlebot.params import Field, Robot, SolverSettings, set_dotted
from paddlebot.studies.speedmap import (
    SpeedMapError,
    default_cache_dir,
    speed_map,
    speed_map_key,
    speed_maps,
)
from paddlebot.testing import SyntheticPoint

ROOT = Path(__file__).resolve().parents[1]
FREQS = np.linspace(0.2, 3.0, 8)


def _calls(d: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in d.glob("*.json")]


@pytest.fixture
def markers(tmp_path):
    d = tmp_path / "markers"
    d.mkdir()
    return d


def test_speed_map_and_cache_hit(tmp_path, markers):
    robot = load_robot(ROOT / "examples" / "robots" / "robot1.toml")
    fn = SyntheticPoint(marker_dir=str(markers))
    da = speed_map(robot, FREQS, cache_dir=tmp_path / "cache", client="serial", point_fn=fn)
    assert da.name == "mean_speed" and da.dims == ("frequency",)
    np.testing.assert_array_equal(da.frequency.values, FREQS)
    assert da.attrs["units"] == "m/s" and da.attrs["robot"] == "robot1" and da.frequency.attrs["units"] == "Hz"
    assert len(_calls(markers)) == len(FREQS)
    # values: the point function at each frequency
    expect = [fn(robot, Field(frequency_Hz=f), SolverSettings())["mean_speed_m_s"] for f in FREQS]
    for p in markers.glob("*.json"):
        p.unlink()
    np.testing.assert_array_equal(da.values, expect)

    # second call: a cache hit, the point function is not called
    again = speed_map(robot, FREQS, cache_dir=tmp_path / "cache", client="serial", point_fn=fn)
    assert _calls(markers) == []
    xr.testing.assert_identical(again, da)
    # the field's own frequency is not part of the key
    assert speed_map_key(robot, FREQS, Field(frequency_Hz=0.7)) == speed_map_key(robot, FREQS, Field(frequency_Hz=5.0))
    speed_map(robot, FREQS, field=Field(frequency_Hz=2.5), cache_dir=tmp_path / "cache", client="serial", point_fn=fn)
    assert _calls(markers) == []

    # a robot parameter, the amplitude, a solver setting or the grid change the key and recompute
    bigger = set_dotted(robot, "disk.radius_m", 20e-6)
    assert speed_map_key(bigger, FREQS) != speed_map_key(robot, FREQS)
    assert speed_map_key(robot, FREQS, Field(amplitude_T=5e-3)) != speed_map_key(robot, FREQS)
    assert speed_map_key(robot, FREQS, settings=SolverSettings(segments=40)) != speed_map_key(robot, FREQS)
    assert speed_map_key(robot, FREQS[:-1]) != speed_map_key(robot, FREQS)
    da2 = speed_map(bigger, FREQS, cache_dir=tmp_path / "cache", client="serial", point_fn=fn)
    calls = _calls(markers)
    assert len(calls) == len(FREQS) and {c["radius_m"] for c in calls} == {20e-6}
    assert not np.allclose(da2.values, da.values)


def test_cache_dir_from_env(tmp_path, monkeypatch, markers):
    monkeypatch.setenv("PADDLEBOT_CACHE_DIR", str(tmp_path / "envcache"))
    assert default_cache_dir() == tmp_path / "envcache"
    da = speed_map(Robot(), [0.5, 1.0], client="serial", point_fn=SyntheticPoint())
    assert Path(da.attrs["store"]).parent == tmp_path / "envcache" / "speedmaps"
    assert Path(da.attrs["store"]).name == f"{da.attrs['cache_key']}.zarr"
    monkeypatch.delenv("PADDLEBOT_CACHE_DIR")
    assert default_cache_dir() == Path.home() / ".cache" / "paddlebot"


def test_partial_map_resumes(tmp_path, markers):
    robot = Robot(name="r")
    fn = SyntheticPoint(marker_dir=str(markers))
    da = speed_map(robot, FREQS, cache_dir=tmp_path, client="serial", point_fn=fn)
    # simulate an interrupted run: two points missing from the store
    pts = sorted((Path(da.attrs["store"]) / ".sweep" / "points").glob("p*.json"))
    pts[2].unlink()
    pts[5].unlink()
    for p in markers.glob("*.json"):
        p.unlink()
    again = speed_map(robot, FREQS, cache_dir=tmp_path, client="serial", point_fn=fn)
    assert sorted(c["frequency_Hz"] for c in _calls(markers)) == [FREQS[2], FREQS[5]]
    xr.testing.assert_identical(again, da)


def test_failed_point_raises_after_computing_the_rest(tmp_path, markers):
    robot = Robot(name="flaky")
    bad_f = float(FREQS[3])
    fn = SyntheticPoint(marker_dir=str(markers), fail_when={"field.frequency_Hz": [bad_f]})
    with pytest.raises(SpeedMapError, match=rf"robot 'flaky' at f = {bad_f:g} Hz: SyntheticFailure") as exc:
        speed_map(robot, FREQS, cache_dir=tmp_path, client="serial", point_fn=fn)
    assert exc.value.failures == [("flaky", bad_f, f"SyntheticFailure: synthetic failure at field.frequency_Hz={bad_f!r}")]
    assert len(_calls(markers)) == len(FREQS)  # the others were computed (and cached)
    for p in markers.glob("*.json"):
        p.unlink()
    # cached failure: raised again without recomputing
    with pytest.raises(SpeedMapError):
        speed_map(robot, FREQS, cache_dir=tmp_path, client="serial", point_fn=fn)
    assert _calls(markers) == []
    # retry_failed recomputes only that point
    good = SyntheticPoint(marker_dir=str(markers))
    da = speed_map(robot, FREQS, cache_dir=tmp_path, client="serial", point_fn=good, retry_failed=True)
    assert [c["frequency_Hz"] for c in _calls(markers)] == [bad_f]
    assert np.isfinite(da.values).all()


def test_speed_maps_batch_on_cluster(tmp_path, markers):
    from paddlebot.cluster import dask_client

    robots = [load_robot(ROOT / "examples" / "robots" / f"robot{i}.toml") for i in (1, 2, 3)]
    fn = SyntheticPoint(marker_dir=str(markers), sleep_s=0.01)
    with dask_client(workers=2) as client:
        maps = speed_maps(robots, FREQS, cache_dir=tmp_path / "c", client=client, point_fn=fn)
        assert len(_calls(markers)) == 3 * len(FREQS)
        assert len({c["pid"] for c in _calls(markers)}) == 2  # spread over both worker processes
    assert [m.attrs["robot"] for m in maps] == ["robot1", "robot2", "robot3"]
    assert len({m.attrs["cache_key"] for m in maps}) == 3
    for robot, m in zip(robots, maps):
        ref = speed_map(robot, FREQS, cache_dir=tmp_path / "serial", client="serial", point_fn=SyntheticPoint())
        xr.testing.assert_equal(m, ref)
    # all three cached: no cluster needed, nothing computed
    for p in markers.glob("*.json"):
        p.unlink()
    again = speed_maps(robots, FREQS, cache_dir=tmp_path / "c", point_fn=fn)
    assert _calls(markers) == []
    for a, b in zip(again, maps):
        xr.testing.assert_identical(a, b)


def test_same_robot_twice_is_computed_once(tmp_path, markers):
    robot = Robot(name="twin")
    a, b = speed_maps([robot, robot], FREQS, cache_dir=tmp_path, client="serial",
                      point_fn=SyntheticPoint(marker_dir=str(markers)))
    assert len(_calls(markers)) == len(FREQS)  # one store, one computation (and no lock clash)
    xr.testing.assert_identical(a, b)
    assert np.isfinite(a.values).all()
