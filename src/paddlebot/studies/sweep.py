"""Declarative parameter sweeps run in parallel on dask.distributed, stored incrementally, resumable.

A :class:`SweepSpec` names a base configuration (robot, field, solver) and one or more *axes*:
dotted parameter names (``robot.disk.radius_m``, ``field.frequency_Hz``, ``solver.segments``) with
the values to try. ``mode="grid"`` runs the full outer product, ``mode="list"`` zips the axes
into explicit points. :func:`run_sweep` evaluates every point with a *point function*
``point_fn(robot, field, settings)`` (default: :func:`paddlebot.simulate.steady_state`) on a dask
cluster (a local one by default) and returns a labelled :class:`xarray.Dataset`.

With a ``store`` every finished point is written at once, atomically, to a point log inside the
store directory; re-running the same sweep with the same store computes only the missing points.
When every point is done the assembled dataset is also written to the store directory as a
consolidated Zarr (v3) group, so ``xarray.open_zarr(store)`` opens it. Layout and resume
semantics: ``docs/sweeps.md``.
"""

from __future__ import annotations

import contextlib
import copy
import datetime as _dt
import hashlib
import json
import math
import os
import shutil
import socket
import time
import uuid
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field as dc_field, is_dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import xarray as xr
from pydantic import BaseModel, ConfigDict, ValidationError, field_validator, model_validator
from pydantic import Field as PField

from paddlebot._version import VERSION_STAMP
from paddlebot.params import (
    ConfigError,
    Field,
    Robot,
    SolverSettings,
    get_dotted,
    load_toml,
    validate,
)

__all__ = [
    "SweepSpec",
    "SweepSpecError",
    "StoreMismatchError",
    "SweepStore",
    "run_sweep",
    "load_sweep",
    "sweep_command",
    "default_point_fn",
    "SyntheticPoint",
    "SyntheticFailure",
    "package_version",
    "OUTPUT_VARS",
]

STORE_FORMAT = "paddlebot-sweep/1"
_META_DIR = ".sweep"
_MODELS: dict[str, type[BaseModel]] = {"robot": Robot, "field": Field, "solver": SolverSettings}

Scalar = float | int | str | bool

# Output variables: name in the Dataset -> (key in SteadyState.as_dict(), units, long name, kind)
OUTPUT_VARS: dict[str, tuple[str, str, str, str]] = {
    "mean_speed": ("mean_speed_m_s", "m/s", "mean swimming speed along the forward axis", "float"),
    "tip_swing_deg": ("tip_swing_deg", "deg", "tip angle swing over a period", "float"),
    "tip_angle_min_deg": ("tip_angle_min_deg", "deg", "minimum tip tangent angle", "float"),
    "tip_angle_max_deg": ("tip_angle_max_deg", "deg", "maximum tip tangent angle", "float"),
    "disk_angle_min_deg": ("disk_angle_min_deg", "deg", "minimum disk angle", "float"),
    "disk_angle_max_deg": ("disk_angle_max_deg", "deg", "maximum disk angle", "float"),
    "residual": ("residual", "1", "periodic-orbit residual reported by the solver", "float"),
    "speed_change": ("speed_change", "1", "cycle-to-cycle mean speed change reported by the solver", "float"),
    "displacement_per_cycle": ("displacement_per_cycle_m", "m", "net forward displacement per drive period", "float"),
    "periods": ("periods", "1", "periods integrated (-1: not available)", "int"),
    "method": ("method", "", "steady-state method (shooting/march)", "str"),
}


class SweepSpecError(ConfigError):
    """An invalid sweep specification; the message names the axis, the value and the point."""


class StoreMismatchError(ValueError):
    """The store holds a different sweep (config or package version) than the one requested."""


def package_version() -> str:
    """The version stamp of results and stores (package version + model revision)."""
    return VERSION_STAMP


