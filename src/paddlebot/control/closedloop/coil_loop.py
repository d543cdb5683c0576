"""The closed loop under a coil system (docs/closed_loop.md, *Coils*; docs/coils.md).

:class:`LoopCoils` is what the closed loop needs of a :class:`~paddlebot.coils.config.CoilSystem`:

- the field the *true* robots feel (:meth:`LoopCoils.true_field`): the realized wave of the phase's
  axis (drive) at the robot's own amplitude (coils.field, when ``local``), its factor
  rounded to ``amplitude_quantum`` (1e-5, execute's MIDPOINT_RTOL) so that robots that barely move
  share their orbits and runs in the RobotSet caches; a calibration error scales the T/A (the
  current stays the one commanded);
- the field the controller's twin plays (:meth:`LoopCoils.centre_field`): the phase axis's realized
  wave at the coils' centre (the controller knows its coils, not the robots' exact amplitudes);
- the envelope (:meth:`LoopCoils.playable`): the frequencies *every* axis plays at the amplitude
  (the loop may re-plan on any axis, and one speed map per robot serves all three);
- the nominal maps' drive (:meth:`LoopCoils.reference_field`): the realized wave of the
  ``reference_axis`` at the centre; by default the axis whose L/R is the median of the three, so
  the realized waves of the other two lie on either side of it and the estimator learns the
  difference as model error.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from ... import units
from ...coils.config import AXES, CoilSystem
from ...coils.field import amplitude_factor
from ...coils.planning import axis_of, check_phase, limit_text
from ...coils.speeds import realized_field
from ...params import Field

__all__ = ["LoopCoils", "AMPLITUDE_QUANTUM"]

#: The local amplitude factor is rounded to this (relative): the same level, the same cached orbit.
AMPLITUDE_QUANTUM = 1e-5


@dataclass(frozen=True)
class LoopCoils:
    """A coil system as the closed loop plays it (module docstring)."""

    system: CoilSystem
    local: bool = True
    reference_axis: str | None = None  # None: the axis of median L/R
    amplitude_quantum: float = AMPLITUDE_QUANTUM
    _centre: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.reference_axis is not None and self.reference_axis not in AXES:
            raise ValueError(f"reference_axis = {self.reference_axis!r}: one of {list(AXES)}")
        if not self.amplitude_quantum > 0:
            raise ValueError(f"amplitude_quantum = {self.amplitude_quantum!r} must be > 0")

    @property
    def axis(self) -> str:
        """The reference axis (the nominal maps' realized wave)."""
        if self.reference_axis is not None:
            return self.reference_axis
        tau = {a: self.system.driver(a).time_constant_s for a in AXES}
        return sorted(AXES, key=lambda a: tau[a])[1]

    def key(self) -> dict[str, Any]:
        """What a trial's result depends on (problem_key)."""
        return {"system": self.system.model_dump(mode="json"), "local": self.local, "axis": self.axis,
                "quantum": self.amplitude_quantum}

    # ------------------------------------------------------------------ fields
    def centre_field(self, phase: Any) -> Field:
        """The phase axis's realized wave at the centre (the twin's field; cached)."""
        k = (axis_of(phase), phase.frequency_Hz, phase.amplitude_T)
        if k not in self._centre:
            self._centre[k] = realized_field(self.system, k[0], k[1], k[2])
        return self._centre[k]

    def factor(self, phase: Any, position_m: Sequence[float]) -> float:
        """The amplitude factor at ``position_m`` on the phase's axis, rounded to the quantum (1: not local)."""
        if not self.local:
            return 1.0

        a = axis_of(phase)
        q = float(amplitude_factor(self.system, a, np.asarray(position_m, float).reshape(1, 3))[0])
        return round(round(q / self.amplitude_quantum) * self.amplitude_quantum, 12)  # 12 digits: no float fuzz

    def true_field(self, phase: Any, position_m: Sequence[float], amplitude_factor: float = 1.0) -> Field:
        """The field a robot at ``position_m`` feels: the realized wave of the phase's axis at its local
        amplitude, times ``amplitude_factor`` (a T/A calibration error: the same current)."""
        c = self.centre_field(phase)
        s = self.factor(phase, position_m) * amplitude_factor
        if s == 1.0:
            return c
        return c.model_copy(update={"amplitude_T": c.amplitude_T * s,
                                    "driver": c.driver.model_copy(update={"tesla_per_amp": c.driver.tesla_per_amp * s})})

    def reference_field(self, frequency_Hz: float, amplitude_T: float) -> Field:
        """The nominal maps' drive: the reference axis's realized wave at the centre."""
        return realized_field(self.system, self.axis, float(frequency_Hz), float(amplitude_T))

    # ------------------------------------------------------------------ envelope
    def playable(self, frequencies_Hz: np.ndarray, amplitude_T: float, axes: Sequence[str] = AXES) -> np.ndarray:
        """Which frequencies every one of ``axes`` plays at ``amplitude_T`` (bool array: the intersection)."""
        f = np.asarray(frequencies_Hz, dtype=float)
        return np.array([all(limit_text(self.system, a, float(fk), amplitude_T) is None for a in axes) for fk in f],
                        dtype=bool)

    def why_not(self, frequency_Hz: float, amplitude_T: float) -> str:
        """Why some axis cannot play ``frequency_Hz`` ('' when every axis can)."""
        for a in AXES:
            why = limit_text(self.system, a, float(frequency_Hz), amplitude_T)
            if why is not None:
                return f"axis {a}: {why}"
        return ""

    def check(self, phase: Any) -> None:
        """CoilLimitError (one line) for a phase beyond its axis's driver (a driver refuses it)."""
        check_phase(self.system, phase)

    def describe(self, frequencies_Hz: np.ndarray, kept_Hz: np.ndarray, amplitude_T: float) -> str:
        """One paragraph for control.md: the system, the envelope used, what the loop assumes."""
        env = self.system.envelope
        dropped = np.setdiff1d(np.asarray(frequencies_Hz, float), np.asarray(kept_Hz, float))
        txt = (f"Coil system {self.system.name}: the true robots feel each phase axis's realized wave (R-L drivers, "
               + ("at their own local amplitude" if self.local else "at the centre's amplitude")
               + f"); the controller plans on the {self.axis} axis's realized-wave speed maps at the centre "
               f"(its twin plays each phase axis's realized wave at the centre) and learns the rest as model error. "
               f"Envelope at {units.mT(amplitude_T):.3g} mT (the field reaches {env.rise_level:.0%} of B0 within "
               f"{env.max_rise_fraction:.0%} of each half period, within the current and voltage limits), "
               f"on every axis: {kept_Hz.size} of {np.size(frequencies_Hz)} grid frequencies, "
               f"{kept_Hz.min():.4g}-{kept_Hz.max():.4g} Hz")
        if dropped.size:
            txt += (f"; {dropped.size} dropped ({', '.join(f'{f:.4g}' for f in dropped[:3])}"
                    f"{' ...' if dropped.size > 3 else ''} Hz; at {dropped.min():.4g} Hz "
                    f"{self.why_not(float(dropped.min()), amplitude_T)})")
        return txt + "."
