"""Plants: what the closed-loop controller drives (docs/closed_loop.md).

A plant takes one field phase at a time and returns what the camera saw while it played:
:meth:`Plant.apply` ``(phase) -> Observation`` (frame times in s from the experiment's start, every
robot's 3-D position in m at each frame). :meth:`Plant.initial` gives the frames taken before the
first phase, with the robots at rest.

- :class:`SimulatedPlant`: "true" robots, drawn from the nominal designs with fabrication scatter
  (lognormal, median = nominal, one coefficient of variation per dotted parameter, seeded), run
  through the simulator (the cilium state carries across phases: :class:`~.twin.RobotSet`); optional
  field-amplitude error and systematic model error (each robot's displacement scaled by a smooth
  factor of log f); optional coil system (control.closedloop.coil_loop: each robot feels the realized wave of
  the phase's axis at its own amplitude); tracker noise (Gaussian, per coordinate) at a frame rate. Frames are
  phase-locked to the drive: one every ``round(f / frame_rate)`` cycles at a cycle start, and one
  at the end of every phase, so the stroke within a cycle does not blur the track.
- :class:`ReplayPlant`: replays a logged run (the commanded phase table and the positions CSV, the
  lab protocol's two files) and checks that the controller commands the logged phases.

Files: ``phase_table.csv`` as :func:`paddlebot.control.openloop.export.write_phase_table` writes it (read
back by :func:`read_phase_table`) and ``positions.csv`` with columns ``time_s, robot, x_m, y_m, z_m``
(:func:`write_positions`, :func:`read_positions`); frames at ``time_s <= 0`` precede the first phase.
"""

from __future__ import annotations

import csv
import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Iterator, Mapping, Protocol, Sequence

import numpy as np
import xarray as xr

from ...params import Field, Robot, SolverSettings, get_dotted, set_dotted
from ...simulation import steady_state
from ...speedmap_format import make_speed_map, stack_drive_maps
from ..openloop.export import write_phase_table
from ..openloop.plan import Phase, Plan
from .twin import RobotSet

__all__ = ["Observation", "Plant", "SimulatedPlant", "ReplayPlant", "ReplayMismatchError", "SystematicFactor",
           "SCATTER_PARAMETERS", "draw_true_robots", "read_phase_table", "write_positions", "read_positions",
           "append_positions", "POSITION_COLUMNS"]

#: Parameters a scalar ``scatter`` applies to: stiffness, magnetization, disk friction (lag time).
SCATTER_PARAMETERS = ("cilium.youngs_modulus_Pa", "cilium.magnetization_A_per_m", "disk.time_constant_s")

_T_TOL = 1e-9  # relative slack when assigning logged frames to phases by time


@dataclass(frozen=True)
class Observation:
    """Tracked positions: frame times ``time_s`` (N,) in s from the start of the first phase and
    ``position_m`` (N, n_robots, 3) in m, robots in the plant's order."""

    time_s: np.ndarray
    position_m: np.ndarray

    @property
    def n_frames(self) -> int:
        return int(self.time_s.size)


class Plant(Protocol):
    """What the controller drives: a coil driver plus a tracker, or a simulation of both."""

    robots: list[str]

    def initial(self) -> Observation:
        """Frames taken before the first phase (robots at rest; times <= 0)."""
        ...

    def apply(self, phase: Phase) -> Observation:
        """Play one whole-cycle phase and return the frames taken during it (the last at its end)."""
        ...


# ----------------------------------------------------------------------------- true robots
def _scatter_map(scatter: float | Mapping[str, float] | None) -> dict[str, float]:
    if scatter is None:
        return {}
    if isinstance(scatter, (int, float)):
        return {p: float(scatter) for p in SCATTER_PARAMETERS}
    return {str(k): float(v) for k, v in scatter.items()}


def draw_true_robots(robots: Sequence[Robot], scatter: float | Mapping[str, float] | None,
                     rng: np.random.Generator) -> list[Robot]:
    """Each robot with every scattered parameter multiplied by ``exp(s z)``, z standard normal and
    ``s = sqrt(ln(1 + cv^2))`` (lognormal with coefficient of variation cv, median = nominal).
    ``scatter``: one cv for :data:`SCATTER_PARAMETERS`, or {dotted name: cv}."""
    cv = _scatter_map(scatter)
    out = []
    for r in robots:
        z = rng.standard_normal(len(cv))
        changes = {}
        for (name, c), zk in zip(cv.items(), z):
            if c < 0 or not math.isfinite(c):
                raise ValueError(f"scatter of {name} = {c!r} must be a coefficient of variation >= 0")
            if c > 0:
                changes[name] = float(get_dotted(r, name)) * math.exp(math.sqrt(math.log1p(c * c)) * zk)
        out.append(set_dotted(r, changes) if changes else r)
    return out


