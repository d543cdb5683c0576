"""The fastest single design within the limits: restarted differential evolution over the design space.

Objective: the mean speed (m/s, forward) at one frequency or the best over the band, for designs
that pass every constraint (inputs within the limits, every band point solved, the tip within
(margin, 180 - margin) deg at every band frequency); an invalid design scores a penalty that grows
with how far its tip goes beyond the band, so the search is pushed back inside.

``scipy.optimize.differential_evolution`` runs with ``updating="deferred"`` and ``workers`` set to a
map that evaluates a whole generation as one batch on the sweep engine (Dask, one store per batch:
:mod:`paddlebot.design.evaluate`). Its seed fixes every generation, so a re-run replays the same
generations from the stores: an interrupted search resumes where it stopped.

Without ``search.single_budget`` that is one run of ``single_maxiter`` generations. With it the search
restarts (IPOP-style): restart k starts from a Latin hypercube seeded from ``search.seed`` and k
(:func:`restart_seed`; restart 0: ``search.seed`` itself and the best library designs, as the single
run; with ``single_restart_with_best`` also the best design so far, which pulls the restart back into
its well), with ``single_popsize x single_pop_growth^k`` members per parameter, and ends when its best
has not improved by ``single_stall_tol`` (relative) for ``single_stall`` generations, when every
member is alike, after ``single_maxiter`` generations, or when the budget (designs evaluated) is
spent: the last generation is cut to it. The best design over all restarts is the result.

The search's solver settings (``space.solver``) rank designs only roughly (~10-20 %, and a design may
solve there but not error-controlled), so the ``single_finalists`` best distinct designs are
simulated again with the error-controlled settings (:func:`final_space`) and the fastest valid one
there is returned.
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

__all__ = ["BatchMap", "SingleDesign", "column_of", "fastest_design", "final_space", "restart_seed", "speed_of"]

_INVALID = 1e3  # objective of an invalid design (+ its tip excess in deg); valid designs score -speed in um/s
_UNTRIED = 1e12  # objective of the members of a generation cut off by the budget (never accepted)
_DISTINCT = 0.05  # finalists differ by at least this much in one unit-cube coordinate
_CMA_SIGMA0 = 0.25  # CMA-ES's first step (unit cube): a quarter of each coordinate's range
_CMA_TOLX = 1e-3  # CMA-ES ends a run when its steps are below this (unit cube): far below the finalists' _DISTINCT


class BatchMap:
    """A ``map``-like callable for ``differential_evolution(workers=...)`` that hands the whole
    population to ``batch(list of unit-cube vectors) -> list of objective values`` at once."""

    def __init__(self, batch: Callable[[list[np.ndarray]], list[float]]):
        self.batch = batch

    def __call__(self, func: Any, iterable: Any) -> list[float]:
        return self.batch([np.asarray(x, float) for x in iterable])


class _EndRun(Exception):
    """Raised by the batch map to end one differential-evolution run (budget spent or stalled)."""


def _cma_run(batch: Callable[[list[np.ndarray]], list[float]], x0: np.ndarray, npop: int, seed: int,
             maxiter: int, margin: float) -> str:
    """One CMA-ES run on the unit cube from ``x0`` (step ``_CMA_SIGMA0``), ``npop`` members a
    generation, each generation one ``batch``; returns why it stopped (the ``cma`` package's test)."""
    import cma  # imported here: only this optimiser needs it

    opts = {"popsize": npop, "bounds": [-margin, 1.0 + margin], "seed": seed % (2 ** 31 - 2) + 1, "maxiter": maxiter,
            "verbose": -9, "verb_log": 0, "verb_disp": 0, "tolx": _CMA_TOLX, "tolfun": 1e-9, "tolflatfitness": 3}
    es = cma.CMAEvolutionStrategy(np.clip(np.asarray(x0, float), 0.0, 1.0).tolist(), _CMA_SIGMA0, opts)
    while not es.stop():
        X = es.ask()
        es.tell(X, batch([np.asarray(x, float) for x in X]))
    stop = es.stop()
    return "maxiter" if "maxiter" in stop else "converged (" + ", ".join(stop) + ")"


def final_space(space: DesignSpace) -> DesignSpace:
    """The space with the default (error-controlled) solver settings: those of ``paddlebot plan``."""
    return space.model_copy(update={"solver": SolverSettings()})


def restart_seed(seed: int, k: int) -> int:
    """The seed of restart ``k`` (its Latin hypercube and its differential evolution): ``seed`` for k = 0."""
    return seed if k == 0 else int(np.random.SeedSequence([seed, k]).generate_state(1)[0])


def column_of(ev: Evaluated, i: int, frequency_Hz: float | None = None) -> int:
    """Design ``i``'s drive column: its fastest at the band frequency nearest ``frequency_Hz``, else
    its fastest on the whole grid."""
    row = np.where(np.isfinite(ev.U[i]), ev.U[i], -np.inf)
    if frequency_Hz is not None:
        near = np.abs(np.log(ev.f / frequency_Hz))
        row = np.where(near <= near.min() * (1 + 1e-12) + 1e-15, row, -np.inf)
        if not np.isfinite(row).any():
            return int(np.argmin(near))
    return int(np.argmax(row))


def speed_of(ev: Evaluated, i: int, frequency_Hz: float | None = None) -> tuple[float, float]:
    """(speed m/s, frequency Hz) of design ``i`` at its :func:`column_of`."""
    k = column_of(ev, i, frequency_Hz)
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
    search_speed_m_s: float = float("nan")  # the returned design's speed on the search maps
    amplitude_T: float = float("nan")  # the drive point of ``speed_m_s``: amplitude (T) and duty
    duty: float = 0.5
    finalists: list[dict[str, Any]] = field(default_factory=list)  # re-ranked on the final maps, search order
    # per run: population, generations (its batches, the initial population as generation 0), designs, why it ended
    restarts: list[dict[str, Any]] = field(default_factory=list)

    @property
    def disk_gain(self) -> float:
        """Speed with the disk over the same cilium without it (best over the band each)."""
        return self.speed_m_s / self.no_disk_speed_m_s if self.no_disk_speed_m_s > 0 else float("inf")


def _distinct_best(tried: list[tuple[float, np.ndarray, float]], n: int) -> list[int]:
    """Indices of the ``n`` best forward-swimming valid designs (objective < 0), each at least
    ``_DISTINCT`` from the others in some unit-cube coordinate (the first is the best)."""
    out: list[int] = []
    for i in sorted(range(len(tried)), key=lambda j: tried[j][0]):
        if tried[i][0] >= 0 or len(out) == n:
            break
        if all(np.max(np.abs(tried[i][1] - tried[j][1])) >= _DISTINCT for j in out):
            out.append(i)
    return out


def fastest_design(space: DesignSpace, *, client: Any = None, cache_dir: str | Path | None = None,
                   point_fn: Callable[..., Any] | None = None, final_point_fn: Callable[..., Any] | None = None,
                   library: Evaluated | None = None, frequency_Hz: float | None = None, progress: bool = False,
                   log: Callable[[str], None] = lambda m: None) -> SingleDesign:
    """Maximise the mean speed within the limits (see the module docstring).

    ``library``: evaluated designs to start from (the fastest valid ones seed the first population).
    ``point_fn``: the search's point function (tests: a synthetic one); ``final_point_fn`` the final
    evaluation's (default: the real simulator with the default settings).
    """
    S = space.search
    d = space.dim
    budget = S.single_budget if S.single_maxiter > 0 else None
    widen = S.single_margin  # the optimisers move in the cube widened by m, a point outside clipped onto its face
    history: list[dict[str, Any]] = []
    tried: list[tuple[float, np.ndarray, float]] = []  # (objective, unit-cube point, search-map speed m/s)
    best: dict[str, Any] = {"J": np.inf}
    run: dict[str, Any] = {}
    batches: list[Evaluated] = []
    gen = [0]  # generations over all restarts (the batch labels)

    def batch(us: list[np.ndarray]) -> list[float]:
        if budget is not None:
            if len(history) >= budget:
                run["why"] = "budget"
                raise _EndRun
            if run["stall"] >= S.single_stall:
                run["why"] = "stalled"
                raise _EndRun
        todo = [np.clip(u, 0.0, 1.0) for u in us] if widen > 0 else us
        todo = todo if budget is None else todo[: budget - len(history)]
        tag = f"restart {run['k']}, " if budget is not None else ""
        ev = evaluate_designs(space, [space.decode(u) for u in todo], client=client, cache_dir=cache_dir,
                              point_fn=point_fn, progress=progress, label=f"fastest design: {tag}generation {gen[0]}")
        batches.append(ev)
        out = []
        for i, u in enumerate(todo):
            if ev.reasons[i] is None:
                v = speed_of(ev, i, frequency_Hz)[0]
                J = units.um(-v)
            else:
                J = _INVALID + tip_excess_deg(space, ev, i) + (1e3 if np.isnan(ev.U[i]).all() else 0.0)
                v = float("nan")
            history.append({"stage": "single", "generation": gen[0], "restart": run["k"], "speed_um_s": units.um(v),
                            "valid": ev.reasons[i] is None})
            tried.append((float(J), u.copy(), v))
            if J < best["J"]:
                best.update(J=J, u=u.copy())
            out.append(float(J))
        gbest = min(out, default=np.inf)
        if gbest < run["J"] - S.single_stall_tol * abs(run["J"]) or not np.isfinite(run["J"]):
            run.update(J=min(gbest, run["J"]), stall=0)
        else:
            run["stall"] += 1
        run["generations"] += 1
        msg = f"best {-best['J']:.4g} um/s" if best["J"] < 0 else "no valid design yet"
        if budget is None:
            log(f"fastest design: generation {gen[0]}: {msg}")
        else:
            log(f"fastest design: restart {run['k']} (population {run['population']}), generation "
                f"{run['generations'] - 1}: {len(history)}/{budget} designs, {msg}")
        gen[0] += 1
        return out + [_UNTRIED] * (len(us) - len(todo))

    restarts: list[dict[str, Any]] = []
    k = 0
    while True:
        npop = max(5, round(S.single_popsize * S.single_pop_growth ** k * d))
        seed = restart_seed(S.seed, k)
        init = qmc.LatinHypercube(d, seed=seed).random(npop)
        if k == 0 and library is not None and library.valid.any():
            order = [i for i in np.argsort(-np.nan_to_num(library.best_speed_m_s, nan=-np.inf)) if library.valid[i]]
            seeds = [space.encode(library.values[i]) for i in order[: npop // 2]]
            init[: len(seeds)] = seeds
        elif k > 0 and S.single_restart_with_best and "u" in best:
            init[0] = best["u"]
        run.update(k=k, population=npop, J=np.inf, stall=0, generations=0, why="maxiter")
        used0 = len(history)
        if S.single_maxiter == 0:
            batch(list(init))
        elif S.single_optimiser == "cma":
            # restart 0 from the fastest valid library design (the DE population's first seed), later ones
            # from their Latin hypercube's first point
            try:
                run["why"] = _cma_run(batch, init[0], npop, seed, S.single_maxiter, widen)
            except _EndRun:
                pass
        else:
            try:
                differential_evolution(lambda u: 0.0, [(-widen, 1.0 + widen)] * d, workers=BatchMap(batch), updating="deferred",
                                       popsize=S.single_popsize, maxiter=S.single_maxiter, seed=seed, init=init,
                                       polish=False, tol=0.0, mutation=(0.5, 1.0), recombination=0.7)
                if run["generations"] <= S.single_maxiter:  # every member alike: scipy's convergence test
                    run["why"] = "converged"
            except _EndRun:
                pass
        if budget is not None and len(history) >= budget:
            run["why"] = "budget"
        restarts.append({"restart": k, "population": npop, "generations": run["generations"], "ended": run["why"],
                         "designs": len(history) - used0, "best_um_s": -run["J"] if run["J"] < 0 else float("nan")})
        if budget is None:
            break
        overall = f"{-best['J']:.4g} um/s" if best["J"] < 0 else "no valid design yet"
        log(f"fastest design: restart {k} ended ({run['why']}) after {run['generations']} generations of {npop}: "
            + (f"its best {-run['J']:.4g} um/s" if run["J"] < 0 else "no valid design")
            + f"; overall {overall}, {len(history)}/{budget} designs")
        if len(history) >= budget:
            break
        k += 1
    if not np.isfinite(best["J"]) or best["J"] >= 0:
        raise RuntimeError("no design within the limits swims forward: widen design.vary or the limits")

    # the search maps rank roughly: the best few distinct designs again on the final maps, the fastest valid wins
    top = _distinct_best(tried, S.single_finalists)
    cands = [space.decode(tried[i][1]) for i in top]
    fs = final_space(space)
    ev = evaluate_designs(fs, cands + [{**cands[0], "disk.radius_m": 0.0}], client=client, cache_dir=cache_dir,
                          point_fn=final_point_fn, progress=progress, label="fastest design: final maps")
    finalists = []
    for j, i in enumerate(top):
        vj, fj = speed_of(ev, j, frequency_Hz)
        finalists.append({"values": cands[j], "search_speed_m_s": tried[i][2], "speed_m_s": vj, "frequency_Hz": fj,
                          "valid_final": ev.reasons[j]})
    ok = [j for j in range(len(top)) if ev.reasons[j] is None]
    w = max(ok, key=lambda j: finalists[j]["speed_m_s"]) if ok else 0
    if len(top) > 1:
        log("fastest design: final maps: " + ", ".join(
            f"{units.um(c['speed_m_s']):.4g} um/s (search {units.um(c['search_speed_m_s']):.4g})"
            + ("" if c["valid_final"] is None else " invalid") for c in finalists) + f"; takes finalist {w + 1}")
    values, u = cands[w], tried[top[w]][1]
    if w == 0:
        ev0, i0 = ev, len(top)
    else:
        ev0 = evaluate_designs(fs, [{**values, "disk.radius_m": 0.0}], client=client, cache_dir=cache_dir,
                               point_fn=final_point_fn, progress=progress, label="fastest design: final maps, no disk")
        i0 = 0
    kf = column_of(ev, w, frequency_Hz)
    v, fk = float(ev.U[w, kf]), float(ev.f[kf])
    v0, f0 = speed_of(ev0, i0, frequency_Hz)
    active = [n + (" (lower)" if ui < 0.01 else " (upper)") for n, ui in zip(space.names, u) if ui < 0.01 or ui > 0.99]
    if frequency_Hz is None and ev.f.size > 1 and fk in (ev.f.min(), ev.f.max()):
        # the best over the band at its edge: the coil system's band is what limits the speed there
        active.append("drive.frequency_min_Hz (band edge)" if fk == ev.f.min() else "drive.frequency_max_Hz (band edge)")
    if ev.B is not None and ev.B.size and ev.B[kf] == ev.B.max() and np.ptp(ev.B) > 0:
        active.append("drive.amplitudes_T (the grid's largest amplitude)")
    m = space.limits.tip_margin_deg
    tmin, tmax = float(np.nanmin(ev.tip_min_deg[w])), float(np.nanmax(ev.tip_max_deg[w]))
    robot = space.robot_of(values, "fastest")
    return SingleDesign(values=values, robot=robot, speed_m_s=v, speed_error_m_s=float(ev.E[w, kf]), frequency_Hz=fk,
                        amplitude_T=float(ev.B[kf]) if ev.B is not None else space.drive.amplitude_T,
                        duty=float(ev.D[kf]) if ev.D is not None else 0.5,
                        body_lengths_per_s=v / (2 * robot.body.radius_m), active_bounds=active, tip_min_deg=tmin,
                        tip_max_deg=tmax, tip_limit_active=min(tmin - m, 180 - m - tmax) < 3.0,
                        valid_final=ev.reasons[w], no_disk_speed_m_s=v0, no_disk_frequency_Hz=f0,
                        no_disk_reason=ev0.reasons[i0], evaluations=len(history), history=history,
                        evaluated=Evaluated.concat(batches) if batches else None,
                        search_speed_m_s=tried[top[w]][2], finalists=finalists, restarts=restarts)
