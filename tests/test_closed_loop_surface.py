"""The closed loop on the whole drive (frequency x amplitude x duty): the surface estimator, the nominal
plan of `control` and `lab` against `plan`'s, and a seeded trial on a small surface request."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from paddlebot.configfiles import load_robot
from paddlebot.control.closedloop.controller import run_closed_loop
from paddlebot.control.closedloop.plant import Observation
from paddlebot.control.closedloop.problem import Case, problem_from_request, trial_plant
from paddlebot.control.closedloop.speedmodel import SpeedModel
from paddlebot.control.openloop.request import run_plan_request
from paddlebot.lab.serve import build_lab
from paddlebot.params import SolverSettings
from paddlebot.speedmap_format import make_speed_map, make_speed_surface
from paddlebot.studies.speedmap import speed_map

EX = Path(__file__).resolve().parents[1] / "examples" / "robots"
COARSE = SolverSettings(accuracy="fixed", segments=16, steps_per_stroke=16)


# ----------------------------------------------------------------------------- the estimator
def _speed(lf: np.ndarray, lb: np.ndarray, duty: np.ndarray) -> np.ndarray:
    """A smooth synthetic speed (m/s) of ln f, ln(B / 7 mT) and duty, with a zero crossing."""
    return 1e-6 * (1.0 + 0.6 * lb) * (np.sin(1.3 * lf - 0.4) + 0.3 + 0.8 * (duty - 0.5) * np.cos(lf))


F = np.geomspace(0.5, 20.0, 16)
AMPS = np.array([7e-3, 12e-3, 20e-3])
DUTIES = np.array([0.3, 0.5])


def _surface(scale: float = 0.0, f_shift: float = 0.0, b_shift: float = 0.0) -> np.ndarray:
    """(duty, amplitude, frequency) speeds of a robot whose error is a speed scale, a shift of its time
    scales (f -> f (1 + f_shift)) and of its torque (B -> B (1 + b_shift)), the same on every slice."""
    d, b, f = np.meshgrid(DUTIES, AMPS, F, indexing="ij")
    return (1 + scale) * _speed(np.log(f * (1 + f_shift)), np.log(b * (1 + b_shift) / 7e-3), d)


def _learned(observed_slices: list[int], noise_rel: float = 0.01, seed: int = 0) -> tuple[SpeedModel, np.ndarray]:
    """The model after noisy measurements at 5 frequencies of each observed slice, and the true surface
    (slices flattened duty-major, as SpeedModel.slices)."""
    nominal = make_speed_surface("r", F, AMPS, DUTIES, _surface())
    true = _surface(0.08, 0.12, 0.1).reshape(len(DUTIES) * len(AMPS), F.size)
    model = SpeedModel(nominal)
    rng = np.random.default_rng(seed)
    for s in observed_slices:
        for k in (1, 4, 8, 11, 14):
            sd = noise_rel * (abs(true[s, k]) + 0.05e-6)
            model.set_observation((s, k), F[k], true[s, k] + rng.normal(0.0, sd), sd**2, model.slices[s])
    return model, true


def test_the_surface_estimator_recovers_a_known_scatter_within_its_error_bars():
    """A robot 8 % faster, its time scales 12 % and its torque 10 % off on every slice, measured to 1 %
    at 5 of 16 frequencies on 5 of 6 slices: on every grid point of those slices the learned speed
    lies within 3 sd of the truth (a Gaussian posterior misses 3 sd at 0.3 % of points), and its
    error is a small fraction of the nominal's."""
    model, true = _learned([0, 1, 2, 3, 4])
    mean, sd = model.grid()
    played = slice(0, 5)
    z = np.abs(mean[played] - true[played]) / sd[played]
    assert np.max(z) < 3.0, np.max(z)
    err, nominal_err = (np.sqrt(np.mean((x[played] - true[played]) ** 2)) for x in (mean, model.u_nom_s))
    assert err < 0.15 * nominal_err, (err, nominal_err)


def test_a_slice_never_played_is_predicted_from_the_shared_part():
    """The slice (20 mT, 50 %) is never measured: the corrections shared by every slice carry the
    other slices' measurements to it, so its prediction is within 3 sd of the truth everywhere, much
    closer than the nominal, and its sd shrinks below the prior's."""
    model, true = _learned([0, 1, 2, 3, 4])
    unplayed = 5
    assert model.slices[unplayed] == (20e-3, 0.5)
    mean, sd = model.grid()
    prior = SpeedModel(make_speed_surface("r", F, AMPS, DUTIES, _surface())).grid()[1]
    z = np.abs(mean[unplayed] - true[unplayed]) / sd[unplayed]
    assert np.max(z) < 3.0, np.max(z)
    err = np.sqrt(np.mean((mean[unplayed] - true[unplayed]) ** 2))
    nominal_err = np.sqrt(np.mean((model.u_nom_s[unplayed] - true[unplayed]) ** 2))
    assert err < 0.35 * nominal_err, (err, nominal_err)
    assert np.all(sd[unplayed] < 0.7 * prior[unplayed])