def canonical_json(obj: Any) -> str:
    """Deterministic JSON (sorted keys, no whitespace, exact float repr) used for hashes."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True)


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


# --------------------------------------------------------------------------------------------
# Spec
# --------------------------------------------------------------------------------------------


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
    try:
        start, stop = float(start), float(stop)
    except (TypeError, ValueError):
        raise ValueError(f"axis {name!r}: start/stop must be numbers (got {spec['start']!r}, {spec['stop']!r})") from None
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
    if len(parts) < 2 or parts[0] not in _MODELS:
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
        loc = ".".join(str(p) for p in e["loc"])
        msg = str(e["msg"]).removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            msg = f"{loc}: unknown key"
        elif loc and not msg.startswith(("axis", "point", "sweep", "base")):
            msg = f"{loc}: {msg} (value {e.get('input')!r})"
        msgs.append(msg)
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
            raw = load_toml(path)
            unknown = set(raw) - set(tables)
            if unknown:
                raise ValueError(f"base config {str(path)!r}: unknown top-level key(s) {sorted(unknown)}")
            tables = {k: dict(raw.get(k, {})) for k in tables}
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
            vals = [x.item() if isinstance(x, np.generic) else x for x in vals]
            if not vals:
                raise ValueError(f"axis {name!r}: empty list of values")
            for x in vals:
                if not isinstance(x, (int, float, str, bool)):
                    raise ValueError(f"axis {name!r}: value {x!r} is not a number, string or boolean")
            out[str(name)] = list(vals)
        return out

    @model_validator(mode="after")
    def _check_points(self) -> "SweepSpec":
        tables = self._base_tables()
        for name in self.axes:
            _check_dotted(name, tables)
        if self.mode == "list":
            lens = {n: len(v) for n, v in self.axes.items()}
            if len(set(lens.values())) > 1:
                raise ValueError(f"mode 'list' zips the axes, so they need equal lengths; got {lens}")
        else:
            for n, vals in self.axes.items():
                seen = set()
                for x in vals:
                    if x in seen:
                        raise ValueError(f"axis {n!r}: value {x!r} appears twice (grid coordinates must be unique)")
                    seen.add(x)
        self._validate_all_points(tables)
        return self

    # -- points --------------------------------------------------------------------------
    def _base_tables(self) -> dict[str, dict]:
        return {
            "robot": self.robot.model_dump(mode="json"),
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
        tables = copy.deepcopy(_tables if _tables is not None else self._base_tables())
        for name, value in self.point_coords(index).items():
            _set_in(tables, name, value)
        return tables

    def _validate_all_points(self, tables: dict) -> None:
        errors: dict[str, list[int]] = {}
        for i in range(self.n_points):
            cfg = self.point_config(i, tables)
            for key, model in _MODELS.items():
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
        return {"name": self.name, "mode": self.mode, "axes": self.axes, **self._base_tables()}

    def config_hash(self) -> str:
        return hashlib.sha256(canonical_json(self.config_dict()).encode()).hexdigest()

    # -- loading -------------------------------------------------------------------------
    @classmethod
    def from_toml(cls, path: str | Path) -> "SweepSpec":
        """Load a study TOML: ``[sweep]`` (name, base, mode, description), ``[sweep.axes]``, and
        optional top-level ``[robot]``/``[field]``/``[solver]`` tables merged over the base.
        A relative ``base`` path is relative to the study file."""
        path = Path(path)
        try:
            raw = load_toml(path)
        except FileNotFoundError:
            raise SweepSpecError(f"study file {str(path)!r} not found") from None
        except Exception as err:
            raise SweepSpecError(f"{path}: cannot parse TOML: {err}") from None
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


# --------------------------------------------------------------------------------------------
# Point functions
# --------------------------------------------------------------------------------------------


def default_point_fn(robot: Robot, field: Field, settings: SolverSettings) -> Any:
    """The real point function: :func:`paddlebot.simulate.steady_state` (imported lazily)."""
    from paddlebot.simulate import steady_state

    return steady_state(robot, field, settings)


class SyntheticFailure(RuntimeError):
    """Raised by :class:`SyntheticPoint` for the values in its ``fail_when``."""


@dataclass
class SyntheticPoint:
    """A cheap, deterministic stand-in for the simulator, for tests and benchmarks.

    Picklable (module-level class), so dask worker processes can run it. It sleeps ``sleep_s``,
    optionally writes one marker file per call into ``marker_dir`` (to count evaluations), raises
    :class:`SyntheticFailure` when a parameter equals one of ``fail_when[dotted]`` and returns a
    smooth function of disk radius, time constant, magnetized length and frequency, in the
    ``SteadyState.as_dict()`` format.
    """

    sleep_s: float = 0.0
    marker_dir: str | None = None
    fail_when: dict[str, list[Scalar]] = dc_field(default_factory=dict)

    def __call__(self, robot: Robot, field: Field, settings: SolverSettings) -> dict[str, Any]:
        models = {"robot": robot, "field": field, "solver": settings}
        f = field.frequency_Hz
        r = robot.disk.radius_m
        tau = robot.disk.time_constant_s
        lm = robot.cilium.magnetized_length_m
        if self.marker_dir:
            rec = {"robot": robot.name, "frequency_Hz": f, "radius_m": r, "time_constant_s": tau, "pid": os.getpid()}
            tmp = Path(self.marker_dir) / f".{uuid.uuid4().hex}.tmp"
            tmp.write_text(json.dumps(rec))
            os.replace(tmp, tmp.with_name(tmp.name[1:-4] + ".json"))
        if self.sleep_s > 0:
            time.sleep(self.sleep_s)
        for dotted, bad in self.fail_when.items():
            top, _, rest = dotted.partition(".")
            v = get_dotted(models[top], rest)
            if any(v == b or (isinstance(v, float) and isinstance(b, (int, float)) and math.isclose(v, b)) for b in bad):
                raise SyntheticFailure(f"synthetic failure at {dotted}={v!r}")
        swing = 150.0 * (lm / 2.5e-6) ** 0.3 / (1.0 + f * tau * 5.0)
        speed = 1e-6 * (r / 15e-6) * math.sin(2 * math.pi * min(f * tau, 0.9)) * math.exp(-f / 5.0)
        speed += 1e-9 * settings.segments / 50.0
        return {
            "mean_speed_m_s": speed,
            "tip_swing_deg": swing,
            "tip_angle_min_deg": 90.0 - swing / 2,
            "tip_angle_max_deg": 90.0 + swing / 2,
            "disk_angle_min_deg": robot.disk.stop_min_deg + 10.0 * f * tau,
            "disk_angle_max_deg": robot.disk.stop_max_deg - 10.0 * f * tau,
            "residual": 1e-9,
            "speed_change": 1e-7,
            "periods": 3 + int(10 * f * tau),
            "method": "synthetic",
        }


def _result_dict(res: Any) -> dict[str, Any]:
    if hasattr(res, "as_dict"):
        d = res.as_dict()
    elif is_dataclass(res) and not isinstance(res, type):
        d = asdict(res)
    elif isinstance(res, Mapping):
        d = dict(res)
    else:
        raise TypeError(f"point function returned {type(res).__name__}; expected SteadyState or a dict")
    out = {}
    for k, v in d.items():
        if isinstance(v, np.generic):
            v = v.item()
        out[str(k)] = v if isinstance(v, (int, float, str, bool)) or v is None else str(v)
    return out


def _evaluate(point_fn: Callable[..., Any], payload: dict[str, Any]) -> dict[str, Any]:
    """Run one point (on a worker): rebuild the models from the serialized config, call the point
    function and return a JSON-able record. Exceptions become a 'failed' record; warnings the
    point function raises are recorded (deduplicated) in ``warnings``."""
    t0 = time.perf_counter()
    rec: dict[str, Any] = {"index": payload["index"], "coords": payload["coords"], "host": socket.gethostname(), "pid": os.getpid()}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            cfg = payload["config"]
            robot = Robot.model_validate(cfg["robot"])
            fld = Field.model_validate(cfg["field"])
            settings = SolverSettings.model_validate(cfg["solver"])
            result = _result_dict(point_fn(robot, fld, settings))
            speed = result.get("mean_speed_m_s")
            if not isinstance(speed, (int, float)) or not math.isfinite(speed):
                raise ValueError(f"point function returned a non-finite or missing mean_speed_m_s ({speed!r})")
            rec.update(status="ok", error="", result=result)
        except Exception as err:  # noqa: BLE001 - every failure is recorded, the sweep goes on
            rec.update(status="failed", error=f"{type(err).__name__}: {err}", result={})
    rec["warnings"] = "; ".join(dict.fromkeys(f"{w.category.__name__}: {w.message}" for w in caught))
    rec["compute_time_s"] = time.perf_counter() - t0
    rec["finished"] = _now()
    return rec


def _evaluate_many(point_fn: Callable[..., Any], payloads: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Evaluate a chunk of points on one worker (see :func:`_evaluate`)."""
    return [_evaluate(point_fn, p) for p in payloads]


