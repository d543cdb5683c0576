"""Sweep specifications: a base configuration plus axes of values for dotted parameters.

A :class:`SweepSpec` names a base configuration (robot, field, solver) and one or more *axes*:
dotted parameter names (``robot.disk.radius_m``, ``field.frequency_Hz``, ``solver.segments``) with
the values to try (SI units). ``mode="grid"`` runs the full outer product (points numbered in C
order over the axes, in the order given), ``mode="list"`` zips the axes into explicit points.
Every point's configuration is validated when the spec is built.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    ValidationError,
    field_validator,
    model_validator,
)
from pydantic import Field as PField

from ..configfiles import load_robot_tables, load_toml
from ..params import ConfigError, Field, Robot, SolverSettings, describe_error, validate
from ..physics import calibrated

__all__ = ["SweepSpec", "SweepSpecError", "Scalar", "MODELS", "canonical_json", "json_sha256", "hydro_data_key",
           "MAX_AXIS_VALUES", "MAX_POINTS"]

#: Caps on a sweep's size (every point is a simulation of seconds to minutes; a larger sweep is a
#: typo, or a job for several sweeps): values of one axis, and points in all.
MAX_AXIS_VALUES = 10_000
MAX_POINTS = 100_000

MODELS: dict[str, type[BaseModel]] = {"robot": Robot, "field": Field, "solver": SolverSettings}

Scalar = float | int | str | bool


class SweepSpecError(ConfigError):
    """An invalid sweep specification; the message names the axis, the value and the point."""


def canonical_json(obj: Any) -> str:
    """Deterministic JSON (sorted keys, no whitespace, exact float repr) used for hashes."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True)


def hydro_data_key(models: Iterable[str]) -> dict[str, str]:
    """What identifies a hydrodynamic model's numbers beyond a robot's dump, for the cache keys: the
    calibrated model's data file (``physics.calibrated.CALIBRATION_ID``); empty for the others."""
    if "calibrated" not in set(models):
        return {}

    return {"calibration": calibrated.CALIBRATION_ID}


def json_sha256(obj: Any) -> str:
    """SHA-256 (hex) of the canonical JSON of ``obj``."""
    return hashlib.sha256(canonical_json(obj).encode()).hexdigest()



def _deep_merge(base: dict, over: Mapping) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), dict):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _as_table(v: Any) -> dict:
    if v is None:
        return {}
    if isinstance(v, BaseModel):
        return v.model_dump(mode="json")
    if isinstance(v, Mapping):
        return dict(v)
    raise ValueError(f"expected a table or a model, got {type(v).__name__}")


def _expand_range(name: str, spec: Mapping) -> list[float]:
    allowed = {"start", "stop", "num", "spacing"}
    extra = set(spec) - allowed
    if extra or not {"start", "stop", "num"} <= set(spec):
        raise ValueError(
            f"axis {name!r}: a range needs keys start, stop, num and optional spacing "
            f"('linear' or 'log'); got {sorted(spec)}"
        )
    start, stop, num = spec["start"], spec["stop"], spec["num"]
    spacing = spec.get("spacing", "linear")
    if not isinstance(num, int) or isinstance(num, bool) or num < 1:
        raise ValueError(f"axis {name!r}: num = {num!r} must be a positive integer")
    if num > MAX_AXIS_VALUES:
        raise ValueError(f"axis {name!r}: num = {num} is above the cap of {MAX_AXIS_VALUES} values per axis "
                         f"(each point is a simulation)")
    for key, v in (("start", start), ("stop", stop)):  # strict, as the configs: no numbers as strings
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"axis {name!r}: {key} = {v!r} must be a finite number (not a string or other "
                             f"type; SI units)")
    start, stop = float(start), float(stop)
    if spacing in ("linear", "lin"):
        vals = np.linspace(start, stop, num)
    elif spacing in ("log", "geometric"):
        if start <= 0 or stop <= 0:
            raise ValueError(f"axis {name!r}: log spacing needs start, stop > 0 (got {start:g}, {stop:g})")
        vals = np.geomspace(start, stop, num)
    else:
        raise ValueError(f"axis {name!r}: spacing = {spacing!r} must be 'linear' or 'log'")
    return [float(x) for x in vals]


