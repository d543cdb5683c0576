"""Config files: TOML in, with one-line errors naming the file, and out; the robot file's strict keys.

:func:`load_toml` reads any of the package's input files (robots, studies, plan requests, coil
systems, design spaces); :func:`load_robot` / :func:`load_config` read a robot file, whose every
physical key is required (:data:`REQUIRED_ROBOT_KEYS`) and whose unknown keys are refused with the
closest allowed one; :func:`defaults_used` names the model choices it left at their defaults. The
models themselves and their validation are :mod:`paddlebot.params`. :func:`toml_table` writes the
TOML the package emits (plans, designed robots).
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from .params import (
    ConfigError,
    Field,
    Hydrodynamics,
    Robot,
    SolverSettings,
    robot_from_dict,
    unknown_keys,
    validate,
)

__all__ = ["load_toml", "REQUIRED_ROBOT_KEYS", "required_robot_keys", "check_robot_table", "defaults_used",
           "load_robot_tables", "load_robot", "load_config", "toml_value", "toml_table"]

#: The tables a robot file may hold.
_TABLES = ("robot", "field", "solver", "hydrodynamics")


def load_toml(path: str | Path) -> dict:
    """Parse a TOML file; a missing, unreadable or malformed file raises :class:`ConfigError`
    naming the file (and, for a syntax error, the line and column). A leading UTF-8 byte-order mark
    (which some Windows editors write) is skipped."""
    try:
        with open(path, "rb") as fh:
            return tomllib.loads(fh.read().decode("utf-8").removeprefix("\ufeff"))
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a directory, not a TOML file") from None
    except OSError as err:
        raise ConfigError(f"{path}: cannot read ({err.strerror})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not a text (UTF-8) TOML file") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: invalid TOML: {err}") from None

#: Physical parameters a robot file must give (dotted, under [robot]); model choices (drag laws,
#: disk mode, RFT length, name) may be left out and take the defaults of ``shared/design.md``,
#: which :func:`defaults_used` lists so that outputs can say so.
REQUIRED_ROBOT_KEYS = (
    "n_paddles",
    "fluid.viscosity_Pa_s",
    "cilium.length_m", "cilium.magnetized_length_m", "cilium.diameter_m", "cilium.youngs_modulus_Pa",
    "cilium.magnetization_A_per_m", "cilium.magnetization_angle_deg", "cilium.clamp_angle_deg",
    "disk.radius_m", "disk.stop_min_deg", "disk.stop_max_deg",
    "body.radius_m",
)

#: Disk parameters required only in one disk mode (and only when the robot has a disk).
_MODE_KEYS = {"lag": "disk.time_constant_s", "torque": "disk.moment_A_m2", "locked": "disk.locked_angle_deg"}

def _has(table: dict, dotted: str) -> bool:
    node: Any = table
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return False
        node = node[part]
    return True

def _leaves(model: type[BaseModel], prefix: str = "") -> list[str]:
    out = []
    for name, info in model.model_fields.items():
        ann = info.annotation
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            out += _leaves(ann, f"{prefix}{name}.")
        else:
            out.append(f"{prefix}{name}")
    return out

def required_robot_keys(table: dict) -> list[str]:
    """The physical keys a ``[robot]`` table must give, for its disk mode."""
    keys = list(REQUIRED_ROBOT_KEYS)
    disk = table.get("disk", {}) if isinstance(table.get("disk"), dict) else {}
    if disk.get("radius_m", 1.0) != 0:
        keys.append(_MODE_KEYS.get(disk.get("mode", "lag"), _MODE_KEYS["lag"]))
    return keys

def check_robot_table(table: dict, where: str) -> None:
    """Raise :class:`ConfigError` when a ``[robot]`` table from ``where`` has an unknown (e.g. misspelt)
    key, named with the close match, or lacks a physical key."""
    unknown = unknown_keys(table, Robot, "robot.")
    if unknown:
        raise ConfigError(f"{where}: " + "; ".join(unknown))
    missing = [k for k in required_robot_keys(table) if not _has(table, k)]
    if missing:
        raise ConfigError(
            f"{where}: missing required key(s) " + ", ".join(f"robot.{k}" for k in missing)
            + " (a robot file gives every physical parameter, in SI units; see examples/robots/default.toml)"
        )

def defaults_used(table: dict) -> list[str]:
    """Dotted keys of :class:`Robot` that ``table`` (a ``[robot]`` table) leaves at their defaults,
    with the default value (e.g. ``"disk.drag_law = 'stokes'"``); only keys that apply."""
    default = Robot().model_dump()
    disk_mode = table.get("disk", {}).get("mode", "lag") if isinstance(table.get("disk"), dict) else "lag"
    skip = {k for m, k in _MODE_KEYS.items() if m != disk_mode}
    out = []
    for k in _leaves(Robot):
        if k in skip or _has(table, k) or k.startswith("hydrodynamics."):  # the model is printed on its own
            continue
        v: Any = default
        for part in k.split("."):
            v = v[part]
        out.append(f"{k} = {'L/2' if k == 'cilium.rft_length_m' and v is None else repr(v)}")
    return out

def load_robot_tables(path: str | Path) -> dict[str, dict]:
    """The ``robot``, ``field`` and ``solver`` tables of a robot file, checked for unknown tables
    and missing physical keys (:data:`REQUIRED_ROBOT_KEYS`); ``field``/``solver`` may be absent. The
    file's top-level ``[hydrodynamics]`` (optional) becomes the robot table's ``hydrodynamics``
    (:class:`paddlebot.params.Hydrodynamics`, ``Robot.hydrodynamics``)."""
    data = load_toml(path)
    unknown = set(data) - set(_TABLES)
    if unknown:
        raise ConfigError(f"{path}: unknown top-level key(s) {sorted(unknown)}; allowed: {', '.join(_TABLES)}")
    for k in _TABLES:
        if k in data and not isinstance(data[k], dict):
            raise ConfigError(f"{path}: {k} must be a table ([{k}]), got {data[k]!r}")
    if "robot" not in data:
        raise ConfigError(f"{path}: no [robot] table (a robot file gives every physical parameter, in SI units; "
                          "see examples/robots/default.toml)")
    robot = dict(data["robot"])
    if "hydrodynamics" in robot:
        raise ConfigError(f"{path}: robot.hydrodynamics: the model choice is a top-level table "
                          "[hydrodynamics] (model, wall_height_m), not [robot.hydrodynamics]")
    check_robot_table(robot, str(path))
    robot.setdefault("name", Path(path).stem)
    if "hydrodynamics" in data:  # validated on its own first: its errors name the file's own table
        validate(Hydrodynamics, data["hydrodynamics"], f"{path}: hydrodynamics.")
        robot["hydrodynamics"] = dict(data["hydrodynamics"])
    return {"robot": robot, "field": data.get("field", {}), "solver": data.get("solver", {})}

def load_robot(path: str | Path) -> Robot:
    """Load a robot TOML file (``[robot]`` with sub-tables fluid/cilium/disk/body; every physical
    key required, see :data:`REQUIRED_ROBOT_KEYS`; the name defaults to the file's stem)."""
    tables = load_robot_tables(path)
    try:
        return robot_from_dict(tables["robot"])
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}") from None

def load_config(path: str | Path) -> tuple[Robot, Field, SolverSettings]:
    """Load robot, field and solver settings from one TOML file (a missing [field] is the paper's
    base case, a missing [solver] the default settings)."""
    t = load_robot_tables(path)
    try:
        return (
            validate(Robot, t["robot"], "robot."),
            validate(Field, t["field"], "field."),
            validate(SolverSettings, t["solver"], "solver."),
        )
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}") from None

def _toml_key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else json.dumps(k)

def toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)  # shortest round-trip repr; inf/nan never reach here (cleaned to str)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a valid TOML basic string
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {v!r} to TOML")

def toml_table(lines: list[str], name: str, table: dict[str, Any]) -> None:
    """Append TOML lines for table ``name`` (nested dicts as sub-tables) to ``lines``."""
    lines.append(f"[{name}]")
    subs = {}
    for k, v in table.items():
        if isinstance(v, dict):
            subs[k] = v
        else:
            lines.append(f"{_toml_key(k)} = {toml_value(v)}")
    lines.append("")
    for k, v in subs.items():
        toml_table(lines, f"{name}.{_toml_key(k)}", v)
