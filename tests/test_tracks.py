"""Real camera tracks: the fault model (outliers, lost robots, common drift) and the estimator that survives it.

The wrapper's statistics run on a stub plant (no simulation); the estimator's unit tests on synthetic
frames with flat speed maps; the closed-loop trials on the coarse model of tests/test_closed_loop.py.
"""


import numpy as np
import pytest

from paddlebot.control.closedloop.controller import run_closed_loop
from paddlebot.control.closedloop.estimator import Estimator
from paddlebot.control.closedloop.montecarlo import Case, Problem, trial_plant, trial_seed
from paddlebot.control.closedloop.plant import Observation
from paddlebot.control.closedloop.tracks import SLOW_DRIFT_M_S, FaultyTracks, TrackFaults
from paddlebot.control.openloop.plan import Phase
from paddlebot.speedmap_format import make_speed_map
from test_closed_loop import TOL, problem  # noqa: F401 - problem: the module fixture (the coarse Sec 2.5 problem)

NOISE = 2e-6


# ----------------------------------------------------------------------------- the fault model
class _Stub:
    """A plant without physics: robot i moves along the phase axis at (i + 1) um/s, frames every 10 s."""

    def __init__(self, n: int = 3, seed: int = 0) -> None:
        self.robots = [f"r{i}" for i in range(n)]
        self._pos = np.zeros((n, 3))
        self._rng = np.random.default_rng(seed)
        self.t = 0.0
        self.phases: list[Phase] = []
        self.true_track = [(0.0, self._pos.copy())]
        self.marker = "inner"

    @property
    def true_positions_m(self) -> np.ndarray:
        return self._pos.copy()

    def initial(self) -> Observation:
        t = -10.0 * np.arange(9, -1, -1)
        return Observation(t, self._pos[None] + self._rng.normal(0, NOISE, (10, *self._pos.shape)))

    def apply(self, phase: Phase) -> Observation:
        t = self.t + np.arange(10.0, phase.duration_s + 1e-9, 10.0)
        speed = 1e-6 * np.arange(1, len(self.robots) + 1)
        pos = self._pos[None] + (t - self.t)[:, None, None] * speed[None, :, None] * phase.axis_vector
        self._pos = pos[-1].copy()
        self.t += phase.duration_s
        self.phases.append(phase)
        self.true_track.append((self.t, self._pos.copy()))
        return Observation(t, pos + self._rng.normal(0, NOISE, pos.shape))


def _play(plant, phases) -> list[Observation]:
    return [plant.initial()] + [plant.apply(ph) for ph in phases]


PHASES = [Phase(axis=a, frequency_Hz=1.0, n_cycles=200_000) for a in ("x", "-y", "z")]  # 60000 frames per robot


@pytest.mark.parametrize("kw, message", [
    (dict(outlier_frac=0.5), r"TrackFaults.outlier_frac = 0.5 must be in \[0, 0.5\)"),
    (dict(outlier_frac=-0.1), r"outlier_frac = -0.1 must be in \[0, 0.5\)"),
    (dict(outlier_m=0.0), r"TrackFaults.outlier_m = 0.0 must be in \(0, 1\) m"),
    (dict(missing_frac=0.7), r"TrackFaults.missing_frac = 0.7 must be in \[0, 0.5\)"),
    (dict(missing_frames=0), r"TrackFaults.missing_frames = 0 must be an integer in \[1, 10000\]"),
    (dict(missing_frames=2.5), r"missing_frames = 2.5 must be an integer"),
    (dict(drift_m_s=-1e-9), r"TrackFaults.drift_m_s = -1e-09 must be in \[0, 1e-5\) m/s"),
    (dict(drift_period_s=0.0), r"TrackFaults.drift_period_s = 0.0 must be in \(0, inf\) s"),
])
def test_track_faults_are_validated_in_one_line(kw, message):
    with pytest.raises(ValueError, match=message):
        TrackFaults(**kw)


def test_no_faults_return_the_inner_observations_bit_for_bit():
    clean, wrapped = _Stub(seed=4), FaultyTracks(_Stub(seed=4), TrackFaults(), seed=9)
    for a, b in zip(_play(clean, PHASES[:2]), _play(wrapped, PHASES[:2])):
        assert np.array_equal(a.time_s, b.time_s) and np.array_equal(a.position_m, b.position_m)
    assert np.array_equal(wrapped.true_positions_m, clean.true_positions_m)
    assert wrapped.marker == "inner" and wrapped.phases == clean.phases  # the rest is the inner plant's


def test_outliers_replace_the_stated_fraction_of_robot_frames():
    f = TrackFaults(outlier_frac=0.02, outlier_m=300e-6)
    clean, wrapped = _Stub(seed=1), FaultyTracks(_Stub(seed=1), f, seed=2)
    a = np.concatenate([o.position_m for o in _play(clean, PHASES)])
    b = np.concatenate([o.position_m for o in _play(wrapped, PHASES)])
    off = np.linalg.norm(b - a, axis=2)
    hit = off > 0
    # 180030 robot-frames: the binomial sd of the fraction is 3.3e-4; 0.0015 is 4.5 sd
    assert abs(hit.mean() - 0.02) < 0.0015
    assert off[hit].min() >= 150e-6 - 1e-12 and off[hit].max() <= 450e-6 + 1e-12  # 300 um x U(0.5, 1.5)
    # the true track is untouched by mis-detections
    assert np.array_equal(wrapped.true_positions_m, clean.true_positions_m)