@dataclass(frozen=True)
class SystematicFactor:
    """A smooth factor of log f within [lo, hi]: ``exp(c + a sin(2 pi u / period + phase))`` with
    ``u = ln(f / f_lo) / ln(f_hi / f_lo)`` (0 at f_lo, 1 at f_hi; the range holds for every f)."""

    c: float
    a: float
    period: float
    phase: float
    f_lo_Hz: float
    f_hi_Hz: float

    @classmethod
    def draw(cls, rng: np.random.Generator, lo: float, hi: float, f_lo_Hz: float = 0.3,
             f_hi_Hz: float = 25.0) -> "SystematicFactor":
        """A random factor: amplitude up to half the log range, centre anywhere it fits, at most one
        period across [f_lo, f_hi]."""
        if not 0 < lo <= hi:
            raise ValueError(f"factor range [{lo:g}, {hi:g}] must satisfy 0 < lo <= hi")
        L, H = math.log(lo), math.log(hi)
        a = rng.uniform(0.0, 0.5 * (H - L))
        return cls(c=rng.uniform(L + a, H - a), a=a, period=rng.uniform(1.0, 3.0),
                   phase=rng.uniform(0.0, 2 * math.pi), f_lo_Hz=f_lo_Hz, f_hi_Hz=f_hi_Hz)

    def __call__(self, f_Hz: float | np.ndarray) -> np.ndarray:
        u = np.log(np.asarray(f_Hz, dtype=float) / self.f_lo_Hz) / math.log(self.f_hi_Hz / self.f_lo_Hz)
        return np.exp(self.c + self.a * np.sin(2 * math.pi * u / self.period + self.phase))


