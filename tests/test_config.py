"""Configuration errors name the field, the value and the allowed range."""

import re
import typing
from pathlib import Path

import pytest
from pydantic import BaseModel

from paddlebot.configfiles import load_config, load_robot
from paddlebot.params import (
    ConfigError,
    Field,
    Robot,
    SolverSettings,
    range_of,
    robot_from_dict,
    set_dotted,
    validate,
)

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


def test_robot_file_must_give_every_physical_key(tmp_path):
    text = (EXAMPLES / "default.toml").read_text()
    p = tmp_path / "r.toml"
    p.write_text("")
    with pytest.raises(ConfigError, match=r"r\.toml: no \[robot\] table"):
        load_robot(p)
    p.write_text("[robot]\nname = 'x'\n")
    with pytest.raises(ConfigError, match=r"missing required key\(s\) robot\.n_paddles, robot\.fluid\.viscosity_Pa_s"):
        load_robot(p)
    p.write_text(text.replace("time_constant_s = 0.2\n", ""))  # lag mode needs tau_d
    with pytest.raises(ConfigError, match=r"missing required key\(s\) robot\.disk\.time_constant_s"):
        load_robot(p)
    # in torque mode the disk moment is required instead of tau_d
    p.write_text(text.replace("time_constant_s = 0.2\n", "").replace('mode = "lag"', 'mode = "torque"'))
    with pytest.raises(ConfigError, match=r"missing required key\(s\) robot\.disk\.moment_A_m2"):
        load_robot(p)


def test_model_choices_may_be_left_out_and_are_reported(tmp_path):
    from paddlebot.configfiles import defaults_used, load_robot_tables

    text = (EXAMPLES / "default.toml").read_text().replace('drag_law = "paper"\n', "").replace('name = "default"\n', "")
    p = tmp_path / "mine.toml"
    p.write_text(text)
    r = load_robot(p)
    assert r.name == "mine" and r.body.drag_law == "paper"  # name from the file, choice from design.md
    used = defaults_used(load_robot_tables(p)["robot"])
    assert "body.drag_law = 'paper'" in used and "cilium.rft_length_m = L/2" in used
    assert not any(u.startswith(("disk.moment_A_m2", "disk.locked_angle_deg")) for u in used)  # not lag-mode keys


@pytest.mark.parametrize("value, pattern", [
    ('"60e-6"', r"robot\.cilium\.length_m = '60e-6' must be a number"),
    ("nan", r"robot\.cilium\.length_m = nan must be a finite number"),
    ("inf", r"robot\.cilium\.length_m = inf must be a finite number"),
    ("true", r"robot\.cilium\.length_m = True must be a number"),
])
def test_numbers_are_strict(tmp_path, value, pattern):
    p = tmp_path / "r.toml"
    p.write_text((EXAMPLES / "default.toml").read_text().replace("length_m = 60e-6", f"length_m = {value}"))
    with pytest.raises(ConfigError, match=pattern):
        load_robot(p)


def _ranged_fields(model, loc=()):
    """(dotted location, type, lo, hi, unit) of every range-constrained field, nested models included,
    read from the fields' own constraints (not from params.range_of, whose output is under test)."""
    for name, info in model.model_fields.items():
        args = [a for a in typing.get_args(info.annotation) if a is not type(None)] or [info.annotation]
        if isinstance(args[0], type) and issubclass(args[0], BaseModel):
            yield from _ranged_fields(args[0], loc + (name,))
            continue
        lo = next((m.ge for m in info.metadata if getattr(m, "ge", None) is not None), None)
        hi = next((m.le for m in info.metadata if getattr(m, "le", None) is not None), None)
        if lo is not None or hi is not None:
            unit = (info.json_schema_extra or {}).get("unit", "")
            yield loc + (name,), args[0], lo, hi, unit


def _out_of_range_cases():
    for model, prefix in ((Robot, "robot."), (Field, "field."), (SolverSettings, "solver.")):
        for loc, typ, lo, hi, unit in _ranged_fields(model):
            for side, bound in (("below", lo), ("above", hi)):
                if bound is None:
                    continue
                step = 1 if typ is int else max(abs(bound), 1.0)
                value = typ(bound - step if side == "below" else bound + step)
                yield pytest.param(model, prefix, loc, value, lo, hi, unit, id=f"{prefix}{'.'.join(loc)}-{side}")


@pytest.mark.parametrize("model, prefix, loc, value, lo, hi, unit", list(_out_of_range_cases()))
def test_every_range_error_names_the_field_the_value_and_the_allowed_range(model, prefix, loc, value, lo, hi, unit):
    """Our validation (params.validate), for each ranged field of Robot, Field and SolverSettings:
    one error naming the dotted field, the value given and the field's own [lo, hi] with its unit,
    and the unit-scale hint exactly for the SI units a wrong scale is likely in."""
    data: dict = {}
    d = data
    for part in loc[:-1]:
        d = d.setdefault(part, {})
    d[loc[-1]] = value
    with pytest.raises(ConfigError) as err:
        validate(model, data, prefix)
    msg = str(err.value)
    where = re.escape(f"{prefix}{'.'.join(loc)}")
    m = re.fullmatch(where + r" = (\S+) is outside the allowed range \[(\S+), (\S+)\] ?(.*)", msg)
    assert m and "; " not in msg, msg
    # the numbers as written (any formatting), read back: the value given and the field's own bounds
    assert float(m[1]) == pytest.approx(value, rel=1e-6)
    assert (float(m[2]), float(m[3])) == (pytest.approx(lo, rel=1e-6), pytest.approx(hi, rel=1e-6)), msg
    hint = " (wrong unit scale? values are SI)"
    assert m[4].removesuffix(hint) == unit, msg
    assert m[4].endswith(hint) == (unit in ("m", "T", "s", "Pa")), msg
    assert range_of(model, loc) == (lo, hi)
    # the bound itself is within the range (another field's constraint may still refuse it)
    d[loc[-1]] = type(value)(lo if value < lo else hi)
    try:
        validate(model, data, prefix)
    except ConfigError as e:
        assert "outside the allowed range" not in str(e), str(e)
