"""Closed-loop independent control: re-plan from tracked positions after every chunk (receding horizon).

:func:`run_closed_loop` drives a :class:`~paddlebot.control.closedloop.plant.Plant` (docs/closed_loop.md). Each
step plans the remaining displacement with :func:`~paddlebot.control.openloop.planner.plan_motion` on the
learned speed maps (:class:`~paddlebot.control.closedloop.estimator.Estimator`) from the estimated positions,
plays one chunk of it, and updates the estimates from the frames taken meanwhile:

- far from the targets: a loose planner band; probes (<= ``probe_s``) of frequencies whose speed is
  not yet known and matters first, then the longest phase (or the one being played: no switch),
  at most ``max_chunk_s``;
- the end game (within ``end_game_m``): frequencies >= ``end_game_min_Hz`` only (small switch
  transients; on speed surfaces the whole grid, the drive points whose speeds are known first), the tolerance's band, the targets shifted by the transients the nominal twin
  predicts for the plan's own sequence and by the common drift the estimator predicts over it (far
  from the targets: over the whole remaining plan), and the plan played whole before looking again;
- every chunk shortened so that no robot's predicted position (``safety_sigmas`` sd and
  ``safety_margin_m`` included) leaves the workspace box;

until every estimated error plus 2 sd is within ``stop_frac`` of the tolerance, the plan is empty,
or the time budget is spent.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import Any, Callable, Literal, Sequence

import numpy as np
import xarray as xr

from ... import units
from ...speedmap_format import DRIVE_RTOL, is_surface
from ...params import Robot, SolverSettings
from ..openloop.plan import Phase, Plan
from ..openloop.planner import (
    InfeasiblePlanError,
    PlannerWarning,
    PlanResult,
    plan_motion,
)
from .estimator import Estimator, EstimatorSettings
from .plant import Plant
from .result import ClosedLoopResult, loop_dataset
from .twin import NominalTwin

__all__ = ["ControllerSettings", "ClosedLoopResult", "run_closed_loop"]

_OFFSET_CONVERGED_M = 0.1e-6  # transient-adjusted re-plans agree to this: done iterating
_END_GAME_MIN_HZ = 3.0  # a frequency map's end game: 3 Hz and above (0.3 -> 3 Hz is ~20 um, 9 -> 20 Hz 0.3 um)


@dataclass(frozen=True)
class ControllerSettings:
    """Closed-loop settings (SI units)."""

    tolerance_m: float = 10e-6  # every robot must end within this of its target
    plan_tolerance_frac: float = 0.3  # re-plans aim within this fraction of the tolerance (planner band)
    stop_frac: float = 0.5  # done when every estimated error + 2 sd is within this fraction of it
    directions: Literal["axes", "signed-axes"] = "signed-axes"
    max_phases: int | None = 3  # per axis, as in the request
    waveform: Literal["square", "sine"] = "square"  # the drive the speed maps are for
    amplitude_T: float = 7e-3  # a frequency map's drive (a speed surface's columns carry their own)
    travel_penalty: float = 0.0  # s/m, as the request's (the planner's objective)
    noise_m: float = 2e-6  # the tracker's position noise, sd per coordinate
    probe_s: float = 900.0  # a probe chunk: long enough to measure a speed to ~1 % at 0.1 frames/s
    max_chunk_s: float = 7200.0  # longest chunk between re-plans
    end_game_m: float = 200e-6  # within this of the targets (per coordinate): the end game
    # the end game's lowest frequency (switch transients above it: < 3 um on frequency maps at 7 mT); None:
    # 3 Hz on frequency maps, the whole grid on speed surfaces, whose amplitude and duty switches bring
    # transients of tens of um at any frequency (docs/closed_loop.md, Surface requests)
    end_game_min_Hz: float | None = None
    # the end game plans on the drive points whose speeds are known (known_rel) when it can; None: on speed
    # surfaces only (docs/closed_loop.md: their many unmeasured points would each be probed for the end
    # game's short phases, too short to measure a speed)
    end_game_known_only: bool | None = None
    # ... and keeps its frequency floor unless the floor's plan, its speeds measured, cannot promise the tolerance
    # by their errors (sum_k sd_k t_k, some robot) and the whole grid's plan halves that error: with many robots the high
    # frequencies alone separate them only by long back-and-forth (mm of travel for 0.1 mm); False: the floor
    end_game_floor_check: bool = True
    far_frac: float = 0.05  # far from the targets the planner band is at least this x the distance left
    known_rel: float = 0.05  # a speed is known once its sd is below this x (|U| + floor) ...
    probe_error_frac: float = 0.3  # ... or its error over the phase is below this x the tolerance
    probe_first: bool = True  # probe every unknown frequency of the plan before the long phases
    adjust_transients: bool = True  # aim past the predicted switch transients
    adjust_drift: bool = True  # ... and past the common drift the estimator predicts over the plan
    transient_iterations: int = 3
    budget_factor: float = 3.0  # time budget = this x the first plan's time (or it + min_budget_s), unless time_budget_s
    # ... raised after each re-plan to the time spent + this x the plan on the learned maps (robots slower
    # than their model need a longer plan than the first, nominal one), up to max_budget_factor x the first
    replan_budget_factor: float = 1.5
    max_budget_factor: float = 10.0
    min_budget_s: float = 7200.0  # the end game's slow high frequencies can take this long for 0.2 mm
    time_budget_s: float | None = None
    max_steps: int = 400  # chunks, per three robots (more robots: more phases and probes per plan)
    # (low, high) corners of the workspace box (m); None: no box
    workspace_m: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    safety_sigmas: float = 4.0  # a chunk is cut so that every predicted position, +- this many sd ...
    safety_margin_m: float = 5e-6  # ... and this margin, stays in the box
    min_cut_s: float = 60.0  # a chunk the box cuts shorter than this is not played (the plan is stuck)
    plan_time_limit_s: float = 30.0  # MILP budget per re-plan (generous: a solve cut short is not repeatable)
    # the nominal twin marches its switch transients on at most this many links and steps per stroke
    # (None: the solver's own); 32 x 16 against the default 48 x 32: within 0.25 um (5 % of one > 1 um)
    # of the default's transients at a third of the cost (docs/closed_loop.md, Cost). The plant keeps
    # the solver's.
    twin_segments: int | None = 32
    twin_steps_per_stroke: int | None = 16
    estimator: EstimatorSettings = field(default_factory=EstimatorSettings)

    def __post_init__(self) -> None:
        if not self.tolerance_m > 0:
            raise ValueError(f"tolerance_m = {self.tolerance_m!r} must be > 0 (m)")
        if not 0 < self.plan_tolerance_frac <= 1 or not 0 < self.stop_frac <= 1:
            raise ValueError("plan_tolerance_frac and stop_frac must lie in (0, 1]")
        if self.workspace_m is not None:
            lo, hi = (np.asarray(c, float) for c in self.workspace_m)
            if lo.shape != (3,) or hi.shape != (3,) or not np.all(lo < hi):
                raise ValueError(f"workspace_m = {self.workspace_m!r} must be ((x, y, z) low, (x, y, z) high) "
                                 f"corners with low < high (m)")


class _Loop:
    """One closed-loop run's state (see :func:`run_closed_loop`)."""

    def __init__(self, plant: Plant, robots: Sequence[Robot], maps: Sequence[xr.DataArray], targets_m: np.ndarray,
                 s: ControllerSettings, solver: SolverSettings | None,
                 twin_field: Callable[[Phase], Any] | None = None) -> None:
        self.plant, self.s = plant, s
        self.names = list(plant.robots)
        if [r.name for r in robots] != self.names or [str(m.attrs.get("robot")) for m in maps] != self.names:
            raise ValueError(f"robots {[r.name for r in robots]} and speed maps "
                             f"{[m.attrs.get('robot') for m in maps]} must match the plant's {self.names}")
        self.targets = np.asarray(targets_m, dtype=float).reshape(len(self.names), 3)
        self.est = Estimator(maps, s.noise_m, s.estimator)
        self.twin = NominalTwin(robots, _twin_settings(solver, s.twin_segments, s.twin_steps_per_stroke), maps,
                                field_of=twin_field)
        self.t = 0.0
        self.current: tuple | None = None  # (axis, frequency, amplitude, duty) being played
        self.excluded: set[tuple[float, float, float]] = set()  # drive points where the twin never settled
        self.box = None if s.workspace_m is None else tuple(np.asarray(c, float) for c in s.workspace_m)
        self.budget = math.inf
        self.played: list[Phase] = []
        self.known_only = s.end_game_known_only if s.end_game_known_only is not None else is_surface(maps[0])
        self.end_game_min_Hz = s.end_game_min_Hz if s.end_game_min_Hz is not None else (
            0.0 if is_surface(maps[0]) else _END_GAME_MIN_HZ)

    # ------------------------------------------------------------------ knowledge
    def unknown(self, ph: Phase) -> bool:
        """A phase to probe first: some robot's speed at its frequency is not known to ``known_rel`` of
        (|U| + floor), and that uncertainty over the phase's length exceeds ``probe_error_frac`` of the
        tolerance (a short phase's speed matters little)."""
        s = self.s
        for m in self.est.speed:
            u, sd = m.posterior(ph.frequency_Hz, _drive(ph))
            if sd[0] > s.known_rel * (abs(u[0]) + m.floor) and sd[0] * ph.duration_s > s.probe_error_frac * s.tolerance_m:
                return True
        return False

    def is_current(self, p: Phase) -> bool:
        return (p.axis, p.frequency_Hz, *_drive(p)) == self.current

    def order(self, res: PlanResult, committed: bool) -> list[Phase]:
        """The order the plan's phases are to be played in: a committed plan in its own order (the phase
        being played first); else probes of unknown frequencies first, then the longest phase (the
        phase being played instead when it is at least half as long: no switch)."""
        phases = sorted(res.plan.phases, key=lambda p: not self.is_current(p))  # stable: the current one first
        if committed:
            return phases
        unknown = [p for p in phases if self.unknown(p)] if self.s.probe_first else []
        rest = sorted((p for p in phases if p not in unknown), key=lambda p: -p.duration_s)
        if rest and not self.is_current(rest[0]):
            cur = [p for p in rest if self.is_current(p) and p.duration_s >= 0.5 * rest[0].duration_s]
            rest = cur + [p for p in rest if p not in cur]
        return unknown + rest

    # ------------------------------------------------------------------ planning
    def transient_offsets(self, phases: Sequence[Phase]) -> np.ndarray:
        """(n, 3) displacement the predicted switch transients add along the phase axes (m)."""
        tr = self.twin.predict(phases)
        off = np.zeros((len(self.names), 3))
        for p, ph in enumerate(phases):
            for i in range(len(self.names)):
                k, _ = self.est.transient_scale(i, ph.frequency_Hz, drive=_drive(ph))
                off[i] += ph.axis_vector * k * tr[p, i]
        return off

    def drift_offsets(self, phases: Sequence[Phase]) -> np.ndarray:
        """(n, 3) displacement the predicted common drift adds over the phases (m; the same for every robot)."""
        d, _ = self.est.drift_m(sum(ph.duration_s for ph in phases), self.t)
        return np.broadcast_to(d, (len(self.names), 3)).copy()

    def known_maps(self) -> list[xr.DataArray]:
        """The learned maps with every drive point where some robot's speed is not yet known (sd above
        ``known_rel`` x (|U| + floor)) unknown (NaN)."""
        known = None
        for m in self.est.speed:
            mean, sd = m.grid()
            k = sd <= self.s.known_rel * (np.abs(mean) + m.floor)
            known = k if known is None else known & k
        out = []
        for m in self.est.speed:
            lm = m.speed_map()
            out.append(lm.copy(data=np.where(known.reshape(lm.shape), lm.values, np.nan)))
        return out

    def plan(self, positions: np.ndarray, offsets: np.ndarray | None = None, tight: bool = True,
             min_frequency_Hz: float = 0.0, tolerance_m: float | None = None, known_only: bool = False) -> PlanResult:
        """plan_motion on the learned maps (from ``min_frequency_Hz`` up; ``known_only``: on the drive
        points whose speeds are known). Tight: the planner band is ``plan_tolerance_frac`` of the
        tolerance (or ``tolerance_m``); else (far from the targets, to be re-planned anyway) also at
        least ``far_frac`` of the largest displacement left, so that rounding the LP to whole cycles
        (milliseconds) does."""
        s = self.s
        maps = [_without(m, self.excluded) for m in (self.known_maps() if known_only else
                                                       [m.speed_map() for m in self.est.speed])]
        if min_frequency_Hz > 0:
            maps = [m.sel(frequency=m.frequency >= min_frequency_Hz) for m in maps]
        targets = self.targets if offsets is None else self.targets - offsets
        tol = s.plan_tolerance_frac * s.tolerance_m if tolerance_m is None else tolerance_m
        if not tight:
            tol = max(tol, s.far_frac * float(np.max(np.abs(targets - positions))))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PlannerWarning)
            return plan_motion(maps, positions, targets, directions=s.directions, whole_cycles=True,
                               position_tol_m=tol, max_phases=s.max_phases, time_limit_s=s.plan_time_limit_s,
                               waveform=s.waveform, amplitude_T=s.amplitude_T, travel_penalty=s.travel_penalty)

    def replan(self) -> tuple[PlanResult, list[Phase], bool]:
        """(plan, the order to play it in, committed). Far from the targets: a loose plan on the whole
        grid. Within ``end_game_m``: a tight plan at ``end_game_min_Hz`` and above (where switch
        transients are small, < 3 um), aimed past its own predicted transients (re-planned until they
        agree) and committed (played whole) once none of its phases needs a probe; until then only
        those probes are played."""
        pos = self.est.positions_m
        s = self.s
        if np.max(np.abs(self.targets - pos)) > s.end_game_m:
            res = self.plan(pos, tight=False)
            if s.adjust_drift:  # aim past the drift over the whole remaining plan (to a tenth of its band)
                tol = 0.1 * s.far_frac * float(np.max(np.abs(self.targets - pos)))
                offsets = np.zeros_like(pos)
                for _ in range(s.transient_iterations):
                    new = self.drift_offsets(res.plan.phases)
                    if np.max(np.abs(new - offsets)) <= tol:
                        break
                    offsets = new
                    res = self.plan(pos, offsets, tight=False)
            return res, self.order(res, False), False
        # the high frequencies (small transients) first, known speeds first where asked; else the whole grid
        fmin = self.end_game_min_Hz
        tries = list(dict.fromkeys([(fmin, True), (fmin, False), (0.0, True), (0.0, False)]))
        tries = [t for t in tries if self.known_only or not t[1]]
        for k, (fmin, known) in enumerate(tries):
            try:
                res = self.plan(pos, min_frequency_Hz=fmin, known_only=known)
                break
            except (InfeasiblePlanError, ValueError):  # ValueError: no drive point left to plan with
                if k == len(tries) - 1:
                    raise
        if (fmin > 0 and s.end_game_floor_check and not any(self.unknown(p) for p in res.plan.phases)
                and (err := self.speed_error_m(res)) > s.tolerance_m):
            try:
                whole = self.plan(pos, known_only=known)
            except (InfeasiblePlanError, ValueError):
                whole = None
            if whole is not None and self.speed_error_m(whole) < 0.5 * err:
                res, fmin = whole, 0.0
        unknown = [p for p in res.plan.phases if self.unknown(p)]
        if unknown:  # probe those; the others wait (played uncommitted, nothing would aim past their transients)
            return res, sorted(unknown, key=lambda p: not self.is_current(p)), False
        seq = self.order(res, True)
        best = (res, seq) if seq else None
        if s.adjust_transients or s.adjust_drift:
            offsets = np.zeros_like(pos)
            for _ in range(s.transient_iterations):
                new = (self.transient_offsets(seq) if s.adjust_transients else 0.0) \
                    + (self.drift_offsets(seq) if s.adjust_drift else 0.0)
                if np.max(np.abs(new - offsets)) <= _OFFSET_CONVERGED_M:
                    break
                offsets = new
                res = self.plan(pos, offsets, min_frequency_Hz=fmin, known_only=known)
                seq = self.order(res, True)
                if seq:
                    best = (res, seq)
            if not seq and best is not None and np.any(np.linalg.norm(self.targets - pos, axis=1) > s.tolerance_m):
                # the offsets that emptied the plan were its predecessor's transients (an empty plan has none):
                # the iteration swung between the two; play the plan with phases
                res, seq = best
        return res, seq, True

    def speed_error_m(self, res: PlanResult) -> float:
        """The largest error a plan's speeds could add to a robot's position (m): sum over its phases of the
        learned speed's sd x the phase's duration."""
        err = np.zeros(len(self.names))
        for ph in res.plan.phases:
            err += ph.duration_s * np.array([m.posterior(ph.frequency_Hz, _drive(ph))[1][0] for m in self.est.speed])
        return float(err.max(initial=0.0))

    def path_ahead(self, seq: Sequence[Phase]) -> np.ndarray:
        """(n, len(seq) + 1, 3) each robot's predicted positions (m) along a sequence of phases from its
        estimate: the learned speed at each phase's drive (what the controller plans with)."""
        pos = self.est.positions_m
        out = [pos.copy()]
        for ph in seq:
            for i, m in enumerate(self.est.speed):
                u, _ = m.posterior(ph.frequency_Hz, _drive(ph))
                pos[i] = pos[i] + ph.axis_vector * float(u[0]) * ph.duration_s
            out.append(pos.copy())
        return np.stack(out, axis=1)

    # ------------------------------------------------------------------ chunks
    def inside(self, ph: Phase, n: int, transient_m: np.ndarray, lead_s: float = 0.0) -> bool:
        """Every robot's predicted position after n cycles of ph (with ``transient_m``, the twin's
        transients of the phase; ``lead_s`` after now: the phases before it), +- safety_sigmas sd, is
        in the box (the common drift from now to the phase's end included)."""
        lo, hi = self.box
        pos, sd = self.est.positions_m, self.est.position_sd_m
        c = int(np.argmax(np.abs(ph.axis_vector)))
        sign = float(np.sign(ph.axis_vector[c]))
        dm, dsd = self.est.drift_m(lead_s + n / ph.frequency_Hz, self.t) if self.s.adjust_drift else (np.zeros(3),) * 2
        for i in range(len(self.names)):
            d, sdd = self.est.predict(i, ph.frequency_Hz, n / ph.frequency_Hz, transient_m[i], drive=_drive(ph))
            d, sdd = d + sign * dm[c], math.hypot(sdd, dsd[c])
            x = pos[i, c] + sign * d
            spread = self.s.safety_sigmas * math.hypot(sd[i, c], sdd) + self.s.safety_margin_m
            now_out = pos[i, c] < lo[c] or pos[i, c] > hi[c]
            if not now_out and (x - spread < lo[c] or x + spread > hi[c]):
                return False
            if now_out and abs(x - np.clip(x, lo[c], hi[c])) > abs(pos[i, c] - np.clip(pos[i, c], lo[c], hi[c])):
                return False  # already outside (misplaced): only moves back toward the box
        return True

    def safe_cycles(self, ph: Phase, n: int, before: Sequence[Phase] = ()) -> int:
        """The most cycles (<= n) of ph, played after ``before`` (phases of a committed plan), that
        :meth:`inside` allows (0: none)."""
        if self.box is None:
            return n
        # the transient is over within the first cycles: the whole chunk's stands for every length;
        # the twin's state is the one ``before`` leaves (its runs are cached: the plan's own prediction)
        tr = self.twin.predict([*before, ph.model_copy(update={"n_cycles": n, "duration_s": n / ph.frequency_Hz})])[-1]
        lead = sum(b.duration_s for b in before)
        if self.inside(ph, n, tr, lead):
            return n
        lo, hi = 0, n  # find the largest count that keeps every robot inside
        while hi - lo > 1:
            mid = (lo + hi) // 2
            lo, hi = (mid, hi) if self.inside(ph, mid, tr, lead) else (lo, mid)
        return lo

    def _cut(self, ph: Phase, cap: int, before: Sequence[Phase] = ()) -> Phase | None:
        """ph shortened to at most ``cap`` cycles, the time budget and the workspace (None: not even one
        cycle); played after ``before`` (the phases of a committed plan before it)."""
        f = ph.frequency_Hz
        m = min(int(ph.n_cycles), cap, math.floor((self.budget - self.t) * f + 1e-9))
        m = self.safe_cycles(ph, m, before) if m >= 1 else 0
        return ph.model_copy(update={"n_cycles": m, "duration_s": m / f}) if m >= 1 else None

    def chunks(self, seq: Sequence[Phase], committed: bool) -> list[tuple[Phase, str]]:
        """What to play before the next re-plan: the whole plan in the end game, else one chunk (a
        probe, or at most ``max_chunk_s``) of the first phase in ``seq`` that the workspace lets play
        whole; if the box cuts every one short, the longest cut (at least ``min_cut_s``; else nothing:
        the plan cannot be played inside the box)."""
        s = self.s
        if committed:
            out = []
            for ph in seq:
                cut = self._cut(ph, int(ph.n_cycles), [c for c, _ in out])
                if cut is None:
                    break
                out.append((cut, "final"))
                if cut.n_cycles < ph.n_cycles:
                    break  # cut short by the budget or the workspace: look again
            return out
        cuts = []
        for ph in seq:
            f = ph.frequency_Hz
            probe = self.unknown(ph)
            want = min(int(ph.n_cycles), max(1, math.ceil(s.probe_s * f) if probe else math.floor(s.max_chunk_s * f)))
            cut = self._cut(ph, want)
            if cut is None:
                continue
            kind = "probe" if probe else ("phase" if cut.n_cycles == ph.n_cycles else "chunk")
            if cut.n_cycles == want or cut.duration_s >= self.budget - self.t - 1e-9:
                return [(cut, kind)]
            cuts.append((cut, kind))
        cuts = [c for c in cuts if c[0].duration_s >= s.min_cut_s]
        return [max(cuts, key=lambda c: c[0].duration_s)] if cuts else []

    def play(self, ph: Phase) -> None:
        obs = self.plant.apply(ph)
        cycles = (obs.time_s - self.t) * ph.frequency_Hz
        at, total = self.twin.advance(ph, cycles)
        unsettled = self.twin.unsettled
        self.est.update(ph.axis_vector, ph.frequency_Hz, self.t, ph.duration_s, obs.time_s, obs.position_m, at, total,
                        drive=_drive(ph), unsettled=unsettled)
        if unsettled.any():  # that drive point's speed depends on the history: the plans leave it out from now on
            self.excluded.add((ph.frequency_Hz, *_drive(ph)))
        self.t += ph.duration_s
        self.current = (ph.axis, ph.frequency_Hz, *_drive(ph))
        self.played.append(ph)