# --------------------------------------------------------------------------------------------
# Store
# --------------------------------------------------------------------------------------------


def _atomic_write(path: Path, text: str, durable: bool = False) -> None:
    """Write-to-temp then rename: a killed process leaves either the old file or the new one.

    Point records are not fsynced (``durable=False``): a process kill cannot lose data that the
    OS has accepted, and fsync on every point cost ~2 ms of the driver's time per point (the
    driver shares the cores with the workers). After an OS crash a torn record fails to parse and
    is recomputed. The store's metadata is written durably."""
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)
        if durable:
            fh.flush()
            os.fsync(fh.fileno())
    os.replace(tmp, path)


def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(d, dict):
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(_flatten(v, f"{prefix}{k}."))
        return out
    return {prefix.rstrip("."): d}


def _diff(a: dict, b: dict, limit: int = 6) -> str:
    fa, fb = _flatten(a), _flatten(b)
    diffs = []
    for k in sorted(set(fa) | set(fb)):
        if fa.get(k, "<absent>") != fb.get(k, "<absent>"):
            diffs.append(f"{k}: store {fa.get(k, '<absent>')!r} vs spec {fb.get(k, '<absent>')!r}")
    more = f" (+{len(diffs) - limit} more)" if len(diffs) > limit else ""
    return "; ".join(diffs[:limit]) + more


