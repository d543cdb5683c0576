"""How fast any set of designs could reach a target set: the speed envelope and the ideal set's plan time.

Every robot of a set is one design, and a plan moves robot ``i`` along axis ``a`` by
``sum_k U_i(c_k) t_k`` over the phases' drive columns ``c_k``. Whatever the designs, robot ``i``
cannot move faster than the fastest speed any design reaches, so along each axis the phases last
at least ``max_i |e_ia| / V``, with ``V`` the largest speed of the **envelope** ``V(c) = max over
designs of |U(c)|`` (signed axes: a robot turned round swims its backward speed forward; axes only:
the largest forward speed, and a robot that must move backward by the largest backward one). An
*ideal set*, whose robots could each take any speed within the envelope at every column
independently, reaches that bound: at a column with ``V``, robot ``i`` swims ``V e_ia / max_j
|e_ja|``. So

    T_ideal = sum_a max_i |e_ia| / V_a      (s; V_a the envelope's largest speed along the sign needed)

is a lower bound on any plan of any set drawn from the designs the envelope was taken over. It is
a bound *as explored*: a design faster than every one simulated would lower it. A real set's time
above it is the price of separability (its robots' maps are not independent); the bound above the
target time says the speed limits (amplitude, frequency band, fabrication) would have to move.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .coset import TargetSet
from .evaluate import Evaluated

__all__ = ["SpeedEnvelope", "speed_envelope", "ideal_set_time"]


@dataclass(frozen=True)
class SpeedEnvelope:
    """The fastest forward and backward speed any valid design reaches at each drive column (m/s,
    >= 0; NaN where none solved), the columns (f Hz, B T, duty) and how many designs it spans."""

    forward_m_s: np.ndarray
    backward_m_s: np.ndarray
    f: np.ndarray
    B: np.ndarray
    D: np.ndarray
    n_designs: int

    def fastest(self, signed: bool) -> tuple[float, float]:
        """(largest forward speed, largest backward speed) usable along one axis (m/s): with
        ``signed`` a robot turned round uses either, so both are the larger of the two."""
        fw = float(np.nanmax(self.forward_m_s)) if np.isfinite(self.forward_m_s).any() else 0.0
        bw = float(np.nanmax(self.backward_m_s)) if np.isfinite(self.backward_m_s).any() else 0.0
        return (max(fw, bw), max(fw, bw)) if signed else (fw, bw)


def speed_envelope(ev: Evaluated) -> SpeedEnvelope:
    """The envelope over the valid designs of ``ev`` (every design of a run: library and optimisers)."""
    U = ev.U[ev.valid].reshape(-1, ev.f.size)
    fin = np.isfinite(U)
    seen = fin.any(axis=0)

    def top(v: np.ndarray) -> np.ndarray:
        return np.where(seen, np.max(np.where(fin, np.maximum(v, 0.0), -np.inf), axis=0, initial=-np.inf), np.nan)

    fw, bw = top(U), top(-U)
    B = ev.B if ev.B is not None else np.full(ev.f.size, np.nan)
    D = ev.D if ev.D is not None else np.full(ev.f.size, np.nan)
    return SpeedEnvelope(fw, bw, ev.f, B, D, int(U.shape[0]))


def ideal_set_time(env: SpeedEnvelope, sets: Sequence[TargetSet]) -> np.ndarray:
    """The ideal set's plan time (s) for each target set (module docstring): inf where a needed
    direction has no speed at all."""
    out = np.empty(len(sets))
    for j, ts in enumerate(sets):
        fw, bw = env.fastest(ts.signed)
        e = ts.displacements_m
        total = 0.0
        for a in range(e.shape[1]):
            need_fw, need_bw = float(np.max(e[:, a], initial=0.0)), float(np.max(-e[:, a], initial=0.0))
            t = 0.0
            for need, v in ((need_fw, fw), (need_bw, bw)):
                if need > 0:
                    t = max(t, need / v if v > 0 else np.inf)
            total += t
        out[j] = total
    return out