def test_missing_robots_come_in_bursts_of_the_stated_length_and_fraction():
    f = TrackFaults(missing_frac=0.03, missing_frames=4)
    wrapped = FaultyTracks(_Stub(seed=1), f, seed=3)
    pos = np.concatenate([o.position_m for o in _play(wrapped, PHASES)])
    lost = np.isnan(pos)
    assert np.array_equal(lost.all(axis=2), lost.any(axis=2))  # a robot is lost whole (its row is NaN)
    lost = lost[:, :, 0]
    # ~450 bursts per robot: the fraction's sd is ~4 x sqrt(1350) / 180030 = 8e-4; 0.004 is 5 sd
    assert abs(lost.mean() - 0.03) < 0.004
    for i in range(lost.shape[1]):  # every run of lost frames is whole bursts (bursts may touch)
        edges = np.flatnonzero(np.diff(np.concatenate([[0], lost[:, i].astype(int), [0]])))
        lengths = edges[1::2] - edges[::2]
        assert np.all(lengths[:-1] % 4 == 0) and lengths.size > 300


def test_the_common_drift_moves_every_robot_and_the_truth_alike():
    f = TrackFaults(drift_m_s=SLOW_DRIFT_M_S, drift_period_s=6 * 3600.0)
    clean, wrapped = _Stub(seed=5), FaultyTracks(_Stub(seed=5), f, seed=6)
    for a, b in zip(_play(clean, PHASES), _play(wrapped, PHASES)):
        d = b.position_m - a.position_m
        np.testing.assert_allclose(d, np.broadcast_to(wrapped.drift_m(a.time_s)[:, None, :], d.shape), rtol=0, atol=1e-15)
    np.testing.assert_allclose(wrapped.true_positions_m - clean.true_positions_m,
                               np.broadcast_to(wrapped.drift_m(wrapped.time_s), (3, 3)), rtol=0, atol=1e-15)
    # the constant part has the stated speed: over whole periods the sinusoid cancels
    P = f.drift_period_s
    np.testing.assert_allclose(np.linalg.norm(wrapped.drift_m(4 * P)) / (4 * P), SLOW_DRIFT_M_S, rtol=1e-9)
    speed = np.linalg.norm(wrapped.drift_velocity_m_s(np.linspace(0, P, 200)), axis=1)
    assert speed.max() <= 1.5 * SLOW_DRIFT_M_S + 1e-18 and speed.min() >= 0.0
    assert np.array_equal(wrapped.drift_m(0.0), np.zeros(3))


# ----------------------------------------------------------------------------- the estimator
F = np.geomspace(0.3, 25.0, 12)
SPEEDS = np.array([0.4e-6, 0.9e-6, 1.4e-6])  # flat maps: the nominal speed at every frequency


def _maps(scale: float = 1.0):
    return [make_speed_map(f"r{i}", F, np.full(F.size, scale * u)) for i, u in enumerate(SPEEDS)]


def _chunk(est: Estimator, rng, t0: float, axis: str, T: float, true_speed: np.ndarray, pos: np.ndarray,
           drift_m_s: np.ndarray = np.zeros(3), spoil=None) -> tuple[float, np.ndarray]:
    """Frames every 10 s of a chunk at 1 Hz along ``axis`` (no transient); returns (t1, true end positions)."""
    ph = Phase(axis=axis, frequency_Hz=float(F[5]), n_cycles=int(T))
    t = t0 + np.arange(10.0, T + 1e-9, 10.0)
    true = pos[None] + (t - t0)[:, None, None] * (true_speed[None, :, None] * ph.axis_vector
                                                  + drift_m_s[None, None, :])
    frames = true + rng.normal(0.0, NOISE, true.shape)
    if spoil is not None:
        frames = spoil(frames)
    n = len(true_speed)
    est.update(ph.axis_vector, ph.frequency_Hz, t0, T, t, frames, np.zeros((n, t.size)), np.zeros(n))
    return t0 + T, true[-1]


def _start(est: Estimator, rng, pos: np.ndarray) -> None:
    est.initial(pos[None] + rng.normal(0, NOISE, (10, *pos.shape)))


def test_a_run_fit_with_outliers_recovers_the_speed_within_its_error_bar():
    rng = np.random.default_rng(0)
    est = Estimator(_maps(), NOISE)
    pos = np.zeros((3, 3))
    _start(est, rng, pos)
    true_speed = 1.2 * SPEEDS
    injected = []

    def spoil(frames):  # 2 % of robot-frames 150-450 um off in a random direction
        hit = rng.random(frames.shape[:2]) < 0.02
        d = rng.normal(size=frames.shape)
        d *= rng.uniform(150e-6, 450e-6, frames.shape[:2])[..., None] / np.linalg.norm(d, axis=2, keepdims=True)
        injected.append(int(hit.sum()))
        return np.where(hit[..., None], frames + d, frames)

    _, end = _chunk(est, rng, 0.0, "x", 3600.0, true_speed, pos, spoil=spoil)
    assert injected[0] >= 10  # there were some
    assert est.dropped_frames == injected[0]  # every mis-detection dropped, and nothing else
    for i, m in enumerate(est.speed):
        (_, u, var), = m.obs.values()
        assert abs(u - true_speed[i]) <= 4 * np.sqrt(var)  # within 4 sd (1e-10 m/s at 360 frames)
    assert np.max(np.abs(est.positions_m - end)) < 1.5e-6


