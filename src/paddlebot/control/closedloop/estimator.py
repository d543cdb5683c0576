"""What the closed-loop controller believes: each robot's speed map, switch transients and position.

Three linear-Gaussian models per robot, refitted from the tracked frames after every commanded chunk
(docs/closed_loop.md):

- :class:`~.speedmodel.SpeedModel` (its own module): the speed over the drive, ``U(f)`` or ``U(f, B, D)``,
  a Gaussian process around the nominal map or surface: corrections shared by every slice (a
  multiplicative one, shifts along ln f and ln B on Legendre polynomials of the scaled ln f), per-slice
  ones with a smaller prior, and a local residual within a slice; on one slice exactly the frequency
  map's model ``U_nom (1 + a.P) + dU_nom/dln f b.P + g``.
- :class:`TransientModel`: the displacement of a switch transient (the cilia settling into a new
  stroke, up to ~25 um) as ``(k0 + k1 (c(f) - 1))`` times the nominal model's own transient for that
  switch (from :class:`~paddlebot.control.closedloop.twin.NominalTwin`), ``c = U/U_nom`` the learned speed ratio
  at the new frequency; Bayesian linear regression for (k0, k1).
- :class:`Tracker`: the position along each coordinate. Chunks at the same axis and drive played
  back to back form a *run*; a run's frames are fitted with ``xi_k = xi_0 + U tau_k + q e_k`` (xi along
  the phase axis, tau the time since the run started, e_k the nominal transient up to frame k, q its
  scale), with the position at the run's start as an informative prior. A run with enough settled
  frames yields speed and transient observations (flat priors on U and q); a short one is fitted
  with the models' predictions as priors and yields a transient observation only.
- :class:`~.drift.DriftModel`: the common drift velocity ``v(t)`` (3,) of the fluid that carries every robot
  alike: per coordinate a Gaussian process in time (a constant plus a squared-exponential part),
  observed by the coordinates off the phase axis (all robots: an intercept each, a common slope).
  Along the phase axis it cannot be told from the speeds within a run, so a run's speed observation
  is its slope minus the drift there (recomputed as later runs along other axes learn it).

Real tracks: a robot not seen in a frame is a NaN row and is skipped; a robot-frame more than
``outlier_sd`` sd from its fit (any coordinate; leave-one-out residual, the noise or a robust scale
of the fit's residuals, whichever is larger) is dropped for all its coordinates and the fits redone
(docs/closed_loop.md, Real tracks).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
import xarray as xr

from .drift import DriftModel, common_slope
from .speedmodel import Drive, SpeedBelief, SpeedModel, SpeedSettings

__all__ = ["EstimatorSettings", "SpeedModel", "SpeedBelief", "TransientModel", "Tracker", "Run", "fit_run", "gate_residuals"]


@dataclass(frozen=True)
class EstimatorSettings(SpeedSettings):
    """Priors and noise of the estimator (dimensionless unless a unit is given). The speed model's
    priors (:class:`~.speedmodel.SpeedSettings`): ``n_basis`` Legendre polynomials of the scaled ln f;
    the multiplicative correction's constant ``scale_sd`` (0.5) and shape ``scale_shape_sd`` (0.25); the
    ln f shift's ``shift_sd`` (0.3: a 30 % shift of the map) and ``shift_shape_sd`` (0.15); the ln B
    shift's ``amp_shift_sd`` / ``amp_shift_shape_sd`` (two or more amplitudes); per-slice coefficients
    at ``slice_sd_frac`` x the shared sds (two or more slices); the local residual ``local_sd``
    (relative to |U_nom| + floor) and ``local_length`` (in ln f); ``floor_frac`` of the robot's largest
    |U_nom|; ``speed_jitter_rel`` added to a measured speed's relative sd."""

    k0_sd: float = 0.3  # transient scale k0 ~ N(1, k0_sd^2)
    k1_sd: float = 0.5  # its dependence on the speed ratio, k1 ~ N(0, k1_sd^2)
    transient_misfit_rel: float = 0.05  # the nominal transient's shape error, relative
    transient_misfit_m: float = 0.2e-6  # ... and absolute (m)
    min_fit_frames: int = 5  # settled frames a run needs to measure a speed
    settled_frac: float = 0.01  # a frame is settled once the nominal transient is within this of its end
    outlier_sd: float = 6.0  # a robot-frame this many sd off its fit (any coordinate) is a mis-detection
    gate_iterations: int = 5  # drop-and-refit rounds per chunk at most
    robust_min_frames: int = 10  # a fit's robust residual scale (1.4826 MAD) is used from this many frames
    learn_drift: bool = True  # learn a common drift of every robot (False: robots still off the phase axis)
    drift_sd_m_s: float = 0.03e-6  # prior sd of the drift velocity's constant part, per coordinate (m/s)
    drift_var_sd_m_s: float = 0.02e-6  # ... of its slowly varying part (m/s)
    drift_length_s: float = 5400.0  # ... and that part's correlation time (s)
    drift_window: float = 4.0  # drift observations within this many correlation times of a query count
    drift_max_obs: int = 60  # ... at most this many (the nearest)
    drift_merge_s: float = 900.0  # drift observations one after another are merged up to this span (s)
    # the drift models compared by marginal likelihood, (constant part, varying part) x their sds: none,
    # constant, slowly varying, varying (no drift is the default: it costs clean tracks nothing)
    drift_models: tuple[tuple[float, float], ...] = ((0.0, 0.0), (1.0, 0.0), (1.0, 0.1), (1.0, 1.0))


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

    def remove_observation(self, key: object) -> None:
        if self.obs.pop(key, None) is not None:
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


