"""Unit conversions at the boundary: SI inside, the lab's units (mm, um, mT, ms, h) in files and text.

Each is one multiplication by a power of ten (or a division by 3600), written once here so that a
value converted on the way in and out is bit for bit what the inline arithmetic gave.
"""

from __future__ import annotations

from typing import TypeVar

__all__ = ["um", "mm", "mT", "ms", "hours", "from_um", "from_mm", "from_mT"]

X = TypeVar("X")  # a float or a numpy array


def um(x_m: X) -> X:
    """Metres (or m/s) to micrometres (or um/s)."""
    return x_m * 1e6  # type: ignore[operator]


def mm(x_m: X) -> X:
    """Metres to millimetres."""
    return x_m * 1e3  # type: ignore[operator]


def mT(b_T: X) -> X:
    """Tesla to millitesla."""
    return b_T * 1e3  # type: ignore[operator]


def ms(t_s: X) -> X:
    """Seconds to milliseconds."""
    return t_s * 1e3  # type: ignore[operator]


def hours(t_s: X) -> X:
    """Seconds to hours."""
    return t_s / 3600  # type: ignore[operator]


def from_um(x_um: X) -> X:
    """Micrometres (or um/s) to metres (or m/s)."""
    return x_um * 1e-6  # type: ignore[operator]


def from_mm(x_mm: X) -> X:
    """Millimetres to metres."""
    return x_mm * 1e-3  # type: ignore[operator]


def from_mT(b_mT: X) -> X:
    """Millitesla to tesla."""
    return b_mT * 1e-3  # type: ignore[operator]
