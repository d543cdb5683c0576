"""Design studies on the real model (coarse grids): the model's own trends, and the report."""

from pathlib import Path

import numpy as np
import pytest

from paddlebot.configfiles import load_robot
from paddlebot.params import Field, Robot, SolverSettings, set_dotted
from paddlebot.simulation import steady_state
from paddlebot.speedmap_format import crossings
from paddlebot.studies import paper

ROBOTS = Path(__file__).resolve().parents[1] / "examples" / "robots"


def _speeds(name, values, field=None):
    field = field or Field()
    out = []
    for v in values:
        if name.startswith("field."):
            out.append(steady_state(Robot(), set_dotted(field, name[6:], v)).mean_speed_m_s)
        else:
            out.append(steady_state(set_dotted(Robot(), name, v), field).mean_speed_m_s)
    return np.array(out)


def test_speed_grows_with_disk_radius_until_disk_drag_matches_shaft_drag():
    # shaft drag C_N L ~ 1.4e-7 N s/m equals the disk's broadside 16 mu r_d at r_d ~ 8.5 um
    v = _speeds("disk.radius_m", [0.0, 3e-6, 6e-6, 30e-6])
    assert v[0] < v[1] < v[2]
    assert v[3] < v[2]  # far beyond it the disk's drag slows the stroke


def test_speed_grows_with_field_strength_at_fixed_frequency():
    v = _speeds("field.amplitude_T", [2e-3, 7e-3, 12e-3])
    assert np.all(np.diff(v) > 0)


@pytest.mark.parametrize("f", [0.7, 5.0])
def test_faster_disk_is_never_slower_in_lag_mode(f):
    v = _speeds("disk.time_constant_s", [0.01, 0.05, 0.2, 1.0], Field(frequency_Hz=f))
    assert np.all(np.diff(v) <= 1e-12)


def test_three_robots_speed_maps_differ_and_cross():
    robots = [load_robot(ROBOTS / f"robot{i}.toml") for i in (1, 2, 3)]
    f = np.array([0.5, 1.0, 2.0, 4.0, 8.0])
    maps = np.array([[steady_state(r, Field(frequency_Hz=fi)).mean_speed_m_s for fi in f] for r in robots])
    for i in range(3):
        for j in range(i + 1, 3):
            assert np.max(np.abs(maps[i] - maps[j])) > 0.05 * np.max(np.abs(maps))
    n_cross = sum(len(crossings(f, maps[i], maps[j])) for i in range(3) for j in range(i + 1, 3))
    assert n_cross >= 1
    assert maps[2, -1] < 0 < maps[2, 0]  # robot 3 swims backward at high frequency


def test_speed_map_point_at_high_frequency_equals_long_time_marching():
    """Robot 3 at 20 Hz has a slow mode (~1000 periods of marching): shooting must agree."""
    r3 = load_robot(ROBOTS / "robot3.toml")
    field = Field(frequency_Hz=20.0)
    shot = steady_state(r3, field)
    march = steady_state(r3, field, SolverSettings(method="march", max_periods=20000, state_tol=1e-8))
    assert shot.method == "shooting" and march.method == "march"
    assert march.periods > 5 * shot.periods
    assert shot.mean_speed_m_s == pytest.approx(march.mean_speed_m_s, rel=0.01)


def test_trend_classifier():
    x = np.arange(5.0)
    assert paper.trend(x, x) == "increasing"
    assert paper.trend(x, -x) == "decreasing"
    assert paper.trend(x, -(x - 2) ** 2 + 10) == "peak"
    assert paper.trend(x, 1 + 1e-3 * x) == "flat"
    assert crossings(np.array([1.0, 2.0]), np.array([0.0, 1.0]), np.array([1.0, 0.0])) == [pytest.approx(2**0.5)]


def test_quick_study_specs_subsample_the_full_grids():
    full = paper.load_study("fig5_disk_radius")
    quick = paper.load_study("fig5_disk_radius", quick=True)
    assert quick.n_points == 5 < full.n_points
    assert set(quick.axes["robot.disk.radius_m"]) <= set(full.axes["robot.disk.radius_m"])