class SweepStore:
    """A sweep's on-disk store: a directory holding ``.sweep/sweep.json`` (config, version,
    created), ``.sweep/points/p<index>.json`` (one file per finished point, written atomically)
    and, once all points are done, the assembled dataset as a consolidated Zarr v3 group."""

    def __init__(self, path: str | Path, spec: SweepSpec, meta: dict[str, Any]):
        self.path = Path(path)
        self.spec = spec
        self.meta = meta

    @property
    def meta_dir(self) -> Path:
        return self.path / _META_DIR

    @property
    def points_dir(self) -> Path:
        return self.meta_dir / "points"

    @classmethod
    def open(cls, path: str | Path, spec: SweepSpec, overwrite: bool = False) -> "SweepStore":
        """Open (resume) or create the store at ``path`` for ``spec``.

        Refuses (:class:`StoreMismatchError`) a store made for a different config or package
        version, unless ``overwrite`` (which deletes it first); never deletes a directory that is
        not a sweep store."""
        path = Path(path)
        meta_file = path / _META_DIR / "sweep.json"
        version = package_version()
        if meta_file.is_file():
            meta = json.loads(meta_file.read_text())
            problem = None
            if meta.get("format") != STORE_FORMAT:
                problem = f"store format {meta.get('format')!r} is not {STORE_FORMAT!r}"
            elif meta.get("config") != json.loads(canonical_json(spec.config_dict())):
                problem = "its config differs from the spec: " + _diff(meta.get("config", {}), json.loads(canonical_json(spec.config_dict())))
            elif meta.get("paddlebot_version") != version:
                problem = f"it was made by paddlebot {meta.get('paddlebot_version')}, this is {version}"
            if problem is None:
                return cls(path, spec, meta)
            if not overwrite:
                raise StoreMismatchError(
                    f"store {str(path)!r} holds a different sweep ({problem}); use another store path, "
                    "or overwrite=True (CLI: --overwrite) to discard it"
                )
            shutil.rmtree(path)
        elif path.exists() and (not path.is_dir() or any(path.iterdir())):
            raise StoreMismatchError(f"{str(path)!r} exists and is not a paddlebot sweep store; refusing to use it")
        (path / _META_DIR / "points").mkdir(parents=True, exist_ok=True)
        meta = {
            "format": STORE_FORMAT,
            "name": spec.name,
            "config": json.loads(canonical_json(spec.config_dict())),
            "config_hash": spec.config_hash(),
            "paddlebot_version": version,
            "n_points": spec.n_points,
            "created": _now(),
            "complete": False,
        }
        _atomic_write(meta_file, json.dumps(meta, indent=1), durable=True)
        return cls(path, spec, meta)

    def _point_file(self, index: int) -> Path:
        return self.points_dir / f"p{index:09d}.json"

    def load_records(self) -> dict[int, dict[str, Any]]:
        """All stored point records by index (temp files of interrupted writes are removed)."""
        recs: dict[int, dict[str, Any]] = {}
        for p in self.points_dir.iterdir():
            if p.name.endswith(".tmp"):
                with contextlib.suppress(OSError):
                    p.unlink()
                continue
            if not (p.name.startswith("p") and p.suffix == ".json"):
                continue
            try:
                rec = json.loads(p.read_text())
            except (OSError, ValueError):  # cannot happen with atomic writes; treat as missing
                p.unlink(missing_ok=True)
                continue
            i = int(rec["index"])
            if p.name != self._point_file(i).name or rec.get("coords") != json.loads(canonical_json(self.spec.point_coords(i))):
                raise StoreMismatchError(f"store {str(self.path)!r}: point file {p.name} does not match the spec's point {i}")
            recs[i] = rec
        return recs

    def write_record(self, rec: dict[str, Any]) -> None:
        """Store one finished point atomically (write to a temp file, rename)."""
        _atomic_write(self._point_file(int(rec["index"])), json.dumps(rec))

    def drop_records(self, indices: Iterator[int] | Sequence[int]) -> None:
        for i in indices:
            self._point_file(i).unlink(missing_ok=True)
        self._set_meta(complete=False)

    def _set_meta(self, **kw: Any) -> None:
        if all(self.meta.get(k) == v for k, v in kw.items()):
            return
        self.meta.update(kw)
        _atomic_write(self.meta_dir / "sweep.json", json.dumps(self.meta, indent=1), durable=True)

    def write_result(self, ds: xr.Dataset) -> None:
        """Write the assembled dataset as a consolidated Zarr group at the store root."""
        self._set_meta(complete=False)
        out = ds.copy()
        for v in out.variables.values():
            v.encoding = {}
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*not recognized as a component of a Zarr hierarchy.*")
            warnings.filterwarnings("ignore", message=".*Consolidated metadata.*")
            out.to_zarr(self.path, mode="a", consolidated=True)
        self._set_meta(complete=True, completed=_now())