def _check_dotted(name: str, tables: Mapping[str, dict]) -> None:
    parts = name.split(".")
    if len(parts) < 2 or parts[0] not in MODELS:
        raise ValueError(
            f"axis {name!r}: a swept parameter must start with robot., field. or solver. "
            "(e.g. 'robot.disk.radius_m', 'field.frequency_Hz', 'solver.segments')"
        )
    node: Any = tables[parts[0]]
    for i, part in enumerate(parts[1:], start=1):
        if not isinstance(node, dict) or part not in node:
            where = ".".join(parts[:i])
            have = sorted(node) if isinstance(node, dict) else []
            raise ValueError(
                f"axis {name!r}: unknown parameter ({part!r} is not in {where}; "
                f"known: {', '.join(have)})"
            )
        node = node[part]
    if isinstance(node, dict):
        raise ValueError(f"axis {name!r}: names a table, not a parameter (known: {', '.join(sorted(node))})")


def _set_in(data: dict, dotted: str, value: Any) -> None:
    parts = dotted.split(".")
    node = data
    for p in parts[:-1]:
        node = node[p]
    node[parts[-1]] = value


def _clean_validation_error(err: ValidationError) -> str:
    msgs = []
    for e in err.errors():
        msg = str(e["msg"]).removeprefix("Value error, ")
        if e["type"] == "value_error" and (not e["loc"] or msg.startswith(("axis", "point", "sweep", "base"))):
            msgs.append(msg)  # the spec's own checks name the axis, value and point
        else:  # as params.validate says it: key, value (never a whole table), range and unit
            msgs.append(describe_error(e, SweepSpec))
    return "; ".join(msgs)