# ----------------------------------------------------------------------------- simulated plant
class SimulatedPlant:
    """Simulated robots and tracker (see the module docstring).

    Parameters
    ----------
    robots : the nominal designs (names as in the plan).
    starts_m : (n, 3) true start positions (m).
    scatter : cv of :data:`SCATTER_PARAMETERS` (float) or {dotted parameter: cv}; None/0: nominal robots.
    noise_m : tracker noise, sd per coordinate (m).
    frame_rate_Hz : frames per second (phase-locked: every round(f / rate) cycles, at least every cycle).
    amplitude_factor : true field amplitude / commanded (a coil calibration error; 1: none).
    factor_range : (lo, hi): each robot's displacement is scaled by its own
        :class:`SystematicFactor` in [lo, hi] (a model error the scatter does not produce); None: none.
    frequency_range_Hz : the f range the systematic factor's shape spans.
    coils : a :class:`~paddlebot.control.closedloop.coil_loop.LoopCoils`: each robot feels the realized wave of the
        phase's axis at its own amplitude (at the chunk's start position; rerun at the midpoint of the
        path it swam when that amplitude differs), and a phase beyond the drivers is refused
        (CoilLimitError); None: the ideal wave everywhere.
    seed : seeds the true robots and factors (one stream) and the noise (another).
    initial_frames : frames taken before the first phase (at times -(k-1)/rate ... 0).
    """

    def __init__(self, robots: Sequence[Robot], starts_m: np.ndarray, *,
                 scatter: float | Mapping[str, float] | None = None, noise_m: float = 0.0,
                 frame_rate_Hz: float = 0.1, amplitude_factor: float = 1.0,
                 factor_range: tuple[float, float] | None = None,
                 frequency_range_Hz: tuple[float, float] = (0.3, 25.0), seed: int = 0,
                 settings: SolverSettings | None = None, initial_frames: int = 10, coils: Any = None) -> None:
        if not (noise_m >= 0 and math.isfinite(noise_m)):
            raise ValueError(f"noise_m = {noise_m!r} must be >= 0 (m)")
        if not (frame_rate_Hz > 0 and math.isfinite(frame_rate_Hz)):
            raise ValueError(f"frame_rate_Hz = {frame_rate_Hz!r} must be > 0 (Hz)")
        if not amplitude_factor > 0:
            raise ValueError(f"amplitude_factor = {amplitude_factor!r} must be > 0")
        self.robots = [r.name for r in robots]
        truth_seq, noise_seq = np.random.SeedSequence(seed).spawn(2)
        truth = np.random.default_rng(truth_seq)
        self.true_robots = draw_true_robots(robots, scatter, truth)
        self.factors = ([SystematicFactor.draw(truth, *factor_range, *frequency_range_Hz) for _ in robots]
                        if factor_range is not None else None)
        self._noise = np.random.default_rng(noise_seq)
        self.noise_m = float(noise_m)
        self.frame_rate_Hz = float(frame_rate_Hz)
        self.amplitude_factor = float(amplitude_factor)
        self.settings = settings or SolverSettings()
        self.initial_frames = int(initial_frames)
        self.coils = coils
        self._pos = np.asarray(starts_m, dtype=float).reshape(len(robots), 3).copy()
        self._sim = RobotSet(self.true_robots, self.settings, field_of=self.true_field)
        self.time_s = 0.0
        self.phases: list[Phase] = []
        self.observations: list[Observation] = []
        self.true_track: list[tuple[float, np.ndarray]] = [(0.0, self._pos.copy())]

    # -------------------------------------------------------------- truth (for evaluation only)
    @property
    def true_positions_m(self) -> np.ndarray:
        """(n, 3) true positions now (m); the controller never reads them."""
        return self._pos.copy()

    def true_field(self, phase: Phase, position_m: np.ndarray | None = None) -> Field:
        """The field a robot at ``position_m`` feels when ``phase`` is commanded (amplitude error
        included; under coils the realized wave of the phase's axis, local amplitude at ``position_m``,
        the centre's when None)."""
        if self.coils is not None:
            return self.coils.true_field(phase, np.zeros(3) if position_m is None else position_m, self.amplitude_factor)
        return Field(waveform=phase.waveform, amplitude_T=phase.amplitude_T * self.amplitude_factor,
                     frequency_Hz=phase.frequency_Hz, duty=phase.duty)

    def factor(self, i: int, f_Hz: float | np.ndarray) -> np.ndarray:
        """Robot i's systematic factor at f (1 without one)."""
        return self.factors[i](f_Hz) if self.factors is not None else np.ones_like(np.asarray(f_Hz, dtype=float))

    def true_speed_maps(self, frequencies_Hz: Sequence[float], waveform: str = "square",
                        amplitude_T: float = 7e-3, duty: float = 0.5) -> list[xr.DataArray]:
        """The true robots' steady speeds (m/s, error-controlled, as the plant plays them) at
        ``frequencies_Hz`` under the commanded amplitude, systematic factor included (uncached:
        throwaway robots). Under coils: the reference axis's realized wave at the centre."""
        f = np.asarray(frequencies_Hz, dtype=float)

        def drive(fk: float) -> Field:
            if self.coils is None:
                return Field(waveform=waveform, amplitude_T=amplitude_T * self.amplitude_factor, frequency_Hz=fk,
                             **({"duty": duty} if waveform == "square" else {}))
            ph = Phase(axis=self.coils.axis, waveform="square", frequency_Hz=fk, amplitude_T=amplitude_T, n_cycles=1)
            return self.coils.true_field(ph, np.zeros(3), self.amplitude_factor)

        out = []
        for i, r in enumerate(self.true_robots):
            with warnings.catch_warnings():  # the stroke's own warnings (tip contact) once per map is enough
                warnings.simplefilter("ignore", RuntimeWarning)
                u = np.array([steady_state(r, drive(float(fk)), self.settings).mean_speed_m_s for fk in f])
            out.append(make_speed_map(r.name, f, u * self.factor(i, f), truth="simulated plant"))
        return out

    def true_speed_surfaces(self, frequencies_Hz: Sequence[float], amplitudes_T: Sequence[float],
                            duties: Sequence[float], waveform: str = "square") -> list[xr.DataArray]:
        """:meth:`true_speed_maps` over a drive grid: one surface per robot (speedmap_format), each
        (duty, amplitude) slice at its own commanded drive."""
        rows = [[self.true_speed_maps(frequencies_Hz, waveform, float(b), float(d)) for b in amplitudes_T]
                for d in duties]
        return [stack_drive_maps(name, list(amplitudes_T), list(duties), [[row[i] for row in drow] for drow in rows],
                                 truth="simulated plant") for i, name in enumerate(self.robots)]

    # -------------------------------------------------------------- the plant protocol
    def _frames(self, positions: np.ndarray) -> np.ndarray:
        noisy = positions.copy()
        if self.noise_m > 0:
            noisy += self._noise.normal(0.0, self.noise_m, size=positions.shape)
        return noisy

    def initial(self) -> Observation:
        k = max(self.initial_frames, 1)
        t = -np.arange(k - 1, -1, -1, dtype=float) / self.frame_rate_Hz
        obs = Observation(t, self._frames(np.repeat(self._pos[None], k, axis=0)))
        self.observations.append(obs)
        return obs

    def apply(self, phase: Phase) -> Observation:
        if phase.n_cycles is None:
            raise ValueError("a plant plays whole-cycle phases (n_cycles)")
        n = int(phase.n_cycles)
        f = phase.frequency_Hz
        step = max(1, int(round(f / self.frame_rate_Hz)))
        k = np.arange(step, n + 1, step, dtype=np.int64)
        if k.size == 0 or k[-1] != n:
            k = np.append(k, n)
        axis = phase.axis_vector
        pos = np.empty((k.size, len(self.robots), 3))
        runs = self._sim.play(phase) if self.coils is None else self._play_coils(phase, n)
        for i, run in enumerate(runs):
            d = run.displacement_after(k) * float(self.factor(i, f))
            pos[:, i, :] = self._pos[i] + d[:, None] * axis[None, :]
            self._pos[i] = pos[-1, i]
        t = self.time_s + k / f
        self.time_s += phase.duration_s
        obs = Observation(t, self._frames(pos))
        self.phases.append(phase)
        self.observations.append(obs)
        self.true_track.append((self.time_s, self._pos.copy()))
        return obs

    def _play_coils(self, phase: Phase, n: int) -> list:
        """Every robot through ``phase`` at its own field: the realized wave at the amplitude of its
        start position, rerun from the same state at its path's midpoint when that differs (as
        execute's field_fn; the amplitude is rounded, so small moves keep the cached orbit)."""
        self.coils.check(phase)
        runs = []
        for i in range(len(self.robots)):
            field = self.true_field(phase, self._pos[i])
            run = self._sim.trial(i, field, n)
            mid = self.true_field(phase, self._pos[i] + 0.5 * run.displacement_m * float(self.factor(i, phase.frequency_Hz))
                                  * phase.axis_vector)
            if mid != field:
                field, run = mid, self._sim.trial(i, mid, n)
            self._sim.commit(i, field, run)
            runs.append(run)
        return runs

    def write_log(self, out_dir: str | Path) -> dict[str, Path]:
        """The run in the lab protocol's files: ``phase_table.csv`` (what was commanded) and
        ``positions.csv`` (every frame, initial ones included)."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        table = write_phase_table(Plan(phases=self.phases, robots=self.robots), out / "phase_table.csv")
        return {"phase_table": table, "positions": write_positions(out / "positions.csv", self.robots,
                                                                   self.observations)}


# ----------------------------------------------------------------------------- files
POSITION_COLUMNS = ("time_s", "robot", "x_m", "y_m", "z_m")


def _position_rows(robots: Sequence[str], obs: Observation) -> Iterator[list[str]]:
    """The CSV rows of one observation: one per robot per frame, floats round-trip exact; a robot
    not seen in a frame (NaN) has empty coordinates (so a frame that saw no robot is kept too)."""
    for t, frame in zip(obs.time_s, obs.position_m):
        for name, p in zip(robots, frame):
            xyz = [repr(float(v)) for v in p] if np.all(np.isfinite(p)) else ["", "", ""]
            yield [repr(float(t)), name, *xyz]


def write_positions(path: str | Path, robots: Sequence[str], observations: Sequence[Observation]) -> Path:
    """``time_s, robot, x_m, y_m, z_m``: one row per robot per frame (floats written round-trip exact;
    a robot the tracker did not see in a frame, NaN, has empty coordinates)."""
    path = Path(path)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(POSITION_COLUMNS)
        for obs in observations:
            w.writerows(_position_rows(robots, obs))
    return path


def append_positions(fh: IO[str], robots: Sequence[str], obs: Observation) -> None:
    """Append one observation's rows to an open positions CSV (the header is the caller's: a new file
    starts with :data:`POSITION_COLUMNS`) and flush, so a killed process loses no frame it took."""
    csv.writer(fh).writerows(_position_rows(robots, obs))
    fh.flush()


def read_positions(path: str | Path, robots: Sequence[str] | None = None) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(robots, frame times (N,) in s, positions (N, n, 3) in m) from a positions CSV. ``robots``: their
    order (default: order of appearance); a robot with empty coordinates, or without a row, in a frame
    is NaN there (not seen); two rows of one robot in one frame are an error. A torn last line (a writer killed mid-row) is
    ignored."""
    path = Path(path)
    with open(path, newline="") as fh:
        text = fh.read()
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]  # the last row was cut short
    rows = list(csv.DictReader(text.splitlines()))
    need = set(POSITION_COLUMNS)
    if not text or not need <= set(csv.DictReader(text.splitlines()).fieldnames or ()):
        raise ValueError(f"{path}: a positions CSV needs the columns {sorted(need)}")
    names = list(robots) if robots is not None else list(dict.fromkeys(r["robot"] for r in rows))
    index = {n: k for k, n in enumerate(names)}
    frames: dict[float, np.ndarray] = {}
    seen: set[tuple[float, int]] = set()
    for j, r in enumerate(rows):
        try:
            t = float(r["time_s"])
            xyz = (r["x_m"], r["y_m"], r["z_m"])
            p = (math.nan,) * 3 if all(v == "" for v in xyz) else tuple(float(v) for v in xyz)
        except (TypeError, ValueError):
            raise ValueError(f"{path}: row {j + 2} has a value that is not a number") from None
        if r["robot"] not in index:
            raise ValueError(f"{path}: row {j + 2} names robot {r['robot']!r}, not one of {names}")
        frame = frames.setdefault(t, np.full((len(names), 3), np.nan))
        k = index[r["robot"]]
        if (t, k) in seen:
            raise ValueError(f"{path}: row {j + 2}: robot {r['robot']!r} twice in the frame at t = {t!r} s")
        seen.add((t, k))
        frame[k] = p
    times = np.array(sorted(frames))
    pos = np.array([frames[t] for t in times]).reshape(times.size, len(names), 3)
    return names, times, pos