# --------------------------------------------------------------------------------------------
# Assembly
# --------------------------------------------------------------------------------------------


def _param_meta(dotted: str) -> dict[str, str]:
    top, *rest = dotted.split(".")
    model: Any = _MODELS.get(top)
    info = None
    for part in rest:
        if not (isinstance(model, type) and issubclass(model, BaseModel)) or part not in model.model_fields:
            return {}
        info = model.model_fields[part]
        model = info.annotation
    if info is None:
        return {}
    extra = info.json_schema_extra if isinstance(info.json_schema_extra, dict) else {}
    meta = {"long_name": info.description or dotted}
    if "unit" in extra:
        meta["units"] = str(extra["unit"]) or "1"
    return meta


def _assemble(spec: SweepSpec, records: Mapping[int, dict[str, Any]], created: str) -> xr.Dataset:
    n, shape, dims = spec.n_points, spec.shape, spec.dims
    arrays: dict[str, np.ndarray] = {}
    for name, (_, _, _, kind) in OUTPUT_VARS.items():
        if kind == "float":
            arrays[name] = np.full(n, np.nan)
        elif kind == "int":
            arrays[name] = np.full(n, -1, dtype=np.int64)
        else:
            arrays[name] = np.full(n, "", dtype=object)
    status = np.full(n, "missing", dtype=object)
    error = np.full(n, "", dtype=object)
    warns = np.full(n, "", dtype=object)
    ctime = np.full(n, np.nan)
    for i, rec in records.items():
        status[i] = rec["status"]
        error[i] = rec.get("error", "")
        warns[i] = rec.get("warnings", "")
        ctime[i] = rec.get("compute_time_s", np.nan)
        res = rec.get("result") or {}
        for name, (key, _, _, kind) in OUTPUT_VARS.items():
            v = res.get(key)
            if v is None:
                continue
            if kind == "float":
                arrays[name][i] = float(v)
            elif kind == "int":
                arrays[name][i] = int(v)
            else:
                arrays[name][i] = str(v)
    data_vars = {}
    for name, (_, units, long_name, _) in OUTPUT_VARS.items():
        attrs = {"long_name": long_name}
        if units:
            attrs["units"] = units
        data_vars[name] = (dims, arrays[name].reshape(shape), attrs)
    data_vars["status"] = (dims, status.reshape(shape), {"long_name": "point status: ok, failed or missing"})
    data_vars["error"] = (dims, error.reshape(shape), {"long_name": "error message of a failed point"})
    data_vars["warnings"] = (dims, warns.reshape(shape), {"long_name": "warnings raised by the point function"})
    data_vars["compute_time_s"] = (dims, ctime.reshape(shape), {"units": "s", "long_name": "wall time of the point function"})
    if spec.mode == "grid":
        coords = {name: (name, np.asarray(vals), _param_meta(name)) for name, vals in spec.axes.items()}
    else:
        coords = {"point": ("point", np.arange(n), {"long_name": "point index"})}
        coords.update({name: ("point", np.asarray(vals), _param_meta(name)) for name, vals in spec.axes.items()})
    n_ok = int(sum(s == "ok" for s in status))
    n_failed = int(sum(s == "failed" for s in status))
    attrs = {
        "title": f"paddlebot sweep {spec.name}",
        "sweep_name": spec.name,
        "sweep_mode": spec.mode,
        "sweep_config": canonical_json(spec.config_dict()),
        "config_hash": spec.config_hash(),
        "paddlebot_version": package_version(),
        "created": created,
        "n_points": n,
        "n_ok": n_ok,
        "n_failed": n_failed,
        "n_missing": n - n_ok - n_failed,
    }
    if spec.description:
        attrs["description"] = spec.description
    return xr.Dataset(data_vars, coords=coords, attrs=attrs)


