"""Validated robot, fluid, field and solver parameters (SI units inside).

Every model is a frozen pydantic model that rejects unknown keys. Bounds are physical
plausibility ranges; a value outside one is rejected with a message that names the field,
its value and the allowed range (which also catches values given in the wrong unit scale,
e.g. a length in micrometres where metres are expected). Defaults are those of
``shared/design.md`` section 6. :func:`validate` is the one place a table becomes a model, and
:func:`describe_error` the one formatter of what went wrong; reading and writing the files is
:mod:`paddlebot.configfiles`.
"""

from __future__ import annotations

import copy
import math
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    ValidationError,
    model_serializer,
    model_validator,
)
from pydantic import Field as PField

from .errors import ConfigError

__all__ = [
    "Fluid",
    "Cilium",
    "Disk",
    "Body",
    "Hydrodynamics",
    "HYDRO_MODELS",
    "Robot",
    "Field",
    "CoilDriver",
    "DriverLimits",
    "SolverSettings",
    "ConfigError",
    "validate",
    "describe_error",
    "robot_from_dict",
    "range_of",
    "unknown_keys",
    "set_dotted",
    "get_dotted",
    "Name",
    "SEED_MAX",
]

#: The largest seed (numpy's and scipy's generators take seeds in 0..2**32 - 1).
SEED_MAX = 2**32 - 1


def _file_safe(v: str) -> str:
    """A name that can be part of a file name: not empty, no path separator, no control character."""
    if not v or v in (".", "..") or any(c in "/\\" or ord(c) < 32 or ord(c) == 127 for c in v):
        raise ValueError(f"{v!r} must be a non-empty name without '/', '\\' or control characters "
                         f"(NUL, newline, ...): it names output files")
    return v


#: A robot's (or a set's) name: it becomes part of output file names.
Name = Annotated[str, AfterValidator(_file_safe)]


def _rng(lo: float, hi: float, unit: str, **kw: Any) -> Any:
    """A float field constrained to [lo, hi] with the range recorded for error messages."""
    return PField(ge=lo, le=hi, json_schema_extra={"unit": unit}, **kw)


class _Model(BaseModel):
    # strict: a number given as a string ("60e-6") is an error, not silently converted;
    # allow_inf_nan=False: NaN and inf are rejected like any other value out of range.
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True, strict=True, allow_inf_nan=False)


class Fluid(_Model):
    """Newtonian fluid."""

    viscosity_Pa_s: float = _rng(1e-5, 10.0, "Pa s", default=1.0e-3, description="dynamic viscosity")


class Cilium(_Model):
    """Elastic, inextensible, partly magnetized rod (the paddle's shaft)."""

    length_m: float = _rng(1e-6, 1e-2, "m", default=60e-6, description="total length L")
    magnetized_length_m: float = _rng(0.0, 1e-2, "m", default=2.5e-6, description="magnetized tip length L_m")
    diameter_m: float = _rng(1e-8, 1e-3, "m", default=0.8e-6, description="diameter d")
    youngs_modulus_Pa: float = _rng(1e3, 1e12, "Pa", default=0.3e6, description="Young's modulus E")
    magnetization_A_per_m: float = _rng(0.0, 2e6, "A/m", default=2.0e4, description="magnetization M")
    magnetization_angle_deg: float = _rng(
        -180.0, 180.0, "deg", default=-55.0,
        description="direction of M: the local tangent turned by this angle, counter-clockwise positive",
    )
    clamp_angle_deg: float = _rng(0.0, 180.0, "deg", default=90.0, description="base tangent angle alpha0 from +x")
    rft_length_m: float | None = _rng(
        1e-8, 1e-2, "m", default=None, description="RFT length q (default L/2); must satisfy d < q < L"
    )

    @model_validator(mode="after")
    def _check(self) -> "Cilium":
        if self.magnetized_length_m > self.length_m:
            raise ValueError(
                f"magnetized_length_m = {self.magnetized_length_m:g} must be <= length_m = {self.length_m:g} m"
            )
        if self.diameter_m >= self.length_m / 5:
            raise ValueError(
                f"diameter_m = {self.diameter_m:g} must be < length_m / 5 = {self.length_m / 5:g} m (slender rod)"
            )
        q = self.q_m
        if not (self.diameter_m < q < self.length_m):
            raise ValueError(
                f"rft_length_m = {q:g} must lie in (diameter_m, length_m) = ({self.diameter_m:g}, {self.length_m:g}) m"
            )
        return self

    @property
    def q_m(self) -> float:
        """RFT length q (m)."""
        return self.length_m / 2 if self.rft_length_m is None else self.rft_length_m

    @property
    def bending_stiffness_N_m2(self) -> float:
        """EI with I = pi d^4 / 64 (N m^2)."""
        return self.youngs_modulus_Pa * math.pi * self.diameter_m**4 / 64.0

    @property
    def moment_per_length_A_m(self) -> float:
        """Magnetic moment per unit length m = M pi d^2 / 4 (A m)."""
        return self.magnetization_A_per_m * math.pi * self.diameter_m**2 / 4.0


