"""Accuracy and cost of the controlled (or screening) mean speed. Prints a table.

    .venv/bin/python benchmarks/bench_accuracy.py            # 4 robots x 12 frequencies + 50 designs
    .venv/bin/python benchmarks/bench_accuracy.py --quick    # 4 robots x 4 frequencies + 10 designs
    .venv/bin/python benchmarks/bench_accuracy.py --solver state_tol=1e-5   # a settings variant
    .venv/bin/python benchmarks/bench_accuracy.py --accuracy screening --json out.json

Points: the robots of examples/robots/*.toml at log-spaced frequencies in 0.3-25 Hz, and seeded
random designs drawn as in tests/test_fuzz.py (eight parameters 0.3-3x the default, 0.1-30 Hz;
draws the validation rejects are skipped). Each point is solved with the default (controlled)
settings (solver.accuracy.solve_controlled, the solve inside steady_state), timed on one core
after compilation and counted in link-steps (links x time steps integrated over every level: the
cost without the machine, to compare runs on a shared or loaded machine); its reference
(paddlebot.solver.accuracy.reference_displacement) is the Richardson extrapolant of the two meshes
two and four times finer than the finest one the controlled solve used (same zoning) at four times
its steps per stroke, whose own error is ~1/16-1/64 of the controlled one's or less.
Reported per group: the fraction of points whose true error |U - U_ref| is within the tolerance
max(atol, rtol |U_ref|) (target >= 99 %), the fraction whose estimate is >= the true error (target
>= 95 %), the time per point (targets: median <= 20 ms, 95th percentile <= 80 ms) and the same for
the previous fixed defaults (50 uniform links, 48 ROS2 steps per stroke, no estimate). Points that
raise SimulationError are counted and listed.

``--accuracy screening`` benchmarks solver.accuracy = "screening" instead (tolerance
max(atol, max(rtol, 1e-2) |U_ref|), solver.accuracy.relative_tolerance) against the same references:
those of the default controlled solve, which is then solved too (untimed by the table's columns; its
median time is printed for a same-sitting comparison). ``--json FILE`` writes the run's median_ms,
p95_ms, within_tol, coverage_robots and coverage_random (fractions; all points for the first three).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
import tomllib
import warnings
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import numpy as np  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402
from test_fuzz import _design  # noqa: E402  (the fuzz test's design generator: one home)

from paddlebot.configfiles import load_robot  # noqa: E402
from paddlebot.params import ConfigError, Field, SolverSettings, validate
from paddlebot.simulation import SimulationError, steady_state  # noqa: E402
from paddlebot.solver.accuracy import reference_displacement, relative_tolerance, solve_controlled  # noqa: E402

#: The fixed defaults before the controlled accuracy (MODEL_REVISION m4).
OLD_DEFAULTS = SolverSettings(accuracy="fixed", segments=50, steps_per_stroke=48, stepper="ros2", grading=2.0,
                              mesh="uniform")


def points(n_freq: int, n_designs: int, seed: int) -> list[tuple[str, str, object, Field]]:
    out = []
    for path in sorted((ROOT / "examples" / "robots").glob("*.toml")):
        robot = load_robot(path)
        for f in np.geomspace(0.3, 25.0, n_freq):
            out.append(("robots", f"{robot.name} {f:.3g} Hz", robot, Field(frequency_Hz=float(f))))
    rng = np.random.default_rng(seed)
    i = 0
    while i < n_designs:
        try:
            robot, field = _design(rng)
        except ConfigError:
            continue
        out.append(("random", f"design {i} {field.frequency_Hz:.3g} Hz", robot, field))
        i += 1
    return out


def _variant(pairs: list[str]) -> SolverSettings:
    """The default settings with KEY=VALUE changes (VALUE as TOML would read it), validated as a file's."""
    table = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep:
            raise ConfigError(f"{pair!r}: expected KEY=VALUE")
        try:
            table[key.strip()] = tomllib.loads(f"v = {value.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            table[key.strip()] = value.strip()
    return validate(SolverSettings, table, "solver.") if table else SolverSettings()


def _timed(fn, repeats: int):
    best, out = math.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return out, best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frequencies", type=int, default=12, help="frequencies per robot (log-spaced 0.3-25 Hz)")
    ap.add_argument("--designs", type=int, default=50, help="random designs")
    ap.add_argument("--seed", type=int, default=20240801, help="seed of the random designs")
    ap.add_argument("--quick", action="store_true", help="4 frequencies and 10 designs")
    ap.add_argument("--repeats", type=int, default=1, help="timing repeats per point (the fastest counts)")
    ap.add_argument("--no-reference", action="store_true", help="time only (no accuracy columns)")
    ap.add_argument("--verbose", action="store_true", help="one line per point")
    ap.add_argument("--solver", action="append", default=[], metavar="KEY=VALUE",
                    help="solve with this solver setting changed (repeatable); the references keep the defaults")
    ap.add_argument("--accuracy", choices=("controlled", "screening"), default="controlled",
                    help="the solver.accuracy benchmarked (the references are the controlled ones either way)")
    ap.add_argument("--json", metavar="FILE", help="write median_ms, p95_ms, within_tol, coverage_robots, coverage_random")
    args = ap.parse_args(argv)
    if args.quick:
        args.frequencies, args.designs = 4, 10
    try:
        settings = _variant(args.solver + [f"accuracy={args.accuracy}"])
    except ConfigError as err:
        print(f"error: --solver: {err}")
        return 2
    screening = settings.accuracy == "screening"
    rtol = relative_tolerance(settings)
    reference_settings = SolverSettings()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        steady_state(load_robot(ROOT / "examples" / "robots" / "default.toml"), Field(), settings)  # compile
        steady_state(load_robot(ROOT / "examples" / "robots" / "default.toml"), Field(), OLD_DEFAULTS)
        rows: dict[str, list[dict]] = {"robots": [], "random": []}
        failed: list[str] = []
        for group, name, robot, field in points(args.frequencies, args.designs, args.seed):
            rec: dict = {"name": name}
            try:
                c, rec["t"] = _timed(lambda: solve_controlled(robot, field, settings), args.repeats)
            except SimulationError as err:
                failed.append(f"{group} {name}: {err}")
                rows[group].append(rec | {"failed": True})
                continue
            f = field.frequency_Hz
            rec.update(U=-c.displacement_m * f, est=c.error_m * f, n=c.segments, M=c.steps_per_stroke,
                       work=c.link_steps, failed=False)
            try:
                old, rec["t_old"] = _timed(lambda: steady_state(robot, field, OLD_DEFAULTS), args.repeats)
                rec["U_old"] = old.mean_speed_m_s
            except SimulationError:
                rec["t_old"], rec["U_old"] = math.nan, math.nan
            if not args.no_reference or screening:
                try:  # screening: the references of the default controlled solve (the same as without it)
                    c_ref, rec["t_ctl"] = _timed(lambda: solve_controlled(robot, field, reference_settings), 1) \
                        if screening else (c, rec["t"])
                except SimulationError as err:
                    c_ref, rec["t_ctl"] = None, math.nan
                    failed.append(f"{group} {name}: controlled (for the reference): {err}")
            if not args.no_reference:
                ref = math.nan if c_ref is None else -reference_displacement(robot, field, reference_settings, c_ref) * f
                rec.update(ref=ref, tol=max(settings.accuracy_atol_m_s, rtol * abs(ref)))
            rows[group].append(rec)
            if args.verbose:
                extra = "" if args.no_reference else (f" ref {rec['ref'] * 1e6:+.5f} err/tol {abs(rec['U'] - rec['ref']) / rec['tol']:.3f}"
                                                      f" est/tol {rec['est'] / rec['tol']:.3f}")
                print(f"{group:6s} {name:28s} U {rec['U'] * 1e6:+.5f} um/s{extra} {rec['n']} links {rec['M']} steps "
                      f"{rec['work'] / 1e3:.0f}k link-steps {rec['t'] * 1e3:.1f} ms (old {rec['t_old'] * 1e3:.1f} ms)", flush=True)

    table = Table(title=f"{settings.accuracy} mean speed (atol {settings.accuracy_atol_m_s:g} m/s, rtol {rtol:g}"
                        + "".join(f", {p}" for p in args.solver) + "), one core")
    cols = ("points", "SimulationError", "true err <= tol", "estimate >= true err", "median ms", "p95 ms",
            "old: median ms", "old: p95 ms", "old: err <= tol", "links (median/max)", "steps (median/max)",
            "k link-steps (median/p95)")
    for c in ("group",) + cols:
        table.add_column(c, justify="right")
    for group, recs in list(rows.items()) + [("all", rows["robots"] + rows["random"])]:
        ok = [r for r in recs if not r["failed"]]
        if not ok:
            continue
        t = np.array([r["t"] for r in ok]) * 1e3
        t_old = np.array([r["t_old"] for r in ok if math.isfinite(r["t_old"])]) * 1e3
        row = [group, str(len(recs)), str(len(recs) - len(ok))]
        if args.no_reference:
            row += ["-", "-"]
        else:
            within = np.mean([abs(r["U"] - r["ref"]) <= r["tol"] for r in ok])
            brackets = np.mean([r["est"] >= abs(r["U"] - r["ref"]) for r in ok])
            row += [f"{within:.1%}", f"{brackets:.1%}"]
        row += [f"{np.median(t):.1f}", f"{np.percentile(t, 95):.1f}", f"{np.median(t_old):.1f}",
                f"{np.percentile(t_old, 95):.1f}"]
        if args.no_reference:
            row += ["-"]
        else:
            row += [f"{np.mean([abs(r['U_old'] - r['ref']) <= r['tol'] for r in ok if math.isfinite(r['U_old'])]):.1%}"]
        ns, ms = [r["n"] for r in ok], [r["M"] for r in ok]
        work = np.array([r["work"] for r in ok]) / 1e3
        row += [f"{statistics.median(ns):g}/{max(ns)}", f"{statistics.median(ms):g}/{max(ms)}",
                f"{np.median(work):.0f}/{np.percentile(work, 95):.0f}"]
        table.add_row(*row)
    Console(width=200).print(table)
    if not args.no_reference:
        bad = [(g, r) for g, recs in rows.items() for r in recs
               if not r["failed"] and (abs(r["U"] - r["ref"]) > r["tol"] or r["est"] < abs(r["U"] - r["ref"]))]
        for g, r in bad:
            print(f"{g} {r['name']}: U {r['U'] * 1e6:+.5f} ref {r['ref'] * 1e6:+.5f} um/s, true error "
                  f"{abs(r['U'] - r['ref']) / r['tol']:.2f} tol, estimate {r['est'] / r['tol']:.2f} tol")
    for msg in failed:
        print("SimulationError:", msg)
    ok = [r for recs in rows.values() for r in recs if not r["failed"]]
    if screening and ok:
        t_ctl = np.array([r["t_ctl"] for r in ok if math.isfinite(r.get("t_ctl", math.nan))]) * 1e3
        t = np.array([r["t"] for r in ok]) * 1e3
        print(f"same sitting: screening median {np.median(t):.2f} ms, p95 {np.percentile(t, 95):.1f} ms; controlled "
              f"median {np.median(t_ctl):.2f} ms, p95 {np.percentile(t_ctl, 95):.1f} ms; link-steps median "
              f"{np.median([r['work'] for r in ok]) / 1e3:.1f}k")
    if args.json:
        def fraction(recs, fn):
            recs = [r for r in recs if not r["failed"] and math.isfinite(r.get("ref", math.nan))]
            return float(np.mean([fn(r) for r in recs])) if recs and not args.no_reference else None

        t = np.array([r["t"] for r in ok]) * 1e3
        out = {"median_ms": float(np.median(t)) if ok else None,
               "p95_ms": float(np.percentile(t, 95)) if ok else None,
               "within_tol": fraction(ok, lambda r: abs(r["U"] - r["ref"]) <= r["tol"]),
               "coverage_robots": fraction(rows["robots"], lambda r: r["est"] >= abs(r["U"] - r["ref"])),
               "coverage_random": fraction(rows["random"], lambda r: r["est"] >= abs(r["U"] - r["ref"])),
               "accuracy": settings.accuracy, "points": sum(len(v) for v in rows.values()),
               "simulation_errors": len(failed)}
        Path(args.json).write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