def load_sweep(store: str | Path) -> xr.Dataset:
    """Assemble the dataset of a (possibly incomplete) store from its point log; points not yet
    computed have status 'missing'."""
    path = Path(store)
    meta_file = path / _META_DIR / "sweep.json"
    if not meta_file.is_file():
        raise StoreMismatchError(f"{str(path)!r} is not a paddlebot sweep store (no {_META_DIR}/sweep.json)")
    meta = json.loads(meta_file.read_text())
    cfg = dict(meta["config"])
    spec = SweepSpec(
        name=cfg.pop("name"), mode=cfg.pop("mode"), axes=cfg.pop("axes"),
        robot=cfg.pop("robot"), field=cfg.pop("field"), solver=cfg.pop("solver"),
    )
    st = SweepStore(path, spec, meta)
    return _assemble(spec, st.load_records(), meta["created"])


# --------------------------------------------------------------------------------------------
# Execution
# --------------------------------------------------------------------------------------------


@dataclass
class _Job:
    spec: SweepSpec
    store: SweepStore | None
    records: dict[int, dict[str, Any]]
    pending: list[int]
    created: str


def _make_job(spec: SweepSpec, store: str | Path | None, overwrite: bool, retry_failed: bool) -> _Job:
    if store is None:
        return _Job(spec, None, {}, list(range(spec.n_points)), _now())
    st = SweepStore.open(store, spec, overwrite=overwrite)
    records = st.load_records()
    if retry_failed:
        failed = [i for i, r in records.items() if r["status"] != "ok"]
        st.drop_records(failed)
        for i in failed:
            del records[i]
    pending = [i for i in range(spec.n_points) if i not in records]
    return _Job(spec, st, records, pending, st.meta["created"])


@contextlib.contextmanager
def _executor(client: Any, scheduler: str | None, workers: int | None) -> Iterator[Any]:
    """Yield a dask Client (or None for the in-process serial path)."""
    if isinstance(client, str):
        if client != "serial":
            raise ValueError(f"client must be a dask.distributed.Client, 'serial' or None, got {client!r}")
        yield None
        return
    if client is not None:
        yield client
        return
    from dask.distributed import Client, LocalCluster

    if scheduler:
        c = Client(scheduler)
        try:
            yield c
        finally:
            c.close()
        return
    n = workers or os.cpu_count() or 1
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*Port .* is already in use.*")
        cluster = LocalCluster(
            n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
        )
    c = Client(cluster)
    try:
        yield c
    finally:
        c.close()
        cluster.close()


