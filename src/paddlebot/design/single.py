"""The fastest single design within the limits: differential evolution over the design space.

Objective: the mean speed (m/s, forward) at one frequency or the best over the band, for designs
that pass every constraint (inputs within the limits, every band point solved, the tip within
(margin, 180 - margin) deg at every band frequency); an invalid design scores a penalty that grows
with how far its tip goes beyond the band, so the search is pushed back inside.

``scipy.optimize.differential_evolution`` runs with ``updating="deferred"`` and ``workers`` set to a
map that evaluates a whole generation as one batch on the sweep engine (Dask, one store per batch:
:mod:`paddlebot.design.evaluate`). Its seed fixes every generation, so a re-run replays the same
generations from the stores: an interrupted search resumes where it stopped.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import differential_evolution
from scipy.stats import qmc

from .. import units
from ..params import Robot, SolverSettings
from .evaluate import Evaluated, evaluate_designs, tip_excess_deg
from .space import DesignSpace

__all__ = ["SingleDesign", "fastest_design", "BatchMap", "final_space", "speed_of"]

_INVALID = 1e3  # objective of an invalid design (+ its tip excess in deg); valid designs score -speed in um/s


class BatchMap:
    """A ``map``-like callable for ``differential_evolution(workers=...)`` that hands the whole
    population to ``batch(list of unit-cube vectors) -> list of objective values`` at once."""

    def __init__(self, batch: Callable[[list[np.ndarray]], list[float]]):
        self.batch = batch

    def __call__(self, func: Any, iterable: Any) -> list[float]:
        return self.batch([np.asarray(x, float) for x in iterable])


def final_space(space: DesignSpace) -> DesignSpace:
    """The space with the default (error-controlled) solver settings: those of ``paddlebot plan``."""
    return space.model_copy(update={"solver": SolverSettings()})


def speed_of(ev: Evaluated, i: int, frequency_Hz: float | None = None) -> tuple[float, float]:
    """(speed m/s, frequency Hz): at the band frequency nearest ``frequency_Hz``, else the best on the band."""
    if frequency_Hz is not None:
        k = int(np.argmin(np.abs(np.log(ev.f / frequency_Hz))))
    else:
        row = np.where(np.isfinite(ev.U[i]), ev.U[i], -np.inf)
        k = int(np.argmax(row))
    return float(ev.U[i, k]), float(ev.f[k])


@dataclass
class SingleDesign:
    """The fastest design found (values on the final, error-controlled maps)."""

    values: dict[str, float]
    robot: Robot
    speed_m_s: float
    speed_error_m_s: float
    frequency_Hz: float
    body_lengths_per_s: float
    active_bounds: list[str]
    tip_min_deg: float
    tip_max_deg: float
    tip_limit_active: bool
    valid_final: str | None  # why the final (accurate) evaluation is invalid; None: valid
    no_disk_speed_m_s: float
    no_disk_frequency_Hz: float
    no_disk_reason: str | None
    evaluations: int
    history: list[dict[str, Any]] = field(default_factory=list)
    evaluated: Evaluated | None = None  # every design the optimiser simulated (its generations), for the co-design pool

    @property
    def disk_gain(self) -> float:
        """Speed with the disk over the same cilium without it (best over the band each)."""
        return self.speed_m_s / self.no_disk_speed_m_s if self.no_disk_speed_m_s > 0 else float("inf")


def fastest_design(space: DesignSpace, *, client: Any = None, cache_dir: str | Path | None = None,
                   point_fn: Callable[..., Any] | None = None, final_point_fn: Callable[..., Any] | None = None,
                   library: Evaluated | None = None, frequency_Hz: float | None = None, progress: bool = False,
                   log: Callable[[str], None] = lambda m: None) -> SingleDesign:
    """Maximise the mean speed within the limits (see the module docstring).

    ``library``: evaluated designs to start from (the fastest valid ones seed the population).
    ``point_fn``: the search's point function (tests: a synthetic one); ``final_point_fn`` the final
    evaluation's (default: the real simulator with the default settings).
    """
    S = space.search
    d = space.dim
    history: list[dict[str, Any]] = []
    best: dict[str, Any] = {"J": np.inf}
    gen = [0]
    batches: list[Evaluated] = []

    def batch(us: list[np.ndarray]) -> list[float]:
        ev = evaluate_designs(space, [space.decode(u) for u in us], client=client, cache_dir=cache_dir,
                              point_fn=point_fn, progress=progress, label=f"fastest design: generation {gen[0]}")
        batches.append(ev)
        out = []
        for i, u in enumerate(us):
            if ev.reasons[i] is None:
                v, fk = speed_of(ev, i, frequency_Hz)
                J = units.um(-v)
            else:
                J = _INVALID + tip_excess_deg(space, ev, i) + (1e3 if np.isnan(ev.U[i]).all() else 0.0)
                v, fk = float("nan"), float("nan")
            history.append({"stage": "single", "generation": gen[0], "speed_um_s": units.um(v), "valid": ev.reasons[i] is None})
            if J < best["J"]:
                best.update(J=J, u=u.copy())
            out.append(float(J))
        log(f"fastest design: generation {gen[0]}: best {-best['J']:.4g} um/s" if best["J"] < 0 else
            f"fastest design: generation {gen[0]}: no valid design yet")
        gen[0] += 1
        return out

    npop = max(5, S.single_popsize * d)
    init = qmc.LatinHypercube(d, seed=S.seed).random(npop)
    if library is not None and library.valid.any():
        order = [i for i in np.argsort(-np.nan_to_num(library.best_speed_m_s, nan=-np.inf)) if library.valid[i]]
        seeds = [space.encode(library.values[i]) for i in order[: npop // 2]]
        init[: len(seeds)] = seeds
    if S.single_maxiter == 0:
        batch(list(init))
    else:
        differential_evolution(lambda u: 0.0, [(0.0, 1.0)] * d, workers=BatchMap(batch), updating="deferred",
                               popsize=S.single_popsize, maxiter=S.single_maxiter, seed=S.seed, init=init,
                               polish=False, tol=0.0, mutation=(0.5, 1.0), recombination=0.7)
    if not np.isfinite(best["J"]) or best["J"] >= 0:
        raise RuntimeError("no design within the limits swims forward: widen design.vary or the limits")
    values = space.decode(best["u"])
    fs = final_space(space)
    ev = evaluate_designs(fs, [values, {**values, "disk.radius_m": 0.0}], client=client, cache_dir=cache_dir,
                          point_fn=final_point_fn, progress=progress, label="fastest design: final maps")
    v, fk = speed_of(ev, 0, frequency_Hz)
    k = int(np.argmin(np.abs(ev.f - fk)))
    v0, f0 = speed_of(ev, 1, frequency_Hz)
    u = best["u"]
    active = [n + (" (lower)" if ui < 0.01 else " (upper)") for n, ui in zip(space.names, u) if ui < 0.01 or ui > 0.99]
    if frequency_Hz is None and ev.f.size > 1 and k in (0, ev.f.size - 1):
        # the best over the band at its edge: the coil system's band is what limits the speed there
        active.append("drive.frequency_min_Hz (band edge)" if k == 0 else "drive.frequency_max_Hz (band edge)")
    m = space.limits.tip_margin_deg
    tmin, tmax = float(np.nanmin(ev.tip_min_deg[0])), float(np.nanmax(ev.tip_max_deg[0]))
    robot = space.robot_of(values, "fastest")
    return SingleDesign(values=values, robot=robot, speed_m_s=v, speed_error_m_s=float(ev.E[0, k]), frequency_Hz=fk,
                        body_lengths_per_s=v / (2 * robot.body.radius_m), active_bounds=active, tip_min_deg=tmin,
                        tip_max_deg=tmax, tip_limit_active=min(tmin - m, 180 - m - tmax) < 3.0,
                        valid_final=ev.reasons[0], no_disk_speed_m_s=v0, no_disk_frequency_Hz=f0,
                        no_disk_reason=ev.reasons[1], evaluations=len(history), history=history,
                        evaluated=Evaluated.concat(batches) if batches else None)
