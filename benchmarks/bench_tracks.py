"""The closed loop on real tracks: clean against outliers, lost frames, a common drift and all three.

Run: ``.venv/bin/python benchmarks/bench_tracks.py [--trials 2] [--scatter 0.15] [--jobs 2] [--default-model]``.

The paper's Sec 2.5 signed-axes request, the same seeds (true robots and noise) in every row, so a
row differs from the clean one by the tracker only. Prints one row per case and trial: the robot
time over the nominal plan's, the worst true final error, the status, the chunks, the wall time.
Default: the coarse model of tests/test_closed_loop.py (16 x 16, 40 frequencies; ~10-25 s a trial);
``--default-model``: the request's own grid and the default solver (minutes a trial).
"""

from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from paddlebot.control.closedloop.controller import ControllerSettings, run_closed_loop  # noqa: E402
from paddlebot.control.closedloop.montecarlo import Case, Problem, trial_plant, trial_seed  # noqa: E402
from paddlebot.control.closedloop.tracks import SLOW_DRIFT_M_S, TrackFaults  # noqa: E402
from paddlebot.control.openloop.request import load_plan_request, request_robots  # noqa: E402
from paddlebot.params import SolverSettings  # noqa: E402
from paddlebot.studies.speedmap import speed_map  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
REQUEST = ROOT / "examples" / "plans" / "paper_sec25_signed.toml"
COARSE = SolverSettings(accuracy="fixed", segments=16, steps_per_stroke=16)

def faults(drift_m_s: float = SLOW_DRIFT_M_S) -> dict[str, TrackFaults | None]:
    """The cases: clean, each fault alone, all three (the drift at ``drift_m_s``)."""
    um = f"{drift_m_s * 1e6:g} um/s"
    return {
        "clean": None,
        "outliers 2 %": TrackFaults(outlier_frac=0.02),
        "missing 2 % (bursts of 3)": TrackFaults(missing_frac=0.02, missing_frames=3),
        f"drift {um}": TrackFaults(drift_m_s=drift_m_s),
        f"all three (drift {um})": replace(TrackFaults.typical(), drift_m_s=drift_m_s),
    }


def coarse_problem(cache: Path, tolerance_m: float = 10e-6) -> Problem:
    """The Sec 2.5 request on the coarse model (as tests/test_closed_loop.py's fixture)."""
    req, configs = load_plan_request(REQUEST)
    robots = request_robots(req, configs)
    f = np.geomspace(0.3, 25.0, 40)
    maps = [speed_map(r, f, settings=COARSE, client="serial", cache_dir=cache) for r in robots]
    pb = Problem(robots, maps, req.starts_m(), req.targets_m(), ControllerSettings(tolerance_m=tolerance_m),
                 solver=COARSE)
    pb.nominal_plan = pb.plan(maps)
    return pb


def default_problem() -> Problem:
    from paddlebot.control.closedloop.montecarlo import problem_from_request
    from paddlebot.workflows.plan import request_speed_map_fn

    fn = request_speed_map_fn(load_plan_request(REQUEST)[0], "serial")
    return problem_from_request(REQUEST, fn, workspace_margin_m=10e-3, oracle_frequencies=0)


def one(pb: Problem, name: str, scatter: float, k: int, learn_drift: bool = True,
        drift_m_s: float = SLOW_DRIFT_M_S) -> dict:
    case = Case(name, scatter, faults=faults(drift_m_s)[name])
    plant = trial_plant(pb, case, trial_seed(0, 0, k))
    c = replace(pb.controller, noise_m=case.noise_m)
    if not learn_drift:
        c = replace(c, estimator=replace(c.estimator, learn_drift=False))
    t0 = time.perf_counter()
    try:
        res = run_closed_loop(plant, pb.robots, pb.maps, pb.targets_m, c, solver=pb.solver)
    except Exception as err:  # noqa: BLE001 - a row says how the trial failed
        return {"case": name, "trial": k, "ratio": np.nan, "hours": np.nan, "err_um": np.nan,
                "status": f"error: {type(err).__name__}: {str(err)[:60]}", "steps": 0, "wall": time.perf_counter() - t0}
    return {"case": name, "trial": k, "ratio": res.total_time_s / pb.nominal_plan.total_time_s,
            "hours": res.total_time_s / 3600, "err_um": 1e6 * float(np.max(res.true_errors_m())),
            "status": res.status, "steps": int(res.dataset.sizes["step"]), "wall": time.perf_counter() - t0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=2)
    ap.add_argument("--scatter", type=float, default=0.15)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--cases", default="", help="comma-separated case names (default: all)")
    ap.add_argument("--drift-um-s", type=float, default=SLOW_DRIFT_M_S * 1e6, help="the drift cases' speed (um/s)")
    ap.add_argument("--cache", type=Path, default=Path(os.environ.get("TMPDIR", "/tmp")) / "paddlebot-bench-tracks")
    ap.add_argument("--default-model", action="store_true")
    ap.add_argument("--no-drift-learning", action="store_true", help="EstimatorSettings(learn_drift=False)")
    a = ap.parse_args()
    pb = default_problem() if a.default_model else coarse_problem(a.cache)
    drift = a.drift_um_s * 1e-6
    names = [n.strip() for n in a.cases.split(",")] if a.cases else list(faults(drift))
    jobs = [(n, k) for n in names for k in range(a.trials)]
    print(f"nominal plan {pb.nominal_plan.total_time_s / 3600:.1f} h; scatter {a.scatter:g}; {a.trials} trials")
    with ProcessPoolExecutor(a.jobs) as ex:
        rows = list(ex.map(one, [pb] * len(jobs), [n for n, _ in jobs], [a.scatter] * len(jobs),
                           [k for _, k in jobs], [not a.no_drift_learning] * len(jobs), [drift] * len(jobs)))
    print("| case | trial | time / nominal | hours | max true error (um) | status | chunks | wall (s) |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['case']} | {r['trial']} | {r['ratio']:.2f} | {r['hours']:.1f} | {r['err_um']:.1f} | "
              f"{r['status']} | {r['steps']} | {r['wall']:.0f} |")


if __name__ == "__main__":
    main()
