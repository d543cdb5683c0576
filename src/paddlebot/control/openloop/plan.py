"""The control plan: a sequence of field phases shared by every robot (SI units).

A :class:`Phase` is one stretch of the drive field: a field axis (the direction every robot's
body is aligned with during the phase, a unit 3-vector), a waveform, a frequency and either a
whole number of cycles (``n_cycles``) or, for a continuous LP plan, a duration. A :class:`Plan`
is the ordered list of phases plus the robot names it was made for and free-form metadata.

Physics reminder (design.md sec 4): a robot swims along its own body axis at the speed its speed
map gives for the phase's frequency; reversing the sign of a symmetric square wave does not
reverse it. A phase along axis ``d`` (unit vector) of duration ``t`` at frequency ``f`` therefore
moves robot ``i`` by ``U_i(f) * t * d`` (m); a phase along ``-x`` means the robots were turned round.

Plans round-trip through TOML (``to_toml``/``from_toml``) and JSON (``to_json``/``from_json``).
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path
from typing import Any, Literal, Sequence

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from ...configfiles import toml_table, toml_value
from ...params import Field as DriveField
from ...speedmap_format import read_speed_surface

__all__ = ["Phase", "Plan", "axis_label", "AXIS_VECTORS", "phase_displacements"]

#: Named field axes accepted by :class:`Phase` (``"x"`` is the same as ``"+x"``).
AXIS_VECTORS: dict[str, tuple[float, float, float]] = {
    "+x": (1.0, 0.0, 0.0),
    "+y": (0.0, 1.0, 0.0),
    "+z": (0.0, 0.0, 1.0),
    "-x": (-1.0, 0.0, 0.0),
    "-y": (0.0, -1.0, 0.0),
    "-z": (0.0, 0.0, -1.0),
}

_UNIT_TOL = 1e-6  # |axis| must be 1 within this (catches un-normalised vectors)
_CYCLE_RTOL = 1e-9  # duration_s vs n_cycles / frequency_Hz consistency


def axis_label(axis: Sequence[float]) -> str:
    """A short label: ``"+x"``, ``"-y"`` ... for a signed coordinate axis, else ``"(0.577,0.577,0.577)"``."""
    v = tuple(float(a) for a in axis)
    for name, ref in AXIS_VECTORS.items():
        if all(abs(a - b) <= 1e-12 for a, b in zip(v, ref)):
            return name
    return "(" + ",".join(f"{a:.3f}" for a in v) + ")"


class Phase(BaseModel):
    """One field phase.

    Attributes
    ----------
    axis : (3,) unit vector (or ``"x"``, ``"+y"``, ``"-z"`` ...): field axis = robots' body direction.
    waveform : ``"square"`` (bipolar, +B0 for ``duty`` of each period, then -B0) or ``"sine"``.
    frequency_Hz : drive frequency f (Hz), > 0.
    n_cycles : whole number of cycles (>= 1) or ``None`` for a continuous-duration phase.
    duration_s : phase duration (s); filled from ``n_cycles / frequency_Hz`` for whole-cycle phases.
    amplitude_T : field amplitude B0 (T), default 7 mT.
    duty : square wave: the fraction of each period at +B0 (default 0.5; a sine's is 0.5).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    axis: tuple[float, float, float]
    waveform: Literal["square", "sine"] = "square"
    frequency_Hz: float = Field(gt=0.0, le=1e4)
    n_cycles: int | None = Field(default=None, ge=1)
    duration_s: float | None = Field(default=None, gt=0.0)
    amplitude_T: float = Field(default=7e-3, gt=0.0, le=1.0)
    duty: float = Field(default=0.5, ge=0.01, le=0.99)

    @field_validator("axis", mode="before")
    @classmethod
    def _axis(cls, v: Any) -> Any:
        if isinstance(v, str):
            key = v.strip().lower()
            key = key if key.startswith(("+", "-")) else "+" + key
            if key not in AXIS_VECTORS:
                raise ValueError(f"axis {v!r} is not one of x, y, z, +x, -x, +y, -y, +z, -z or a 3-vector")
            return AXIS_VECTORS[key]
        arr = np.asarray(v, dtype=float)
        if arr.shape != (3,) or not np.all(np.isfinite(arr)):
            raise ValueError(f"axis must be a finite 3-vector, got {v!r}")
        norm = float(np.linalg.norm(arr))
        if abs(norm - 1.0) > _UNIT_TOL:
            raise ValueError(f"axis must be a unit vector (|axis| = {norm:.6g}); normalise it")
        if abs(norm - 1.0) > 1e-12:  # only touch the bits when needed, so round trips are exact
            arr = arr / norm
        return tuple(float(a) + 0.0 for a in arr)  # + 0.0 turns -0.0 into 0.0

    @model_validator(mode="after")
    def _duration(self) -> "Phase":
        if self.n_cycles is None and self.duration_s is None:
            raise ValueError("a phase needs n_cycles (whole cycles) or duration_s (continuous plan)")
        if self.n_cycles is not None:
            exact = self.n_cycles / self.frequency_Hz
            if self.duration_s is not None and abs(self.duration_s - exact) > _CYCLE_RTOL * exact:
                raise ValueError(
                    f"duration_s = {self.duration_s!r} disagrees with n_cycles / frequency_Hz = {exact!r} s"
                )
            object.__setattr__(self, "duration_s", exact)
        if self.waveform == "sine" and self.duty != 0.5:
            raise ValueError(f"duty = {self.duty:g}: a sine wave has no duty cycle (leave it at 0.5)")
        return self

    @property
    def drive(self) -> DriveField:
        """The phase's drive as a :class:`paddlebot.params.Field` (waveform, amplitude, frequency, duty)."""
        return DriveField(waveform=self.waveform, amplitude_T=self.amplitude_T, frequency_Hz=self.frequency_Hz,
                          duty=self.duty)

    @property
    def axis_vector(self) -> np.ndarray:
        """The field axis as a (3,) float array."""
        return np.array(self.axis, dtype=float)

    @property
    def label(self) -> str:
        """Axis label (``"+x"`` ... or the rounded vector)."""
        return axis_label(self.axis)

    @property
    def cycles(self) -> float:
        """Number of cycles (float; equals ``n_cycles`` for a whole-cycle phase)."""
        return float(self.n_cycles) if self.n_cycles is not None else self.duration_s * self.frequency_Hz

    @property
    def is_whole_cycle(self) -> bool:
        return self.n_cycles is not None


def _clean(value: Any) -> Any:
    """Make metadata TOML/JSON-safe and round-trip stable (numpy -> python, drop None, inf -> str)."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items() if v is not None}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_clean(v) for v in (value.tolist() if isinstance(value, np.ndarray) else value)]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        f = float(value)
        return f if math.isfinite(f) else repr(f)  # JSON has no inf/nan
    if isinstance(value, (str, Path)):
        return str(value)
    raise TypeError(f"plan metadata value {value!r} of type {type(value).__name__} is not serialisable")


class Plan(BaseModel):
    """An ordered list of field phases applied to all ``robots`` at once.

    ``meta`` is free-form (planner settings, starts/targets, solver info); it is cleaned on
    construction so that it survives TOML and JSON round trips unchanged (``None`` entries are
    dropped, non-finite floats become strings).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    phases: list[Phase] = Field(default_factory=list)
    robots: list[str]
    meta: dict[str, Any] = Field(default_factory=dict)

    @field_validator("meta", mode="before")
    @classmethod
    def _meta(cls, v: Any) -> Any:
        return _clean(dict(v or {}))

    @field_validator("robots")
    @classmethod
    def _robots(cls, v: list[str]) -> list[str]:
        if not v:
            raise ValueError("a plan needs at least one robot")
        if len(set(v)) != len(v):
            raise ValueError(f"robot names must be unique, got {v}")
        return v

    # ------------------------------------------------------------------ properties
    @property
    def n_phases(self) -> int:
        return len(self.phases)

    @property
    def durations_s(self) -> np.ndarray:
        """(n_phases,) phase durations (s)."""
        return np.array([p.duration_s for p in self.phases], dtype=float)

    @property
    def start_times_s(self) -> np.ndarray:
        """(n_phases,) start time of each phase (s); phases run back to back from t = 0."""
        d = self.durations_s
        return np.concatenate([[0.0], np.cumsum(d)[:-1]]) if d.size else d

    @property
    def total_duration_s(self) -> float:
        return float(self.durations_s.sum())

    @property
    def is_whole_cycle(self) -> bool:
        """True when every phase has an integer number of cycles."""
        return all(p.is_whole_cycle for p in self.phases)

    # ------------------------------------------------------------------ predictions
    def speed_matrix(self, speed_maps: Sequence[Any]) -> np.ndarray:
        """(n_robots, n_phases) speed U_i (m/s) in each phase's drive.

        ``speed_maps`` are ``mean_speed`` DataArrays: frequency maps (dim ``frequency``, Hz; they hold
        for every phase's amplitude and duty) or speed surfaces (the slice at each phase's amplitude
        and duty, which must be on the surface's grid); they are matched to ``robots`` by their
        ``attrs["robot"]`` (or by position if names are missing). Values between grid frequencies
        are linearly interpolated; a frequency outside a map's range or a drive off a surface's
        grid raises ValueError.
        """
        maps = _match_maps(self.robots, speed_maps)
        f = np.array([p.frequency_Hz for p in self.phases], dtype=float)
        out = np.zeros((len(self.robots), f.size))
        for i, da in enumerate(maps):
            s = read_speed_surface(da, i)
            grid = s.frequencies_Hz
            if f.size and (f.min() < grid[0] * (1 - 1e-12) or f.max() > grid[-1] * (1 + 1e-12)):
                raise ValueError(
                    f"{self.robots[i]}: plan frequencies {f.min():g}-{f.max():g} Hz leave the speed map's "
                    f"range {grid[0]:g}-{grid[-1]:g} Hz"
                )
            for k, p in enumerate(self.phases):
                at = s.slice_index(p.amplitude_T, p.duty)
                if at is None:
                    raise ValueError(f"{self.robots[i]}: phase {k} ({p.amplitude_T:g} T, duty {p.duty:g}) is off the "
                                     f"speed surface's grid ({s.amplitudes_T.tolist()} T x duties {s.duties.tolist()})")
                out[i, k] = np.interp(f[k], grid, s.speeds_m_s[at])
        return out

    def phase_displacements(self, speed_maps: Sequence[Any]) -> np.ndarray:
        """(n_phases, n_robots, 3) displacement of each robot in each phase (m)."""
        return phase_displacements(self.speed_matrix(speed_maps), self)

    def predicted_displacements(self, speed_maps: Sequence[Any]) -> np.ndarray:
        """(n_robots, 3) net displacement of each robot predicted from the speed maps (m)."""
        return self.phase_displacements(speed_maps).sum(axis=0)

    # ------------------------------------------------------------------ I/O
    def to_dict(self) -> dict[str, Any]:
        return self.model_dump(mode="json", exclude_none=True)

    def to_json(self, path: str | Path | None = None, indent: int = 2) -> str:
        """The plan as JSON text; also written to ``path`` when given."""
        text = json.dumps(self.to_dict(), indent=indent)
        if path is not None:
            Path(path).write_text(text + "\n")
        return text

    @classmethod
    def from_json(cls, text_or_path: str | Path) -> "Plan":
        """Load from JSON text or a path to a ``.json`` file."""
        text = _read_if_path(text_or_path)
        return cls.model_validate(json.loads(text))

    def to_toml(self, path: str | Path | None = None) -> str:
        """The plan as TOML text (``robots``, ``[meta]``, ``[[phases]]``); written to ``path`` if given."""
        d = self.to_dict()
        lines = ["# paddlebot control plan (SI units: Hz, s, T; axis = field / body direction)"]
        lines.append(f"robots = {toml_value(d['robots'])}")
        lines.append("")
        toml_table(lines, "meta", d.get("meta", {}))
        for ph in d.get("phases", []):
            lines.append("[[phases]]")
            for k, v in ph.items():
                lines.append(f"{k} = {toml_value(v)}")
            lines.append("")
        text = "\n".join(lines).rstrip() + "\n"
        if path is not None:
            Path(path).write_text(text)
        return text

    @classmethod
    def from_toml(cls, text_or_path: str | Path) -> "Plan":
        """Load from TOML text or a path to a ``.toml`` file."""
        text = _read_if_path(text_or_path)
        data = tomllib.loads(text)
        data.setdefault("phases", [])
        return cls.model_validate(data)


# ---------------------------------------------------------------------- helpers
def phase_displacements(U: np.ndarray, plan: Plan) -> np.ndarray:
    """(n_phases, n_robots, 3) displacement (m) of each robot in each phase of ``plan`` given its speed
    in each phase ``U`` (n_robots, n_phases; m/s)."""
    if not plan.phases:
        return np.zeros((0, len(plan.robots), 3))
    axes = np.array([p.axis for p in plan.phases])  # (P, 3)
    return (U.T * plan.durations_s[:, None])[:, :, None] * axes[:, None, :]


def _read_if_path(text_or_path: str | Path) -> str:
    if isinstance(text_or_path, Path):
        return text_or_path.read_text()
    s = str(text_or_path)
    if "\n" not in s and len(s) < 4096 and s.endswith((".toml", ".json")) and Path(s).exists():
        return Path(s).read_text()
    return s


def _match_maps(robots: Sequence[str], speed_maps: Sequence[Any]) -> list[Any]:
    maps = list(speed_maps)
    by_name = {str(m.attrs.get("robot")): m for m in maps if m.attrs.get("robot") is not None}
    if all(r in by_name for r in robots):
        return [by_name[r] for r in robots]
    if len(maps) == len(robots):
        return maps
    missing = [r for r in robots if r not in by_name]
    raise ValueError(f"no speed map for robot(s) {missing} (maps given for {sorted(by_name)})")


