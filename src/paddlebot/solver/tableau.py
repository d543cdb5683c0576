"""Rosenbrock W-method coefficients as data (one tableau per method).

Standard form, stages k_i including h (Hairer & Wanner IV.7):

    (I - gamma h J) k_i = h f(t + c_i h, Y_i) + h J sum_{j<i} Gamma_ij k_j,
    Y_i = y + sum_{j<i} alpha_ij k_j,      y_new = y + sum_i b_i k_i,      c_i = sum_j alpha_ij.

A W-method keeps its order for any approximation J of the Jacobian. The compiled steppers
(``solver.stepper``) read these arrays; numba freezes module-level arrays into the compiled code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["RosenbrockTableau", "ROS2", "ROS34PW2"]


def _frozen(a) -> np.ndarray:
    out = np.array(a, dtype=float)
    out.flags.writeable = False
    return out


@dataclass(frozen=True)
class RosenbrockTableau:
    """An s-stage Rosenbrock (W-)method in the standard form (module docstring).

    ``dense_u``, ``dense_w``: optional dense output y(t + s h) ~ y + sum_i (s du_i + s^2 dw_i) k_i
    (dw = b - du, so that s = 1 gives y_new).
    """

    name: str
    order: int
    gamma: float
    alpha: np.ndarray  # (s, s), strictly lower triangular
    Gamma: np.ndarray  # (s, s), strictly lower triangular (gamma on the diagonal is implied)
    b: np.ndarray  # (s,)
    dense_u: np.ndarray | None = None  # (s,)
    c: np.ndarray = field(init=False)  # (s,) stage times
    dense_w: np.ndarray | None = field(init=False)

    def __post_init__(self) -> None:
        for name in ("alpha", "Gamma", "b", "dense_u"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, _frozen(v))
        object.__setattr__(self, "c", _frozen(self.alpha.sum(axis=1)))
        object.__setattr__(self, "dense_w", None if self.dense_u is None else _frozen(self.b - self.dense_u))

    @property
    def stages(self) -> int:
        return self.b.size

    def transformed(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The equivalent form without J products on the right-hand side, (a, C, m):

            (I - gamma h J) u_i = h f(y + sum_{j<i} a_ij u_j) + sum_{j<i} C_ij u_j,  y_new = y + sum_i m_i u_i,

        with u = T k, T = I + Gamma / gamma (unit lower triangular): a = alpha T^-1, C = I - T^-1
        (strictly lower), m = b T^-1. (ROS2: a_21 = 1, C_21 = -2, m = (3/2, 1/2), Verwer et al. 1999.)
        """
        s = self.stages
        T = np.eye(s) + self.Gamma / self.gamma
        Ti = np.eye(s)
        for i in range(s):  # forward substitution: exact for a 2-stage method
            for j in range(i):
                Ti[i, j] = -sum(T[i, k] * Ti[k, j] for k in range(j, i))
        return self.alpha @ Ti, np.eye(s) - Ti, self.b @ Ti


_G2 = 1.0 + 1.0 / math.sqrt(2.0)

#: ROS2 (Verwer, Spee, Blom & Hundsdorfer 1999): 2 stages, order 2 for any W, L-stable.
ROS2 = RosenbrockTableau(
    name="ros2",
    order=2,
    gamma=_G2,
    alpha=[[0.0, 0.0], [1.0, 0.0]],
    Gamma=[[0.0, 0.0], [-2.0 * _G2, 0.0]],
    b=[0.5, 0.5],
)

#: ROS34PW2 (Rang & Angermann 2005): 4 stages, W-method of order 3, L-stable, stiffly accurate
#: (b_i = alpha_4i + Gamma_4i, b_4 = gamma). Dense output second order for any W: sum du = 1,
#: sum du_i c_i = 0, sum du_i g_i = -gamma (g_i = sum_j Gamma_ij); du is the minimum-norm solution.
ROS34PW2 = RosenbrockTableau(
    name="ros34pw2",
    order=3,
    gamma=0.43586652150845900,
    alpha=[[0.0, 0.0, 0.0, 0.0],
           [0.87173304301691801, 0.0, 0.0, 0.0],
           [0.84457060015369423, -0.11299064236484185, 0.0, 0.0],
           [0.0, 0.0, 1.0, 0.0]],
    Gamma=[[0.0, 0.0, 0.0, 0.0],
           [-0.87173304301691801, 0.0, 0.0, 0.0],
           [-0.90338057013044082, 0.054180672388095326, 0.0, 0.0],
           [0.24212380706095346, -1.2232505839045147, 0.54526025533510214, 0.0]],
    b=[0.24212380706095346, -1.2232505839045147, 1.5452602553351020, 0.43586652150845900],
    dense_u=[0.8142139305225979, 0.288654577784635, 0.5542105721327256, -0.6570790804399589],
)