def test_a_frequency_map_is_one_slice_of_the_same_model():
    """A frequency map and the one-slice surface of the same speeds give the same posterior, bit for bit."""
    u = _surface()[1, 0]
    a = SpeedModel(make_speed_map("r", F, u))
    b = SpeedModel(make_speed_surface("r", F, [7e-3], [0.5], u[None, None, :]))
    for m in (a, b):
        m.set_observation(0, F[3], 1.1 * u[3], 1e-16, (7e-3, 0.5))
        m.set_observation(1, F[9], 0.9 * u[9], 1e-16, (7e-3, 0.5))
    np.testing.assert_array_equal(a.grid()[0], b.grid()[0])
    np.testing.assert_array_equal(a.grid()[1], b.grid()[1])


# ----------------------------------------------------------------------------- plan = control = lab
def _request(tmp: Path, extra: str = "") -> Path:
    p = tmp / "surface.toml"
    p.write_text(
        f'[[robots]]\nname = "A"\nconfig = "{EX.as_posix()}/robot1.toml"\nstart_mm = [0.0, 0.0, 0.0]\ntarget_mm = [0.12, 0.05, 0.0]\n'
        f'[[robots]]\nname = "B"\nconfig = "{EX.as_posix()}/robot3.toml"\nstart_mm = [1.0, 0.0, 0.0]\ntarget_mm = [1.04, 0.1, 0.0]\n'
        '[planner]\ndirections = "signed-axes"\nwhole_cycles = true\nposition_tol_m = 10e-6\nmax_phases = 3\n'
        f'amplitudes_T = [7e-3, 20e-3]\nduties = [0.3, 0.5]\n{extra}'
        '[planner.frequencies_Hz]\nmin = 1.0\nmax = 20.0\ncount = 4\n')
    return p


def _synthetic_fn(config: Path, f: np.ndarray, field=None):
    """Two different robots' speeds at any drive (m/s): cheap, no simulation."""
    k = 1.0 if "robot1" in str(config) else -0.7
    lf, lb = np.log(f), np.log(field.amplitude_T / 7e-3)
    u = 1e-6 * (1 + 0.5 * lb) * (np.sin(lf + k) + 0.4 * k + (field.duty - 0.5) * (1 + k) * np.cos(2 * lf))
    return make_speed_map(load_robot(config).name, f, u)


class _AtRest:
    """A plant that only shows the robots at rest at their starts (the first plan needs no more)."""

    def __init__(self, names, starts_m):
        self.robots, self.starts = list(names), np.asarray(starts_m)

    def initial(self) -> Observation:
        return Observation(np.array([0.0]), self.starts[None].copy())

    def apply(self, phase):  # pragma: no cover - max_steps = 0: never played
        raise AssertionError("nothing is played")


def _phases(plan) -> list[tuple]:
    return [(p.label, p.frequency_Hz, p.amplitude_T, p.duty, p.n_cycles) for p in plan.phases]


def _first_plan(pb) -> list[tuple]:
    res = run_closed_loop(_AtRest(pb.names, pb.starts_m), pb.robots, pb.maps, pb.targets_m,
                          replace(pb.controller, max_steps=0, noise_m=1e-9))
    return _phases(res.first_plan.plan)


@pytest.mark.parametrize("extra", ["", "exclude = [[2.71441761659491, 20e-3, 0.3]]\n"], ids=["grid", "with exclude"])
def test_control_and_lab_play_the_plan_that_plan_makes(tmp_path, extra):
    """`paddlebot plan`'s plan of a surface request (2 robots, 4 frequencies x 2 amplitudes x 2 duties),
    the closed loop's nominal plan (`control`) and the lab session's first plan: the same phases
    (axis, frequency, amplitude, duty, cycles), on drives other than amplitude_T at 50 %; an excluded
    drive point in none of them."""
    req = _request(tmp_path, extra)
    planned = _phases(run_plan_request(req, tmp_path / "plan", _synthetic_fn)["plan"])
    pb = problem_from_request(req, _synthetic_fn, 10e-3, 0)
    lab = build_lab(req, tmp_path / "log", speed_map_fn=_synthetic_fn)
    assert _phases(pb.nominal_plan.plan) == planned
    assert _first_plan(pb) == planned
    assert _phases(lab.session.problem.nominal_plan.plan) == planned
    assert _first_plan(lab.session.problem) == planned
    assert any((b, d) != (7e-3, 0.5) for _, _, b, d, _ in planned), planned  # the surface's drives, not amplitude_T's
    if extra:
        assert not any(abs(f - 2.71441761659491) < 1e-9 and b == 20e-3 and d == 0.3 for _, f, b, d, _ in planned)
    lab.session.close()


