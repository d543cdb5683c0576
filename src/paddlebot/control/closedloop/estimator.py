"""What the closed-loop controller believes: each robot's speed map, switch transients and position.

Three linear-Gaussian models per robot, refitted from the tracked frames after every commanded chunk
(docs/closed_loop.md):

- :class:`SpeedModel`: the speed map ``U(f)`` as a Gaussian process around the nominal map:
  ``U(f) = U_nom(f) (1 + sum_j a_j P_j(u)) + dU_nom/dln f (f) sum_j b_j P_j(u) + g(f)``, Legendre
  polynomials ``P_j`` of ``u`` (ln f scaled to [-1, 1]), a multiplicative correction ``a`` and a
  log-frequency shift ``b`` (Bayesian linear regression on these basis functions) plus a smooth local
  residual ``g`` (squared-exponential in ln f, scaled by |U_nom|), so that measured frequencies are
  honoured to their measurement error while the basis carries the correction to the others. The
  shift term moves zero crossings, which a multiplicative correction cannot.
- :class:`TransientModel`: the displacement of a switch transient (the cilia settling into a new
  stroke, up to ~25 um) as ``(k0 + k1 (c(f) - 1))`` times the nominal model's own transient for that
  switch (from :class:`~paddlebot.control.closedloop.twin.NominalTwin`), ``c = U/U_nom`` the learned speed ratio
  at the new frequency; Bayesian linear regression for (k0, k1).
- :class:`Tracker`: the position along each coordinate. Chunks at the same axis and frequency played
  back to back form a *run*; a run's frames are fitted with ``xi_k = xi_0 + U tau_k + q e_k`` (xi along
  the phase axis, tau the time since the run started, e_k the nominal transient up to frame k, q its
  scale), with the position at the run's start as an informative prior. A run with enough settled
  frames yields speed and transient observations (flat priors on U and q); a short one is fitted
  with the models' predictions as priors and yields a transient observation only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
import xarray as xr

from ...speedmap_format import make_speed_map, read_speed_map

__all__ = ["EstimatorSettings", "SpeedModel", "TransientModel", "Tracker", "Run", "fit_run"]


@dataclass(frozen=True)
class EstimatorSettings:
    """Priors and noise of the estimator (dimensionless unless a unit is given)."""

    n_basis: int = 3  # Legendre polynomials P_0..P_{n-1} of the scaled ln f
    scale_sd: float = 0.5  # prior sd of the multiplicative correction's constant a_0
    scale_shape_sd: float = 0.25  # ... of its higher terms a_j
    shift_sd: float = 0.3  # prior sd of the ln f shift's constant b_0 (0.3: a 30 % shift of the map)
    shift_shape_sd: float = 0.15  # ... of its higher terms b_j
    local_sd: float = 0.1  # local residual g: sd relative to |U_nom| + floor
    local_length: float = 0.15  # its correlation length in ln f
    floor_frac: float = 0.05  # speed floor (fraction of the robot's largest |U_nom|) for relative scales
    k0_sd: float = 0.3  # transient scale k0 ~ N(1, k0_sd^2)
    k1_sd: float = 0.5  # its dependence on the speed ratio, k1 ~ N(0, k1_sd^2)
    transient_misfit_rel: float = 0.05  # the nominal transient's shape error, relative
    transient_misfit_m: float = 0.2e-6  # ... and absolute (m)
    min_fit_frames: int = 5  # settled frames a run needs to measure a speed
    settled_frac: float = 0.01  # a frame is settled once the nominal transient is within this of its end
    speed_jitter_rel: float = 1e-4  # added relative sd of a measured speed (round-off, orbit resolution)


def _legendre(u: np.ndarray, n: int) -> np.ndarray:
    return np.polynomial.legendre.legvander(np.clip(u, -1.5, 1.5), n - 1)


class SpeedModel:
    """One robot's speed map U(f) (m/s): a Gaussian process around its nominal map (module docstring)."""

    def __init__(self, nominal_map: xr.DataArray, settings: EstimatorSettings | None = None) -> None:
        self.settings = s = settings or EstimatorSettings()
        d = read_speed_map(nominal_map)
        self.robot = d.robot
        self.f = d.frequencies_Hz
        self.ln_f = np.log(self.f)
        self.u_nom = d.speeds_m_s
        self.du_nom = np.gradient(self.u_nom, self.ln_f)
        self._lo, self._hi = self.ln_f[0], self.ln_f[-1]
        self.floor = s.floor_frac * float(np.nanmax(np.abs(self.u_nom)))
        J = s.n_basis
        self._prior_var = np.concatenate([[s.scale_sd**2], np.full(J - 1, s.scale_shape_sd**2),
                                          [s.shift_sd**2], np.full(J - 1, s.shift_shape_sd**2)])
        self.obs: dict[object, tuple[float, float, float]] = {}  # key -> (f Hz, U m/s, variance)
        self._cache: tuple | None = None
        self._at_f: dict[float, tuple[np.ndarray, np.ndarray]] = {}  # posterior at one f, until the next observation
        self._map: xr.DataArray | None = None  # speed_map(), until the next observation

    # ------------------------------------------------------------------ prior
    def _at(self, f_Hz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        lf = np.log(np.asarray(f_Hz, dtype=float))
        return lf, np.interp(lf, self.ln_f, self.u_nom), np.interp(lf, self.ln_f, self.du_nom)

    def nominal(self, f_Hz: float | np.ndarray) -> np.ndarray:
        """U_nom at f (m/s), interpolated in ln f."""
        return self._at(np.atleast_1d(f_Hz))[1]

    def _features(self, lf: np.ndarray, u: np.ndarray, du: np.ndarray) -> np.ndarray:
        P = _legendre(2.0 * (lf - self._lo) / (self._hi - self._lo) - 1.0, self.settings.n_basis)
        return np.hstack([u[:, None] * P, du[:, None] * P])

    def _kernel(self, a: tuple, b: tuple) -> np.ndarray:
        s = self.settings
        fa, fb = self._features(*a), self._features(*b)
        sa, sb = np.abs(a[1]) + self.floor, np.abs(b[1]) + self.floor
        d = (a[0][:, None] - b[0][None, :]) / s.local_length
        return fa @ (self._prior_var[:, None] * fb.T) + (s.local_sd**2) * np.outer(sa, sb) * np.exp(-0.5 * d * d)

    # ------------------------------------------------------------------ data
    def set_observation(self, key: object, f_Hz: float, u_m_s: float, var: float) -> None:
        """A measured speed (m/s, variance in (m/s)^2) at f; a later call with the same key replaces it."""
        jitter = (self.settings.speed_jitter_rel * (abs(u_m_s) + self.floor)) ** 2
        self.obs[key] = (float(f_Hz), float(u_m_s), float(var) + jitter)
        self._cache = None
        self._at_f = {}
        self._map = None

    def _solve(self) -> tuple:
        if self._cache is None:
            if not self.obs:
                self._cache = (None, None, None)
            else:
                fo, uo, vo = (np.array(c) for c in zip(*self.obs.values()))
                at_o = self._at(fo)
                K = self._kernel(at_o, at_o) + np.diag(vo)
                L = np.linalg.cholesky(K + 1e-12 * np.max(np.diag(K)) * np.eye(K.shape[0]))
                alpha = np.linalg.solve(L.T, np.linalg.solve(L, uo - at_o[1]))
                self._cache = (at_o, L, alpha)
        return self._cache

    def posterior(self, f_Hz: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean and sd of U at f (m/s). At a single f kept until the next observation (the
        controller asks for the same phases' speeds several times per step)."""
        f = np.atleast_1d(np.asarray(f_Hz, dtype=float))
        if f.shape != (1,):
            return self._posterior(f)
        hit = self._at_f.get(float(f[0]))
        if hit is None:
            hit = self._at_f[float(f[0])] = self._posterior(f)
        return hit[0].copy(), hit[1].copy()

    def _posterior(self, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        at = self._at(f)
        prior_var = np.einsum("ij,ij->i", self._features(*at) * self._prior_var, self._features(*at))
        prior_var = prior_var + self.settings.local_sd**2 * (np.abs(at[1]) + self.floor) ** 2
        at_o, L, alpha = self._solve()
        if at_o is None:
            return at[1].copy(), np.sqrt(prior_var)
        Ks = self._kernel(at, at_o)
        mean = at[1] + Ks @ alpha
        v = np.linalg.solve(L, Ks.T)
        return mean, np.sqrt(np.maximum(prior_var - np.einsum("ij,ij->j", v, v), 0.0))

    def ratio(self, f_Hz: float | np.ndarray) -> np.ndarray:
        """Learned speed / nominal speed at f (1 where |U_nom| is below the floor; clipped to [0.25, 4])."""
        m, _ = self.posterior(f_Hz)
        u = self.nominal(f_Hz)
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(np.abs(u) > self.floor, m / u, 1.0)
        return np.clip(r, 0.25, 4.0)

    def speed_map(self) -> xr.DataArray:
        """The learned map on the nominal grid (posterior mean; ``mean_speed_error`` = posterior sd; a copy
        of the one kept until the next observation)."""
        if self._map is None:
            m, sd = self.posterior(self.f)
            self._map = make_speed_map(self.robot, self.f, m, sd, estimate="closed-loop posterior")
        return self._map.copy(deep=True)


class TransientModel:
    """One robot's switch transients: ``(k0 + k1 (c(f) - 1))`` x the nominal transient (module docstring)."""

    def __init__(self, settings: EstimatorSettings | None = None) -> None:
        self.settings = settings or EstimatorSettings()
        self.obs: dict[object, tuple[float, float, float, float]] = {}  # key -> (c(f), nominal m, observed m, var)
        self._post: tuple[np.ndarray, np.ndarray] | None = None

    def set_observation(self, key: object, ratio: float, nominal_m: float, observed_m: float, var: float) -> None:
        """An observed transient (m, variance m^2) where the nominal model predicted ``nominal_m``."""
        s = self.settings
        misfit = (s.transient_misfit_rel * nominal_m) ** 2 + s.transient_misfit_m**2
        self.obs[key] = (float(ratio), float(nominal_m), float(observed_m), float(var) + misfit)
        self._post = None

    def _posterior(self) -> tuple[np.ndarray, np.ndarray]:
        if self._post is None:
            s = self.settings
            prec = np.diag([1.0 / s.k0_sd**2, 1.0 / s.k1_sd**2])
            eta = prec @ np.array([1.0, 0.0])
            for c, nom, y, var in self.obs.values():
                h = np.array([nom, (c - 1.0) * nom]) * 1e6  # um: O(1) numbers
                prec = prec + np.outer(h, h) / (var * 1e12)
                eta = eta + h * (y * 1e6) / (var * 1e12)
            cov = np.linalg.inv(prec)
            self._post = (cov @ eta, cov)
        return self._post

    @property
    def coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean (k0, k1) and covariance."""
        return self._posterior()

    def scale(self, ratio: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean and sd of the factor on the nominal transient at a frequency with speed ratio ``ratio``."""
        mean, cov = self._posterior()
        h = np.stack([np.ones_like(np.asarray(ratio, float)), np.asarray(ratio, float) - 1.0], axis=-1)
        return h @ mean, np.sqrt(np.einsum("...i,ij,...j->...", h, cov, h))


@dataclass
class Run:
    """Back-to-back chunks at one axis and frequency for one robot: the frames along the axis."""

    key: object
    axis: int  # coordinate (0, 1, 2)
    sign: float  # +1 / -1: the phase axis along that coordinate
    frequency_Hz: float
    t0_s: float  # when the run started (s)
    xi0_m: float  # position along the phase axis at the start (prior mean, m)
    xi0_var: float  # its variance (m^2)
    tau_s: list[np.ndarray] = field(default_factory=list)  # frame times since t0 (s), per chunk
    xi_m: list[np.ndarray] = field(default_factory=list)  # frame positions along the phase axis (m)
    e_m: list[np.ndarray] = field(default_factory=list)  # nominal transient up to each frame (m)
    duration_s: float = 0.0
    transient_m: float = 0.0  # the nominal transient over the run so far, to its last chunk's end (m)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return np.concatenate(self.tau_s), np.concatenate(self.xi_m), np.concatenate(self.e_m)


def fit_run(tau: np.ndarray, xi: np.ndarray, e: np.ndarray, noise_var: float, prior_mean: np.ndarray,
            prior_var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gaussian posterior (mean, covariance) of (xi_0 m, U m/s, q) from ``xi_k = xi_0 + U tau_k + q e_k``
    with independent priors (variance ``inf``: flat). Solved in scaled units (um, um per run, um)."""
    T = max(float(tau.max()) if tau.size else 0.0, 1.0)
    E = max(float(np.max(np.abs(e))) if e.size else 0.0, 1e-9)
    scale = np.array([1e-6, 1e-6 / T, 1e-6 / E])  # parameter units: um, um over the run, um of transient
    H = np.column_stack([np.ones_like(tau), tau * 1e6 * scale[1], e * 1e6 * scale[2]])
    prec = np.diag(np.where(np.isfinite(prior_var), 1.0 / np.maximum(prior_var / scale**2, 1e-300), 0.0))
    eta = prec @ (np.asarray(prior_mean, float) / scale)
    w = 1.0 / (noise_var * 1e12)
    prec = prec + w * H.T @ H
    eta = eta + w * H.T @ (xi * 1e6)
    cov = np.linalg.pinv(prec, hermitian=True)
    return (cov @ eta) * scale, cov * np.outer(scale, scale)


class Tracker:
    """Position estimates (m) of every robot and the runs they came from (module docstring)."""

    def __init__(self, n_robots: int, noise_m: float, settings: EstimatorSettings | None = None) -> None:
        self.settings = settings or EstimatorSettings()
        self.noise_var = max(float(noise_m), 1e-9) ** 2  # a 1 nm floor keeps noiseless fits regular
        self.mean = np.zeros((n_robots, 3))
        self.var = np.full((n_robots, 3), np.inf)
        self.runs: list[list[Run]] = [[] for _ in range(n_robots)]

    def static_update(self, i: int, coords: Sequence[int], frames: np.ndarray) -> None:
        """Frames (N, 3) that see robot i's coordinates ``coords`` at rest: average them in."""
        if frames.shape[0] == 0:
            return
        for c in coords:
            prec0 = 0.0 if not np.isfinite(self.var[i, c]) else 1.0 / self.var[i, c]
            prec = prec0 + frames.shape[0] / self.noise_var
            mean0 = 0.0 if prec0 == 0.0 else self.mean[i, c]
            self.mean[i, c] = (prec0 * mean0 + frames[:, c].sum() / self.noise_var) / prec
            self.var[i, c] = 1.0 / prec

    def settled(self, run: Run, e: np.ndarray) -> np.ndarray:
        """Frames whose nominal transient is within ``settled_frac`` of the run's (or 10 nm)."""
        tol = max(self.settings.settled_frac * abs(run.transient_m), 1e-8)
        return np.abs(e - run.transient_m) <= tol

    def position_sd(self) -> np.ndarray:
        return np.sqrt(self.var)


class Estimator:
    """Speed, transient and position models of every robot, updated chunk by chunk (module docstring)."""

    def __init__(self, nominal_maps: Sequence[xr.DataArray], noise_m: float,
                 settings: EstimatorSettings | None = None) -> None:
        self.settings = s = settings or EstimatorSettings()
        self.speed = [SpeedModel(m, s) for m in nominal_maps]
        self.transient = [TransientModel(s) for _ in nominal_maps]
        self.tracker = Tracker(len(nominal_maps), noise_m, s)
        self._count = 0

    @property
    def n_robots(self) -> int:
        return len(self.speed)

    def initial(self, frames_m: np.ndarray) -> None:
        """Frames (N, n, 3) of the robots at rest before the first phase."""
        for i in range(self.n_robots):
            self.tracker.static_update(i, (0, 1, 2), frames_m[:, i, :])

    @property
    def positions_m(self) -> np.ndarray:
        return self.tracker.mean.copy()

    @property
    def position_sd_m(self) -> np.ndarray:
        return self.tracker.position_sd()

    def transient_scale(self, i: int, f_Hz: float, exclude: object = None) -> tuple[float, float]:
        """Mean and sd of robot i's factor on the nominal transient of a switch to f."""
        model = self.transient[i]
        if exclude is not None and exclude in model.obs:
            model = TransientModel(self.settings)
            model.obs = {k: v for k, v in self.transient[i].obs.items() if k != exclude}
        m, sd = model.scale(self.speed[i].ratio(f_Hz)[0])
        return float(m), float(sd)

    def predict(self, i: int, f_Hz: float, duration_s: float, nominal_transient_m: float) -> tuple[float, float]:
        """Robot i's forward displacement (m) in a phase and its sd: U T + scale x nominal transient."""
        u, su = self.speed[i].posterior(f_Hz)
        k, sk = self.transient_scale(i, f_Hz)
        s = self.settings
        var = (duration_s * su[0]) ** 2 + (sk * nominal_transient_m) ** 2 \
            + (s.transient_misfit_rel * nominal_transient_m) ** 2 + s.transient_misfit_m**2
        return float(u[0] * duration_s + k * nominal_transient_m), math.sqrt(var)

    def update(self, phase_axis: np.ndarray, f_Hz: float, t0_s: float, duration_s: float, time_s: np.ndarray,
               frames_m: np.ndarray, transient_m: np.ndarray, transient_total_m: np.ndarray) -> None:
        """One chunk: ``phase_axis`` (a signed coordinate axis), f, its start (s) and duration (s), the
        frames taken during it (times (N,) s, positions (N, n, 3) m) and the twin's transient at each
        frame ((n, N) m, forward, since the chunk started) and over the chunk ((n,) m)."""
        c = int(np.argmax(np.abs(phase_axis)))
        sign = float(np.sign(phase_axis[c]))
        if not np.isclose(abs(phase_axis[c]), 1.0):
            raise ValueError(f"closed-loop phases run along coordinate axes; got {tuple(phase_axis)}")
        others = [k for k in (0, 1, 2) if k != c]
        tr = self.tracker
        for i in range(self.n_robots):
            runs = tr.runs[i]
            last = runs[-1] if runs else None
            if (last is None or last.axis != c or last.sign != sign or last.frequency_Hz != f_Hz
                    or not math.isclose(last.t0_s + last.duration_s, t0_s, rel_tol=1e-12, abs_tol=1e-9)):
                self._count += 1
                last = Run(key=(i, self._count), axis=c, sign=sign, frequency_Hz=f_Hz, t0_s=t0_s,
                           xi0_m=sign * tr.mean[i, c], xi0_var=tr.var[i, c])
                runs.append(last)
            offset = last.transient_m
            last.tau_s.append(np.asarray(time_s, float) - last.t0_s)
            last.xi_m.append(sign * frames_m[:, i, c])
            last.e_m.append(offset + transient_m[i])
            last.duration_s += duration_s
            last.transient_m = offset + float(transient_total_m[i])
            tr.static_update(i, others, frames_m[:, i, :])
            self._refit(i, last)

    def _refit(self, i: int, run: Run) -> None:
        tr, s = self.tracker, self.settings
        tau, xi, e = run.arrays()
        dtr = run.transient_m
        has_tr = abs(dtr) > 1e-9  # a nanometre transient carries no information on its scale
        ratio = float(self.speed[i].ratio(run.frequency_Hz)[0])
        inf = math.inf
        if np.count_nonzero(tr.settled(run, e)) >= s.min_fit_frames:
            # the frames measure the speed (slope) and the transient (intercept) by themselves
            mean, cov = fit_run(tau, xi, e, tr.noise_var, np.array([run.xi0_m, 0.0, 1.0]),
                                np.array([run.xi0_var, inf, inf if has_tr else 1.0]))
            self.speed[i].set_observation(run.key, run.frequency_Hz, mean[1], cov[1, 1])
            if has_tr:
                self.transient[i].set_observation(run.key, ratio, dtr, mean[2] * dtr, cov[2, 2] * dtr**2)
        else:
            # too few frames: the models' predictions are the priors (no speed observation from this run)
            u, su = self.speed[i].posterior(run.frequency_Hz)
            k, sk = self.transient_scale(i, run.frequency_Hz, exclude=run.key)
            mean, cov = fit_run(tau, xi, e, tr.noise_var, np.array([run.xi0_m, u[0], k]),
                                np.array([run.xi0_var, su[0] ** 2, sk**2 if has_tr else 1.0]))
            if has_tr:  # what the frames say about this transient, given the speed
                m2, c2 = fit_run(tau, xi, e, tr.noise_var, np.array([run.xi0_m, u[0], 1.0]),
                                 np.array([run.xi0_var, su[0] ** 2, inf]))
                self.transient[i].set_observation(run.key, ratio, dtr, m2[2] * dtr, c2[2, 2] * dtr**2)
        h = np.array([1.0, run.duration_s, dtr])  # the run's end: its last chunk's end
        tr.mean[i, run.axis] = run.sign * float(h @ mean)
        tr.var[i, run.axis] = max(float(h @ cov @ h), 1e-24)
