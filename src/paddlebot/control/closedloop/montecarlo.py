"""Monte Carlo evaluation: closed loop against the open-loop plan on the same simulated true robots.

A *case* is a kind of plant (fabrication scatter, tracker noise, systematic model error, field
amplitude error); a *trial* draws its true robots and noise from a seed (numpy SeedSequence of the
base seed, the case's index and the trial's). Each trial runs

- closed loop: :func:`~paddlebot.control.closedloop.controller.run_closed_loop` on a :class:`SimulatedPlant`;
- open loop: the nominal plan (the closed loop's first plan) played on a fresh plant with the same
  seed, so the same true robots and noise;
- optionally the *oracle*: the whole-cycle plan on the true robots' own speed maps (a coarse grid),
  the time a controller that knew the robots exactly would need (switch transients aside).

:func:`run_montecarlo` runs the trials in parallel on a Dask client (one task each; ``client=None``:
serially) and returns an ``xarray.Dataset`` (dims case, trial, robot; units in attrs);
:func:`summarize` gives the error distribution per robot (median, 95th percentile, max, in um and
body lengths) and the time ratios, closed and open loop side by side.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import xarray as xr

from ... import units
from ...studies.spec import json_sha256
from ..openloop.planner import InfeasiblePlanError
from .controller import run_closed_loop
from .plant import SimulatedPlant
from .problem import (  # the problem and its plant have their own module; re-exported for the Monte Carlo's users
    Case,
    ControlRequestError,
    Problem,
    load_closed_loop_request,
    problem_from_request,
    problem_key,
    trial_plant,
)

__all__ = ["Case", "Problem", "PAPER_CASES", "ControlRequestError", "load_closed_loop_request", "problem_from_request", "run_trial",
           "run_montecarlo", "TrialRecords", "problem_key", "summarize", "trial_seed", "trial_plant", "open_loop"]


#: The closed-loop evaluation: scatter 0 / 10 / 20 % with 2 um noise, and a systematic factor in [0.6, 2].
PAPER_CASES = (
    Case("scatter 0 %", 0.0),
    Case("scatter 10 %", 0.1),
    Case("scatter 20 %", 0.2),
    Case("systematic factor 0.6-2", 0.0, factor_range=(0.6, 2.0), time_target=2.0),
)


def trial_seed(seed: int, case_index: int, trial: int) -> int:
    """The plant seed of one trial (independent streams per case and trial)."""
    return int(np.random.SeedSequence([seed, case_index, trial]).generate_state(1)[0])


def open_loop(plant: SimulatedPlant, plan: Any) -> tuple[np.ndarray, np.ndarray]:
    """Play every phase of ``plan`` on ``plant``: (times at the phase ends (s), true positions there (m))."""
    plant.initial()
    for ph in plan.phases:
        plant.apply(ph)
    t = np.array([t for t, _ in plant.true_track])
    return t, np.array([p for _, p in plant.true_track])


def run_trial(problem: Problem, case: Case, seed: int, keep: bool = False) -> dict[str, Any]:
    """One trial (module docstring). Returns numbers per robot (m, s); with ``keep`` also the closed
    loop's dataset, the learned and true speed maps and the plant (for figures and logs)."""
    closed_plant = trial_plant(problem, case, seed)
    t0 = time.perf_counter()
    controller = replace(problem.controller, noise_m=max(case.noise_m, 1e-9))  # the tracker's stated noise
    cl = run_closed_loop(closed_plant, problem.robots, problem.maps, problem.targets_m, controller,
                         solver=problem.solver,
                         twin_field=None if problem.coils is None else problem.coils.centre_field)
    wall = time.perf_counter() - t0
    open_plant = trial_plant(problem, case, seed)
    t_open, track_open = open_loop(open_plant, problem.nominal_plan.plan)
    out: dict[str, Any] = {
        "closed_error": cl.true_errors_m(),
        "estimated_error": cl.dataset.estimated_error.isel(point=-1).values,
        "open_error": np.linalg.norm(track_open[-1] - problem.targets_m, axis=1),
        "closed_time": cl.total_time_s,
        "status": cl.status,
        "steps": int(cl.dataset.sizes["step"]),
        "switches": int(np.count_nonzero(np.diff(cl.dataset.frequency.values) != 0)),
        "wall": wall,
        "oracle_time": math.nan,
    }
    if problem.oracle_frequencies_Hz is not None:
        try:
            out["oracle_time"] = problem.plan(problem.true_maps(closed_plant)).total_time_s
        except InfeasiblePlanError:
            out["oracle_time"] = math.inf
    if keep:
        out.update(dataset=cl.dataset, learned_maps=[m.speed_map() for m in cl.estimator.speed],
                   plant=closed_plant, open_time=t_open, open_track=track_open, result=cl)
    return out