class Disk(_Model):
    """The magnetic disk (paddle blade) at the cilium tip."""

    radius_m: float = _rng(0.0, 1e-2, "m", default=15e-6, description="disk radius r_d (0: no disk)")
    time_constant_s: float = _rng(1e-6, 1e3, "s", default=0.2, description="feathering time constant tau_d (lag mode)")
    stop_min_deg: float = _rng(0.0, 90.0, "deg", default=5.0, description="lower stop (edge-on)")
    stop_max_deg: float = _rng(0.0, 90.0, "deg", default=85.0, description="upper stop (square)")
    mode: Literal["lag", "torque", "locked"] = PField(
        default="lag", description="lag: first-order lag toward a stop; torque: Eq 20; locked: fixed angle"
    )
    locked_angle_deg: float = _rng(0.0, 90.0, "deg", default=45.0, description="disk angle in locked mode")
    moment_A_m2: float = _rng(0.0, 1e-3, "A m^2", default=0.0, description="disk magnetic moment m_d (torque mode)")
    joint_friction_N_m_s: float = _rng(0.0, 1.0, "N m s", default=0.0, description="viscous joint friction (torque mode)")
    drag_law: Literal["stokes", "projected"] = PField(
        default="stokes", description="stokes: exact thin-disk tensor (Eq 17); projected: heuristic effective area"
    )

    @model_validator(mode="after")
    def _check(self) -> "Disk":
        if not self.stop_min_deg < self.stop_max_deg:
            raise ValueError(
                f"stop_min_deg = {self.stop_min_deg:g} must be < stop_max_deg = {self.stop_max_deg:g} (allowed 0-90 deg)"
            )
        if self.mode == "torque" and self.radius_m > 0 and self.moment_A_m2 <= 0:
            raise ValueError("moment_A_m2 must be > 0 in torque mode (allowed range (0, 1e-3] A m^2)")
        return self


class Body(_Model):
    """The robot's main body."""

    radius_m: float = _rng(1e-7, 1e-1, "m", default=100e-6, description="effective radius r_m")
    drag_law: Literal["paper", "sphere", "fixed"] = PField(
        default="paper", description="paper: 8.5 mu r_m (Eq 27); sphere: 6 pi mu r_m; fixed: body held (U = 0)"
    )


#: The hydrodynamic models (docs/model.md, *Which hydrodynamic model to trust when*).
HYDRO_MODELS = ("rft", "calibrated", "stokeslet")


class Hydrodynamics(_Model):
    """How the fluid's resistance is computed (a robot file's top-level ``[hydrodynamics]`` table).

    ``rft``: resistive-force theory along the cilium, an isolated disk and body, no interaction;
    ``stokeslet``: the whole robot in regularized Stokeslets (the reference; slow);
    ``calibrated``: RFT with corrections fitted to the reference. ``wall_height_m``: a no-slip
    plane wall parallel to the swim axis at this distance from the body's centre (None: unbounded
    fluid); the RFT model has no wall.
    """

    model: Literal["rft", "calibrated", "stokeslet"] = PField(
        default="rft", description="rft: resistive-force theory; calibrated: RFT fitted to the reference; "
                                   "stokeslet: the full regularized-Stokeslet reference")
    wall_height_m: float | None = _rng(
        1e-7, 1e-1, "m", default=None,
        description="distance from the body's centre to a no-slip wall parallel to the swim axis (None: no wall)",
    )

    @model_validator(mode="after")
    def _check(self) -> "Hydrodynamics":
        if self.model == "rft" and self.wall_height_m is not None:
            raise ValueError(f"wall_height_m = {self.wall_height_m:g} m needs model = 'calibrated' or "
                             "'stokeslet' (resistive-force theory has no wall)")
        return self

    def label(self) -> str:
        """The model as printed beside a result: ``rft``, ``calibrated (wall at 200 um)``."""
        wall = "" if self.wall_height_m is None else f" (wall at {self.wall_height_m * 1e6:.4g} um)"
        return f"{self.model}{wall}"