# ----------------------------------------------------------------------------- a trial
def test_a_seeded_trial_on_a_surface_request_ends_within_the_tolerance(tmp_path):
    """Robots 20 % off their model (seeded), 2 um tracker noise: the closed loop on the speed surfaces
    ends with every robot within the 10 um tolerance (true errors), playing more than one drive (seeds 1-3
    all converge: docs/closed_loop.md, Surface requests; seed 3 is the quickest, ~10 s)."""
    req = _request(tmp_path)
    fn = lambda cp, f, field=None: speed_map(load_robot(cp), f, field=field, settings=COARSE,  # noqa: E731
                                             client="serial", cache_dir=tmp_path / "cache")
    pb = problem_from_request(req, fn, 10e-3, 0)
    pb.solver = COARSE
    plant = trial_plant(pb, Case("scatter 20 %", 0.2), seed=3)
    res = run_closed_loop(plant, pb.robots, pb.maps, pb.targets_m, pb.controller, solver=COARSE)
    assert res.status == "converged", res.status
    assert np.all(res.true_errors_m() <= pb.controller.tolerance_m), res.true_errors_m()
    drives = {(float(b), float(d)) for b, d in zip(res.dataset.amplitude.values, res.dataset.duty.values)}
    assert len(drives) > 1, drives


# ----------------------------------------------------------------------------- the lab's payload
def test_a_simulated_lab_session_on_a_surface_request_shows_the_drive(tmp_path):
    """A simulated session of the surface request (seed 3, as the trial above) converges; its dashboard
    payload follows the speed maps' contract: the grid's frequencies, one slice per (amplitude, duty),
    nominal and learned speeds [robot][slice][frequency], measurements tagged with their slice; every
    phase it commanded carries its amplitude and duty."""
    from paddlebot.control.closedloop.plant import read_phase_table
    from paddlebot.lab.serve import SimulationOptions

    req = _request(tmp_path)
    fn = lambda cp, f, field=None: speed_map(load_robot(cp), f, field=field, settings=COARSE,  # noqa: E731
                                             client="serial", cache_dir=tmp_path / "cache")
    pb = problem_from_request(req, fn, 10e-3, 0)
    pb.solver = COARSE
    lab = build_lab(req, tmp_path / "log", problem=pb,
                    simulate=SimulationOptions(scatter=0.2, noise_m=2e-6, frame_rate_Hz=0.1, seed=3, speedup=0))
    lab.start()
    assert lab.session.wait(120), lab.session.state()
    assert lab.session.state()["status"] == "converged"
    maps = lab.session.dashboard()["maps"]
    assert maps["frequency_Hz"] == pytest.approx(np.geomspace(1.0, 20.0, 4).tolist())
    assert [(s["amplitude_T"], s["duty"], s["label"]) for s in maps["slices"]] == [
        (7e-3, 0.3, "7 mT, 30 %"), (20e-3, 0.3, "20 mT, 30 %"), (7e-3, 0.5, "7 mT, 50 %"), (20e-3, 0.5, "20 mT, 50 %")]
    for key in ("nominal_m_s", "nominal_sd_m_s"):
        assert np.shape(maps[key]) == (2, 4, 4)
    np.testing.assert_allclose(np.array(maps["nominal_m_s"], float)[1, 3], pb.maps[1].sel(amplitude=20e-3, duty=0.5).values)
    assert len(maps["learned"]) == 2 and all(np.shape(m["mean"]) == np.shape(m["sd"]) == (4, 4) for m in maps["learned"])
    played = read_phase_table(tmp_path / "log" / "phase_table.csv")
    drives = [(p.amplitude_T, p.duty) for p in played]
    for meas in maps["measured"]:
        assert meas and all(len(row) == 4 and maps["slices"][row[3]]["amplitude_T"] in (7e-3, 20e-3) for row in meas)
        assert {(maps["slices"][row[3]]["amplitude_T"], maps["slices"][row[3]]["duty"]) for row in meas} <= set(drives)
    lab.session.close()