class TrialRecords:
    """Finished trials on disk (one JSON file each, keyed by the problem, the case and the seed), so an
    interrupted Monte Carlo resumes where it stopped; a record of another problem is never read."""

    def __init__(self, directory: str | Path, problem: Problem):
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.key = problem_key(problem)

    def _path(self, case: Case, seed: int) -> Path:
        return self.dir / f"trial_{json_sha256([self.key, repr(case), int(seed)])[:24]}.json"

    def load(self, case: Case, seed: int) -> dict[str, Any] | None:
        path = self._path(case, seed)
        try:
            rec = json.loads(path.read_text())
        except (OSError, ValueError):
            return None  # absent or torn (a run killed mid-write): computed again
        return {k: np.asarray(v) if isinstance(v, list) else v for k, v in rec.items()}

    def save(self, case: Case, seed: int, result: dict[str, Any]) -> None:
        path = self._path(case, seed)
        doc = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in result.items()}
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(doc, allow_nan=True))
        tmp.replace(path)


def run_montecarlo(problem: Problem, cases: Sequence[Case] = PAPER_CASES, trials: int = 20, seed: int = 0,
                   client: Any = None, log: Any = None, record_dir: str | Path | None = None) -> xr.Dataset:
    """Every case x ``trials`` trials (on ``client``, a dask.distributed Client, one task per trial;
    None: serially in this process). With ``record_dir`` every finished trial is kept there and a
    re-run computes only the missing ones. ``log(str)`` hears of each trial as it ends. Returns the
    results as a Dataset (dims case, trial, robot)."""
    if trials < 1:
        raise ValueError(f"trials = {trials} must be >= 1")
    if problem.nominal_plan is None:
        problem.nominal_plan = problem.plan(problem.maps)
    jobs = [(c, k, trial_seed(seed, c, k)) for c in range(len(cases)) for k in range(trials)]
    records = TrialRecords(record_dir, problem) if record_dir is not None else None
    results: list[Any] = [records.load(cases[c], s) if records else None for c, _, s in jobs]
    todo = [i for i, r in enumerate(results) if r is None]
    if log and records and len(todo) < len(jobs):
        log(f"{len(jobs) - len(todo)} of {len(jobs)} trials already done ({records.dir})")

    def finished(i: int, r: dict[str, Any]) -> None:
        c, k, s = jobs[i]
        results[i] = r
        if records:
            records.save(cases[c], s, r)
        if log:
            done = sum(x is not None for x in results)
            log(f"[{done}/{len(jobs)}] {cases[c].name}, trial {k}: {r['status']}, closed loop "
                f"{np.round(units.um(r['closed_error']), 1)} um in {r['closed_time'] / problem.nominal_plan.total_time_s:.2f} "
                f"x the plan, open loop {np.round(units.um(r['open_error']), 1)} um ({r['wall']:.1f} s)")

    if client is not None and todo:
        from distributed import as_completed

        shared = client.scatter(problem, broadcast=True)
        futures = {client.submit(run_trial, shared, cases[jobs[i][0]], jobs[i][2], pure=False): i for i in todo}
        for fut in as_completed(futures):
            finished(futures[fut], fut.result())
    else:
        for i in todo:
            finished(i, run_trial(problem, cases[jobs[i][0]], jobs[i][2]))
    C, T = len(cases), trials
    grid = lambda key: np.array([r[key] for r in results]).reshape(C, T, *np.shape(results[0][key]))  # noqa: E731
    body = np.array([r.body.radius_m for r in problem.robots])
    return xr.Dataset(
        {
            "closed_error": (("case", "trial", "robot"), grid("closed_error"),
                             {"units": "m", "long_name": "closed loop: true final distance from the target"}),
            "estimated_error": (("case", "trial", "robot"), grid("estimated_error"),
                                {"units": "m", "long_name": "closed loop: estimated final distance from the target"}),
            "open_error": (("case", "trial", "robot"), grid("open_error"),
                           {"units": "m", "long_name": "open loop (nominal plan): true final distance from the target"}),
            "closed_time": (("case", "trial"), grid("closed_time"), {"units": "s", "long_name": "closed loop: robot time"}),
            "oracle_time": (("case", "trial"), grid("oracle_time"),
                            {"units": "s", "long_name": "plan on the true robots' speed maps (inf: infeasible)"}),
            "status": (("case", "trial"), grid("status").astype(str)),
            "steps": (("case", "trial"), grid("steps"), {"long_name": "chunks commanded"}),
            "switches": (("case", "trial"), grid("switches"), {"long_name": "frequency switches"}),
            "wall": (("case", "trial"), grid("wall"), {"units": "s", "long_name": "closed loop: wall time of the trial"}),
            "seed": (("case", "trial"), np.array([s for _, _, s in jobs]).reshape(C, T)),
            "body_length": ("robot", 2 * body, {"units": "m", "long_name": "body length 2 r_m"}),
        },
        coords={"case": [c.name for c in cases], "trial": np.arange(T), "robot": problem.names,
                "time_target": ("case", [c.time_target for c in cases])},
        attrs={"nominal_time_s": problem.nominal_plan.total_time_s, "tolerance_m": problem.controller.tolerance_m,
               "base_seed": seed, "noise_m": ",".join(f"{c.noise_m:g}" for c in cases),
               "scatter": ",".join(str(c.scatter) for c in cases),
               "oracle_frequencies": 0 if problem.oracle_frequencies_Hz is None else len(problem.oracle_frequencies_Hz)},
    )


