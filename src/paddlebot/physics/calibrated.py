"""The ``calibrated`` model: RFT with two resistance factors and a speed factor fitted to the
``stokeslet`` reference (physics/data/calibration.json), at RFT cost.

The RFT generalized resistance of one paddle's unit (link rates and the body speed U, before U is
eliminated) is linear in five coefficients (:data:`TERMS`: the cilium's C_T and C_N, the disk's
translational tensor, its rotational drag zeta_r, the body's share zeta / N; :func:`rft_generalized`).
The calibrated model multiplies the four paddle terms by one *shielding* factor c_p (the drag of a
paddle among its neighbours and next to the body, relative to an isolated one) and the body's by
c_b (the body's drag with the paddles' flow on it), and the resulting RFT speed by a speed factor
c_U (what the two factors miss: the paddles' and the body's flow fields moving each other), each
    log c = sum_j w_j x_j(robot, frequency),
x the design's features (:func:`features`). Fitted by benchmarks/calibrate_hydro.py: c_p and c_b
per reference solve by least squares on its resistance along the stroke, then all weights by
least squares over the designs; the file keeps every reference point's relative residual, and
their RMS is the model's error bar (:func:`residual`). Why not five free factors: fitted freely
to the reference's (R_eff, a) they run to C_T, C_N -> 0 (the collective, body-coupled resistance
of 40 paddles is not an RFT resistance); two physically named factors stay in 0.2-3.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
from importlib import resources

import numpy as np

from ..params import Robot
from .drag import disk_components
from .geometry import end_angle
from .packing import I_BFIXED, I_CN, I_CT, I_MU, I_N, I_NPAD, I_ROT, I_TIPW, I_ZETA, N_PARAMS
from .resistance import rft_coefficients

__all__ = ["TERMS", "FEATURES", "rft_generalized", "features", "factors", "speed_factor", "calibrate", "residual",
           "CALIBRATION_ID", "load"]

#: The corrected RFT terms, in the order of the factors: (name, parameter-vector slot).
TERMS = (("cilium_tangential", I_CT), ("cilium_normal", I_CN), ("disk_translation", I_MU),
         ("disk_rotation", I_ROT), ("body", I_ZETA))

#: The features x_j of a design (:func:`features`).
FEATURES = ("one", "crowding", "slenderness", "disk", "wall", "sperm_number", "disk_lag")


def rft_generalized(P: np.ndarray, th: np.ndarray, phi: float, coefficients: np.ndarray | None = None) -> np.ndarray:
    """RFT generalized resistance ((n + 1) x (n + 1), link rates then U) of one paddle's unit with the
    five :data:`TERMS` scaled by ``coefficients`` (None: 1), or, with ``coefficients="split"``, the
    five terms' matrices (5, n + 1, n + 1). Eliminating U (stokes_robot.eliminate_body) gives
    drag.resistance_matrix."""
    n = int(P[I_N])
    ds = P[N_PARAMS:N_PARAMS + n]
    c, s = np.cos(th), np.sin(th)
    parts = np.zeros((5, n + 1, n + 1))
    A = np.zeros((2, n + 1))  # velocity of the link's start per rate
    A[0, n] = 1.0
    for j in range(n):
        t = np.array([c[j], s[j]])
        p = np.array([-s[j], c[j]])
        B = np.zeros((2, n + 1))
        B[:, j] = p
        d = ds[j]
        for k, e in ((0, t), (1, p)):
            a_ = e @ A
            b_ = e @ B
            parts[k] += d * np.outer(a_, a_) + 0.5 * d * d * (np.outer(a_, b_) + np.outer(b_, a_)) \
                + d ** 3 / 3.0 * np.outer(b_, b_)
        A = A + d * B
    parts[0] *= P[I_CT]
    parts[1] *= P[I_CN]
    xx, xy, yy = disk_components(P, end_angle(th, P[I_TIPW]), phi)
    parts[2] = A.T @ np.array([[xx, xy], [xy, yy]]) @ A
    g = np.zeros(n + 1)
    if n >= 2:
        g[n - 1], g[n - 2] = 1.0 + P[I_TIPW], -P[I_TIPW]
    else:
        g[0] = 1.0
    parts[3, n - 1] = P[I_ROT] * g  # the couple on the tip link alone, as drag.resistance_matrix
    if P[I_BFIXED] == 0.0:
        parts[4, n, n] = P[I_ZETA] / P[I_NPAD]
    if isinstance(coefficients, str):
        return parts
    k = np.ones(5) if coefficients is None else np.asarray(coefficients, dtype=float)
    return np.tensordot(k, parts, axes=1)


def features(robot: Robot, wall_height_m: float | None = None, frequency_Hz: float = 0.7) -> np.ndarray:
    """x(robot, f): 1; crowding N 2 r_d / (2 pi (r_m + L / 2)) (disk diameter over the paddles'
    spacing half way up); slenderness 1 / ln(L / d); disk size r_d / L; wall closeness
    (r_m + L + r_d) / h (0 in bulk); log10 of the sperm number L (C_N 2 pi f / EI)^(1/4); the disk's
    lag tau_d f."""

    c, d, b = robot.cilium, robot.disk, robot.body
    crowd = robot.n_paddles * 2.0 * d.radius_m / (2.0 * math.pi * (b.radius_m + 0.5 * c.length_m))
    wall = 0.0 if wall_height_m is None else (b.radius_m + c.length_m + d.radius_m) / wall_height_m
    _, cn = rft_coefficients(robot.fluid.viscosity_Pa_s, c.q_m, c.diameter_m)
    sp = c.length_m * (cn * 2.0 * math.pi * frequency_Hz / c.bending_stiffness_N_m2) ** 0.25
    return np.array([1.0, crowd, 1.0 / math.log(c.length_m / c.diameter_m), d.radius_m / c.length_m, wall,
                     math.log10(sp), d.time_constant_s * frequency_Hz])


@functools.lru_cache(maxsize=1)
def load() -> dict:
    """The calibration data file (physics/data/calibration.json)."""
    with resources.files("paddlebot.physics").joinpath("data/calibration.json").open() as fh:
        return json.load(fh)


def _file_hash() -> str:
    data = resources.files("paddlebot.physics").joinpath("data/calibration.json").read_bytes()
    return hashlib.sha256(data).hexdigest()[:12]


#: Identifies the calibration data: part of every cache key of a ``calibrated`` result.
CALIBRATION_ID = _file_hash()


def factors(robot: Robot, wall_height_m: float | None = None, frequency_Hz: float = 0.7) -> np.ndarray:
    """The five factors on the :data:`TERMS` (c_p on the four paddle terms, c_b on the body's)."""
    w = np.asarray(load()["weights"], dtype=float)  # (2, features): log c_p, log c_b
    cp, cb = np.exp(w @ features(robot, wall_height_m, frequency_Hz))
    return np.array([cp, cp, cp, cp, cb])


def speed_factor(robot: Robot, wall_height_m: float | None = None, frequency_Hz: float = 0.7) -> float:
    """c_U: the calibrated speed is c_U times RFT's speed with :func:`factors` applied."""
    w = np.asarray(load()["speed_weights"], dtype=float)
    return float(np.exp(w @ features(robot, wall_height_m, frequency_Hz)))


def calibrate(P: np.ndarray, robot: Robot, wall_height_m: float | None = None, frequency_Hz: float = 0.7) -> np.ndarray:
    """A copy of the packed vector ``P`` (packing.pack) with the calibrated coefficients."""
    out = np.array(P, dtype=float, copy=True)
    for (_, slot), k in zip(TERMS, factors(robot, wall_height_m, frequency_Hz)):
        out[slot] *= k
    return out


def residual(robot: Robot | None = None, wall_height_m: float | None = None) -> float:
    """The calibrated speed's relative error against the reference: the RMS of the fit's relative
    residuals (bulk or wall set), a fraction."""
    r = load()["residuals"]
    key = "bulk" if wall_height_m is None else "wall"
    vals = np.asarray(r.get(key) or r["bulk"], dtype=float)
    return float(np.sqrt(np.mean(vals ** 2))) if vals.size else math.nan