def gate_residuals(r: np.ndarray, pred_var: np.ndarray, in_fit: np.ndarray, noise_var: float,
                   robust_min: int) -> np.ndarray:
    """Standardized leave-one-out residuals of a linear-Gaussian fit (dimensionless): a frame in the
    fit (leverage ``h = pred_var / noise_var``) ``|r| / sqrt(noise_var (1 - h))``, one outside it
    ``|r| / sqrt(noise_var + pred_var)``; divided by the robust scale 1.4826 x their median over the
    frames in the fit when there are ``robust_min`` of them and it exceeds 1 (a fit that does not
    describe its frames to the noise, e.g. a poor prediction, gates nothing it should keep)."""
    r = np.abs(np.asarray(r, float))
    h = np.clip(np.asarray(pred_var, float) / noise_var, 0.0, 0.99)
    z = np.where(in_fit, r / np.sqrt(noise_var * (1.0 - h)), r / np.sqrt(noise_var * (1.0 + h)))
    if np.count_nonzero(in_fit) >= robust_min:
        z = z / max(1.0, 1.4826 * float(np.median(z[in_fit])))
    return z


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
    drive: Drive | None = None  # (amplitude T, duty) of its phases (None: the map's one drive)
    unsettled: bool = False  # the nominal twin never settled in one of its chunks: evidence, not a speed
    tau_s: list[np.ndarray] = field(default_factory=list)  # frame times since t0 (s), per chunk
    xi_m: list[np.ndarray] = field(default_factory=list)  # frame positions along the phase axis (m; NaN: not seen)
    e_m: list[np.ndarray] = field(default_factory=list)  # nominal transient up to each frame (m)
    base: list[np.ndarray] = field(default_factory=list)  # frames seen and not dropped off the axis, per chunk
    duration_s: float = 0.0
    transient_m: float = 0.0  # the nominal transient over the run so far, to its last chunk's end (m)
    apparent: tuple[float, float] | None = None  # measured slope (m/s, drift included) and its variance
    used: np.ndarray | None = None  # the frames the last fit used

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return np.concatenate(self.tau_s), np.concatenate(self.xi_m), np.concatenate(self.e_m)

    def mask(self) -> np.ndarray:
        return np.concatenate(self.base)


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
        """Frames (N, 3) that see robot i's coordinates ``coords`` at rest: average them in (rows with
        a NaN, a frame that did not see the robot, are skipped)."""
        frames = np.asarray(frames, dtype=float)
        frames = frames[np.all(np.isfinite(frames), axis=1)]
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


