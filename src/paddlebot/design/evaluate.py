"""Evaluate a batch of designs at every frequency of the band: one list-mode sweep store per batch.

A batch (a library, one generation of an optimiser, the scatter corners of a set) is one
:class:`~paddlebot.studies.spec.SweepSpec` in ``list`` mode whose points are (design, frequency)
pairs, run by the sweep engine (:func:`~paddlebot.studies.engine.run_batch`: Dask, progress bar,
checksummed point records). Its store lives in ``<cache>/designs/<key>.zarr``, the key the SHA-256
of the batch's configuration and the package's version stamp (:func:`batch_key`), so the same
batch asked again (a re-run, or a resumed optimiser replaying its seeded generations) is read
back, an interrupted batch computes only its missing points, and another model revision computes
afresh (its numbers differ) instead of meeting a store it may not reuse.

Constraints checked from the simulation: every point of a design must solve, and its tip must stay
within (margin, 180 deg - margin) over the whole stroke at every band frequency
(:meth:`DesignSpace.tip_ok`), at the drive's amplitude and 50 % duty (its base band,
:meth:`~paddlebot.design.space.Drive.base_columns`). With a drive grid, a design whose tip leaves
the margin (or whose solve fails) at another drive point stays valid, and that point's speed is
NaN for it: a plan of a set containing it cannot use that point (the planner and the set objective
drop columns with an unknown speed), as a lab would not drive its robots into their bodies. Designs that break an input limit (:meth:`DesignSpace.input_violation`)
are not simulated.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import units
from .._version import VERSION_STAMP
from ..params import get_dotted
from ..speedmap_format import make_speed_map, make_speed_surface
from ..studies.engine import run_batch
from ..studies.spec import SweepSpec, json_sha256
from ..studies.speedmap import default_cache_dir
from .space import DesignSpace

__all__ = ["Evaluated", "evaluate_designs", "tip_excess_deg"]


@dataclass
class Evaluated:
    """A batch of designs at the drive's columns: frequencies ``f`` (Hz), amplitudes ``B`` (T) and
    duties ``D`` (each (K,), frequency fastest; one amplitude and 50 % duty without a drive grid),
    speeds ``U`` and their error estimates ``E`` (m/s, NaN where not solved), tip angle extremes
    (deg), and why a design is invalid (None: valid)."""

    values: list[dict[str, float]]
    f: np.ndarray
    U: np.ndarray
    E: np.ndarray
    tip_min_deg: np.ndarray
    tip_max_deg: np.ndarray
    reasons: list[str | None] = field(default_factory=list)
    B: np.ndarray | None = None
    D: np.ndarray | None = None

    @property
    def valid(self) -> np.ndarray:
        return np.array([r is None for r in self.reasons], dtype=bool)

    @property
    def best_speed_m_s(self) -> np.ndarray:
        """Each design's largest forward speed on the band (m/s; NaN where nothing solved)."""
        with np.errstate(all="ignore"):
            return np.where(np.isfinite(self.U).any(axis=1), np.nanmax(np.where(np.isfinite(self.U), self.U, -np.inf),
                                                                        axis=1), np.nan)

    def subset(self, idx: Sequence[int]) -> "Evaluated":
        idx = list(idx)
        return Evaluated([self.values[i] for i in idx], self.f, self.U[idx], self.E[idx], self.tip_min_deg[idx],
                         self.tip_max_deg[idx], [self.reasons[i] for i in idx], self.B, self.D)

    @staticmethod
    def concat(parts: Sequence["Evaluated"]) -> "Evaluated":
        return Evaluated([v for p in parts for v in p.values], parts[0].f, np.vstack([p.U for p in parts]),
                         np.vstack([p.E for p in parts]), np.vstack([p.tip_min_deg for p in parts]),
                         np.vstack([p.tip_max_deg for p in parts]), [r for p in parts for r in p.reasons], parts[0].B,
                         parts[0].D)

    def speed_map(self, i: int, name: str, drive: Any) -> Any:
        """Design ``i``'s speeds as the plan's speed map: a frequency map, or a speed surface over
        ``drive.grid`` (a :class:`~paddlebot.design.space.Drive`)."""
        grid = drive.grid
        if grid is None:
            return make_speed_map(name, self.f, self.U[i], self.E[i])
        amps, duties = grid
        shape = (len(duties), len(amps), self.f.size // (len(duties) * len(amps)))
        return make_speed_surface(name, self.f[: shape[2]], amps, duties, self.U[i].reshape(shape),
                                  self.E[i].reshape(shape))


def evaluate_designs(space: DesignSpace, designs: Sequence[dict[str, float]], *, client: Any = None,
                     cache_dir: str | Path | None = None, point_fn: Callable[..., Any] | None = None,
                     progress: bool = False, label: str = "designs", chunk: int | None = None) -> Evaluated:
    """Simulate every design (a {dotted robot parameter: SI value} dict over ``space.robot``) at every
    frequency of ``space.drive``; see the module docstring. ``chunk``: designs per store (the
    library's 32, so a smaller library that is a prefix of a larger one shares its stores)."""
    f, B, D = space.drive.columns()
    n, K = len(designs), f.size
    U, E = np.full((n, K), np.nan), np.full((n, K), np.nan)
    tmin, tmax = np.full((n, K), np.nan), np.full((n, K), np.nan)
    reasons: list[str | None] = [space.input_violation(d) for d in designs]
    run = [i for i in range(n) if reasons[i] is None]
    if run:
        keys = sorted({k for i in run for k in designs[i]})
        root = Path(cache_dir).expanduser() if cache_dir is not None else default_cache_dir()
        size = chunk or len(run)
        parts = [run[a:a + size] for a in range(0, len(run), size)]
        sweeps = []
        for c, part in enumerate(parts):
            axes: dict[str, list[Any]] = {}
            for k in keys:
                default = float(get_dotted(space.robot, k))
                col = []
                for i in part:
                    v = designs[i].get(k, default)
                    col += [int(round(v)) if k == "n_paddles" else float(v)] * K
                axes[f"robot.{k}"] = col
            axes["field.frequency_Hz"] = [float(x) for x in f] * len(part)
            if space.drive.grid is not None:  # without a grid the batch (and its cache key) is as before
                axes["field.amplitude_T"] = [float(x) for x in B] * len(part)
                axes["field.duty"] = [float(x) for x in D] * len(part)
            # one name per chunk: the engine's task keys are built from the sweep's name and point index
            spec = SweepSpec(name=f"design-{space.name}-{c}", mode="list", robot=space.robot, field=space.drive.field(),
                             solver=space.solver, axes=axes)
            sweeps.append((spec, root / "designs" / f"{batch_key(spec)}.zarr"))
        dss = run_batch(sweeps, client=client, point_fn=point_fn, progress=progress, label=label)
        got = {name: np.concatenate([ds[name].values.reshape(-1) for ds in dss]) for name in
               ("status", "error", "mean_speed", "mean_speed_error", "tip_angle_min_deg", "tip_angle_max_deg")}
        shape = (len(run), K)
        status = got["status"].reshape(shape)
        errors = got["error"].reshape(shape)
        for name, arr in (("mean_speed", U), ("mean_speed_error", E), ("tip_angle_min_deg", tmin),
                          ("tip_angle_max_deg", tmax)):
            arr[run] = got[name].astype(float).reshape(shape)
        base = space.drive.base_columns()
        for j, i in enumerate(run):
            bad = np.flatnonzero((status[j] != "ok") & base)
            if bad.size:
                reasons[i] = f"simulation failed at {_drive_label(f, B, D, bad[0])}: {errors[j, bad[0]]}"
                continue
            ok = space.tip_ok(tmin[i], tmax[i]) & (status[j] == "ok")
            if not ok[base].all():
                k = int(np.flatnonzero(~ok & base)[0])
                m = space.limits.tip_margin_deg
                reasons[i] = (f"tip leaves ({m:g}, {180 - m:g}) deg at {_drive_label(f, B, D, k)} "
                              f"({tmin[i, k]:.1f} to {tmax[i, k]:.1f} deg)")
            elif not ok.all():  # a drive point of the grid off the base band: unusable for this design, not fatal
                U[i, ~ok] = np.nan
                E[i, ~ok] = np.nan
    return Evaluated(list(designs), f, U, E, tmin, tmax, reasons, B, D)


def _drive_label(f: np.ndarray, B: np.ndarray, D: np.ndarray, k: int) -> str:
    """``"3.2 Hz"``, or ``"3.2 Hz, 10 mT, duty 0.3"`` when the drive has a grid."""
    grid = np.ptp(B) > 0 or np.ptp(D) > 0
    return f"{f[k]:.3g} Hz" + (f", {units.mT(B[k]):.3g} mT, duty {D[k]:.2g}" if grid else "")


def batch_key(spec: SweepSpec) -> str:
    """The cache key of a batch: SHA-256 of its configuration hash and the package's version stamp
    (a store made by another model revision holds other numbers)."""
    return json_sha256({"config": spec.config_hash(), "paddlebot_version": VERSION_STAMP})


def tip_excess_deg(space: DesignSpace, ev: Evaluated, i: int) -> float:
    """How far design ``i``'s tip goes beyond the allowed band (deg; 0 when within)."""
    m = space.limits.tip_margin_deg
    lo = np.nanmax(m - ev.tip_min_deg[i]) if np.isfinite(ev.tip_min_deg[i]).any() else 90.0
    hi = np.nanmax(ev.tip_max_deg[i] - (180 - m)) if np.isfinite(ev.tip_max_deg[i]).any() else 90.0
    return float(max(lo, hi, 0.0))
