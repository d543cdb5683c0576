"""Coil-system files (TOML, validated once here): three orthogonal coil axes and their drivers.

Format (SI units; docs/coils.md)::

    name = "helmholtz-10cm"

    [workspace]                    # the box the field map and the uniformity check cover
    half_size_mm = [10.0, 10.0, 10.0]

    [envelope]                     # what counts as a square wave the driver "can make"
    rise_level = 0.95              # the field must reach this fraction of B0 ...
    max_rise_fraction = 0.25       # ... within this fraction of each half period

    [driver]                       # defaults for every axis's driver ([axes.X.driver] overrides)
    mode = "current"               # "current" (current loop) or "voltage"
    voltage_limit_V = 48.0
    current_limit_A = 10.0
    bandwidth_Hz = 1000.0          # current mode

    [axes.x]
    kind = "helmholtz"             # "helmholtz" (spacing R), "maxwell" (3 coils), "custom" (spacing_m)
    radius_m = 0.10
    turns = 222                    # per coil (Maxwell: the central coil; the outer ones 49/64 of it)
    resistance_ohm = 6.0           # the axis's winding in series; or wire_diameter_m (copper)
    winding_radius_m = 0.008       # bundle radius for the computed inductance; or inductance_H

:func:`load_coils` returns a :class:`CoilSystem`; a mistake raises
:class:`paddlebot.params.ConfigError` naming the file, the key, its value and what is allowed.
"""

from __future__ import annotations

from functools import cached_property
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, field_validator, model_validator
from pydantic import Field as PField

from .. import units
from ..configfiles import load_toml
from ..params import CoilDriver, ConfigError, DriverLimits, validate
from . import geometry as geo
from .field import field_per_amp
from .geometry import AXES

__all__ = ["CoilSystem", "CoilAxis", "Workspace", "Envelope", "load_coils", "coils_from_dict",
           "AXES"]



def _rng(lo: float, hi: float, unit: str, **kw: Any) -> Any:
    return PField(ge=lo, le=hi, json_schema_extra={"unit": unit}, **kw)