class _Progress:
    def __init__(self, enabled: bool, total: int, label: str):
        self.enabled = enabled and total > 0
        self.total, self.label = total, label
        self._p = None

    def __enter__(self) -> "_Progress":
        if self.enabled:
            from rich.console import Console
            from rich.progress import (
                BarColumn, MofNCompleteColumn, Progress, ProgressColumn, TextColumn,
                TimeElapsedColumn, TimeRemainingColumn,
            )
            from rich.text import Text

            class _Rate(ProgressColumn):
                def render(self, task: Any) -> Text:
                    s = task.finished_speed or task.speed
                    return Text(f"{s:.2f} pt/s" if s else "-- pt/s")

            console = Console(stderr=True)
            # On a non-terminal (CI log) rich draws no live bar: only the final state is printed.
            self._p = Progress(
                TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), _Rate(),
                TextColumn("failed {task.fields[failed]}"), TimeElapsedColumn(), TextColumn("ETA"),
                TimeRemainingColumn(), console=console, transient=False,
            )
            self._p.__enter__()
            self._task = self._p.add_task(self.label, total=self.total, failed=0)
            self._failed = 0
        return self

    def advance(self, failed: bool) -> None:
        if self._p is not None:
            self._failed += bool(failed)
            self._p.update(self._task, advance=1, failed=self._failed)

    def __exit__(self, *exc: Any) -> None:
        if self._p is not None:
            self._p.__exit__(*exc)


def _payload(spec: SweepSpec, index: int, tables: dict) -> dict[str, Any]:
    return {
        "index": index,
        "coords": json.loads(canonical_json(spec.point_coords(index))),
        "config": spec.point_config(index, tables),
    }


def _run_jobs(
    jobs: Sequence[_Job], client: Any, scheduler: str | None, workers: int | None,
    point_fn: Callable[..., Any], progress: bool, label: str,
) -> None:
    """Evaluate the pending points of all jobs in one batch; store each record as it arrives."""
    total = sum(len(j.pending) for j in jobs)
    if total == 0:
        return
    if getattr(point_fn, "__module__", None) == __name__ and getattr(point_fn, "__name__", "") == "default_point_fn":
        # fail fast instead of recording every point as failed (failed points count as done)
        try:
            import paddlebot.simulate  # noqa: F401
        except ImportError as err:
            raise RuntimeError(f"the default point function needs paddlebot.simulate, which does not import: {err}") from err

    def accept(job: _Job, rec: dict[str, Any]) -> None:
        if job.store is not None:
            job.store.write_record(rec)
        job.records[int(rec["index"])] = rec

    tables = [j.spec._base_tables() for j in jobs]
    with _executor(client, scheduler, workers) as ex, _Progress(progress, total, label) as bar:
        if ex is None:
            for job, tab in zip(jobs, tables):
                for i in job.pending:
                    rec = _evaluate(point_fn, _payload(job.spec, i, tab))
                    accept(job, rec)
                    bar.advance(rec["status"] != "ok")
            return
        from dask.distributed import as_completed

        token = uuid.uuid4().hex[:8]
        futures: dict[Any, list[tuple[_Job, int]]] = {}
        items = [(job, i, tab) for job, tab in zip(jobs, tables) for i in job.pending]
        # A steady state takes ~10 ms; dask's per-task cost is of that order, so points go in
        # chunks of up to 16 (about 4 chunks per worker), each stored as soon as its chunk returns.
        n_workers = max(1, len(ex.scheduler_info().get("workers", {})))
        chunk = max(1, min(16, math.ceil(len(items) / (4 * n_workers))))
        try:
            for c0 in range(0, len(items), chunk):
                group = items[c0:c0 + chunk]
                job0, i0, _ = group[0]
                fut = ex.submit(
                    _evaluate_many, point_fn, [_payload(job.spec, i, tab) for job, i, tab in group],
                    key=f"paddlebot-{job0.spec.name}-{i0}-{len(group)}-{token}", pure=False,
                )
                futures[fut] = [(job, i) for job, i, _ in group]
            for fut in as_completed(list(futures)):
                members = futures.pop(fut)
                try:
                    recs = fut.result()
                except Exception as err:  # worker lost repeatedly (KilledWorker), cancelled...
                    recs = [{
                        "index": i, "coords": json.loads(canonical_json(job.spec.point_coords(i))),
                        "status": "failed", "error": f"{type(err).__name__}: {err}", "result": {},
                        "finished": _now(),
                    } for job, i in members]
                for (job, _), rec in zip(members, recs):
                    accept(job, rec)
                    bar.advance(rec["status"] != "ok")
                fut.release()
        finally:
            if futures:
                with contextlib.suppress(Exception):
                    ex.cancel(list(futures))