class SweepSpec(BaseModel):
    """A declarative sweep: a base configuration plus axes of values for dotted parameters.

    Build it in Python::

        SweepSpec(name="radius", base="examples/robots/default.toml",
                  axes={"robot.disk.radius_m": [5e-6, 15e-6, 25e-6],
                        "field.frequency_Hz": {"start": 0.1, "stop": 5, "num": 20, "spacing": "log"}})

    ``base`` may be a TOML path (tables [robot] [field] [solver]), a tuple ``(robot, field,
    settings)`` of models, or a dict of tables; ``robot=``/``field=``/``solver=`` tables (or
    models) given as well are merged on top of the base. Every point's configuration is
    validated when the spec is built; errors raise :class:`SweepSpecError` naming the axis, the
    value and the point.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = PField(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$", max_length=120)
    mode: Literal["grid", "list"] = "grid"
    robot: Robot = Robot()
    field: Field = Field()
    solver: SolverSettings = SolverSettings()
    axes: dict[str, list[Scalar]]
    description: str = ""
    base_path: str | None = None

    def __init__(self, **data: Any) -> None:
        try:
            super().__init__(**data)
        except ValidationError as err:
            raise SweepSpecError(f"sweep {data.get('name', '?')!r}: {_clean_validation_error(err)}") from None

    # -- input normalisation -------------------------------------------------------------
    @model_validator(mode="before")
    @classmethod
    def _resolve_base(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        data = dict(data)
        base = data.pop("base", None)
        tables: dict[str, dict] = {"robot": {}, "field": {}, "solver": {}}
        if base is None:
            pass
        elif isinstance(base, (str, Path)):
            path = Path(base)
            if not path.is_file():
                raise ValueError(f"base config {str(path)!r} not found")
            # a base is a robot file: the same rules (every physical key, unknown tables refused)
            tables = {k: dict(v) for k, v in load_robot_tables(path).items()}
            data.setdefault("base_path", str(path))
        elif isinstance(base, (tuple, list)):
            for obj in base:
                key = {Robot: "robot", Field: "field", SolverSettings: "solver"}.get(type(obj))
                if key is None:
                    raise ValueError(f"base: expected Robot, Field or SolverSettings, got {type(obj).__name__}")
                tables[key] = _as_table(obj)
        elif isinstance(base, BaseModel):
            return cls._resolve_base({**data, "base": (base,)})
        elif isinstance(base, Mapping):
            unknown = set(base) - set(tables)
            if unknown:
                raise ValueError(f"base: unknown table(s) {sorted(unknown)}; allowed: robot, field, solver")
            tables = {k: _as_table(base.get(k)) for k in tables}
        else:
            raise ValueError(f"base: expected a TOML path, models or tables, got {type(base).__name__}")
        for k in tables:
            if k in data:
                tables[k] = _deep_merge(tables[k], _as_table(data[k]))
            data[k] = tables[k]
        return data

    @field_validator("axes", mode="before")
    @classmethod
    def _expand_axes(cls, v: Any) -> Any:
        if not isinstance(v, Mapping) or not v:
            raise ValueError("sweep needs at least one axis: a mapping of dotted name -> list of values")
        out = {}
        for name, vals in v.items():
            if isinstance(vals, Mapping):
                vals = _expand_range(name, vals)
            elif isinstance(vals, np.ndarray):
                vals = vals.tolist()
            elif isinstance(vals, (str, bytes)) or not isinstance(vals, Sequence):
                raise ValueError(f"axis {name!r}: values must be a list or {{start, stop, num, spacing}}, got {vals!r}")
            if not vals:
                raise ValueError(f"axis {name!r}: empty list of values; give at least one")
            if len(vals) > MAX_AXIS_VALUES:
                raise ValueError(f"axis {name!r}: {len(vals)} values is above the cap of {MAX_AXIS_VALUES} values per "
                                 f"axis (each point is a simulation)")
            vals = [x.item() if isinstance(x, np.generic) else x for x in vals]
            for x in vals:
                if not isinstance(x, (int, float, str, bool)):
                    raise ValueError(f"axis {name!r}: value {x!r} is not a number, string or boolean")
            out[str(name)] = list(vals)
        return out

    @model_validator(mode="after")
    def _check_points(self) -> "SweepSpec":
        tables = self.base_tables()
        for name in self.axes:
            _check_dotted(name, tables)
        if self.mode == "list":
            lens = {n: len(v) for n, v in self.axes.items()}
            if len(set(lens.values())) > 1:
                raise ValueError(f"mode 'list' zips the axes, so they need equal lengths; got {lens}")
        elif self.n_points > MAX_POINTS:
            sizes = " x ".join(str(len(v)) for v in self.axes.values())
            raise ValueError(f"axes: the grid has {self.n_points} points ({sizes}), above the cap of {MAX_POINTS} "
                             f"points (each point is a simulation); split it into several sweeps")
        if self.mode == "grid":
            for n, vals in self.axes.items():
                seen = set()
                for x in vals:
                    if x in seen:
                        raise ValueError(f"axis {n!r}: value {x!r} appears twice (grid coordinates must be unique)")
                    seen.add(x)
        self._validate_all_points(tables)
        return self

    # -- points --------------------------------------------------------------------------
    def base_tables(self) -> dict[str, dict]:
        """The base configuration as JSON-able tables ``{"robot": ..., "field": ..., "solver": ...}``."""
        robot = self.robot.model_dump(mode="json")
        if "hydrodynamics" not in robot and any(n.startswith("robot.hydrodynamics.") for n in self.axes):
            # the default model is left out of a robot's dump (unchanged keys); an axis needs its table
            robot["hydrodynamics"] = dict(self.robot.hydrodynamics)
        return {
            "robot": robot,
            "field": self.field.model_dump(mode="json"),
            "solver": self.solver.model_dump(mode="json"),
        }

    @property
    def dims(self) -> tuple[str, ...]:
        return tuple(self.axes) if self.mode == "grid" else ("point",)

    @property
    def shape(self) -> tuple[int, ...]:
        if self.mode == "grid":
            return tuple(len(v) for v in self.axes.values())
        return (len(next(iter(self.axes.values()))),)

    @property
    def n_points(self) -> int:
        return int(math.prod(self.shape))

    def point_coords(self, index: int) -> dict[str, Scalar]:
        """Axis values of point ``index`` (flat, C order over the grid)."""
        if not 0 <= index < self.n_points:
            raise IndexError(f"point {index} out of range (sweep has {self.n_points} points)")
        if self.mode == "grid":
            idx = np.unravel_index(index, self.shape)
            return {n: vals[int(i)] for (n, vals), i in zip(self.axes.items(), idx)}
        return {n: vals[index] for n, vals in self.axes.items()}

    def point_config(self, index: int, _tables: dict | None = None) -> dict[str, dict]:
        """The serialized configuration ``{"robot": ..., "field": ..., "solver": ...}`` of a point."""
        tables = copy.deepcopy(_tables if _tables is not None else self.base_tables())
        for name, value in self.point_coords(index).items():
            _set_in(tables, name, value)
        return tables

    def _validate_all_points(self, tables: dict) -> None:
        errors: dict[str, list[int]] = {}
        for i in range(self.n_points):
            cfg = self.point_config(i, tables)
            for key, model in MODELS.items():
                try:
                    validate(model, cfg[key], f"{key}.")
                except ConfigError as err:
                    errors.setdefault(str(err), []).append(i)
        if not errors:
            return
        n_bad = len({i for v in errors.values() for i in v})
        lines = []
        for msg, idx in list(errors.items())[:5]:
            coords = ", ".join(f"{k}={v!r}" for k, v in self.point_coords(idx[0]).items())
            more = f" (and {len(idx) - 1} more points)" if len(idx) > 1 else ""
            lines.append(f"point {idx[0]} ({coords}){more}: {msg}")
        raise ValueError(f"{n_bad} of {self.n_points} points are invalid: " + " | ".join(lines))

    # -- identity ------------------------------------------------------------------------
    def config_dict(self) -> dict[str, Any]:
        """What identifies the sweep's results (compared on resume; no description/base path)."""
        models = [self.robot.hydrodynamics.model, *self.axes.get("robot.hydrodynamics.model", ())]
        return {"name": self.name, "mode": self.mode, "axes": self.axes, **self.base_tables(), **hydro_data_key(models)}

    def config_hash(self) -> str:
        """SHA-256 of the canonical JSON of :meth:`config_dict`."""
        return json_sha256(self.config_dict())

    @classmethod
    def from_config(cls, config: Mapping[str, Any], axis_order: Sequence[str] | None = None) -> "SweepSpec":
        """Rebuild a spec from its :meth:`config_dict` (as stored in a sweep store, where the axes'
        keys are sorted) with the axes in ``axis_order`` (default: as they come)."""
        axes = dict(config["axes"])
        if axis_order is not None:
            axes = {name: axes[name] for name in axis_order}
        return cls(name=config["name"], mode=config["mode"], axes=axes,
                   robot=config["robot"], field=config["field"], solver=config["solver"])

    # -- loading -------------------------------------------------------------------------
    @classmethod
    def from_toml(cls, path: str | Path) -> "SweepSpec":
        """Load a study TOML: ``[sweep]`` (name, base, mode, description), ``[sweep.axes]``, and
        optional top-level ``[robot]``/``[field]``/``[solver]`` tables merged over the base.
        A relative ``base`` path is relative to the study file."""
        path = Path(path)
        try:
            raw = load_toml(path)
        except ConfigError as err:  # names the file: missing, unreadable or invalid TOML
            raise SweepSpecError(str(err)) from None
        unknown = set(raw) - {"sweep", "robot", "field", "solver"}
        if unknown:
            raise SweepSpecError(f"{path}: unknown top-level key(s) {sorted(unknown)}; allowed: sweep, robot, field, solver")
        if "sweep" not in raw:
            raise SweepSpecError(f"{path}: missing [sweep] table")
        data = dict(raw["sweep"])
        if "base" in data and isinstance(data["base"], str):
            b = Path(data["base"]).expanduser()
            data["base"] = b if b.is_absolute() else (path.parent / b)
        for k in ("robot", "field", "solver"):
            if k in raw:
                data[k] = raw[k]
        try:
            return cls(**data)
        except SweepSpecError as err:
            raise SweepSpecError(f"{path}: {err}") from None