@dataclass
class _RunFit:
    mean: np.ndarray
    cov: np.ndarray
    measured: bool  # the frames measured the speed (flat priors on U and q)
    used: np.ndarray  # the run's frames the fit used (seen, not dropped)
    prior: tuple[np.ndarray, np.ndarray]  # the priors it used


class Estimator:
    """Speed, transient, drift and position models of every robot, updated chunk by chunk (module
    docstring)."""

    def __init__(self, nominal_maps: Sequence[xr.DataArray], noise_m: float,
                 settings: EstimatorSettings | None = None) -> None:
        self.settings = s = settings or EstimatorSettings()
        self.speed = [SpeedModel(m, s) for m in nominal_maps]
        self.transient = [TransientModel(s) for _ in nominal_maps]
        self.tracker = Tracker(len(nominal_maps), noise_m, s)
        self.drift = DriftModel(s)
        self.t_s = 0.0  # the end of the last chunk (s)
        self.missing_frames = 0  # robot-frames not seen (NaN)
        self.dropped_frames = 0  # robot-frames dropped as mis-detections
        self._count = 0

    @property
    def n_robots(self) -> int:
        return len(self.speed)

    def initial(self, frames_m: np.ndarray) -> None:
        """Frames (N, n, 3) of the robots at rest before the first phase (a NaN row: not seen). A
        robot-frame beyond ``outlier_sd`` sd of the robot's median frame (any coordinate) is dropped.
        (Their common slope is no observation of the drift: ten frames over 90 s at 2 um measure it to
        ~0.013 um/s, noise against a slow drift.)"""
        s, tr = self.settings, self.tracker
        frames = np.asarray(frames_m, dtype=float)
        ok = np.all(np.isfinite(frames), axis=2)
        self.missing_frames += int(np.count_nonzero(~ok))
        for i in range(self.n_robots):
            rows = np.flatnonzero(ok[:, i])
            if rows.size == 0:
                raise ValueError(f"robot {i}: no frame before the first phase shows it (all NaN): its start is unknown")
            f = frames[rows, i, :]
            dev = np.abs(f - np.median(f, axis=0))
            scale = math.sqrt(tr.noise_var)
            if rows.size >= s.robust_min_frames:
                scale = max(scale, 1.4826 * float(np.median(dev)))
            bad = np.any(dev > s.outlier_sd * scale, axis=1)
            ok[rows[bad], i] = False
            self.dropped_frames += int(np.count_nonzero(bad))
            tr.static_update(i, (0, 1, 2), frames[ok[:, i], i, :])

    @property
    def positions_m(self) -> np.ndarray:
        return self.tracker.mean.copy()

    def beliefs(self) -> list[SpeedBelief]:
        """What the estimator believes of every robot's speed over the drive (the public view: a
        dashboard or a report reads this, not the models)."""
        return [m.belief() for m in self.speed]

    @property
    def position_sd_m(self) -> np.ndarray:
        return self.tracker.position_sd()

    def transient_scale(self, i: int, f_Hz: float, exclude: object = None,
                        drive: Drive | None = None) -> tuple[float, float]:
        """Mean and sd of robot i's factor on the nominal transient of a switch to f (at ``drive``)."""
        model = self.transient[i]
        if exclude is not None and exclude in model.obs:
            model = TransientModel(self.settings)
            model.obs = {k: v for k, v in self.transient[i].obs.items() if k != exclude}
        m, sd = model.scale(self.speed[i].ratio(f_Hz, drive)[0])
        return float(m), float(sd)

    def drift_m(self, duration_s: float, start_s: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The common drift displacement (3,) m over ``duration_s`` from ``start_s`` (default: the end
        of the last chunk) and its sd (3,); zeros without drift learning."""
        mean, sd = np.zeros(3), np.zeros(3)
        if not self.settings.learn_drift or duration_s <= 0:
            return mean, sd
        a = self.t_s if start_s is None else float(start_s)
        for c in range(3):
            v, var = self.drift.velocity(c, a, a + duration_s, "mean")
            mean[c], sd[c] = v * duration_s, math.sqrt(var) * duration_s
        return mean, sd

    def predict(self, i: int, f_Hz: float, duration_s: float, nominal_transient_m: float,
                axis_vector: np.ndarray | None = None, start_s: float | None = None,
                drive: Drive | None = None) -> tuple[float, float]:
        """Robot i's forward displacement (m) in a phase (at ``drive``) and its sd: U T + scale x nominal
        transient, plus, given the phase's ``axis_vector``, the predicted drift along it (from ``start_s``)."""
        u, su = self.speed[i].posterior(f_Hz, drive)
        k, sk = self.transient_scale(i, f_Hz, drive=drive)
        s = self.settings
        var = (duration_s * su[0]) ** 2 + (sk * nominal_transient_m) ** 2 \
            + (s.transient_misfit_rel * nominal_transient_m) ** 2 + s.transient_misfit_m**2
        d = float(u[0] * duration_s + k * nominal_transient_m)
        if axis_vector is not None and s.learn_drift:
            a = np.asarray(axis_vector, dtype=float)
            dm, dsd = self.drift_m(duration_s, start_s)
            d += float(a @ dm)
            var += float((a * a) @ (dsd * dsd))
        return d, math.sqrt(var)

    # ------------------------------------------------------------------ one chunk
    def update(self, phase_axis: np.ndarray, f_Hz: float, t0_s: float, duration_s: float, time_s: np.ndarray,
               frames_m: np.ndarray, transient_m: np.ndarray, transient_total_m: np.ndarray,
               drive: Drive | None = None, unsettled: Sequence[bool] | None = None) -> None:
        """One chunk: ``phase_axis`` (a signed coordinate axis), f, its start (s) and duration (s), the
        frames taken during it (times (N,) s, positions (N, n, 3) m; a robot not seen in a frame: NaN)
        and the twin's transient at each frame ((n, N) m, forward, since the chunk started) and over
        the chunk ((n,) m); ``drive`` (amplitude T, duty) and, per robot, whether the nominal twin
        never settled onto a periodic stroke in the chunk (its run is then evidence of the position,
        not of a speed or a transient)."""
        c = int(np.argmax(np.abs(phase_axis)))
        sign = float(np.sign(phase_axis[c]))
        if not np.isclose(abs(phase_axis[c]), 1.0):
            raise ValueError(f"closed-loop phases run along coordinate axes; got {tuple(phase_axis)}")
        others = [k for k in (0, 1, 2) if k != c]
        tr, s = self.tracker, self.settings
        t = np.asarray(time_s, dtype=float)
        frames = np.asarray(frames_m, dtype=float).reshape(t.size, self.n_robots, 3)
        seen = np.all(np.isfinite(frames), axis=2)  # (N, n)
        self.missing_frames += int(np.count_nonzero(~seen))
        runs = []
        for i in range(self.n_robots):
            rl = tr.runs[i]
            last = rl[-1] if rl else None
            if (last is None or last.axis != c or last.sign != sign or last.frequency_Hz != f_Hz
                    or last.drive != drive or not math.isclose(last.t0_s + last.duration_s, t0_s, rel_tol=1e-12, abs_tol=1e-9)):
                self._count += 1
                last = Run(key=(i, self._count), axis=c, sign=sign, frequency_Hz=f_Hz, t0_s=t0_s,
                           xi0_m=sign * tr.mean[i, c], xi0_var=tr.var[i, c], drive=drive)
                rl.append(last)
            if unsettled is not None and unsettled[i]:
                last.unsettled = True
            offset = last.transient_m
            last.tau_s.append(t - last.t0_s)
            last.xi_m.append(sign * frames[:, i, c])
            last.e_m.append(offset + np.asarray(transient_m[i], dtype=float))
            last.base.append(seen[:, i].copy())
            last.duration_s += duration_s
            last.transient_m = offset + float(transient_total_m[i])
            runs.append(last)
        # off the axis: every robot at rest but for the drift; the drift's prior over the chunk
        prior_m, prior_v = tr.mean.copy(), tr.var.copy()
        t1_s = t0_s + duration_s
        off_bad = np.zeros_like(seen)
        N = t.size
        for _ in range(s.gate_iterations + 1):
            for i, run in enumerate(runs):
                run.base[-1] = seen[:, i] & ~off_bad[:, i]
            fits = [self._fit(i, run) for i, run in enumerate(runs)]
            on_used = np.column_stack([f.used[f.used.size - N:] for f in fits]) if N else seen
            mask = seen & ~off_bad & on_used
            offs, slopes = {}, {}
            for k in others:  # the drift over the chunk: the model with the chunk's own common slope
                slopes[k] = common_slope(t, frames[:, :, k], mask, tr.noise_var) if s.learn_drift else None
                dv = (0.0, 0.0) if not s.learn_drift else (
                    self.drift.velocity(k, t0_s, t1_s) if slopes[k] is None
                    else self.drift.velocity_with(k, t0_s, t1_s, (t0_s, t1_s, *slopes[k])))
                offs[k] = self._off_axis(t0_s, duration_s, t, frames[:, :, k], mask, prior_m[:, k], prior_v[:, k], dv)
            z = np.max([o[2] for o in offs.values()], axis=0)
            new = mask & (z > s.outlier_sd)
            if not new.any():
                break
            off_bad |= new
        self.dropped_frames += int(np.count_nonzero(seen & ~mask))
        for i, (run, fit) in enumerate(zip(runs, fits)):
            self._commit(i, run, fit)
        for k, (x, v, _) in offs.items():
            tr.mean[:, k], tr.var[:, k] = x, v
            if slopes[k] is not None:
                self.drift.add(k, t0_s, t1_s, *slopes[k])
        self.t_s = t1_s
        if s.learn_drift:
            self._refresh_speeds()

    def _off_axis(self, t0_s: float, duration_s: float, t: np.ndarray, y: np.ndarray, mask: np.ndarray,
                  xp: np.ndarray, vp: np.ndarray, drift: tuple[float, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One coordinate off the phase axis over a chunk: every robot at rest but for the common drift
        (velocity ``drift``: mean m/s, variance, from the drift model with this chunk's slope). Each
        robot's position at the chunk's start (prior: the estimate ``xp``, ``vp``) from its frames
        ``y`` (N, n) where ``mask``, less the drift since. Returns the positions at the chunk's end
        (n,) m, their variances (the drift's included) and the frames' standardized residuals (N, n)."""
        s, tr = self.settings, self.tracker
        v, P = drift
        tau = t - t0_s
        pp = np.where(np.isfinite(vp), 1.0 / np.maximum(vp, 1e-30), 0.0)
        w = 1.0 / tr.noise_var
        M = mask.astype(float)
        d = np.where(mask, y - v * tau[:, None], 0.0)
        prec = np.maximum(pp + w * M.sum(axis=0), 1e-300)
        x0 = (pp * np.where(np.isfinite(xp), xp, 0.0) + w * d.sum(axis=0)) / prec
        tbar = w * (M * tau[:, None]).sum(axis=0) / prec  # the data's mean time, weighted with the prior's
        T = float(duration_s)
        x_end = x0 + v * T
        v_end = 1.0 / prec + (T - tbar) ** 2 * P
        r = np.where(mask, y - (x0[None, :] + v * tau[:, None]), 0.0)
        pv = 1.0 / prec[None, :] + (tau[:, None] - tbar[None, :]) ** 2 * P
        z = np.where(mask, gate_residuals(r, pv, mask, tr.noise_var, s.robust_min_frames), 0.0)
        return x_end, np.maximum(v_end, 1e-24), z

    def _fit(self, i: int, run: Run) -> _RunFit:
        """The run's fit along its axis (module docstring) on its frames seen and not dropped, with
        its own frames gated: the fit, drop what lies beyond ``outlier_sd``, refit."""
        tr, s = self.tracker, self.settings
        tau, xi, e = run.arrays()
        base = run.mask()
        has_tr = abs(run.transient_m) > 1e-9  # a nanometre transient carries no information on its scale
        vd, vd_var = (self.drift.velocity(run.axis, run.t0_s, run.t0_s + run.duration_s)
                      if s.learn_drift else (0.0, 0.0))
        inf = math.inf
        H = np.column_stack([np.ones_like(tau), tau, e])
        used = base.copy()
        for _ in range(s.gate_iterations + 1):
            tv, xv, ev = tau[used], xi[used], e[used]
            measured = np.count_nonzero(tr.settled(run, ev)) >= s.min_fit_frames
            if measured:  # the frames measure the speed (slope) and the transient (intercept) by themselves
                prior = (np.array([run.xi0_m, 0.0, 1.0]), np.array([run.xi0_var, inf, inf if has_tr else 1.0]))
            else:  # too few frames: the models' predictions (the drift along the axis included) are the priors
                u, su = self.speed[i].posterior(run.frequency_Hz, run.drive)
                k, sk = self.transient_scale(i, run.frequency_Hz, exclude=run.key, drive=run.drive)
                prior = (np.array([run.xi0_m, u[0] + run.sign * vd, k]),
                         np.array([run.xi0_var, su[0] ** 2 + vd_var, sk**2 if has_tr else 1.0]))
            mean, cov = fit_run(tv, xv, ev, tr.noise_var, *prior)
            if not base.any():
                break
            Hb = H[base]
            pv = np.einsum("ij,jk,ik->i", Hb, cov, Hb)
            z = gate_residuals(xi[base] - Hb @ mean, pv, used[base], tr.noise_var, s.robust_min_frames)
            keep = base.copy()
            keep[base] = z <= s.outlier_sd
            if np.array_equal(keep, used):
                break
            used = keep
        return _RunFit(mean, cov, bool(measured), used, prior)

    def _commit(self, i: int, run: Run, fit: _RunFit) -> None:
        """Observations and the position at the run's end from its fit."""
        tr = self.tracker
        tau, xi, e = run.arrays()
        run.used = fit.used
        dtr = run.transient_m
        has_tr = abs(dtr) > 1e-9
        ratio = float(self.speed[i].ratio(run.frequency_Hz, run.drive)[0])
        mean, cov = fit.mean, fit.cov
        if run.unsettled:  # the robot's stroke is not the map's: its slope is no speed there, its offset no transient
            run.apparent = None
            self.speed[i].remove_observation(run.key)
            self.transient[i].remove_observation(run.key)
        elif fit.measured:
            run.apparent = (float(mean[1]), float(cov[1, 1]))
            self._set_speed(i, run)
            if has_tr:
                self.transient[i].set_observation(run.key, ratio, dtr, mean[2] * dtr, cov[2, 2] * dtr**2)
        elif has_tr:  # what the frames say about this transient, given the speed
            pm, pv = fit.prior
            m2, c2 = fit_run(tau[fit.used], xi[fit.used], e[fit.used], tr.noise_var, np.array([pm[0], pm[1], 1.0]),
                             np.array([pv[0], pv[1], math.inf]))
            self.transient[i].set_observation(run.key, ratio, dtr, m2[2] * dtr, c2[2, 2] * dtr**2)
        h = np.array([1.0, run.duration_s, dtr])  # the run's end: its last chunk's end
        tr.mean[i, run.axis] = run.sign * float(h @ mean)
        tr.var[i, run.axis] = max(float(h @ cov @ h), 1e-24)

    def _set_speed(self, i: int, run: Run, drift: tuple[float, float] | None = None) -> None:
        """The run's speed observation: its measured slope less the drift along its axis there."""
        S, var = run.apparent
        if drift is None:
            drift = (self.drift.velocity(run.axis, run.t0_s, run.t0_s + run.duration_s, "slope")
                     if self.settings.learn_drift else (0.0, 0.0))
        self.speed[i].set_observation(run.key, run.frequency_Hz, S - run.sign * drift[0], var, run.drive)

    def _refresh_speeds(self) -> None:
        """Recompute the speed observations of the runs within the drift's window: runs along other axes
        since have told the drift along theirs."""
        s = self.settings
        horizon = self.t_s - s.drift_window * s.drift_length_s
        memo: dict[tuple, tuple[float, float]] = {}
        for i, runs in enumerate(self.tracker.runs):
            for run in reversed(runs):
                if run.t0_s + run.duration_s < horizon:
                    break
                if run.apparent is None:
                    continue
                key = (run.axis, run.t0_s, run.duration_s)
                if key not in memo:
                    memo[key] = self.drift.velocity(run.axis, run.t0_s, run.t0_s + run.duration_s, "slope")
                self._set_speed(i, run, memo[key])
