"""What the closed loop believes about one robot's speed over the drive: a Gaussian process around its
nominal speed map or speed surface (docs/closed_loop.md, *Speed over the drive*).

At a drive point (frequency f, amplitude B, duty D) of slice ``s`` = (B, D)::

    U(f, s) = U_nom (1 + sum_j a_j P_j(u)) + dU_nom/dln f sum_j b_j P_j(u) + dU_nom/dln B sum_j c_j P_j(u)  [shared]
            + U_nom sum_j a_sj P_j(u) + dU_nom/dln f sum_j b_sj P_j(u)                                   [slice s]
            + g_s(f)                                                                                      [local]

``P_j`` Legendre polynomials of ``u`` (ln f scaled to [-1, 1] over the grid). The *shared* part is what one
robot's fabrication error does everywhere on the drive: a speed scale (``a``), a shift along ln f
(``b``: a different disk time constant or cilium stiffness moves the robot's time scales, and zero
crossings with them) and a shift along ln B (``c``: a magnetization error scales the torque m x B as
an amplitude error would; only with two or more amplitudes). The *per-slice* coefficients (prior sd
``slice_sd_frac`` x the shared ones) carry what that first-order picture misses at each (B, D); the
*local* residual ``g_s`` (squared exponential in ln f, within a slice only) lets a measured point be
honoured to its measurement error. A slice never played is predicted from the shared part.

With one slice (a frequency-only request) there are no per-slice or ln B terms: the model is the
frequency map's ``U_nom (1 + a.P) + dU_nom/dln f b.P + g`` exactly (the same numbers).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import xarray as xr

from ...speedmap_format import DRIVE_RTOL, is_surface, make_speed_map, make_speed_surface, read_speed_surface

__all__ = ["SpeedModel", "SpeedSettings", "SpeedBelief"]

Drive = tuple[float, float]  # (amplitude T, duty)


@dataclass(frozen=True)
class SpeedSettings:
    """The speed model's priors (dimensionless; see the module docstring). EstimatorSettings carries them."""

    n_basis: int = 3
    scale_sd: float = 0.5
    scale_shape_sd: float = 0.25
    shift_sd: float = 0.3
    shift_shape_sd: float = 0.15
    amp_shift_sd: float = 0.3
    amp_shift_shape_sd: float = 0.15
    slice_sd_frac: float = 0.5
    local_sd: float = 0.1
    local_length: float = 0.15
    floor_frac: float = 0.05
    speed_jitter_rel: float = 1e-4


@dataclass(frozen=True)
class SpeedBelief:
    """What the model believes now, on its grid: ``mean_m_s`` and ``sd_m_s`` (n_slices, n_frequencies),
    NaN where the drive point is not to be used (excluded); ``slices`` their (amplitude T, duty) (NaN for
    a frequency map's unstated drive); ``measured`` the speed observations (f Hz, U m/s, sd m/s, slice)."""

    robot: str
    frequencies_Hz: np.ndarray
    slices: list[Drive]
    mean_m_s: np.ndarray
    sd_m_s: np.ndarray
    measured: list[tuple[float, float, float, int]]


def _legendre(u: np.ndarray, n: int) -> np.ndarray:
    return np.polynomial.legendre.legvander(np.clip(u, -1.5, 1.5), n - 1)


def _fill(lf: np.ndarray, row: np.ndarray) -> np.ndarray:
    """A slice's speeds with its NaN (excluded) points interpolated in ln f (zeros: all NaN)."""
    ok = np.isfinite(row)
    if ok.all():
        return row
    if not ok.any():
        return np.zeros_like(row)
    return np.interp(lf, lf[ok], row[ok])


