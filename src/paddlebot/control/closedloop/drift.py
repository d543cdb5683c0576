"""The common drift of the fluid that carries every robot alike, as the closed loop's estimator learns it.

:class:`DriftModel`: per coordinate, the drift velocity ``v(t)`` (m/s) as a Gaussian process in time (a
constant plus a slowly varying part, or none: the likeliest of ``EstimatorSettings.drift_models``),
observed as least-squares slopes common to every robot's frames off the phase axis
(:func:`common_slope`); the estimator (control.closedloop.estimator) subtracts it from the speeds it
measures along the phase axis and adds it to the positions it predicts (docs/closed_loop.md, Real tracks).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .estimator import EstimatorSettings

__all__ = ["DriftModel", "common_slope"]

_GL_X, _GL_W = np.polynomial.legendre.leggauss(5)  # Gauss-Legendre nodes and weights on [-1, 1]


class DriftModel:
    """The common drift velocity ``v(t)`` (m/s) of every robot, per coordinate: a Gaussian process in
    time with kernel ``(a sd0)^2 + (b sd1)^2 exp(-(t - t')^2 / (2 l^2))`` (a constant plus a slowly
    varying part; ``(a, b)`` the one of ``drift_models`` with the largest marginal likelihood over the
    window: without evidence of a drift, none), observed as weighted averages of ``v`` over intervals: the common least-squares slope of
    frames spread over [a, b] measures ``v`` with the weight ``6 s (1 - s)``, ``s = (t - a) / (b - a)``.
    Only the observations within ``drift_window`` correlation times of a query (at most
    ``drift_max_obs``, the nearest) are used."""

    def __init__(self, settings: EstimatorSettings) -> None:
        self.settings = settings
        self._obs: list[list[tuple[float, float, float, float]]] = [[], [], []]  # (a s, b s, v m/s, var)
        self._arr: list[np.ndarray | None] = [None, None, None]
        self._solved: dict[tuple[int, int, int], tuple] = {}

    def add(self, c: int, a_s: float, b_s: float, v_m_s: float, var: float) -> None:
        """Coordinate c's drift velocity seen as a least-squares slope over [a, b] (s), variance (m/s)^2.
        Short observations one after another are merged (inverse-variance weighted) up to ``drift_merge_s``,
        so that the many short chunks of an end game do not crowd the informative ones out of a window."""
        obs = self._obs[c]
        a_s, b_s, v_m_s, var = float(a_s), float(max(b_s, a_s)), float(v_m_s), float(var)
        if obs:
            a0, b0, v0, var0 = obs[-1]
            if b_s - a0 <= self.settings.drift_merge_s and var > 0 and var0 > 0:
                w0, w1 = 1.0 / var0, 1.0 / var
                obs[-1] = (a0, b_s, (w0 * v0 + w1 * v_m_s) / (w0 + w1), 1.0 / (w0 + w1))
                self._arr[c] = None
                self._solved = {k: v for k, v in self._solved.items() if k[0] != c}
                return
        obs.append((a_s, b_s, v_m_s, var))
        self._arr[c] = None

    def observations(self, c: int) -> np.ndarray:
        """(m, 4): a (s), b (s), v (m/s), variance ((m/s)^2) of coordinate c's observations."""
        if self._arr[c] is None:
            self._arr[c] = np.array(self._obs[c], dtype=float).reshape(-1, 4)
        return self._arr[c]

    @staticmethod
    def _nodes(a: np.ndarray, b: np.ndarray, kind: str) -> tuple[np.ndarray, np.ndarray]:
        s = 0.5 * (_GL_X + 1.0)
        t = a[:, None] + (b - a)[:, None] * s[None, :]
        w = 0.5 * _GL_W * (6.0 * s * (1.0 - s) if kind == "slope" else 1.0)
        return t, np.broadcast_to(w / w.sum(), t.shape)

    def _kernels(self, ta: np.ndarray, wa: np.ndarray, tb: np.ndarray, wb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The constant and the varying part's kernels between two sets of interval averages ((um/s)^2)."""
        st = self.settings
        d = (ta[:, :, None, None] - tb[None, None, :, :]) / st.drift_length_s
        se = (st.drift_var_sd_m_s * 1e6) ** 2 * np.einsum("ij,ijkl,kl->ik", wa, np.exp(-0.5 * d * d), wb)
        return np.full(se.shape, (st.drift_sd_m_s * 1e6) ** 2), se

    def _window(self, c: int, a: float, b: float) -> tuple[int, int]:
        st = self.settings
        obs = self.observations(c)
        W = st.drift_window * st.drift_length_s
        lo = int(np.searchsorted(obs[:, 1], a - W, side="left"))
        hi = int(np.searchsorted(obs[:, 0], b + W, side="right"))
        if hi - lo > st.drift_max_obs:
            mid = int(np.searchsorted(obs[:, 0], 0.5 * (a + b)))
            lo = min(max(mid - st.drift_max_obs // 2, lo), hi - st.drift_max_obs)
            hi = lo + st.drift_max_obs
        return lo, hi

    def _solve(self, c: int, lo: int, hi: int) -> tuple:
        """The window's GP under the likeliest of ``drift_models`` (no drift unless the frames show one;
        a drift that does not vary learned as a constant, so no recent noisy chunk moves it)."""
        key = (c, lo, hi)
        hit = self._solved.get(key)
        if hit is None:
            obs = self.observations(c)[lo:hi]
            t, w = self._nodes(obs[:, 0], obs[:, 1], "slope")
            K0, K1 = self._kernels(t, w, t, w)
            y = obs[:, 2] * 1e6
            best = None
            for a0, a1 in self.settings.drift_models:
                K = a0**2 * K0 + a1**2 * K1 + np.diag(obs[:, 3] * 1e12 + 1e-12)
                L = np.linalg.cholesky(K + 1e-10 * np.max(np.diag(K)) * np.eye(K.shape[0]))
                beta = np.linalg.solve(L, y)
                logml = -0.5 * float(beta @ beta) - float(np.sum(np.log(np.diag(L))))
                if best is None or logml > best[0] + 1e-9:
                    best = (logml, (a0, a1), L, np.linalg.solve(L.T, beta))
            if len(self._solved) > 64:
                self._solved.clear()
            hit = self._solved[key] = (t, w, best[1], best[2], best[3])
        return hit

    def velocity(self, c: int, a_s: float, b_s: float, kind: str = "mean") -> tuple[float, float]:
        """Posterior mean (m/s) and variance ((m/s)^2) of coordinate c's drift velocity averaged over
        [a, b]: uniformly (``"mean"``: the displacement over it / its length) or with the least-squares
        slope weight (``"slope"``)."""
        tq, wq = self._nodes(np.array([float(a_s)]), np.array([float(max(b_s, a_s))]), kind)
        lo, hi = self._window(c, a_s, b_s) if self._obs[c] else (0, 0)
        if hi <= lo:
            return 0.0, 0.0  # nothing seen near [a, b]: no evidence of a drift
        t, w, (a0, a1), L, alpha = self._solve(c, lo, hi)
        if a0 == 0.0 and a1 == 0.0:
            return 0.0, 0.0
        q0, q1 = self._kernels(tq, wq, tq, wq)
        kqq = float(a0**2 * q0[0, 0] + a1**2 * q1[0, 0])
        k0, k1 = self._kernels(tq, wq, t, w)
        kq = (a0**2 * k0 + a1**2 * k1)[0]
        v = np.linalg.solve(L, kq)
        return float(kq @ alpha) * 1e-6, max(kqq - float(v @ v), 0.0) * 1e-12

    def velocity_with(self, c: int, a_s: float, b_s: float, extra: tuple[float, float, float, float],
                      kind: str = "mean") -> tuple[float, float]:
        """:meth:`velocity` with one more observation ``extra`` (a, b, v, var) of coordinate c, not kept."""
        saved = list(self._obs[c])
        self.add(c, *extra)
        try:
            return self.velocity(c, a_s, b_s, kind)
        finally:
            self._obs[c] = saved
            self._arr[c] = None
            self._solved = {k: v for k, v in self._solved.items() if k[0] != c}



def common_slope(t: np.ndarray, y: np.ndarray, ok: np.ndarray, noise_var: float) -> tuple[float, float] | None:
    """The least-squares slope (m/s) and its variance common to every robot's frames ``y`` (N, n) at
    times ``t`` (N,) where ``ok``, each robot with its own intercept; None without information."""
    num = den = 0.0
    for i in range(y.shape[1]):
        sel = ok[:, i]
        if np.count_nonzero(sel) < 2:
            continue
        dt = t[sel] - t[sel].mean()
        num += float(dt @ (y[sel, i] - y[sel, i].mean()))
        den += float(dt @ dt)
    if den <= 1e-6:
        return None
    return num / den, noise_var / den