def run_closed_loop(plant: Plant, robots: Sequence[Robot], nominal_maps: Sequence[xr.DataArray],
                    targets_m: Any, settings: ControllerSettings | None = None,
                    solver: SolverSettings | None = None, log: Callable[[str], None] | None = None,
                    twin_field: Callable[[Phase], Any] | None = None,
                    observer: Callable[[str, Any, dict], None] | None = None) -> ClosedLoopResult:
    """Drive ``plant`` until every robot is within ``settings.tolerance_m`` of ``targets_m`` (n, 3; m).

    ``robots`` and ``nominal_maps`` are the model (nominal designs and their speed maps, in the
    plant's robot order). The truth of a simulated plant (``true_positions_m``) is recorded in the
    result for evaluation; no decision reads it. ``twin_field(phase)``: the field the nominal twin
    plays (a coil system's realized wave at the centre: control.closedloop.coil_loop.LoopCoils.centre_field;
    default the phase's ideal drive); the maps must then be of the realized waves, on frequencies
    the drivers play (the planner commands nothing else). ``observer(event, loop, info)``, if given,
    is told what the loop believes as it goes (a live dashboard): ``"plan"`` after every re-plan
    (info: ``plan``, the PlanResult, and ``sequence``, its phases in playing order), ``"played"``
    after every chunk (info: ``phase``, ``kind``); ``loop.est`` is the estimator. It must not change
    the loop's state.
    """
    s = settings or ControllerSettings()
    L = _Loop(plant, robots, nominal_maps, targets_m, s, solver, twin_field)
    L.est.initial(plant.initial().position_m)
    first = L.plan(L.est.positions_m, tolerance_m=s.tolerance_m)  # the open-loop plan: the request's own
    L.budget = (s.time_budget_s if s.time_budget_s is not None
                else max(s.budget_factor * first.total_time_s, first.total_time_s + s.min_budget_s))
    steps: list[dict] = []
    points = [_point(L, plant)]
    status = "max steps"
    max_steps = s.max_steps * max(1.0, len(L.names) / 3)
    while len(steps) < max_steps:
        err = np.linalg.norm(L.targets - L.est.positions_m, axis=1)
        if np.all(err + 2 * np.linalg.norm(L.est.position_sd_m, axis=1) <= s.stop_frac * s.tolerance_m):
            status = "converged"
            break
        if L.budget - L.t < s.min_cut_s:
            status = "time budget"
            break
        try:
            res, seq, committed = L.replan()
        except InfeasiblePlanError as e:
            status = f"infeasible: {e}"
            break
        if not seq:
            status = "converged" if np.all(err <= s.tolerance_m) else "nothing to plan"
            break
        if s.time_budget_s is None:
            L.budget = min(max(L.budget, L.t + s.replan_budget_factor * res.total_time_s),
                           max(s.max_budget_factor * first.total_time_s, L.budget))
        if observer:
            observer("plan", L, {"plan": res, "sequence": seq, "committed": committed})
        picks = L.chunks(seq, committed)
        if not picks:
            status = "workspace" if L.budget - L.t >= s.min_cut_s else "time budget"
            break
        for ph, kind in picks:
            steps.append({"start_s": L.t, "duration_s": ph.duration_s, "frequency_Hz": ph.frequency_Hz,
                          "amplitude_T": ph.amplitude_T, "duty": ph.duty,
                          "cycles": int(ph.n_cycles), "axis": ph.label, "kind": kind,
                          "plan_time_s": res.total_time_s, "plan_phases": len(res.plan.phases)})
            L.play(ph)
            points.append(_point(L, plant))
            if observer:
                observer("played", L, {"phase": ph, "kind": kind})
            if log:
                log(f"t = {L.t / 3600:7.3f} h  {kind:5s} {ph.label} {ph.frequency_Hz:7.3f} Hz {units.mT(ph.amplitude_T):4.3g} mT "
                    f"{ph.duty:4.2f} x {ph.n_cycles:8d}  "
                    f"est. errors (um) {np.round(units.um(np.linalg.norm(L.targets - L.est.positions_m, axis=1)), 1)}")
    executed = Plan(phases=L.played, robots=L.names,
                    meta={"controller": "paddlebot.control.closedloop.controller.run_closed_loop", "status": status})
    ds = loop_dataset(L.names, L.targets, steps, points, status, first, s.tolerance_m, L.t, L.budget)
    return ClosedLoopResult(status, first, executed, ds, L.est, L.targets)