class SpeedModel:
    """One robot's speed over the drive (m/s): a Gaussian process around its nominal map or surface."""

    def __init__(self, nominal_map: xr.DataArray, settings: Any = None) -> None:
        self.settings = s = settings or SpeedSettings()
        d = read_speed_surface(nominal_map)
        self.surface = is_surface(nominal_map)
        self.robot = d.robot
        self.f = d.frequencies_Hz
        self.ln_f = np.log(self.f)
        self.amplitudes_T, self.duties = d.amplitudes_T, d.duties
        nd, na, nf = d.speeds_m_s.shape
        raw = d.speeds_m_s.reshape(nd * na, nf)
        self.valid = np.isfinite(raw)  # (S, F): drive points the plan may use
        self.slices: list[Drive] = [(float(self.amplitudes_T[a]), float(self.duties[k]))
                                    for k in range(nd) for a in range(na)]
        self.u_nom_s = np.array([_fill(self.ln_f, r) for r in raw])
        self.du_nom_s = np.gradient(self.u_nom_s, self.ln_f, axis=1)
        self.n_slices = len(self.slices)
        self._amp = na > 1  # a shift along ln B needs two amplitudes
        if self._amp:
            grid = self.u_nom_s.reshape(nd, na, nf)
            self.db_nom_s = np.gradient(grid, np.log(self.amplitudes_T), axis=1).reshape(nd * na, nf)
        self.u_nom, self.du_nom = self.u_nom_s[0], self.du_nom_s[0]  # slice 0 (a frequency map's only one)
        self._lo, self._hi = self.ln_f[0], self.ln_f[-1]
        self.floor = s.floor_frac * float(np.nanmax(np.abs(raw)))
        J = s.n_basis
        shared = [[s.scale_sd**2], np.full(J - 1, s.scale_shape_sd**2), [s.shift_sd**2], np.full(J - 1, s.shift_shape_sd**2)]
        if self._amp:
            shared += [[s.amp_shift_sd**2], np.full(J - 1, s.amp_shift_shape_sd**2)]
        per_slice = ([] if self.n_slices == 1 else
                     [s.slice_sd_frac**2 * np.concatenate(shared[:4])] * self.n_slices)
        self._prior_var = np.concatenate(shared + per_slice)
        self.obs: dict[object, tuple[float, float, float]] = {}  # key -> (f Hz, U m/s, variance)
        self.obs_slice: dict[object, int] = {}  # key -> the observation's slice
        self._cache: tuple | None = None
        self._at_f: dict[tuple[float, int], tuple[np.ndarray, np.ndarray]] = {}
        self._map: xr.DataArray | None = None

    # ------------------------------------------------------------------ the drive
    def slice_of(self, drive: Drive | None) -> int:
        """The slice of a drive (amplitude T, duty) (within DRIVE_RTOL; a frequency map's unstated drive
        matches any; None: slice 0). ValueError for a drive off the grid."""
        if drive is None or self.n_slices == 1 and not self.surface:
            return 0
        b, du = drive
        for k, (a, d) in enumerate(self.slices):
            if (not np.isfinite(a) or abs(a - b) <= DRIVE_RTOL * abs(b)) and \
                    (not np.isfinite(d) or abs(d - du) <= DRIVE_RTOL * abs(du)):
                return k
        raise ValueError(f"{self.robot}: drive {b:g} T, duty {du:g} is not on the speed surface's grid {self.slices}")

    # ------------------------------------------------------------------ prior
    def _at(self, f_Hz: np.ndarray, si: np.ndarray | int = 0) -> tuple:
        lf = np.log(np.asarray(f_Hz, dtype=float))
        si = np.broadcast_to(np.asarray(si, dtype=int), lf.shape)
        if self.n_slices == 1:
            u, du = np.interp(lf, self.ln_f, self.u_nom), np.interp(lf, self.ln_f, self.du_nom)
            return lf, u, du, None, si
        u, du, db = (np.empty_like(lf) for _ in range(3))
        for k in np.unique(si):
            m = si == k
            u[m] = np.interp(lf[m], self.ln_f, self.u_nom_s[k])
            du[m] = np.interp(lf[m], self.ln_f, self.du_nom_s[k])
            db[m] = np.interp(lf[m], self.ln_f, self.db_nom_s[k]) if self._amp else 0.0
        return lf, u, du, db, si

    def nominal(self, f_Hz: float | np.ndarray, drive: Drive | None = None) -> np.ndarray:
        """U_nom at f (m/s) in a drive's slice, interpolated in ln f."""
        return self._at(np.atleast_1d(f_Hz), self.slice_of(drive))[1]

    def _features(self, lf: np.ndarray, u: np.ndarray, du: np.ndarray, db: Any = None, si: Any = None) -> np.ndarray:
        P = _legendre(2.0 * (lf - self._lo) / (self._hi - self._lo) - 1.0, self.settings.n_basis)
        base = np.hstack([u[:, None] * P, du[:, None] * P])
        if self.n_slices == 1:
            return base
        parts = [base] + ([db[:, None] * P] if self._amp else [])
        own = np.zeros((lf.size, self.n_slices, base.shape[1]))
        own[np.arange(lf.size), si] = base
        return np.hstack(parts + [own.reshape(lf.size, -1)])

    def _kernel(self, a: tuple, b: tuple) -> np.ndarray:
        s = self.settings
        fa, fb = self._features(*a), self._features(*b)
        sa, sb = np.abs(a[1]) + self.floor, np.abs(b[1]) + self.floor
        d = (a[0][:, None] - b[0][None, :]) / s.local_length
        local = (s.local_sd**2) * np.outer(sa, sb) * np.exp(-0.5 * d * d)
        if self.n_slices > 1:
            local = local * (a[4][:, None] == b[4][None, :])  # the local residual stays within its slice
        return fa @ (self._prior_var[:, None] * fb.T) + local

    # ------------------------------------------------------------------ data
    def set_observation(self, key: object, f_Hz: float, u_m_s: float, var: float, drive: Drive | None = None) -> None:
        """A measured speed (m/s, variance in (m/s)^2) at f in a drive's slice; a later call with the same
        key replaces it."""
        jitter = (self.settings.speed_jitter_rel * (abs(u_m_s) + self.floor)) ** 2
        self.obs[key] = (float(f_Hz), float(u_m_s), float(var) + jitter)
        self.obs_slice[key] = self.slice_of(drive)
        self._cache = None
        self._at_f = {}
        self._map = None

    def remove_observation(self, key: object) -> None:
        """Forget the observation ``key`` (if any)."""
        if self.obs.pop(key, None) is not None:
            self.obs_slice.pop(key)
            self._cache = None
            self._at_f = {}
            self._map = None

    def _solve(self) -> tuple:
        if self._cache is None:
            if not self.obs:
                self._cache = (None, None, None)
            else:
                fo, uo, vo = (np.array(c) for c in zip(*self.obs.values()))
                at_o = self._at(fo, np.array([self.obs_slice[k] for k in self.obs], dtype=int))
                K = self._kernel(at_o, at_o) + np.diag(vo)
                L = np.linalg.cholesky(K + 1e-12 * np.max(np.diag(K)) * np.eye(K.shape[0]))
                alpha = np.linalg.solve(L.T, np.linalg.solve(L, uo - at_o[1]))
                self._cache = (at_o, L, alpha)
        return self._cache

    def posterior(self, f_Hz: float | np.ndarray, drive: Drive | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean and sd of U at f (m/s) in a drive's slice. At a single f kept until the next
        observation (the controller asks for the same phases' speeds several times per step)."""
        f = np.atleast_1d(np.asarray(f_Hz, dtype=float))
        si = self.slice_of(drive)
        if f.shape != (1,):
            return self._posterior(f, si)
        key = (float(f[0]), si)
        hit = self._at_f.get(key)
        if hit is None:
            hit = self._at_f[key] = self._posterior(f, si)
        return hit[0].copy(), hit[1].copy()

    def _posterior(self, f: np.ndarray, si: np.ndarray | int) -> tuple[np.ndarray, np.ndarray]:
        at = self._at(f, si)
        prior_var = np.einsum("ij,ij->i", self._features(*at) * self._prior_var, self._features(*at))
        prior_var = prior_var + self.settings.local_sd**2 * (np.abs(at[1]) + self.floor) ** 2
        at_o, L, alpha = self._solve()
        if at_o is None:
            return at[1].copy(), np.sqrt(prior_var)
        Ks = self._kernel(at, at_o)
        mean = at[1] + Ks @ alpha
        v = np.linalg.solve(L, Ks.T)
        return mean, np.sqrt(np.maximum(prior_var - np.einsum("ij,ij->j", v, v), 0.0))

    def ratio(self, f_Hz: float | np.ndarray, drive: Drive | None = None) -> np.ndarray:
        """Learned speed / nominal speed at f (1 where |U_nom| is below the floor; clipped to [0.25, 4])."""
        m, _ = self.posterior(f_Hz, drive)
        u = self.nominal(f_Hz, drive)
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(np.abs(u) > self.floor, m / u, 1.0)
        return np.clip(r, 0.25, 4.0)

    def grid(self) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean and sd (m/s) on the whole grid, (n_slices, n_frequencies); NaN where excluded."""
        S, F = self.valid.shape
        if S == 1:
            m, sd = self.posterior(self.f)
            m, sd = m[None, :], sd[None, :]
        else:
            m, sd = self._posterior(np.tile(self.f, S), np.repeat(np.arange(S), F))
            m, sd = m.reshape(S, F), sd.reshape(S, F)
        return np.where(self.valid, m, np.nan), np.where(self.valid, sd, np.nan)

    def speed_map(self) -> xr.DataArray:
        """The learned map (a surface for a surface) on the nominal grid (posterior mean;
        ``mean_speed_error`` = posterior sd; NaN at excluded points; a copy of the one kept until the
        next observation)."""
        if self._map is None:
            m, sd = self.grid()
            if self.surface:
                shape = (self.duties.size, self.amplitudes_T.size, self.f.size)
                self._map = make_speed_surface(self.robot, self.f, self.amplitudes_T, self.duties, m.reshape(shape),
                                               sd.reshape(shape), estimate="closed-loop posterior")
            else:
                self._map = make_speed_map(self.robot, self.f, m[0], sd[0], estimate="closed-loop posterior")
        return self._map.copy(deep=True)

    def belief(self) -> SpeedBelief:
        """The public view of what the model believes (:class:`SpeedBelief`)."""
        m, sd = self.grid()
        meas = sorted((o[0], o[1], float(np.sqrt(o[2])), self.obs_slice[k]) for k, o in self.obs.items())
        return SpeedBelief(self.robot, self.f.copy(), list(self.slices), m, sd, meas)