def read_phase_table(path: str | Path) -> list[Phase]:
    """The phases of a ``phase_table.csv`` (:func:`paddlebot.control.openloop.export.write_phase_table`)."""
    path = Path(path)
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    phases = []
    for j, r in enumerate(rows):
        try:
            axis = (float(r["axis_x"]), float(r["axis_y"]), float(r["axis_z"]))
            kw = dict(axis=axis, waveform=r["waveform"], frequency_Hz=float(r["frequency_Hz"]),
                      amplitude_T=float(r["amplitude_T"]), duty=float(r.get("duty") or 0.5))  # older tables: 50 %
            if r["whole_cycles"] == "True":
                phases.append(Phase(**kw, n_cycles=int(r["cycles"])))
            else:
                phases.append(Phase(**kw, duration_s=float(r["duration_s"])))
        except (KeyError, ValueError) as err:
            raise ValueError(f"{path}: row {j + 2} is not a phase-table row ({err})") from None
    return phases


# ----------------------------------------------------------------------------- replay
class ReplayMismatchError(RuntimeError):
    """The controller commanded a phase other than the logged one."""


class ReplayPlant:
    """Replays a logged run: ``phase_table.csv`` (the commanded phases) and ``positions.csv``.

    :meth:`apply` returns the frames logged during the next phase, after checking that the commanded
    phase is the logged one (axis, waveform, frequency, cycles, amplitude); a different command raises
    :class:`ReplayMismatchError`, since the log says nothing about what another phase would have done.
    """

    def __init__(self, phase_table_csv: str | Path, positions_csv: str | Path) -> None:
        self.logged = read_phase_table(phase_table_csv)
        self.robots, self._t, self._pos = read_positions(positions_csv)
        self._k = 0
        self._time = 0.0

    def initial(self) -> Observation:
        sel = self._t <= 0.0
        if not sel.any():
            raise ValueError("the positions log has no frame at time_s <= 0 (before the first phase)")
        return Observation(self._t[sel], self._pos[sel])

    def apply(self, phase: Phase) -> Observation:
        if self._k >= len(self.logged):
            raise ReplayMismatchError(f"the log ends after {len(self.logged)} phases; the controller commanded another "
                                      f"({phase.label}, {phase.frequency_Hz:g} Hz, {phase.n_cycles} cycles)")
        ref = self.logged[self._k]
        if ref.model_dump() != phase.model_dump():
            raise ReplayMismatchError(
                f"phase {self._k}: the controller commanded {phase.label} {phase.frequency_Hz!r} Hz x {phase.n_cycles} "
                f"cycles, the log has {ref.label} {ref.frequency_Hz!r} Hz x {ref.n_cycles} cycles")
        start, end = self._time, self._time + ref.duration_s
        sel = (self._t > start + _T_TOL * max(start, 1.0)) & (self._t <= end + _T_TOL * max(end, 1.0))
        self._k += 1
        self._time = end
        return Observation(self._t[sel], self._pos[sel])