class Robot(_Model):
    """A paddle robot: a body carrying ``n_paddles`` identical, symmetrically placed paddles, in
    the fluid as ``hydrodynamics`` says."""

    name: Name = "default"
    n_paddles: int = PField(default=40, ge=1, le=100000, description="number of paddles N")
    fluid: Fluid = Fluid()
    cilium: Cilium = Cilium()
    disk: Disk = Disk()
    body: Body = Body()
    hydrodynamics: Hydrodynamics = Hydrodynamics()

    @model_serializer(mode="wrap")
    def _dump(self, handler: Any) -> Any:
        # the default model dumps as before the choice existed: cache keys and store hashes unchanged,
        # and any other model changes them
        d = handler(self)
        if isinstance(d, dict) and d.get("hydrodynamics") in (Hydrodynamics().model_dump(), None):
            d.pop("hydrodynamics", None)
        return d

    @model_validator(mode="after")
    def _check_wall(self) -> "Robot":
        h = self.hydrodynamics.wall_height_m
        reach = self.body.radius_m + self.cilium.length_m + self.disk.radius_m
        if h is not None and h <= reach:
            raise ValueError(
                f"hydrodynamics.wall_height_m = {h:g} m must exceed the robot's reach body.radius_m + "
                f"cilium.length_m + disk.radius_m = {reach:g} m (a paddle would cross the wall)")
        return self


class DriverLimits(_Model):
    """A coil driver's own settings: its mode and limits (a coil-system file's ``[driver]`` table).

    ``voltage`` mode: the driver applies the square wave +-R I0 (I0 the current of the commanded
    amplitude), so the current rises with tau = L/R; ``current`` mode: a current loop of first
    order with ``bandwidth_Hz``, its voltage clipped at +-``voltage_limit_V``.
    """

    mode: Literal["voltage", "current"] = "current"
    voltage_limit_V: float = _rng(1e-3, 1e5, "V", default=48.0, description="driver voltage limit")
    current_limit_A: float = _rng(1e-4, 1e5, "A", default=10.0, description="driver current limit")
    bandwidth_Hz: float = _rng(1e-3, 1e8, "Hz", default=1e3, description="current loop bandwidth (current mode)")


class CoilDriver(DriverLimits):
    """One coil axis behind its driver, as the realized waveform needs it (docs/coils.md): the
    driver's limits, the coil as an R-L load, and ``tesla_per_amp``, the field per ampere along the
    axis where the robot is.
    """

    resistance_ohm: float = _rng(1e-4, 1e5, "ohm", default=6.0, description="winding resistance R")
    inductance_H: float = _rng(1e-8, 100.0, "H", default=0.038, description="winding inductance L")
    tesla_per_amp: float = _rng(1e-9, 10.0, "T/A", default=2e-3, description="field per ampere at the robot")

    @property
    def time_constant_s(self) -> float:
        """L/R (s)."""
        return self.inductance_H / self.resistance_ohm


class Field(_Model):
    """Uniform drive field along the swim axis; with ``driver`` the square wave a coil and its
    driver realize (paddlebot.coils.driver), else the ideal wave."""

    waveform: Literal["square", "sine"] = "square"
    amplitude_T: float = _rng(0.0, 1.0, "T", default=7e-3, description="amplitude B0")
    frequency_Hz: float = _rng(1e-3, 1e4, "Hz", default=0.7, description="drive frequency f")
    duty: float = _rng(0.01, 0.99, "", default=0.5, description="square wave: fraction of the period at +B0")
    driver: CoilDriver | None = PField(default=None, description="coil and driver (None: the ideal wave)")

    @model_serializer(mode="wrap")
    def _dump(self, handler: Any) -> Any:
        # an ideal field dumps as before the driver existed: cache keys and store hashes unchanged
        d = handler(self)
        if isinstance(d, dict) and d.get("driver", 0) is None:
            d.pop("driver")
        return d

    @model_validator(mode="after")
    def _check_driver(self) -> "Field":
        d = self.driver
        if d is None:
            return self
        if self.waveform != "square":
            raise ValueError(f"waveform = {self.waveform!r}: a coil driver plays square waves only")
        current = self.amplitude_T / d.tesla_per_amp
        if current > d.current_limit_A * (1 + 1e-12):
            raise ValueError(f"amplitude_T = {self.amplitude_T:g} needs {current:.4g} A, above the driver's "
                             f"current_limit_A = {d.current_limit_A:g} A")
        if current * d.resistance_ohm > d.voltage_limit_V * (1 + 1e-12):
            raise ValueError(f"amplitude_T = {self.amplitude_T:g} needs {current * d.resistance_ohm:.4g} V "
                             f"(R I = {d.resistance_ohm:g} ohm x {current:.4g} A), above the driver's "
                             f"voltage_limit_V = {d.voltage_limit_V:g} V")
        return self

    @property
    def period_s(self) -> float:
        return 1.0 / self.frequency_Hz


