"""Verify a planned request by simulating the whole plan, and report it against the request's tolerance.

One home for what ``paddlebot plan`` and ``paddlebot reproduce`` say about a verified plan: each
robot's simulated final position and its distance from the target, set against the request's own
``planner.position_tol_m`` (met or not), written to ``verification.csv`` and ``verification.md`` in
the output folder, and into ``summary.md`` in place of the "not verified" line.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ... import units
from ...params import Robot
from .execute import Execution, execute
from .plan import Plan
from .planner import PlanResult
from .request import UNVERIFIED_LINE

__all__ = ["Verification", "verify_plan", "UNSETTLED_MIN_CYCLES"]

#: A phase this long (cycles) in which a robot never reaches a periodic stroke is reported: its speed
#: map's orbit is not the stroke the robot is on (shorter phases end inside their switch transient).
UNSETTLED_MIN_CYCLES = 1000
UNSETTLED_WHY = ("its speed is not the speed map's (the stroke at that drive point depends on where the previous "
                 "phase left the cilia, docs/model.md); re-plan without that drive point")

#: Why simulated positions differ from the speed-map prediction (stated wherever a tolerance is missed).
WHY_MISSED = (
    "the planner uses steady-state speed maps, while at every phase switch the cilia settle into the new "
    "frequency's stroke, a transient that moves each robot by up to a few tens of um whatever the phase's "
    "length (docs/control.md); closing the loop on tracked positions removes it"
)


@dataclass
class Verification:
    """A simulated plan beside its targets: errors (m) against the request's tolerance (m)."""

    robots: list[str]
    targets_m: np.ndarray
    predicted_m: np.ndarray
    simulated_m: np.ndarray
    tolerance_m: float
    execution: Execution
    error_bound_m: np.ndarray | None = None  # the plan's speed-map error bound per robot (m; NaN: none)
    plan: Plan | None = None  # the plan simulated (names the phases that never settled)

    def unsettled(self) -> list[tuple[int, list[str]]]:
        """Phases of at least :data:`UNSETTLED_MIN_CYCLES` cycles in which some robot never settled onto
        a periodic stroke (every cycle simulated, no orbit reached): (phase index, robots)."""
        if self.plan is None or self.execution is None:
            return []
        ds = self.execution.dataset
        if "cycles_simulated" not in ds or ds.attrs.get("mode") != "smart":
            return []  # brute mode simulates every cycle of every phase
        sim = ds["cycles_simulated"].values  # (robots, phases)
        out = []
        for k, p in enumerate(self.plan.phases):
            n = int(round(p.cycles))
            if n >= UNSETTLED_MIN_CYCLES:
                who = [r for i, r in enumerate(self.robots) if sim[i, k] >= n]
                if who:
                    out.append((k, who))
        return out

    @property
    def errors_m(self) -> np.ndarray:
        """Euclidean distance of each robot's simulated final position from its target (m)."""
        return np.linalg.norm(self.simulated_m - self.targets_m, axis=1)

    @property
    def met(self) -> np.ndarray:
        return self.errors_m <= self.tolerance_m

    @property
    def all_met(self) -> bool:
        return bool(np.all(self.met))

    def rows(self, starts_m: np.ndarray) -> list[dict[str, Any]]:
        disp = np.linalg.norm(self.targets_m - starts_m, axis=1)
        return [
            {"robot": r,
             "target_mm": units.mm(self.targets_m[i]), "predicted_mm": units.mm(self.predicted_m[i]),
             "simulated_mm": units.mm(self.simulated_m[i]), "error_um": units.um(self.errors_m[i]),
             "tolerance_um": units.um(self.tolerance_m), "met": bool(self.met[i]),
             "map_error_bound_um": (units.um(self.error_bound_m[i]) if self.error_bound_m is not None else float("nan")),
             "error_over_displacement": self.errors_m[i] / disp[i] if disp[i] > 0 else 0.0}
            for i, r in enumerate(self.robots)
        ]

    def markdown(self, starts_m: np.ndarray) -> str:
        fmt = lambda v: "(" + ", ".join(f"{x:.3f}" for x in v) + ")"  # noqa: E731
        lines = ["| robot | target (mm) | predicted by maps (mm) | simulated (mm) | error (um) | tolerance (um) "
                 "| met | speed-map error bound (um) | error / displacement |", "|---|---|---|---|---|---|---|---|---|"]
        for r in self.rows(starts_m):
            lines.append(f"| {r['robot']} | {fmt(r['target_mm'])} | {fmt(r['predicted_mm'])} | {fmt(r['simulated_mm'])} "
                         f"| {_error(r['error_um'])} | {r['tolerance_um']:.3g} | {'yes' if r['met'] else '**no**'} "
                         f"| {_um(r['map_error_bound_um'])} | {r['error_over_displacement']:.2%} |")
        lines += ["", self.verdict()]
        return "\n".join(lines)

    def verdict(self) -> str:
        tol = units.um(self.tolerance_m)
        notes = "".join(
            f" Phase {k} ({self.plan.phases[k].label}, {self.plan.phases[k].frequency_Hz:.4g} Hz, "
            f"{units.mT(self.plan.phases[k].amplitude_T):.3g} mT, duty {self.plan.phases[k].duty:.2g}): "
            f"{', '.join(who)} never settled onto a periodic stroke in its {int(round(self.plan.phases[k].cycles))} "
            f"cycles; {UNSETTLED_WHY}." for k, who in self.unsettled())
        notes += "".join(
            f" {r}: the simulation diverged in phase {k} ({self.plan.phases[k].label if self.plan else k}), so its "
            f"position after it is unknown (NaN): {msg}." for r, k, msg in (self.execution.diverged() if self.execution is not None else []))
        if self.all_met:
            return f"Every robot ends within the request's tolerance of {tol:.3g} um." + notes
        missed = [r for r, m in zip(self.robots, self.met) if not m]
        return (f"{len(missed)} of {len(self.robots)} robots ({', '.join(missed)}) end outside the request's tolerance "
                f"of {tol:.3g} um (worst {_worst(self.errors_m)}): {WHY_MISSED}." + notes)

    def write(self, out: Path, starts_m: np.ndarray) -> dict[str, Path]:
        """verification.csv (one row per robot) and verification.md in ``out``."""
        out.mkdir(parents=True, exist_ok=True)
        csv_path, md_path = out / "verification.csv", out / "verification.md"
        with open(csv_path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["robot", "target_x_mm", "target_y_mm", "target_z_mm", "simulated_x_mm", "simulated_y_mm",
                        "simulated_z_mm", "error_um", "tolerance_um", "met", "map_error_bound_um"])
            for r in self.rows(starts_m):
                w.writerow([r["robot"], *(f"{v:.6g}" for v in r["target_mm"]), *(f"{v:.6g}" for v in r["simulated_mm"]),
                            f"{r['error_um']:.6g}", f"{r['tolerance_um']:.6g}", "yes" if r["met"] else "no",
                            f"{r['map_error_bound_um']:.6g}"])
        md_path.write_text("# Verification by simulating the whole plan\n\n" + self.markdown(starts_m) + "\n")
        return {"verification_csv": csv_path, "verification_md": md_path}