def summarize(ds: xr.Dataset) -> list[dict[str, Any]]:
    """One row per case, loop (closed / open) and robot (and "all"): final error median, 95th
    percentile and max (um and body lengths), the fraction within the tolerance, and (closed loop)
    the fraction of trials with every robot within it in at most the case's time target (x the
    nominal plan's time; and x the longer of it and the oracle's, the true robots' own plan), with the
    time ratios to the nominal plan (median, 95th percentile, max) and of the oracle plan."""
    tol = ds.attrs["tolerance_m"]
    T0 = ds.attrs["nominal_time_s"]
    rows = []
    for c in ds.case.values:
        d = ds.sel(case=c)
        ratio = d.closed_time.values / T0
        all_in = (d.closed_error.values <= tol).all(axis=1)
        target = float(d.time_target)
        for loop in ("closed", "open"):
            err = d[f"{loop}_error"]
            for r in [*ds.robot.values, "all"]:
                e = err.values.ravel() if r == "all" else err.sel(robot=r).values
                bl = float(ds.body_length.max() if r == "all" else ds.body_length.sel(robot=r))
                row = {"case": str(c), "loop": loop, "robot": str(r), "trials": int(d.sizes["trial"]),
                       "median_um": units.um(float(np.median(e))), "p95_um": units.um(float(np.percentile(e, 95))),
                       "max_um": units.um(float(np.max(e))), "median_bl": float(np.median(e)) / bl,
                       "p95_bl": float(np.percentile(e, 95)) / bl, "max_bl": float(np.max(e)) / bl,
                       "within_tol": float(np.mean(e <= tol))}
                if loop == "closed" and r == "all":
                    oracle = d.oracle_time.values / T0
                    row.update(all_within_tol=float(np.mean(all_in)),
                               all_within_tol_in_time=float(np.mean(all_in & (ratio <= target))),
                               # the same target against the true robots' own best plan (when it is longer)
                               all_within_tol_in_oracle_time=float(np.mean(all_in & (
                                   d.closed_time.values <= target * np.maximum(T0, d.oracle_time.values)))),
                               time_target=target, time_ratio_median=float(np.median(ratio)),
                               time_ratio_p95=float(np.percentile(ratio, 95)), time_ratio_max=float(np.max(ratio)),
                               oracle_ratio_median=float(np.median(oracle)) if np.isfinite(oracle).any() else math.nan,
                               closed_over_oracle_median=float(np.median(d.closed_time.values / d.oracle_time.values)),
                               converged=float(np.mean(d.status.values == "converged")),
                               wall_median_s=float(np.median(d.wall.values)))
                if loop == "open" and r == "all":
                    row.update(all_within_tol=float(np.mean((d.open_error.values <= tol).all(axis=1))), time_ratio_median=1.0)
                rows.append(row)
    return rows