class SolverSettings(_Model):
    """Numerical settings (docs/model.md, Numerics).

    ``accuracy = "controlled"`` (default): the mean speed is extrapolated from three nested meshes
    of about accuracy_segments/4, /2 and x1 links (Richardson, second order; the coarsest is
    refined where the cilium's length scales need it) at ``steps_per_stroke``,
    with an error estimate; the resolution is doubled (links up to ``max_segments``, steps up to
    ``max_steps_per_stroke``) until the estimate is within max(``accuracy_atol_m_s``,
    ``accuracy_rtol`` |U|), else a SimulationError says what was reached. ``"screening"``: the same
    with its own estimate at the relative tolerance max(``accuracy_rtol``, 1e-2)
    (solver.accuracy.SCREENING_RTOL), from the two coarsest meshes at half ``steps_per_stroke``, for
    searches that only rank designs (finalists must be re-solved controlled; docs/model.md,
    *Screening*). ``"fixed"``: one solve at ``segments`` and ``steps_per_stroke``, no estimate (for
    references and tests); ``segments`` is also the mesh on which control.execute marches a plan's
    switch transients.
    """

    accuracy: Literal["controlled", "screening", "fixed"] = PField(
        default="controlled",
        description="controlled: extrapolated speed within the tolerance; screening: the same at ~1e-2, "
                    "for ranking; fixed: one resolution",
    )
    accuracy_atol_m_s: float = _rng(1e-15, 1e-3, "m/s", default=1e-9, description="absolute speed tolerance")
    accuracy_rtol: float = _rng(1e-8, 0.5, "", default=1e-3, description="relative speed tolerance")
    segments: int = PField(default=48, ge=4, le=2000,
                           description="cilium links of one resolution (fixed; the mesh a plan's transients are marched on)")
    accuracy_segments: int = PField(default=24, ge=4, le=2000,
                                    description="controlled: links of the finest of the three first meshes")
    max_segments: int = PField(default=384, ge=4, le=2000, description="most links a controlled solve refines to")
    mesh: Literal["zoned", "uniform"] = PField(
        default="zoned", description="links: zoned (a joint where the magnetization starts) or uniform"
    )
    steps_per_stroke: int = PField(default=32, ge=4, le=100000, description="time steps per half period")
    max_steps_per_stroke: int = PField(default=512, ge=4, le=100000,
                                       description="most steps per stroke a controlled solve refines to")
    grading: float = _rng(1.0, 6.0, "", default=3.0, description="step grading exponent after each field switch")
    stepper: Literal["ros2", "ros34pw2"] = PField(
        default="ros34pw2", description="time stepper: ros2 (2nd-order W-method) or ros34pw2 (3rd-order W-method)"
    )
    method: Literal["shooting", "march"] = "shooting"
    state_tol: float = _rng(1e-12, 1e-1, "", default=1e-6, description="period-start state repeat, relative to swing")
    speed_rtol: float = _rng(1e-10, 1e-1, "", default=1e-4, description="mean speed repeat, relative")
    max_periods: int = PField(default=2000, ge=1, le=10**7, description="most periods integrated before giving up")
    transient_periods: int = PField(default=2, ge=0, le=10000, description="periods marched before shooting")

    @model_validator(mode="after")
    def _check(self) -> "SolverSettings":
        if self.accuracy != "fixed" and (self.max_segments < self.accuracy_segments
                                              or self.max_steps_per_stroke < self.steps_per_stroke):
            raise ValueError(f"max_segments = {self.max_segments} and max_steps_per_stroke = "
                             f"{self.max_steps_per_stroke} must be >= accuracy_segments = {self.accuracy_segments} and "
                             f"steps_per_stroke = {self.steps_per_stroke}")
        return self




