"""The drag laws: RFT coefficients of the cilium (Eqs 6-7), the disk (Eqs 16-19), the body (Eq 27).

All functions are pure and return SI values; the disk's translational law is one compiled function,
:func:`disk_drag`, that the kernels (drag.disk_components) and :func:`disk_translational_tensor`
both evaluate. Tensors are expressed in the beat plane (x = swim axis, y = the cilium's base normal).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__ = [
    "rft_coefficients",
    "disk_drag",
    "disk_translational_tensor",
    "disk_rotational_drag",
    "body_drag",
    "PROJECTED_FLOOR",
    "DRAG_LAWS",
]

#: Isotropic floor of the heuristic ``projected`` disk law, as a fraction of 16 mu r_d (design.md 3).
PROJECTED_FLOOR = 0.02

# Codes of the disk drag laws (floats: stored in the parameter vector, packing.I_DLAW).
DRAG_STOKES, DRAG_PROJECTED = 0.0, 1.0
DRAG_LAWS = {"stokes": DRAG_STOKES, "projected": DRAG_PROJECTED}


def rft_coefficients(viscosity_Pa_s: float, q_m: float, diameter_m: float) -> tuple[float, float]:
    """Tangential and normal RFT drag coefficients (C_T, C_N) in N s / m^2 (Eqs 6-7)."""
    log = math.log(4.0 * q_m / diameter_m)
    c_t = 8.0 * math.pi * viscosity_Pa_s / (-2.0 + 4.0 * log)
    c_n = 8.0 * math.pi * viscosity_Pa_s / (1.0 + 2.0 * log)
    return c_t, c_n


def disk_normal(tip_angle_rad: float, disk_angle_rad: float) -> np.ndarray:
    """Unit normal of the disk (3-vector, lab/body axes) for tip tangent angle alpha(L) and disk angle phi.

    The blade contains the tip tangent t = (cos a, sin a, 0); phi = 90 deg puts the normal along
    the in-plane tip normal p = (-sin a, cos a, 0) (square), phi = 0 along e_z (edge-on).
    """
    p = np.array([-math.sin(tip_angle_rad), math.cos(tip_angle_rad), 0.0])
    ez = np.array([0.0, 0.0, 1.0])
    return math.cos(disk_angle_rad) * ez + math.sin(disk_angle_rad) * p


@nb.njit(cache=True, fastmath={"contract"}, error_model="numpy")
def disk_drag(law, viscosity, radius, tip_angle, phi):
    """(xx, xy, yy) of the in-plane disk resistance mu K (N s/m; force = -mu K u, Eq 16) for the law
    code ``law`` (DRAG_STOKES; any other code: DRAG_PROJECTED), viscosity (Pa s), disk radius (m),
    tip tangent angle alpha(L) and disk angle phi (rad), p = (-sin alpha, cos alpha) the tip normal.

    ``stokes``: K = (16/3) r_d (2 I + n n^T) (Eq 17 with i1 the normal n, whose in-plane part is
    sin(phi) p): 16 r_d broadside, 32/3 r_d edgewise. ``projected``: the heuristic effective-area law
    of design.md 3, 16 r_d sin(phi) along p plus an isotropic floor of 2 % of 16 r_d.
    """
    r = radius
    mu = viscosity
    px = -math.sin(tip_angle)
    py = math.cos(tip_angle)
    s = math.sin(phi)
    if law == DRAG_STOKES:
        a = 16.0 / 3.0 * r * mu
        return a * (2.0 + s * s * px * px), a * s * s * px * py, a * (2.0 + s * s * py * py)
    a = 16.0 * r * mu
    fl = PROJECTED_FLOOR
    return a * (s * px * px + fl), a * s * px * py, a * (s * py * py + fl)


def disk_translational_tensor(
    radius_m: float, tip_angle_rad: float, disk_angle_rad: float, law: str = "stokes"
) -> np.ndarray:
    """In-plane 2x2 block of the disk resistance tensor K (m); force = -mu K u (Eq 16): :func:`disk_drag`
    at unit viscosity, ``law`` one of ``stokes``, ``projected``."""
    if law not in DRAG_LAWS:
        raise ValueError(f"disk drag law {law!r}: allowed 'stokes', 'projected'")
    xx, xy, yy = disk_drag(DRAG_LAWS[law], 1.0, float(radius_m), float(tip_angle_rad), float(disk_angle_rad))
    return np.array([[xx, xy], [xy, yy]])


def disk_rotational_drag(viscosity_Pa_s: float, radius_m: float) -> float:
    """Rotational drag coefficient mu * 32/3 r_d^3 (N m s) of a disk, any axis (Eqs 18-19)."""
    return viscosity_Pa_s * 32.0 / 3.0 * radius_m**3


def body_drag(viscosity_Pa_s: float, radius_m: float, law: str = "paper") -> float:
    """Body translational drag coefficient (N s/m): 8.5 mu r_m (Eq 27), a sphere's 6 pi mu r_m, or inf (held)."""
    if law == "paper":
        return 8.5 * viscosity_Pa_s * radius_m
    if law == "sphere":
        return 6.0 * math.pi * viscosity_Pa_s * radius_m
    if law == "fixed":
        return math.inf
    raise ValueError(f"body drag law {law!r}: allowed 'paper', 'sphere', 'fixed'")
