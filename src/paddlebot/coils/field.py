"""The field a coil system makes, from magpylib current loops (SI: m, A, T).

Each coil is one filamentary circular loop of ``turns`` x the coil current (the winding's cross
section is neglected: for a bundle of radius c the centre field changes by O((c/R)^2), 0.3 % at
c = R/20, and equally at every point, so uniformity and the T/A ratio to the centre are kept).
An axis's coils are coaxial with that axis and centred on the origin. Results are per ampere of
the axis's coil current, so the field of a current I is ``I`` times them.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import magpylib as magpy
import numpy as np
import xarray as xr
from scipy.spatial.transform import Rotation

from .. import units
from .geometry import AXES

if TYPE_CHECKING:  # the coil system's model calls this module (centre_T_per_A)
    from .config import CoilSystem

__all__ = ["axis_collection", "field_per_amp", "amplitude_factor", "field_map", "uniformity"]

# a Circle lies in the xy-plane (normal +z): turn it so its normal is the axis
_ORIENT = {"x": Rotation.from_rotvec([0.0, math.pi / 2, 0.0]), "y": Rotation.from_rotvec([-math.pi / 2, 0.0, 0.0]),
           "z": Rotation.identity()}


def axis_collection(system: CoilSystem, axis: str) -> magpy.Collection:
    """The axis's coils as magpylib Circles carrying turns x 1 A, normals along +axis."""
    a = axis.strip("+-")
    unit = np.eye(3)[AXES.index(a)]
    loops = [magpy.current.Circle(current=float(n), diameter=2.0 * r, position=tuple(z * unit),
                                  orientation=_ORIENT[a]) for z, r, n in system.axis(a).loops]
    return magpy.Collection(*loops)


def field_per_amp(system: CoilSystem, axis: str, points_m: np.ndarray) -> np.ndarray:
    """B (T/A), shape (n, 3), of ``axis``'s coils at points (n, 3) m."""
    pts = np.asarray(points_m, dtype=float).reshape(-1, 3)
    return np.asarray(axis_collection(system, axis).getB(pts)).reshape(-1, 3)


def amplitude_factor(system: CoilSystem, axis: str, points_m: np.ndarray) -> np.ndarray:
    """The along-axis field per ampere at points (n, 3), relative to the centre's (n,): the factor
    by which a robot there feels the commanded amplitude."""
    a = axis.strip("+-")
    c = AXES.index(a)
    return field_per_amp(system, a, points_m)[:, c] / system.centre_T_per_A[a]


def field_map(system: CoilSystem, axis: str, n: int = 21, plane: str = "through-axis") -> xr.Dataset:
    """|B| per ampere and its along-axis non-uniformity on a square grid over the workspace, in the
    plane through the centre that contains the axis (axis horizontal, the next axis vertical).

    Dataset: ``B_per_A`` (T/A), ``nonuniformity`` (B_axis / B_axis(0) - 1), ``transverse`` (|B_perp| /
    B_axis(0)) over (u, v) in m; attrs: axis, the in-plane axes, units.
    """
    a = axis.strip("+-")
    i = AXES.index(a)
    j = (i + 1) % 3
    half = system.workspace_half_m()
    u = np.linspace(-half[i], half[i], n)
    v = np.linspace(-half[j], half[j], n)
    U, V = np.meshgrid(u, v, indexing="ij")
    pts = np.zeros((U.size, 3))
    pts[:, i], pts[:, j] = U.ravel(), V.ravel()
    B = field_per_amp(system, a, pts)
    k0 = system.centre_T_per_A[a]
    along = B[:, i] / k0 - 1.0
    perp = np.linalg.norm(np.delete(B, i, axis=1), axis=1) / k0
    shape = U.shape
    return xr.Dataset(
        {"B_per_A": (("u", "v"), np.linalg.norm(B, axis=1).reshape(shape), {"units": "T/A"}),
         "nonuniformity": (("u", "v"), along.reshape(shape), {"units": "1", "long_name": "B_axis / B_axis(centre) - 1"}),
         "transverse": (("u", "v"), perp.reshape(shape), {"units": "1", "long_name": "|B_perp| / B_axis(centre)"})},
        coords={"u": ("u", u, {"units": "m", "axis": AXES[i]}), "v": ("v", v, {"units": "m", "axis": AXES[j]})},
        attrs={"axis": a, "u_axis": AXES[i], "v_axis": AXES[j], "centre_T_per_A": k0, "coils": system.name},
    )


def uniformity(system: CoilSystem, axis: str, half_m: np.ndarray | None = None, n: int = 9) -> dict[str, float]:
    """Worst along-axis deviation from the centre (|B_axis/B_axis(0) - 1|) and worst transverse
    fraction over an n^3 grid of the box +-half_m (the workspace by default)."""
    a = axis.strip("+-")
    i = AXES.index(a)
    half = system.workspace_half_m() if half_m is None else np.asarray(half_m, float)
    g = [np.linspace(-h, h, n) for h in half]
    pts = np.stack(np.meshgrid(*g, indexing="ij"), axis=-1).reshape(-1, 3)
    B = field_per_amp(system, a, pts)
    k0 = system.centre_T_per_A[a]
    dev = np.abs(B[:, i] / k0 - 1.0)
    perp = np.linalg.norm(np.delete(B, i, axis=1), axis=1) / k0
    return {"max_deviation": float(dev.max()), "max_transverse": float(perp.max()),
            "box_half_mm": [float(units.mm(h)) for h in half]}