def _short_array(e: Any) -> bool:
    return e["type"] == "missing" and bool(e["loc"]) and isinstance(e["loc"][-1], int)


def _format_error(err: ValidationError, model: type[BaseModel], prefix: str = "") -> str:
    errors = err.errors()
    needed: dict[tuple, int] = {}  # a fixed-length array given short: pydantic reports each missing item
    for e in filter(_short_array, errors):
        needed[e["loc"][:-1]] = max(needed.get(e["loc"][:-1], 0), e["loc"][-1] + 1)
    msgs = (describe_error(e, model, prefix, needed.get(e["loc"][:-1])) for e in errors)
    return "; ".join(dict.fromkeys(msgs))


def _bound(v: float) -> str:
    """A range's bound as text: short (``1e+06``), but exact where that would round it (a seed's 2**32 - 1)."""
    text = f"{v:g}"
    return text if float(text) == v else str(v)


def describe_error(e: Any, model: type[BaseModel], prefix: str = "", needed: int | None = None) -> str:
    """One pydantic error (an item of ``ValidationError.errors()`` raised by ``model``) as the text
    :func:`validate` reports: the dotted key, the value (truncated; never a whole table) and what is
    allowed (range and unit, type, or the model's own check). ``needed``: for an array given too
    short, how many values it takes (default: at least one more than the missing item's index)."""
    loc = ".".join(str(p) for p in e["loc"])
    where = f"{prefix}{loc}" if loc else prefix.rstrip(".")
    value = e.get("input")
    ctx = e.get("ctx") or {}
    if e["type"] == "extra_forbidden":
        return f"{where}: unknown key" + _suggest(model, e["loc"])
    if _short_array(e):
        n = len(value) if isinstance(value, (list, tuple)) else e["loc"][-1]
        need = f"{needed} needed" if needed is not None else f"at least {e['loc'][-1] + 1} needed"
        shown = _short(list(value) if isinstance(value, tuple) else value)  # as the TOML gave it
        return f"{where.rpartition('.')[0]} = {shown}: too few values ({n} given, {need})"
    if e["type"] == "missing":
        return f"{where}: missing required key"
    if "ge" in ctx or "le" in ctx or e["type"] in ("greater_than_equal", "less_than_equal"):
        unit = _unit_of(model, e["loc"])
        lo, hi = range_of(model, e["loc"])
        lo, hi = (ctx.get("ge", lo) if math.isinf(lo) else lo), (ctx.get("le", hi) if math.isinf(hi) else hi)
        return (f"{where} = {_short(value)} is outside the allowed range [{_bound(lo)}, {_bound(hi)}] {unit}".rstrip()
                + (" (wrong unit scale? values are SI)" if unit in ("m", "T", "s", "Pa") else ""))
    if e["type"] in _TYPE_ERRORS:
        unit = _unit_of(model, e["loc"])
        lo, hi = range_of(model, e["loc"])
        rng = f" in [{lo:g}, {hi:g}] {unit}".rstrip() if math.isfinite(lo) or math.isfinite(hi) else ""
        return f"{where} = {_short(value)} must be {_TYPE_ERRORS[e['type']]}{rng}"
    if e["type"] in ("value_error", "assertion_error"):
        # a model's own check: its message names the fields and values (never the whole table)
        msg = str(e["msg"]).removeprefix("Value error, ").removeprefix("Assertion failed, ")
        return f"{where}: {msg}" if where else msg
    return f"{where or model.__name__}: {e['msg']} (value {_short(value)})"


#: The most characters of a value an error message quotes.
_VALUE_CHARS = 60


def _short(value: Any) -> str:
    """``repr(value)`` for an error message, truncated; a table is named by its keys, never dumped."""
    if isinstance(value, dict):
        keys = ", ".join(str(k) for k in value)
        text = f"a table with keys {keys}" if keys else "an empty table"
    else:
        text = repr(value)
    return text if len(text) <= _VALUE_CHARS else text[:_VALUE_CHARS - 3] + "..."


def _model_at(model: type[BaseModel], loc: tuple) -> type[BaseModel] | None:
    """The model that holds the key at ``loc`` (its parent), through optional, list and dict fields."""
    m: type[BaseModel] | None = model
    for part in loc[:-1]:
        if isinstance(part, int) or m is None:
            continue
        if part in m.model_fields:
            found = _models_in(m.model_fields[part].annotation)
            m = found[0] if found else None
        # else: a dict key (e.g. an axis name) or a list index: the same value type
    return m


