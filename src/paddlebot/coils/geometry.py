"""Coil geometry: the loops of a Helmholtz, Maxwell or custom axis, and its inductance and resistance.

Formulas (SI; docs/coils.md gives the reasons):

- Self-inductance of a coil of N turns, mean radius a, wound as a bundle of round cross-section
  of radius c << a (uniform current density over the bundle; Maxwell / Rosa, Grover's "thin
  ring"): ``L = mu0 N^2 a (ln(8 a / c) - 7/4)``.
- Mutual inductance of two coaxial filamentary loops of radii a, b a distance d apart (Maxwell):
  ``M = mu0 sqrt(a b) [(2/k - k) K(k) - (2/k) E(k)]``, ``k^2 = 4 a b / ((a + b)^2 + d^2)``,
  K and E the complete elliptic integrals (scipy's ellipk/ellipe take m = k^2), times
  N_1 N_2 for two coils.
- An axis's coils are in series, aiding: ``L_axis = sum_i L_i + sum_{i != j} M_ij``.
- Resistance from the wire (when not given): copper at 20 C, ``R = rho l / (pi d_w^2 / 4)``,
  ``l = sum_i N_i 2 pi a_i``, rho = 1.72e-8 ohm m.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import ellipe, ellipk

__all__ = ["AXES", "MU0", "COPPER_RESISTIVITY", "axis_loops", "self_inductance", "mutual_inductance",
           "axis_inductance", "wire_resistance", "helmholtz_centre_T_per_A"]

#: The three coil axes, in the order every per-axis array uses.
AXES = ("x", "y", "z")

MU0 = 4e-7 * math.pi * 1.00000000055  # CODATA 2018 vacuum permeability (H/m)
COPPER_RESISTIVITY = 1.72e-8  # ohm m at 20 C

#: Maxwell's three-coil uniform-field coil: outer coils of radius sqrt(4/7) R at +-sqrt(3/7) R
#: (all three on a sphere of radius R), turns outer : central = 49 : 64.
MAXWELL_OUTER_TURNS = 49.0 / 64.0


def axis_loops(kind: str, radius_m: float, turns: int, spacing_m: float | None = None) -> list[tuple[float, float, float]]:
    """The loops of one axis: (position along the axis m, radius m, turns) each, centred on 0."""
    R = radius_m
    if kind == "helmholtz":
        return [(-R / 2, R, turns), (R / 2, R, turns)]
    if kind == "custom":
        s = R if spacing_m is None else spacing_m
        return [(-s / 2, R, turns), (s / 2, R, turns)]
    if kind == "maxwell":
        zo, ro, no = math.sqrt(3.0 / 7.0) * R, math.sqrt(4.0 / 7.0) * R, round(MAXWELL_OUTER_TURNS * turns)
        return [(-zo, ro, no), (0.0, R, turns), (zo, ro, no)]
    raise ValueError(f"coil kind {kind!r}: allowed 'helmholtz', 'maxwell', 'custom'")


def self_inductance(turns: float, radius_m: float, winding_radius_m: float) -> float:
    """L (H) of one coil: mu0 N^2 a (ln(8a/c) - 7/4)."""
    a, c = radius_m, winding_radius_m
    return MU0 * turns**2 * a * (math.log(8.0 * a / c) - 1.75)


def mutual_inductance(a: float, b: float, d: float) -> float:
    """M (H) of two coaxial one-turn loops of radii a, b (m), a distance d (m) apart."""
    m = 4.0 * a * b / ((a + b) ** 2 + d**2)
    k = math.sqrt(m)
    return MU0 * math.sqrt(a * b) * ((2.0 / k - k) * float(ellipk(m)) - (2.0 / k) * float(ellipe(m)))


def axis_inductance(loops: list[tuple[float, float, float]], winding_radius_m: float) -> float:
    """L (H) of an axis's coils in series, aiding: self-inductances plus twice each mutual pair."""
    L = sum(self_inductance(n, r, winding_radius_m) for _, r, n in loops)
    for i in range(len(loops)):
        for j in range(i + 1, len(loops)):
            (zi, ri, ni), (zj, rj, nj) = loops[i], loops[j]
            L += 2.0 * ni * nj * mutual_inductance(ri, rj, abs(zi - zj))
    return L


def wire_resistance(loops: list[tuple[float, float, float]], wire_diameter_m: float) -> float:
    """R (ohm) of the axis's copper winding."""
    length = sum(2.0 * math.pi * r * n for _, r, n in loops)
    return COPPER_RESISTIVITY * length / (math.pi * wire_diameter_m**2 / 4.0)


def helmholtz_centre_T_per_A(turns: float, radius_m: float) -> float:
    """The closed form at a Helmholtz pair's centre: 8 mu0 N / (5^(3/2) R) (T/A)."""
    return 8.0 * MU0 * turns / (5.0**1.5 * radius_m)


def loops_array(loops: list[tuple[float, float, float]]) -> np.ndarray:
    return np.array(loops, dtype=float).reshape(-1, 3)