def test_frames_without_a_robot_are_skipped_and_a_robot_lost_for_a_whole_chunk_is_predicted():
    rng = np.random.default_rng(1)
    est = Estimator(_maps(), NOISE)
    pos = np.zeros((3, 3))
    _start(est, rng, pos)

    def lose(frames):  # robot 0 lost in a third of the frames, robot 1 in every other one
        frames = frames.copy()
        frames[::3, 0] = np.nan
        frames[::2, 1] = np.nan
        return frames

    t, pos = _chunk(est, rng, 0.0, "x", 1800.0, SPEEDS, pos, spoil=lose)
    assert est.missing_frames == 60 + 90
    assert np.all(np.isfinite(est.positions_m)) and np.max(np.abs(est.positions_m - pos)) < 1.5e-6
    sd_before = est.position_sd_m[2, 1]

    def gone(frames):  # robot 2 not seen at all
        frames = frames.copy()
        frames[:, 2] = np.nan
        return frames

    t, pos = _chunk(est, rng, t, "y", 600.0, SPEEDS, pos, spoil=gone)
    # it moved as predicted (its speed along y: the map, here exact), with a larger sd than before
    assert abs(est.positions_m[2, 1] - pos[2, 1]) < 3 * est.position_sd_m[2, 1]
    assert est.position_sd_m[2, 1] > sd_before
    assert np.max(np.abs(est.positions_m[:2] - pos[:2])) < 1.5e-6


def test_a_common_drift_is_learned_from_runs_along_different_axes():
    rng = np.random.default_rng(2)
    v = np.array([0.02e-6, -0.015e-6, 0.01e-6])  # m/s: a slow drift, 36-72 um an hour
    est = Estimator(_maps(0.8), NOISE)  # the maps 20 % off: the speeds are learned too
    pos = np.zeros((3, 3))
    _start(est, rng, pos)
    t = 0.0
    for axis in ("x", "-y", "z", "-x"):
        t, pos = _chunk(est, rng, t, axis, 3600.0, SPEEDS, pos, drift_m_s=v)
    for c in range(3):
        m, var = est.drift.velocity(c, t - 3600.0, t)
        # each coordinate is off the axis in two or three hours of frames: the common slope of 3 robots
        # x 360 frames x 2 um is known to ~2e-11 m/s; 2e-10 m/s (1 % of the drift) leaves room
        assert abs(m - v[c]) < 2e-10
    # each run's speed is its slope less the drift along its axis (the first run's learned afterwards,
    # from the y and z runs' frames off the x axis): within 1e-9 m/s (0.25 % of the slowest robot)
    for i, m in enumerate(est.speed):
        for (_, u, _) in m.obs.values():
            assert abs(u - SPEEDS[i]) < 1e-9
    assert np.max(np.abs(est.positions_m - pos)) < 1.5e-6
    # the prediction of the next hour's drift is the drift, and the positions follow it
    d, sd = est.drift_m(3600.0)
    np.testing.assert_allclose(d, 3600.0 * v, rtol=0, atol=1e-6)


# ----------------------------------------------------------------------------- closed loop
def _trial(pb: Problem, faults: TrackFaults | None, k: int):
    plant = trial_plant(pb, Case("15 %", 0.15, faults=faults), trial_seed(0, 0, k))
    res = run_closed_loop(plant, pb.robots, pb.maps, pb.targets_m, pb.controller, solver=pb.solver)
    return res, plant


@pytest.mark.parametrize("k", [0, 1])
def test_the_loop_on_faulty_tracks_ends_within_the_tolerance_in_the_clean_time(problem, k):  # noqa: F811 - the fixture
    clean, _ = _trial(problem, None, k)
    faulty, plant = _trial(problem, TrackFaults.typical(), k)
    # 2 % outliers 300 um off, 2 % of frames lost in bursts of 3, a 2 nm/s drift varying over 6 h
    # (7 um an hour; it carries the robots 0.3-0.9 mm over the session): every robot ends within the
    # tolerance (true errors, the drift included) ...
    assert faulty.converged and np.all(faulty.true_errors_m() <= TOL)
    assert np.linalg.norm(plant.drift_m(plant.time_s)) > 0.3e-3
    # ... in at most 1.1 x the time of the same trial (true robots, noise) on clean tracks
    assert faulty.total_time_s <= 1.1 * clean.total_time_s
    assert clean.converged and np.all(clean.true_errors_m() <= TOL)
    assert faulty.estimator.dropped_frames > 0 and faulty.estimator.missing_frames > 0