def _suggest(model: type[BaseModel], loc: tuple) -> str:
    """"; did you mean X?" for a misspelt key, with the keys allowed there."""
    import difflib

    parent = _model_at(model, loc)
    if parent is None or not loc:
        return ""
    allowed = list(parent.model_fields)
    close = difflib.get_close_matches(str(loc[-1]), allowed, n=1, cutoff=0.6)
    return f"; did you mean {close[0]}?" if close else f" (allowed: {', '.join(allowed)})"


_TYPE_ERRORS = {
    "float_type": "a number (not a string or other type)",
    "int_type": "a whole number (not a string or other type)",
    "bool_type": "true or false",
    "string_type": "a string",
    "finite_number": "a finite number (not NaN or inf)",
    "int_from_float": "a whole number",
}


def _models_in(ann: Any) -> list[type[BaseModel]]:
    """The pydantic models inside an annotation (``M``, ``M | None``, ``list[M]``, ``dict[K, M]``)."""
    import typing

    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return [ann]
    return [m for a in typing.get_args(ann) for m in _models_in(a)]


def _field_info(model: type[BaseModel], loc: tuple) -> Any:
    m: Any = model
    info = None
    for part in loc:
        if isinstance(part, int):
            continue  # a list or tuple index: the same field
        owners = [x for x in _models_in(m) if part in x.model_fields]
        if not owners:
            if isinstance(m, type) and issubclass(m, BaseModel):
                return None  # not a field of the model (an unknown key)
            continue  # a dict key (e.g. an axis name): the field's value type
        info = owners[0].model_fields[part]
        m = info.annotation
    return info


def _unit_of(model: type[BaseModel], loc: tuple) -> str:
    info = _field_info(model, loc)
    extra = getattr(info, "json_schema_extra", None) or {}
    return extra.get("unit", "") if isinstance(extra, dict) else ""


def range_of(model: type[BaseModel], loc: tuple) -> tuple[float, float]:
    info = _field_info(model, loc)
    lo, hi = -math.inf, math.inf
    for meta in getattr(info, "metadata", []):
        lo = getattr(meta, "ge", lo) if getattr(meta, "ge", None) is not None else lo
        hi = getattr(meta, "le", hi) if getattr(meta, "le", None) is not None else hi
    return lo, hi


def validate(model: type[BaseModel], data: dict, prefix: str = "") -> Any:
    """Validate ``data`` into ``model``; raise :class:`ConfigError` with a readable message."""
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise ConfigError(_format_error(err, model, prefix)) from None


def robot_from_dict(data: dict) -> Robot:
    return validate(Robot, data, "robot.")


def unknown_keys(table: dict, model: type[BaseModel], prefix: str) -> list[str]:
    """``"<prefix>key: unknown key; did you mean ...?"`` for each key of ``table`` (and its sub-tables)
    that ``model`` does not have."""
    out = []
    for k, v in table.items():
        if k not in model.model_fields:
            out.append(f"{prefix}{k}: unknown key" + _suggest(model, (k,)))
            continue
        sub = _models_in(model.model_fields[k].annotation)
        if isinstance(v, dict) and sub:
            out += unknown_keys(v, sub[0], f"{prefix}{k}.")
    return out


def get_dotted(model: BaseModel, dotted: str) -> Any:
    obj: Any = model
    for part in dotted.split("."):
        if not hasattr(obj, part):
            raise ConfigError(f"unknown parameter {dotted!r} (no {part!r} in {type(obj).__name__})")
        obj = getattr(obj, part)
    return obj


def set_dotted(model: BaseModel, dotted: str | dict[str, Any], value: Any = None) -> Any:
    """Return a validated copy of ``model`` with the parameter at ``dotted`` (e.g. 'disk.radius_m')
    set to ``value``; ``dotted`` may instead be a mapping {dotted name: value} applied together."""
    changes = dotted if isinstance(dotted, dict) else {dotted: value}
    data = copy.deepcopy(model.model_dump(exclude_defaults=False))
    for name, val in changes.items():
        parts = name.split(".")
        node = data
        for part in parts[:-1]:
            if not isinstance(node.get(part), dict):
                raise ConfigError(f"unknown parameter {name!r} for {type(model).__name__}")
            node = node[part]
        if parts[-1] not in node:
            raise ConfigError(f"unknown parameter {name!r} for {type(model).__name__}")
        node[parts[-1]] = val
    return validate(type(model), data, "")


