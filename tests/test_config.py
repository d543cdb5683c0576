"""Configuration errors name the field, the value and the allowed range."""

from pathlib import Path

import pytest

from paddlebot.params import ConfigError, Robot, load_config, load_robot, robot_from_dict, set_dotted

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "robots"


def test_example_robots_load_with_the_design_values():
    r1, r2, r3 = (load_robot(EXAMPLES / f"robot{i}.toml") for i in (1, 2, 3))
    assert (r1.disk.time_constant_s, r2.disk.time_constant_s, r3.disk.time_constant_s) == (0.02, 0.12, 0.08)
    assert r3.cilium.magnetized_length_m == 7.5e-6 and r3.disk.radius_m == 25e-6
    default, field, _ = load_config(EXAMPLES / "default.toml")
    assert default == Robot(name="default") and field.frequency_Hz == 0.7


@pytest.mark.parametrize(
    "data, pattern",
    [
        ({"cilium": {"length_m": -60e-6}}, r"cilium\.length_m = -6e-05 is outside the allowed range \[1e-06, 0\.01\] m"),
        ({"cilium": {"length_m": 60}}, r"cilium\.length_m = 60 .*wrong unit scale"),
        ({"cilium": {"magnetized_length_m": 80e-6}}, r"magnetized_length_m = 8e-05 must be <= length_m = 6e-05"),
        ({"disk": {"stop_max_deg": 120}}, r"disk\.stop_max_deg = 120 is outside the allowed range \[0, 90\] deg"),
        ({"disk": {"stop_min_deg": -5}}, r"disk\.stop_min_deg = -5 is outside the allowed range \[0, 90\] deg"),
        ({"disk": {"stop_min_deg": 50, "stop_max_deg": 40}}, r"stop_min_deg = 50 must be < stop_max_deg = 40"),
        ({"disk": {"radius": 1e-5}}, r"robot\.disk\.radius: unknown key"),
        ({"fluid": {"viscosity_Pa_s": 1e-3, "density": 1000}}, r"robot\.fluid\.density: unknown key"),
        ({"disk": {"mode": "spin"}}, r"robot\.disk\.mode"),
    ],
)
def test_bad_input_is_rejected_with_a_clear_message(data, pattern):
    with pytest.raises(ConfigError, match=pattern):
        robot_from_dict(data)


def test_unknown_top_level_table_and_dotted_name(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[robots]\nname = 'x'\n")
    with pytest.raises(ConfigError, match="unknown top-level key"):
        load_config(p)
    with pytest.raises(ConfigError, match="unknown parameter 'disk.radius'"):
        set_dotted(Robot(), "disk.radius", 1e-5)