class _M(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


class CoilAxis(_M):
    kind: Literal["helmholtz", "maxwell", "custom"] = "helmholtz"
    radius_m: float = _rng(1e-3, 10.0, "m")
    spacing_m: float | None = _rng(1e-4, 20.0, "m", default=None)
    turns: int = PField(ge=1, le=10**6, json_schema_extra={"unit": "turns"})
    resistance_ohm: float | None = _rng(1e-4, 1e5, "ohm", default=None)
    wire_diameter_m: float | None = _rng(1e-5, 0.05, "m", default=None)
    inductance_H: float | None = _rng(1e-8, 100.0, "H", default=None)
    winding_radius_m: float | None = _rng(1e-5, 1.0, "m", default=None)
    driver: DriverLimits = DriverLimits()

    @model_validator(mode="after")
    def _check(self) -> "CoilAxis":
        if self.kind == "custom" and self.spacing_m is None:
            raise ValueError("spacing_m is required for kind = 'custom' (the distance between the two coils, m)")
        if self.kind != "custom" and self.spacing_m is not None:
            raise ValueError(f"spacing_m = {self.spacing_m:g}: a {self.kind} axis fixes its spacing; "
                             f"use kind = 'custom' for another")
        if (self.resistance_ohm is None) == (self.wire_diameter_m is None):
            raise ValueError("give exactly one of resistance_ohm (ohm) and wire_diameter_m (m, copper)")
        if (self.inductance_H is None) == (self.winding_radius_m is None):
            raise ValueError("give exactly one of inductance_H (H) and winding_radius_m (m, computed: docs/coils.md)")
        if self.winding_radius_m is not None and self.winding_radius_m >= 0.5 * self.radius_m:
            raise ValueError(f"winding_radius_m = {self.winding_radius_m:g} must be < radius_m / 2 = "
                             f"{0.5 * self.radius_m:g} m (the inductance formula needs a thin winding)")
        return self

    @property
    def loops(self) -> list[tuple[float, float, float]]:
        """(position along the axis m, radius m, turns) of each coil."""
        return geo.axis_loops(self.kind, self.radius_m, self.turns, self.spacing_m)

    @property
    def inductance(self) -> float:
        """L (H): given, or computed from the geometry (coils.geometry)."""
        return self.inductance_H if self.inductance_H is not None else geo.axis_inductance(self.loops, self.winding_radius_m)

    @property
    def inductance_source(self) -> str:
        return "given" if self.inductance_H is not None else "computed (thin-ring self + elliptic mutual)"

    @property
    def resistance(self) -> float:
        """R (ohm): given, or that of the copper wire."""
        return self.resistance_ohm if self.resistance_ohm is not None else geo.wire_resistance(self.loops, self.wire_diameter_m)


class Workspace(_M):
    half_size_mm: tuple[float, float, float] = (10.0, 10.0, 10.0)

    @field_validator("half_size_mm", mode="before")
    @classmethod
    def _tuple(cls, v: Any) -> Any:
        return tuple(v) if isinstance(v, list) else v

    @model_validator(mode="after")
    def _pos(self) -> "Workspace":
        if not all(0 < h <= 1e4 for h in self.half_size_mm):
            raise ValueError(f"half_size_mm = {list(self.half_size_mm)} must be three numbers in (0, 1e4] mm")
        return self


class Envelope(_M):
    rise_level: float = _rng(0.5, 0.999, "", default=0.95)
    max_rise_fraction: float = _rng(0.01, 1.0, "", default=0.25)


class CoilSystem(_M):
    """Three orthogonal coil axes (x, y, z) and their drivers."""

    name: str = "coils"
    workspace: Workspace = Workspace()
    envelope: Envelope = Envelope()
    axes: dict[Literal["x", "y", "z"], CoilAxis]

    @model_validator(mode="after")
    def _all(self) -> "CoilSystem":
        missing = [a for a in AXES if a not in self.axes]
        if missing:
            raise ValueError(f"axes: missing {', '.join('axes.' + a for a in missing)} (a coil system drives x, y and z)")
        return self

    def axis(self, name: str) -> CoilAxis:
        return self.axes[name.strip("+-")]

    @cached_property
    def centre_T_per_A(self) -> dict[str, float]:
        """Field per ampere along each axis at the centre (T/A), from magpylib (coils.field)."""

        return {a: float(field_per_amp(self, a, np.zeros((1, 3)))[0, AXES.index(a)]) for a in AXES}

    def driver(self, axis: str, tesla_per_amp: float | None = None) -> CoilDriver:
        """The :class:`paddlebot.params.CoilDriver` of ``axis`` (the centre's T/A unless given)."""
        ax = self.axis(axis)
        k = self.centre_T_per_A[axis.strip("+-")] if tesla_per_amp is None else tesla_per_amp
        d = ax.driver
        return CoilDriver(mode=d.mode, resistance_ohm=ax.resistance, inductance_H=ax.inductance,
                          voltage_limit_V=d.voltage_limit_V, current_limit_A=d.current_limit_A,
                          tesla_per_amp=k, bandwidth_Hz=d.bandwidth_Hz)

    def workspace_half_m(self) -> np.ndarray:
        return units.from_mm(np.array(self.workspace.half_size_mm))


def amplitude_limit(system: CoilSystem, amplitude_T: float) -> str:
    """"" when every axis's driver holds ``amplitude_T`` at the centre (its current limit, and its
    voltage limit across the winding's R); else one line: the first axis that cannot, the current it
    needs, the limit it passes, and the largest amplitude (mT) all three axes make."""
    import math

    caps = {}
    for a in AXES:
        d = system.driver(a)
        i_cap, which = d.current_limit_A, f"current_limit_A = {d.current_limit_A:g} A"
        if d.voltage_limit_V / d.resistance_ohm < i_cap:
            i_cap = d.voltage_limit_V / d.resistance_ohm
            which = f"voltage_limit_V = {d.voltage_limit_V:g} V (R = {d.resistance_ohm:.4g} ohm)"
        caps[a] = (i_cap * d.tesla_per_amp, which, d)
    bad = [a for a in AXES if amplitude_T > caps[a][0] * (1 + 1e-12)]
    if not bad:
        return ""
    top_mT = units.mT(min(c[0] for c in caps.values()))
    k = 3 - math.floor(math.log10(top_mT)) if top_mT > 0 else 0
    top = math.floor(top_mT * 10**k) / 10**k  # 4 digits, rounded down: the value printed is allowed
    _, which, d = caps[bad[0]]
    need = amplitude_T / d.tesla_per_amp
    return (f"axis {bad[0]} needs {need:.4g} A (R I = {need * d.resistance_ohm:.4g} V), above its driver's {which}; "
            f"allowed (0, {top:g}] mT for this coil system")


def coils_from_dict(data: dict, where: str = "coils") -> CoilSystem:
    """Validate a coil-system table; ``[driver]`` defaults are merged into each axis's driver."""
    data = dict(data)
    defaults = data.pop("driver", {})
    if not isinstance(defaults, dict):
        raise ConfigError(f"{where}: driver must be a table ([driver]), got {defaults!r}")
    try:  # the defaults once, under their own name (not once per axis they are merged into)
        validate(DriverLimits, defaults, "driver.")
    except ConfigError as err:
        raise ConfigError(f"{where}: {err}") from None
    axes = data.get("axes")
    if isinstance(axes, dict):
        merged = {}
        for k, v in axes.items():
            if isinstance(v, dict):
                own = v.get("driver", {})
                v = {**v, "driver": {**defaults, **own} if isinstance(own, dict) else own}
            merged[k] = v
        data["axes"] = merged
    try:
        return validate(CoilSystem, data, "")
    except ConfigError as err:
        raise ConfigError(f"{where}: {err}") from None


def load_coils(path: str | Path) -> CoilSystem:
    """Load and validate a coil-system TOML file (:class:`paddlebot.params.ConfigError` on a mistake)."""
    data = load_toml(path)
    system = coils_from_dict(data, str(path))
    if "name" not in data:
        system = system.model_copy(update={"name": Path(path).stem})
    return system
