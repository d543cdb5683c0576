"""Benchmark of a closed-loop trial. Run: `.venv/bin/python benchmarks/bench_closed_loop.py`.

Prints a table, one row per trial of the paper's Sec 2.5 signed-axes request (20 % scatter, 2 um
noise, 0.1 frames/s, default solver settings, one process): the closed loop's wall time, the robot
time it simulated, its chunks and switches, and where the wall time went (plant simulation,
nominal twin, planner, the rest: estimator and bookkeeping), and the process's CPU time (the measure
that other jobs on a shared machine do not inflate; BLAS threads are capped at one). Target: < 30 s
per trial on one core. Speed maps come from the cache (computed first if missing; not timed).

``--transients``: instead, the nominal twin's switch transients on the controller's twin mesh
(``ControllerSettings.twin_segments`` x ``twin_steps_per_stroke``) against the solver's own mesh, for 15
switches (from one frequency's orbit to another, 3000 cycles) of the three robots, and the time each
mesh takes to march them.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
import warnings
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core (before numpy loads)

import numpy as np  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402

import paddlebot.control.closedloop.controller as closed_loop  # noqa: E402
import paddlebot.control.closedloop.plant as plant_mod  # noqa: E402
from paddlebot.configfiles import load_robot  # noqa: E402
from paddlebot.control.closedloop.controller import run_closed_loop  # noqa: E402
from paddlebot.control.closedloop.montecarlo import (  # noqa: E402
    Case,
    problem_from_request,
    trial_plant,
    trial_seed,
)
from paddlebot.control.closedloop.twin import NominalTwin, transient_at  # noqa: E402
from paddlebot.control.openloop.execute import advance  # noqa: E402
from paddlebot.params import Field, SolverSettings
from paddlebot.studies.speedmap import speed_map  # noqa: E402

REQUEST = Path(__file__).resolve().parents[1] / "examples" / "plans" / "paper_sec25_signed.toml"
TARGET_S = 30.0


class _Clock:
    """Accumulates the wall time spent inside a wrapped callable."""

    def __init__(self, owner, name: str) -> None:
        self.owner, self.name, self.orig, self.s = owner, name, getattr(owner, name), 0.0

        def timed(*a, **k):
            t0 = time.perf_counter()
            try:
                return self.orig(*a, **k)
            finally:
                self.s += time.perf_counter() - t0

        setattr(owner, name, timed)

    def restore(self) -> None:
        setattr(self.owner, self.name, self.orig)


#: (from, to) frequencies (Hz; the nearest grid ones) of the switches --transients compares
SWITCHES = ((0.3, 3.0), (0.3, 25), (3.0, 25), (8.4, 5.6), (22.4, 0.5), (21.9, 14.7), (6.16, 25), (25, 3.0),
            (0.5, 21.9), (14.0, 1.7), (0.41, 8.4), (5.6, 0.51), (23.4, 1.27), (3.03, 6.44), (6.03, 23.4))


def transients(pb) -> None:
    """The twin's transients on its mesh against the solver's (see the module docstring)."""
    grid = pb.maps[0].frequency.values
    pairs = [tuple(float(grid[np.argmin(abs(grid - f))]) for f in pair) for pair in SWITCHES]
    c = pb.controller
    solver = pb.solver or SolverSettings()
    meshes = {"solver": solver, "twin": closed_loop._twin_settings(solver, c.twin_segments, c.twin_steps_per_stroke)}
    out = {}
    for name, s in meshes.items():
        twin = NominalTwin(pb.robots, s, pb.maps)
        field = lambda f: Field(waveform=c.waveform, amplitude_T=c.amplitude_T, frequency_Hz=f)  # noqa: E731
        for a, b in pairs:  # orbits first (not timed)
            for i in range(len(pb.robots)):
                twin.solved(i, field(a)), twin.solved(i, field(b))
        t0, tr = time.process_time(), []
        for a, b in pairs:
            for i, r in enumerate(pb.robots):
                system, orbit, corr = twin.solved(i, field(b))
                run = advance(r, field(b), s, twin.solved(i, field(a))[1].y0, 3000, solved=(system, orbit),
                              correction_m=corr)
                tr.append(transient_at(run, np.array([3000]))[0])
        out[name] = (np.array(tr), time.process_time() - t0, s)
    ref, t_ref, s_ref = out["solver"]
    tw, t_tw, s_tw = out["twin"]
    d = np.abs(tw - ref)
    big = np.abs(ref) > 1e-6
    rel = d[big] / np.abs(ref[big])
    print(f"{len(ref)} switch transients (|size| {np.abs(ref).min() * 1e6:.2f}-{np.abs(ref).max() * 1e6:.1f} um): "
          f"twin mesh {s_tw.segments} x {s_tw.steps_per_stroke} against {s_ref.segments} x {s_ref.steps_per_stroke}: "
          f"max difference {d.max() * 1e6:.3f} um; on the {big.sum()} above 1 um {np.median(rel):.1%} median, "
          f"{rel.max():.1%} max; marching CPU {t_tw:.1f} s against {t_ref:.1f} s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--scatter", type=float, default=0.2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--transients", action="store_true", help="compare the twin's mesh with the solver's instead")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    pb = problem_from_request(REQUEST, lambda cp, f: speed_map(load_robot(cp), f, client="serial"))
    if args.transients:
        transients(pb)
        return
    case = Case(f"scatter {args.scatter:.0%}", args.scatter)
    table = Table(title=f"closed-loop trial, {case.name}, 2 um noise, nominal plan "
                        f"{pb.nominal_plan.total_time_s / 3600:.1f} h (one process)")
    for col in ("trial", "status", "robot time (h)", "x nominal", "chunks", "switches", "max error (um)",
                "wall (s)", "cpu (s)", "plant (s)", "twin (s)", "planner (s)", "rest (s)", f"< {TARGET_S:g} s"):
        table.add_column(col, justify="right")
    walls, cpus = [], []
    for k in range(args.trials):
        plant = trial_plant(pb, case, trial_seed(args.seed, 0, k))
        clocks = [_Clock(plant_mod.SimulatedPlant, "apply"), _Clock(closed_loop.NominalTwin, "advance"),
                  _Clock(closed_loop.NominalTwin, "predict"), _Clock(closed_loop, "plan_motion")]
        t0, c0 = time.perf_counter(), time.process_time()
        res = run_closed_loop(plant, pb.robots, pb.maps, pb.targets_m, pb.controller)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        for c in clocks:
            c.restore()
        sim, twin, plan = clocks[0].s, clocks[1].s + clocks[2].s, clocks[3].s
        walls.append(wall)
        cpus.append(cpu)
        ds = res.dataset
        switches = int((ds.frequency.values[1:] != ds.frequency.values[:-1]).sum())
        table.add_row(str(k), res.status, f"{res.total_time_s / 3600:.1f}",
                      f"{res.total_time_s / pb.nominal_plan.total_time_s:.2f}", str(ds.sizes["step"]), str(switches),
                      f"{res.true_errors_m().max() * 1e6:.1f}", f"{wall:.1f}", f"{cpu:.1f}", f"{sim:.1f}", f"{twin:.1f}",
                      f"{plan:.1f}", f"{wall - sim - twin - plan:.1f}", "yes" if wall < TARGET_S else "no")
    Console().print(table)
    print(f"median wall time per trial: {statistics.median(walls):.1f} s, CPU time {statistics.median(cpus):.1f} s "
          f"(target < {TARGET_S:g} s)")


if __name__ == "__main__":
    main()