def _drive(ph: Phase) -> tuple[float, float]:
    """A phase's (amplitude T, duty): its slice of a speed surface."""
    return (ph.amplitude_T, ph.duty)


def _without(m: xr.DataArray, points: set[tuple[float, float, float]]) -> xr.DataArray:
    """A learned map or surface with the drive points ``points`` (f Hz, amplitude T, duty) unknown (NaN:
    the planner does not use them)."""
    if not points:
        return m
    f = m.frequency.values
    drop = xr.zeros_like(m, dtype=bool)
    for fx, b, du in points:
        sel = np.isclose(f, fx, rtol=DRIVE_RTOL, atol=0)
        at = xr.DataArray(sel, dims=("frequency",), coords={"frequency": f})
        if "amplitude" in m.dims:
            at = at & xr.DataArray(np.isclose(m.amplitude.values, b, rtol=DRIVE_RTOL, atol=0), dims=("amplitude",),
                                   coords={"amplitude": m.amplitude.values})
        if "duty" in m.dims:
            at = at & xr.DataArray(np.isclose(m.duty.values, du, rtol=DRIVE_RTOL, atol=0), dims=("duty",),
                                   coords={"duty": m.duty.values})
        drop = drop | at
    return m.where(~drop)


def _twin_settings(solver: SolverSettings | None, segments: int | None, steps: int | None) -> SolverSettings:
    """The solver settings with at most ``segments`` links and ``steps`` steps per stroke (None: unchanged)."""
    s = solver or SolverSettings()
    update = {}
    if segments is not None and s.segments > segments:
        update["segments"] = int(segments)
    if steps is not None and s.steps_per_stroke > steps:
        update["steps_per_stroke"] = int(steps)
    return s.model_copy(update=update) if update else s


def _point(L: _Loop, plant: Plant) -> dict:
    truth = getattr(plant, "true_positions_m", None)
    return {"time_s": L.t, "estimate": L.est.positions_m, "sd": L.est.position_sd_m,
            "true": np.full((len(L.names), 3), np.nan) if truth is None else np.asarray(truth, float)}