def _error(um: float) -> str:
    return f"{um:.1f}" if np.isfinite(um) else "diverged"


def _worst(errors_m: np.ndarray) -> str:
    """The largest finite error in um, or 'unknown' when every robot diverged."""
    finite = errors_m[np.isfinite(errors_m)]
    return f"{units.um(finite.max()):.1f} um" if finite.size else "unknown"


def _um(v: float) -> str:
    return f"{v:.3g}" if np.isfinite(v) else "not estimated"


def verify_plan(result: PlanResult, robots: Sequence[Robot], tolerance_m: float, out: Path | None = None,
                client: Any = None, field_fn: Any = None) -> Verification:
    """Simulate ``result.plan`` for ``robots`` (in the plan's order) and compare with the targets.

    With ``out``: writes verification.csv/.md, execution.nc and, if ``out/summary.md`` exists,
    replaces its "not verified" line with the verification table. ``field_fn``: the field each
    robot feels (execute; e.g. coils.planning.CoilDrive for realized waves at local amplitudes).
    """
    ex = execute(result.plan, robots, result.starts_m, client=client, field_fn=field_fn)
    v = Verification(robots=list(result.robots), targets_m=result.targets_m, predicted_m=result.predicted_final_m,
                     simulated_m=ex.final_positions_m, tolerance_m=float(tolerance_m), execution=ex,
                     error_bound_m=result.position_error_bound_m, plan=result.plan)
    if out is not None:
        v.write(out, result.starts_m)
        ex.dataset.to_netcdf(out / "execution.nc", engine="h5netcdf")
        summary = out / "summary.md"
        if summary.is_file():
            text = summary.read_text()
            section = ("Verified by simulating the whole plan (transients at every phase switch included):\n\n"
                       + v.markdown(result.starts_m))
            summary.write_text(text.replace(UNVERIFIED_LINE, section) if UNVERIFIED_LINE in text
                               else text + "\n## Verification\n\n" + section + "\n")
    return v
