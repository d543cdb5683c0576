"""Reference solves of the ``stokeslet`` model and the fit of the ``calibrated`` model to them.

    .venv/bin/python benchmarks/calibrate_hydro.py refs --set fit --out /tmp/refs_fit.jsonl            # bulk
    .venv/bin/python benchmarks/calibrate_hydro.py refs --set check --wall 2 --out /tmp/refs_wall.jsonl  # wall
    .venv/bin/python benchmarks/calibrate_hydro.py fit /tmp/refs_*.jsonl                               # -> data file

Sets: ``fit``: the default robot and robots 1-3 at 0.7 Hz and seeded random designs (seed 11);
``check``: the default robot and robots 1-3 at 5 frequencies and 20 seeded random designs (seed
29): the issue's targets. Random designs: the design space's default parameters
(design.space.DEFAULT_VARY, log-uniform) and N in {1, 2, 5, 10, 20, 40}, at 0.35-2.8 Hz; draws the
validation rejects or the solver cannot solve are skipped (and listed). ``--wall K``: a wall at K
body radii from the body's centre (K = 2: one radius of gap, the issue's "wall at one body radius").
``--levels 1``: the coarse resolution alone (the wall's references: an image sum costs N^2).
Each reference appends one JSON line (resumable: points already in the file are skipped). ``fit``
writes src/paddlebot/physics/data/calibration.json (weights, per-point residuals) and prints the
calibrated model's error on every reference point.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from paddlebot.configfiles import load_robot  # noqa: E402
from paddlebot.params import Field, Robot, SolverSettings  # noqa: E402

FREQS = (0.35, 0.7, 1.4, 2.8, 5.6)
N_CHOICES = (1, 2, 5, 10, 20, 40)
DATA = ROOT / "src/paddlebot/physics/data/calibration.json"


def example_robots() -> list[Robot]:
    return [load_robot(ROOT / f"examples/robots/{n}.toml") for n in ("default", "robot1", "robot2", "robot3")]


def random_designs(seed: int, count: int) -> list[tuple[Robot, float]]:
    """``count`` seeded draws (robot, frequency) that validate."""
    from paddlebot.design.space import DEFAULT_VARY

    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        vals = {k: float(math.exp(rng.uniform(math.log(lo), math.log(hi)))) for k, (lo, hi) in DEFAULT_VARY.items()}
        n = int(rng.choice(N_CHOICES))
        f = float(math.exp(rng.uniform(math.log(0.35), math.log(2.8))))
        d = Robot().model_dump()
        d["name"] = f"rand{seed}_{len(out)}"
        d["n_paddles"] = n
        for k, v in vals.items():
            sec, key = k.split(".")
            d[sec][key] = v
        d["cilium"]["magnetized_length_m"] = min(d["cilium"]["magnetized_length_m"], 0.5 * d["cilium"]["length_m"])
        d["cilium"]["diameter_m"] = max(d["cilium"]["diameter_m"], d["cilium"]["length_m"] / 150.0)
        try:
            out.append((Robot.model_validate(d), f))
        except Exception:  # noqa: BLE001 - a draw the validation rejects is skipped
            continue
    return out


def point_set(name: str) -> list[tuple[Robot, float]]:
    if name == "fit":
        return [(r, 0.7) for r in example_robots()] + random_designs(11, 24)
    if name == "check":
        return [(r, f) for r in example_robots() for f in FREQS] + random_designs(29, 20)
    raise SystemExit(f"--set {name!r}: allowed fit, check")


def key_of(robot: Robot, f: float, wall: float | None) -> str:
    return json.dumps([robot.model_dump(mode="json"), f, wall], sort_keys=True)


def cmd_refs(args: argparse.Namespace) -> None:
    from paddlebot.solver import stokes_robot as ss

    out = Path(args.out)
    done = set()
    if out.exists():
        done = {json.loads(line)["key"] for line in out.read_text().splitlines() if line.strip()}
    pts = point_set(args.set)
    if args.limit:
        pts = pts[args.offset: args.offset + args.limit]
    for robot, f in pts:
        wall = None if not args.wall else args.wall * robot.body.radius_m
        k = key_of(robot, f, wall)
        if k in done:
            continue
        field = Field(frequency_Hz=f)
        t0 = time.process_time()
        try:
            if args.levels == 2:
                st = ss.stokeslet_steady(robot, field, wall_height_m=wall, samples=args.samples)
                speed, err, rft, levels = st.mean_speed_m_s, st.mean_speed_error_m_s, st.rft_speed_m_s, st.levels
                last = st.detail
            else:
                last = ss.solve_corrected(robot, field, ss.REFERENCE_SETTINGS, ss.default_resolution(robot),
                                          wall_height_m=wall, samples=args.samples)
                speed, err, rft = last["speed_m_s"], math.nan, last["rft_speed_m_s"]
                levels = [(last["points"], speed)]
        except Exception as e:  # noqa: BLE001 - listed, not fatal
            print(f"skip {robot.name} {f:g} Hz: {type(e).__name__}: {e}", flush=True)
            continue
        rec = {"key": k, "name": robot.name, "robot": robot.model_dump(mode="json"), "frequency_Hz": f,
               "wall_height_m": wall, "speed_m_s": speed, "error_m_s": err, "rft_dense_m_s": rft,
               "levels": levels, "cpu_s": time.process_time() - t0,
               "states": np.asarray(last["states"]).tolist(), "generalized": np.asarray(last["generalized"]).tolist(),
               "P": np.asarray(last["P"]).tolist()}
        with out.open("a") as fh:
            fh.write(json.dumps(rec) + "\n")
        print(f"{robot.name:>10} N={robot.n_paddles:3d} f={f:5.2f} wall={wall} ref {speed * 1e6:9.4f} um/s "
              f"rft(dense) {rft * 1e6:9.4f} ratio {speed / rft if rft else math.nan:6.3f} cpu {rec['cpu_s']:.0f} s",
              flush=True)


def load_refs(files: list[str]) -> list[dict]:
    """The reference records of the files, once per point."""
    recs: dict[str, dict] = {}
    for f in files:
        for line in Path(f).read_text().splitlines():
            if line.strip():
                r = json.loads(line)
                recs.setdefault(r["key"], r)
    return list(recs.values())


def design_factors(rec: dict) -> np.ndarray:
    """(log c_p, log c_b) of one reference, along its stroke: c_p the ratio of the traces of the
    link-rate resistance (reference over RFT's paddle terms; the trace weighs the links by their
    drag, i.e. the outer cilium and the disk), c_b the body factor that then matches the x-x entry.
    (A least-squares fit of every entry, each scaled by its diagonal, ran from 0.08 to 0.37 between
    two frequencies of one robot: the nearly-static base links steered it.)"""
    from paddlebot.physics.calibrated import rft_generalized

    P = np.asarray(rec["P"])
    n = int(P[0])
    tr_ref = tr_pad = 0.0
    uu_ref, uu_pad, uu_body = [], [], []
    for y, G in zip(rec["states"], rec["generalized"]):
        y, G = np.asarray(y), np.asarray(G)
        parts = rft_generalized(P, y[:-1], float(y[-1]), "split")
        pad = parts[:4].sum(axis=0)
        tr_ref += float(np.trace(G[:n, :n]))
        tr_pad += float(np.trace(pad[:n, :n]))
        uu_ref.append(G[n, n])
        uu_pad.append(pad[n, n])
        uu_body.append(parts[4][n, n])
    cp = min(max(tr_ref / tr_pad, 0.05), 20.0)
    body = float(np.mean(uu_body))
    cb = 1.0 if body <= 0 else min(max((np.mean(uu_ref) - cp * np.mean(uu_pad)) / body, 0.05), 20.0)
    return np.log([cp, cb])


def _features(rec: dict) -> np.ndarray:
    from paddlebot.physics import calibrated

    return calibrated.features(Robot.model_validate(rec["robot"]), rec["wall_height_m"], rec["frequency_Hz"])


def _ridge(X: np.ndarray, y: np.ndarray, lam: float, cols: list[int]) -> np.ndarray:
    """Ridge regression of y on X's columns ``cols`` (cols[0] the intercept, not penalized), the
    others standardized first; returns the weights on the raw features."""
    w = np.zeros(X.shape[1])
    F = X[:, cols[1:]]
    mu, sd = F.mean(axis=0), F.std(axis=0)
    sd[sd == 0] = 1.0
    Z = np.column_stack([np.ones(len(y)), (F - mu) / sd])
    reg = np.diag([0.0] + [1.0] * len(cols[1:])) * lam * len(y)
    b = np.linalg.solve(Z.T @ Z + reg, Z.T @ y)
    w[cols[1:]] = b[1:] / sd
    w[cols[0]] = b[0] - np.sum(b[1:] * mu / sd)
    return w


def is_fit_point(r: dict) -> bool:
    """The fit set: the seed-11 designs and the example robots at 0.7 Hz (the rest are checks)."""
    return r["name"].startswith("rand11") or (not r["name"].startswith("rand") and r["frequency_Hz"] == 0.7)


def cmd_fit(args: argparse.Namespace) -> None:
    from paddlebot.physics import calibrated
    from paddlebot.solver import stokes_robot as ss

    recs, excluded = [], []
    for r in load_refs(args.files):
        err = r.get("error_m_s")
        if not (r["speed_m_s"] and r["rft_dense_m_s"]):
            continue
        if err is not None and math.isfinite(err) and err > args.max_error * abs(r["speed_m_s"]):
            excluded.append({"name": r["name"], "frequency_Hz": r["frequency_Hz"], "wall_height_m": r["wall_height_m"],
                             "reference_m_s": r["speed_m_s"], "error_m_s": err})
            print(f"excluded {r['name']} {r['frequency_Hz']:g} Hz: reference {r['speed_m_s'] * 1e6:.4g} +- "
                  f"{err * 1e6:.2g} um/s is not converged")
            continue
        recs.append(r)
    fit = recs if args.all else [r for r in recs if is_fit_point(r)]
    X = np.array([_features(r) for r in fit])
    Y = np.array([design_factors(r) for r in fit]) if args.factors == "fit" else np.zeros((len(fit), 2))
    has_wall = bool(np.any(X[:, 4] > 0))
    cols = [0, 1, 2, 3] + ([4] if has_wall else [])
    W = np.array([_ridge(X, Y[:, i], max(args.ridge, 0.1), cols) for i in range(2)])
    if args.factors == "none":
        W[:] = 0.0
    # the speed factor: the reference over RFT with the two factors, on the reference's mesh
    corr = {}
    for r in recs:
        if args.factors == "none":  # c_p = c_b = 1: the corrected RFT speed is RFT's on the same mesh
            corr[r["key"]] = r["rft_dense_m_s"]
            continue
        robot = Robot.model_validate(r["robot"])
        cp, cb = np.exp(W @ _features(r))
        try:
            corr[r["key"]] = ss.corrected_rft_speed(robot, Field(frequency_Hz=r["frequency_Hz"]),
                                                    np.array([cp, cp, cp, cp, cb]))
        except Exception as e:  # noqa: BLE001
            print(f"calibrated solve failed for {r['name']}: {e}")
            corr[r["key"]] = math.nan
    ratio = np.array([r["speed_m_s"] / corr[r["key"]] for r in fit])
    ok = ratio > 0
    scols = cols + [5, 6]
    lam = args.ridge
    if lam < 0:  # choose the ridge by the leave-one-out error
        def loo_rms(lv: float) -> float:
            errs = []
            for i in np.flatnonzero(ok):
                keep = ok & (np.arange(len(fit)) != i)
                if keep.sum() >= 2:
                    w_i = _ridge(X[keep], np.log(ratio[keep]), lv, scols)
                    errs.append(float(np.exp(w_i @ X[i])) / ratio[i] - 1.0)
            return float(np.sqrt(np.mean(np.square(errs)))) if errs else math.inf

        lam = min((0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0, 100.0), key=loo_rms)
        print(f"ridge chosen by leave-one-out: {lam:g}")
    args.ridge = lam
    ws = _ridge(X[ok], np.log(ratio[ok]), args.ridge, scols)
    # leave-one-out: each fit point predicted by the fit without it (the stored residual; honest
    # where the fit has few points); check points by the full fit
    fit_keys = [r["key"] for r in fit]
    loo = {}
    for i, k in enumerate(fit_keys):
        keep = ok & (np.arange(len(fit)) != i)
        if keep.sum() >= 2:
            loo[k] = _ridge(X[keep], np.log(ratio[keep]), args.ridge, scols)
    resid = {"bulk": [], "wall": []}
    rows = []
    for r in recs:
        u = corr[r["key"]] * float(np.exp(ws @ _features(r)))
        u_loo = corr[r["key"]] * float(np.exp(loo.get(r["key"], ws) @ _features(r)))
        e = (u_loo - r["speed_m_s"]) / abs(r["speed_m_s"])
        if math.isfinite(e):
            resid["bulk" if r["wall_height_m"] is None else "wall"].append(e)
        rows.append((r["name"], r["robot"]["n_paddles"], r["frequency_Hz"], r["wall_height_m"], r["speed_m_s"],
                     r["rft_dense_m_s"], u, e, r in fit))
    data = {"about": "calibrated model (physics/calibrated.py): [log c_p, log c_b] = weights @ features, "
                     "log c_U = speed_weights @ features; fitted by benchmarks/calibrate_hydro.py fit to the "
                     "stokeslet references in points (calibrated_m_s: the shipped fit's speed on the "
                     "reference's mesh; relative_error: leave-one-out for fitted points, the shipped fit's "
                     "for the others; residuals: those relative errors)",
            "ridge": args.ridge, "resistance_factors": args.factors, "excluded_unconverged": excluded,
            "terms": [t for t, _ in calibrated.TERMS], "features": list(calibrated.FEATURES),
            "weights": W.tolist(), "speed_weights": ws.tolist(), "residuals": resid,
            "points": [{"name": a, "n_paddles": b, "frequency_Hz": c, "wall_height_m": d, "reference_m_s": e,
                        "rft_m_s": f, "calibrated_m_s": g, "relative_error": h, "fitted": i}
                       for a, b, c, d, e, f, g, h, i in rows]}
    if not args.dry:
        DATA.write_text(json.dumps(data, indent=1) + "\n")
    print(f"{'point':>10} {'N':>3} {'f Hz':>5} {'wall um':>7} {'ref um/s':>9} {'rft':>9} {'calib':>9} {'err %':>6} "
          "fit (err: leave-one-out)")
    for a, b, c, d, e, f, g, h, i in rows:
        print(f"{a:>10} {b:3d} {c:5.2f} {(d or 0) * 1e6:7.0f} {e * 1e6:9.4f} {f * 1e6:9.4f} {g * 1e6:9.4f} "
              f"{100 * h:6.1f} {'*' if i else ''}")
    for k, v in resid.items():
        if v:
            v = np.abs(v)
            print(f"{k}: {len(v)} points, RMS {100 * math.sqrt(np.mean(v ** 2)):.1f} %, max {100 * v.max():.1f} %, "
                  f"within 5 %: {np.mean(v <= 0.05) * 100:.0f} %")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("refs")
    r.add_argument("--set", default="fit")
    r.add_argument("--wall", type=float, default=0.0)
    r.add_argument("--out", required=True)
    r.add_argument("--levels", type=int, default=1)
    r.add_argument("--samples", type=int, default=24)
    r.add_argument("--offset", type=int, default=0)
    r.add_argument("--limit", type=int, default=0)
    f = sub.add_parser("fit")
    f.add_argument("files", nargs="+")
    f.add_argument("--ridge", type=float, default=-1.0, help="ridge weight (< 0: chosen by leave-one-out)")
    f.add_argument("--dry", action="store_true")
    f.add_argument("--max-error", type=float, default=0.5,
                   help="leave out references whose error estimate exceeds this fraction of their speed")
    f.add_argument("--all", action="store_true", help="fit on every point (default: the fit set's)")
    f.add_argument("--factors", choices=("fit", "none"), default="none",
                   help="fit the resistance factors c_p, c_b per point (fit) or keep them 1 (none, the default: "
                        "the crowded references' resistance is not converged at the disks, docs/stokes.md)")
    args = ap.parse_args()
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    {"refs": cmd_refs, "fit": cmd_fit}[args.cmd](args)


if __name__ == "__main__":
    main()
