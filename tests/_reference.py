"""Dense reference steps (test-only): the compiled O(n) steppers written with dense matrices and LAPACK.

They read the same tableaus (paddlebot.solver.tableau) and the same right-hand-side kernels, so a
difference from the compiled step is an error of the structured linear algebra or of the
workspace bookkeeping, not of the method.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from paddlebot.field import S_SGN
from paddlebot.physics import drag, forces, geometry, packing
from paddlebot.solver import stepper
from paddlebot.solver.tableau import ROS2, ROS34PW2


def _clip(P: np.ndarray, phi: float) -> float:
    return min(max(phi, P[packing.I_SMIN]), P[packing.I_SMAX])


def ros2_step_dense(P, th, phi, t, h, seg, K, b, ell):
    """One ROS2 step (transformed form, as stepper.ros2_step_into) with dense LU; returns (theta, phi, dX)."""
    a, C, m = ROS2.transformed()
    gh = ROS2.gamma * h
    sgn = seg[S_SGN]
    bx0 = stepper.field_at(seg, t)
    R, _ = drag.resistance_matrix(P, th, phi)
    Q, dmag = forces.generalized_forces(P, th, phi, bx0, K, b, ell)
    W = scipy.linalg.lu_factor(R + gh * (K + np.diag(dmag)))
    k1 = scipy.linalg.lu_solve(W, Q)
    r1, d1 = stepper._disk(P, geometry.end_angle(th, P[packing.I_TIPW]), phi, bx0, sgn)
    k1p = r1 / (1.0 - gh * d1)

    th2 = th + a[1, 0] * h * k1
    phi2 = _clip(P, phi + a[1, 0] * h * k1p)
    bx1 = stepper.field_at(seg, t + h)
    R2, _ = drag.resistance_matrix(P, th2, phi2)
    Q2, _ = forces.generalized_forces(P, th2, phi2, bx1, K, b, ell)
    f2 = np.linalg.solve(R2, Q2)
    k2 = scipy.linalg.lu_solve(W, R @ (f2 + C[1, 0] * k1))
    r2, _ = stepper._disk(P, geometry.end_angle(th2, P[packing.I_TIPW]), phi2, bx1, sgn)
    k2p = (r2 + C[1, 0] * k1p) / (1.0 - gh * d1)

    th_new = th + h * (m[0] * k1 + m[1] * k2)
    phi_new = _clip(P, phi + h * (m[0] * k1p + m[1] * k2p))
    a_row = drag.body_speed_row(P, 0.5 * (th + th_new), 0.5 * (phi + phi_new))
    return th_new, phi_new, float(a_row @ (th_new - th))


def ros34_step_dense(P, th, phi, t, h, seg, K, b, ell):
    """One ROS34PW2 step (standard form) with theta and phi as one dense system,
    W = I + gamma h diag(R_n^{-1} (K + K_mag), -d1); returns (theta, phi, dX) with dX the line
    integral of a . dtheta along the dense output by 2-point Gauss (stepper.ros34_step_into)."""
    tab = ROS34PW2
    n = th.size
    Rn, _ = drag.resistance_matrix(P, th, phi)
    _, dmag = forces.generalized_forces(P, th, phi, stepper.field_at(seg, t), K, b, ell)
    _, d1 = stepper._disk(P, geometry.end_angle(th, P[packing.I_TIPW]), phi, stepper.field_at(seg, t), seg[S_SGN])
    J = np.zeros((n + 1, n + 1))
    J[:n, :n] = -np.linalg.solve(Rn, K + np.diag(dmag))
    J[n, n] = d1

    def F(tt, z):
        R, _ = drag.resistance_matrix(P, z[:n], z[n])
        bx = stepper.field_at(seg, tt)
        Q, _ = forces.generalized_forces(P, z[:n], z[n], bx, K, b, ell)
        r, _ = stepper._disk(P, geometry.end_angle(z[:n], P[packing.I_TIPW]), z[n], bx, seg[S_SGN])
        return np.r_[np.linalg.solve(R, Q), r]

    z = np.r_[th, phi]
    M = np.eye(n + 1) - h * tab.gamma * J
    ks = []
    for i in range(tab.stages):
        Y = z + sum((tab.alpha[i, j] * ks[j] for j in range(i)), np.zeros(n + 1))
        Y[n] = _clip(P, Y[n])
        rhs = h * F(t + tab.c[i] * h, Y) + h * J @ sum((tab.Gamma[i, j] * ks[j] for j in range(i)), np.zeros(n + 1))
        ks.append(np.linalg.solve(M, rhs))
    Kk = np.array(ks)
    dX = 0.0
    for s in (stepper.GAUSS_S1, stepper.GAUSS_S2):
        p = z + (s * tab.dense_u + s * s * tab.dense_w) @ Kk
        _, a = drag.resistance_matrix(P, p[:n], _clip(P, p[n]))
        dX += 0.5 * a @ ((tab.dense_u + 2 * s * tab.dense_w) @ Kk)[:n]
    zn = z + tab.b @ Kk
    return zn[:n], _clip(P, zn[n]), dX
