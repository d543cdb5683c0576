"""Real camera tracks for simulation: mis-detections, lost robots and a common drift of the fluid.

A real tracker now and then reports a robot hundreds of um from where it is (an *outlier*: it
locked onto dirt, another robot, a reflection), loses a robot for a few frames (*missing*: NaN in
``Observation.position_m``), and sees every robot carried alike by a slow background flow of the
fluid (*common drift*: evaporation, convection; physical, so the true positions move too).
:class:`FaultyTracks` wraps any plant and adds these to what it returns (docs/closed_loop.md,
"Real tracks").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..openloop.export import write_phase_table
from ..openloop.plan import Phase, Plan
from .plant import Observation, Plant, write_positions

__all__ = ["TrackFaults", "FaultyTracks", "SLOW_DRIFT_M_S", "SLOW_DRIFT_PERIOD_S"]

#: A "slow" background flow (docs/closed_loop.md, Real tracks): 2 nm/s carries every robot 7 um an
#: hour (0.7x the Sec 2.5 tolerance: it must be learned) and 0.55 mm over the 76 h plan (4-5 % of the
#: 10-15 mm moves). 0.02 um/s, slow against the robots' 0.2-1.5 um/s, is not slow against their
#: 0.02-0.09 um/s at the high frequencies the plans lean on, nor against the moves (5.5 mm a session).
SLOW_DRIFT_M_S = 0.002e-6
#: ... varying over hours (room temperature and evaporation cycles).
SLOW_DRIFT_PERIOD_S = 6 * 3600.0


@dataclass(frozen=True)
class TrackFaults:
    """What a real tracker adds to the true track (SI units; all zero: a perfect tracker).

    - ``outlier_frac``: fraction of robot-frames replaced by a mis-detection ``outlier_m`` x U(0.5, 1.5)
      away from the truth in a random direction;
    - ``missing_frac``: fraction of robot-frames lost (NaN), in bursts of ``missing_frames``
      consecutive frames of one robot;
    - ``drift_m_s``: the common drift: a constant velocity of this magnitude (random direction) plus a
      sinusoid of half that amplitude per coordinate (random direction and phases) of period
      ``drift_period_s``; the same for every robot, true positions included.
    """

    outlier_frac: float = 0.0
    outlier_m: float = 300e-6
    missing_frac: float = 0.0
    missing_frames: int = 3
    drift_m_s: float = 0.0
    drift_period_s: float = SLOW_DRIFT_PERIOD_S

    def __post_init__(self) -> None:
        def bad(name: str, rng: str) -> ValueError:
            return ValueError(f"TrackFaults.{name} = {getattr(self, name)!r} must be {rng}")

        for name in ("outlier_frac", "missing_frac"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.0 <= v < 0.5):
                raise bad(name, "in [0, 0.5) (a fraction of robot-frames)")
        if not (isinstance(self.outlier_m, (int, float)) and 0.0 < self.outlier_m < 1.0):
            raise bad("outlier_m", "in (0, 1) m")
        if isinstance(self.missing_frames, bool) or not isinstance(self.missing_frames, (int, np.integer)) \
                or not 1 <= self.missing_frames <= 10_000:
            raise bad("missing_frames", "an integer in [1, 10000] (frames per burst)")
        if not (isinstance(self.drift_m_s, (int, float)) and 0.0 <= self.drift_m_s < 1e-5):
            raise bad("drift_m_s", "in [0, 1e-5) m/s")
        if not (isinstance(self.drift_period_s, (int, float)) and 0.0 < self.drift_period_s < math.inf):
            raise bad("drift_period_s", "in (0, inf) s")

    @classmethod
    def typical(cls) -> "TrackFaults":
        """2 % outlier frames 300 um off, 2 % of frames lost in bursts of 3, a slow drift (2 nm/s, 6 h)."""
        return cls(outlier_frac=0.02, missing_frac=0.02, missing_frames=3, drift_m_s=SLOW_DRIFT_M_S)

    @property
    def none(self) -> bool:
        return self.outlier_frac == 0 and self.missing_frac == 0 and self.drift_m_s == 0


class FaultyTracks:
    """``plant`` seen through a faulty tracker (:class:`TrackFaults`; its own seeded streams).

    The drift ``d(t)`` (3,) is added to every robot's observed and true positions; outliers and
    missing bursts touch the observations only. Attributes it does not define (``true_speed_maps``,
    ``phases``, ...) are the inner plant's.
    """

    def __init__(self, plant: Plant, faults: TrackFaults, seed: int = 0) -> None:
        self.inner = plant
        self.faults = faults
        self.robots = list(plant.robots)
        ss = np.random.SeedSequence(seed, spawn_key=(0x7AC5,))  # not the plant's own streams
        drift_ss, self._out_rng, self._miss_rng = (np.random.default_rng(s) for s in ss.spawn(3))
        v = faults.drift_m_s
        self.drift_v0_m_s = v * _unit(drift_ss)  # constant part (3,)
        self.drift_v1_m_s = 0.5 * v * _unit(drift_ss)  # sinusoid amplitudes (3,)
        self.drift_phase = drift_ss.uniform(0.0, 2 * math.pi, 3)
        self._lost_left = np.zeros(len(self.robots), dtype=np.int64)  # frames left of each robot's burst
        self.time_s = 0.0
        self.observations: list[Observation] = []

    def __getattr__(self, name: str) -> Any:
        if name == "inner":  # not yet set (unpickling): no recursion
            raise AttributeError(name)
        return getattr(self.inner, name)

    # -------------------------------------------------------------- the drift
    def drift_m(self, t_s: float | np.ndarray) -> np.ndarray:
        """The common drift displacement since t = 0 at ``t_s`` ((..., 3) m)."""
        t = np.asarray(t_s, dtype=float)[..., None]
        w = 2 * math.pi / self.faults.drift_period_s
        return self.drift_v0_m_s * t + self.drift_v1_m_s * (np.sin(w * t + self.drift_phase)
                                                            - np.sin(self.drift_phase)) / w

    def drift_velocity_m_s(self, t_s: float | np.ndarray) -> np.ndarray:
        """The drift velocity at ``t_s`` ((..., 3) m/s)."""
        t = np.asarray(t_s, dtype=float)[..., None]
        w = 2 * math.pi / self.faults.drift_period_s
        return self.drift_v0_m_s + self.drift_v1_m_s * np.cos(w * t + self.drift_phase)

    @property
    def true_positions_m(self) -> np.ndarray:
        """(n, 3) true positions now, the flow included (m)."""
        pos = self.inner.true_positions_m
        return pos + self.drift_m(self.time_s) if self.faults.drift_m_s > 0 else pos

    @property
    def true_track(self) -> list[tuple[float, np.ndarray]]:
        track = self.inner.true_track
        if self.faults.drift_m_s == 0:
            return track
        return [(t, p + self.drift_m(t)) for t, p in track]

    # -------------------------------------------------------------- the plant protocol
    def _spoil(self, obs: Observation) -> Observation:
        f = self.faults
        if f.none:
            return obs
        pos = np.array(obs.position_m, dtype=float, copy=True)
        N, n = pos.shape[:2]
        if f.drift_m_s > 0:
            pos += self.drift_m(obs.time_s)[:, None, :]
        if f.outlier_frac > 0:
            hit = self._out_rng.random((N, n)) < f.outlier_frac
            size = f.outlier_m * self._out_rng.uniform(0.5, 1.5, (N, n))
            d = self._out_rng.standard_normal((N, n, 3))
            d /= np.linalg.norm(d, axis=-1, keepdims=True)
            pos[hit] += (size[..., None] * d)[hit]
        if f.missing_frac > 0:
            m, L = f.missing_frac, int(f.missing_frames)
            p = m / (L * (1.0 - m) + m)  # burst starts per seen frame, so that the lost fraction is m
            u = self._miss_rng.random((N, n))
            for k in range(N):
                for i in range(n):
                    if self._lost_left[i] == 0 and u[k, i] < p:
                        self._lost_left[i] = L
                    if self._lost_left[i] > 0:
                        pos[k, i] = np.nan
                        self._lost_left[i] -= 1
        return Observation(obs.time_s, pos)

    def initial(self) -> Observation:
        out = self._spoil(self.inner.initial())
        self.observations.append(out)
        return out

    def apply(self, phase: Phase) -> Observation:
        out = self._spoil(self.inner.apply(phase))
        self.time_s += phase.duration_s
        self.observations.append(out)
        return out

    def write_log(self, out_dir: str | Path) -> dict[str, Path]:
        """The lab protocol's files of what this tracker reported (robots not seen in a frame: no row)."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        table = write_phase_table(Plan(phases=list(self.inner.phases), robots=self.robots), out / "phase_table.csv")
        return {"phase_table": table, "positions": write_positions(out / "positions.csv", self.robots,
                                                                   self.observations)}


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.standard_normal(3)
    return v / np.linalg.norm(v)
