"""The three hydrodynamic models' cost and error against the ``stokeslet`` reference. Prints a table.

    .venv/bin/python benchmarks/bench_hydro.py --refs /tmp/refs_bulk_check.jsonl /tmp/refs_wall_fit.jsonl
    .venv/bin/python benchmarks/bench_hydro.py --compute --points 1      # solve the reference here (minutes)
    .venv/bin/python benchmarks/bench_hydro.py --refs FILE --json out.json

Reference points come from benchmarks/calibrate_hydro.py's JSON-lines files (``refs``: speed, CPU
seconds) or, with ``--compute``, are solved here (the default robot at 0.7 Hz, bulk; ``--points``
more of the example robots). Per point: the controlled RFT solve (the package's default settings)
and the calibrated model (the same solve with physics.calibrated's coefficients, times its speed
factor), each timed in process CPU seconds after compilation (median of ``--repeat``), and each
model's relative error against the reference. RFT's own error is the full-Stokes effect the
calibrated model corrects; the calibrated cost target is <= 2x RFT. ``--json FILE`` writes the rows
and the per-model medians (cost_s, abs_error).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "benchmarks"))

from paddlebot.params import Field, Robot  # noqa: E402


def _timed(fn, repeat: int) -> tuple[float, float]:
    out, times = math.nan, []
    for _ in range(repeat):
        t0 = time.process_time()
        out = fn()
        times.append(time.process_time() - t0)
    return out, float(np.median(times))


def rft_speed(robot: Robot, field: Field) -> float:
    from paddlebot.simulation import steady_state

    return steady_state(robot, field).mean_speed_m_s


def calibrated_speed(robot: Robot, field: Field, wall: float | None) -> float:
    """The calibrated model through the package's own controlled solve: every packed vector gets
    physics.calibrated.calibrate (the pack is wrapped for the call), times the speed factor."""
    from paddlebot.physics import calibrated, packing

    orig = packing.pack

    def pack(r, segments, magnetized=0):
        return calibrated.calibrate(orig(r, segments, magnetized), r, wall, field.frequency_Hz)

    packing.pack = pack
    try:
        u = rft_speed(robot, field)
    finally:
        packing.pack = orig
    return u * calibrated.speed_factor(robot, wall, field.frequency_Hz)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--refs", nargs="*", default=[])
    ap.add_argument("--compute", action="store_true")
    ap.add_argument("--points", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json")
    args = ap.parse_args()
    refs = []
    if args.compute:
        import calibrate_hydro as ch

        from paddlebot.solver.stokes_robot import stokeslet_steady

        for robot in ch.example_robots()[: args.points]:
            st = stokeslet_steady(robot, Field(frequency_Hz=0.7))
            refs.append({"name": robot.name, "robot": robot.model_dump(mode="json"), "frequency_Hz": 0.7,
                         "wall_height_m": None, "speed_m_s": st.mean_speed_m_s, "cpu_s": st.cpu_s})
    seen = set()
    for f in args.refs:
        for line in Path(f).read_text().splitlines():
            r = json.loads(line) if line.strip() else None
            if r and r.get("key") not in seen:  # once per point
                seen.add(r.get("key"))
                refs.append(r)
    if not refs:
        raise SystemExit("no reference points: give --refs FILE... or --compute")
    rft_speed(Robot(), Field())  # compile
    rows = []
    for r in refs:
        robot = Robot.model_validate(r["robot"])
        field = Field(frequency_Hz=r["frequency_Hz"])
        wall = r["wall_height_m"]
        u_r, c_r = _timed(lambda: rft_speed(robot, field), args.repeat)
        u_c, c_c = _timed(lambda: calibrated_speed(robot, field, wall), args.repeat)
        ref = r["speed_m_s"]
        rows.append({"point": r["name"], "n_paddles": robot.n_paddles, "frequency_Hz": r["frequency_Hz"],
                     "wall_height_m": wall, "reference_m_s": ref, "reference_cpu_s": r["cpu_s"],
                     "rft_m_s": u_r, "rft_cpu_s": c_r, "rft_error": (u_r - ref) / abs(ref),
                     "calibrated_m_s": u_c, "calibrated_cpu_s": c_c, "calibrated_error": (u_c - ref) / abs(ref)})
    print(f"{'point':>10} {'N':>3} {'f Hz':>5} {'wall um':>7} | {'stokeslet um/s':>14} {'cpu s':>7} | "
          f"{'rft um/s':>9} {'cpu ms':>7} {'err %':>7} | {'calib um/s':>10} {'cpu ms':>7} {'err %':>7}")
    for w in rows:
        print(f"{w['point']:>10} {w['n_paddles']:3d} {w['frequency_Hz']:5.2f} {(w['wall_height_m'] or 0) * 1e6:7.0f} | "
              f"{w['reference_m_s'] * 1e6:14.4f} {w['reference_cpu_s']:7.1f} | {w['rft_m_s'] * 1e6:9.4f} "
              f"{w['rft_cpu_s'] * 1e3:7.1f} {100 * w['rft_error']:7.1f} | {w['calibrated_m_s'] * 1e6:10.4f} "
              f"{w['calibrated_cpu_s'] * 1e3:7.1f} {100 * w['calibrated_error']:7.1f}")
    summary = {}
    for m, cost in (("stokeslet", "reference_cpu_s"), ("rft", "rft_cpu_s"), ("calibrated", "calibrated_cpu_s")):
        err = [0.0] * len(rows) if m == "stokeslet" else [abs(w[f"{m}_error"]) for w in rows]
        summary[m] = {"cost_s": float(np.median([w[cost] for w in rows])), "abs_error": float(np.median(err)),
                      "max_abs_error": float(np.max(err)), "within_5pct": float(np.mean(np.array(err) <= 0.05))}
    print(f"\n{'model':>10} {'median cpu s':>12} {'median |err|':>12} {'max |err|':>9} {'within 5 %':>10}")
    for m, s in summary.items():
        print(f"{m:>10} {s['cost_s']:12.4g} {100 * s['abs_error']:11.1f}% {100 * s['max_abs_error']:8.1f}% "
              f"{100 * s['within_5pct']:9.0f}%")
    print(f"calibrated / rft cost: {summary['calibrated']['cost_s'] / summary['rft']['cost_s']:.2f}x")
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows, "summary": summary}, indent=1))


if __name__ == "__main__":
    main()