def test_a_frequency_request_is_one_slice_on_the_dashboard():
    """A frequency-only problem's payload: one slice at its amplitude and 50 % duty, [robot][1][frequency]."""
    from paddlebot.control.closedloop.problem import Problem
    from paddlebot.lab.session import _nominal_maps

    maps = [make_speed_map(n, F, _surface()[1, 0] * k) for n, k in (("a", 1.0), ("b", -0.5))]
    pb = Problem([], maps, np.zeros((2, 3)), np.zeros((2, 3)))
    out = _nominal_maps(pb)
    assert out["slices"] == [{"amplitude_T": 7e-3, "duty": 0.5, "label": "7 mT, 50 %"}]
    assert np.shape(out["nominal_m_s"]) == (2, 1, F.size)


def test_paddlebot_control_runs_a_surface_request(tmp_path, monkeypatch):
    """`paddlebot control`'s run (the Monte Carlo, the oracle on the true surfaces, the figures and
    control.md) on the surface request: one trial at 20 % scatter, every robot within the tolerance and
    the oracle's time finite."""
    import paddlebot.workflows.closed_loop as wcl

    make = wcl.problem_from_request

    def coarse(*a, **k):
        pb = make(*a, **k)
        pb.solver = COARSE
        return pb

    monkeypatch.setattr(wcl, "problem_from_request", coarse)
    fn = lambda cp, f, field=None: speed_map(load_robot(cp), f, field=field, settings=COARSE,  # noqa: E731
                                             client="serial", cache_dir=tmp_path / "cache")
    res = wcl.run_control_request(_request(tmp_path), tmp_path / "out", fn, cases=[Case("scatter 20 %", 0.2)], trials=1,
                                  seed=2, oracle_frequencies=50)
    ds = res["dataset"]
    assert np.all(ds.closed_error.values <= 10e-6), ds.closed_error.values
    assert np.isfinite(ds.oracle_time.values).all() and ds.oracle_time.values[0, 0] > 0
    assert (tmp_path / "out" / "speed_maps_learned.png").is_file() and (tmp_path / "out" / "control.md").is_file()


# ----------------------------------------------------------------------------- the unsettled-drive rule
def test_a_run_whose_robot_never_settles_is_evidence_not_a_speed():
    """A chunk in which the nominal twin never settled (for robot 0): its frames still place the robot,
    but give no speed observation; the other robot's chunk measures its speed. A run of >= 1000 cycles
    that simulated every cycle without reaching an orbit is what the twin calls unsettled."""
    from paddlebot.control.closedloop.estimator import Estimator
    from paddlebot.control.closedloop.twin import never_settled
    from paddlebot.control.openloop.execute import PhaseRun

    maps = [make_speed_map(n, F, _surface()[1, 0] * k) for n, k in (("a", 1.0), ("b", 1.5))]
    est = Estimator(maps, 1e-6)
    est.initial(np.zeros((10, 2, 3)))
    t = np.arange(1, 31) * 30.0
    u = np.array([1e-6, 1.5e-6])
    frames = np.zeros((t.size, 2, 3))
    frames[:, :, 0] = t[:, None] * u[None, :]
    zero = np.zeros((2, t.size))
    est.update(np.array([1.0, 0.0, 0.0]), 5.0, 0.0, 900.0, t, frames, zero, np.zeros(2), drive=(7e-3, 0.5),
               unsettled=[True, False])
    assert not est.speed[0].obs and len(est.speed[1].obs) == 1
    np.testing.assert_allclose(est.positions_m[:, 0], 900.0 * u, atol=1e-6)
    run = lambda n, sim, orbit: PhaseRun(y=np.zeros(3), displacement_m=0.0, cycles_simulated=sim, n_cycles=n,  # noqa: E731
                                         cycle_m=np.zeros(sim), orbit_m=0.0, on_orbit=orbit)
    assert never_settled(run(2000, 2000, False))
    assert not never_settled(run(2000, 300, True)) and not never_settled(run(500, 500, False))


def test_a_drive_point_the_loop_leaves_out_is_unknown_on_the_learned_surface():
    from paddlebot.control.closedloop.controller import _without

    m = make_speed_surface("r", F, AMPS, DUTIES, _surface())
    out = _without(m, {(float(F[3]), 12e-3, 0.3)})
    assert np.isnan(out.sel(amplitude=12e-3, duty=0.3).values[3])
    assert np.count_nonzero(np.isnan(out.values)) == 1