def _finish(job: _Job) -> xr.Dataset:
    ds = _assemble(job.spec, job.records, job.created)
    if job.store is not None and ds.attrs["n_missing"] == 0 and not job.store.meta.get("complete"):
        job.store.write_result(ds)
    return ds


def run_sweep(
    spec: SweepSpec | str | Path,
    store: str | Path | None = None,
    client: Any = None,
    scheduler: str | None = None,
    workers: int | None = None,
    point_fn: Callable[..., Any] | None = None,
    progress: bool = True,
    overwrite: bool = False,
    retry_failed: bool = False,
) -> xr.Dataset:
    """Run a sweep and return its labelled dataset.

    Parameters
    ----------
    spec: a :class:`SweepSpec` or the path of a study TOML.
    store: directory of the resumable store (None: keep results in memory only). Re-running with
        the same store computes only the missing points.
    client: a ``dask.distributed.Client`` to run on, or ``"serial"`` (in-process, same point
        function, for references and debugging). None: ``scheduler`` or a new local cluster.
    scheduler: address of a running dask scheduler (``"tcp://host:8786"``).
    workers: worker processes of the local cluster (default: all cores).
    point_fn: ``f(robot, field, settings) -> SteadyState | dict``; must be importable by the
        workers (module level). Default: :func:`default_point_fn`.
    progress: show a rich progress bar on stderr.
    overwrite: discard a store that holds a different sweep instead of refusing it.
    retry_failed: recompute points stored as failed (default: failed points count as done).
    """
    if not isinstance(spec, SweepSpec):
        spec = SweepSpec.from_toml(spec)
    job = _make_job(spec, store, overwrite, retry_failed)
    _run_jobs([job], client, scheduler, workers, point_fn or default_point_fn, progress, spec.name)
    return _finish(job)


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def sweep_command(
    study_toml: Path,
    out: Path | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    overwrite: bool = False,
    retry_failed: bool = False,
    progress: bool = True,
) -> xr.Dataset:
    """CLI body: load the study, run it into ``<out>/<name>.zarr`` (out defaults to ``out``),
    print a summary table and return the dataset."""
    from rich.console import Console
    from rich.table import Table

    console = Console()
    spec = SweepSpec.from_toml(study_toml)
    store = Path(out or "out") / f"{spec.name}.zarr"
    t0 = time.perf_counter()
    ds = run_sweep(spec, store=store, scheduler=scheduler, workers=workers, progress=progress,
                   overwrite=overwrite, retry_failed=retry_failed)
    wall = time.perf_counter() - t0

    summary = Table(title=f"sweep {spec.name}", show_header=False)
    for k, v in [
        ("store", str(store)), ("mode", spec.mode),
        ("axes", ", ".join(f"{n} ({len(v)})" for n, v in spec.axes.items())),
        ("points", ds.attrs["n_points"]), ("ok", ds.attrs["n_ok"]), ("failed", ds.attrs["n_failed"]),
        ("wall time", f"{wall:.1f} s"), ("paddlebot", ds.attrs["paddlebot_version"]),
    ]:
        summary.add_row(k, str(v))
    console.print(summary)

    flat = ds.stack(_p=spec.dims) if spec.mode == "grid" and len(spec.dims) > 1 else ds
    dim = "_p" if "_p" in flat.dims else spec.dims[0]
    n = flat.sizes[dim]
    if n <= 40:
        t = Table(title="results")
        for name in spec.axes:
            t.add_column(name)
        for c in ("mean_speed (um/s)", "tip_swing_deg", "periods", "status"):
            t.add_column(c)
        for j in range(n):
            p = flat.isel({dim: j})
            t.add_row(
                *[_fmt(p[name].item()) for name in spec.axes],
                _fmt(float(p.mean_speed) * 1e6), _fmt(float(p.tip_swing_deg)), str(int(p.periods)), str(p.status.item()),
            )
        console.print(t)
    failed = [(j, flat.isel({dim: j})) for j in range(n) if flat.status.isel({dim: j}).item() == "failed"]
    for j, p in failed[:10]:
        coords = ", ".join(f"{name}={_fmt(p[name].item())}" for name in spec.axes)
        console.print(f"[red]failed[/red] {coords}: {p.error.item()}")
    if len(failed) > 10:
        console.print(f"... and {len(failed) - 10} more failed points (see the 'error' variable)")
    return ds
