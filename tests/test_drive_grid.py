"""Richer field programs: speed surfaces over (frequency, amplitude, duty) and the planner's columns over them."""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from paddlebot.cli import app
from paddlebot.control.openloop.export import phase_table, sample_field
from paddlebot.control.openloop.plan import Phase, Plan
from paddlebot.control.openloop.planner import InfeasiblePlanError, plan_motion
from paddlebot.design.evaluate import evaluate_designs
from paddlebot.design.space import DesignSpace, Drive, Search, Targets
from paddlebot.speedmap_format import (
    is_surface,
    make_speed_map,
    make_speed_surface,
    read_speed_map,
    read_speed_surface,
    stack_drive_maps,
)
from paddlebot.testing import SyntheticPoint
from paddlebot.workflows.design import run_design

EX = Path(__file__).resolve().parents[1] / "examples"
UM = 1e-6


def _two_robot_surface(with_duty: bool = False):
    """Hand-solved case on x: columns (f, B) -> speeds (um/s) of robots a, b:
    (1 Hz, 5 mT) (1, 1); (2 Hz, 5 mT) (0.5, 0.5); (1 Hz, 10 mT) (2, 0); (2 Hz, 10 mT) (0, 1).
    Targets (2, 1) mm: the 5 mT slice alone is infeasible (both robots move alike); over the grid the
    LP optimum is 1000 s of (1 Hz, 5 mT) + 500 s of (1 Hz, 10 mT) = 1500 s (dual y = (0.5, 0.5) s/um:
    y.U_k <= 1 on every column, equality on the two active ones)."""
    f = np.array([1.0, 2.0])
    a = np.array([[1.0, 0.5], [2.0, 0.0]]) * UM  # robot a: [amplitude][frequency]
    b = np.array([[1.0, 0.5], [0.0, 1.0]]) * UM
    if with_duty:  # the same numbers on a duty axis (amplitude fixed)
        return [make_speed_surface(n, f, [7e-3], [0.5, 0.3], u[:, None, :]) for n, u in (("a", a), ("b", b))]
    return [make_speed_surface(n, f, [5e-3, 10e-3], [0.5], u[None]) for n, u in (("a", a), ("b", b))]


def test_surface_reads_back_with_its_error_and_in_canonical_column_order():
    f, amps, duties = np.array([1.0, 3.0, 9.0]), np.array([5e-3, 10e-3]), np.array([0.3, 0.5])
    U = np.arange(12.0).reshape(2, 2, 3) * UM
    E = 0.01 * U + 1e-9
    da = make_speed_surface("r", f, amps, duties, U, E)
    assert is_surface(da) and not is_surface(make_speed_map("r", f, U[0, 0]))
    s = read_speed_surface(da.transpose("frequency", "duty", "amplitude"))  # any dim order reads the same
    np.testing.assert_array_equal(s.speeds_m_s, U)
    np.testing.assert_array_equal(s.errors_m_s, E)
    fc, Bc, Dc, Uc, Ec = s.columns()
    assert fc.tolist() == [1.0, 3.0, 9.0] * 4  # frequency fastest
    assert Bc.tolist() == [5e-3] * 3 + [10e-3] * 3 + [5e-3] * 3 + [10e-3] * 3
    assert Dc.tolist() == [0.3] * 6 + [0.5] * 6
    np.testing.assert_array_equal(Uc, U.ravel())
    assert s.slice_index(10e-3, 0.3) == (0, 1) and s.slice_index(8e-3, 0.3) is None
    with pytest.raises(ValueError, match="speed surface"):  # consumers of frequency maps say so
        read_speed_map(da)
    with pytest.raises(ValueError, match="distinct"):
        read_speed_surface(make_speed_surface("r", f, [5e-3, 5e-3], [0.5], U[:1]))
    # stacked from frequency maps, one per (amplitude, duty)
    rows = [[make_speed_map("r", f, U[d, a], E[d, a]) for a in range(2)] for d in range(2)]
    st = read_speed_surface(stack_drive_maps("r", amps, duties, rows))
    np.testing.assert_array_equal(st.speeds_m_s, U)
    np.testing.assert_array_equal(st.errors_m_s, E)
    # a frequency map reads as a one-slice surface whose drive is unknown (the planner's)
    one = read_speed_surface(make_speed_map("r", f, U[0, 0]))
    assert one.speeds_m_s.shape == (1, 1, 3) and np.isnan(one.amplitudes_T[0]) and one.slice_index(3e-3, 0.7) == (0, 0)


@pytest.mark.parametrize("with_duty", [False, True])
def test_planner_with_amplitude_or_duty_columns_recovers_the_hand_solved_two_robot_case(with_duty):
    maps = _two_robot_surface(with_duty)
    starts, targets = np.zeros((2, 3)), np.array([[2e-3, 0, 0], [1e-3, 0, 0]])
    one_slice = [m.isel(duty=[0], amplitude=[0]) for m in maps]
    with pytest.raises(InfeasiblePlanError):  # one amplitude (one duty): the robots cannot be separated
        plan_motion(one_slice, starts, targets, compare_with_axes=False)
    res = plan_motion(maps, starts, targets)
    assert res.total_time_s == pytest.approx(1500.0, rel=1e-9)
    got = sorted(((p.frequency_Hz, p.amplitude_T, p.duty, p.duration_s) for p in res.plan.phases), key=lambda g: -g[3])
    hi = (7e-3, 0.3) if with_duty else (10e-3, 0.5)
    lo = (7e-3, 0.5) if with_duty else (5e-3, 0.5)
    assert got == [pytest.approx((1.0, *lo, 1000.0)), pytest.approx((1.0, *hi, 500.0))]
    np.testing.assert_allclose(res.predicted_final_m, targets, atol=1e-12)
    # the plan predicts the same from the surfaces themselves (each phase reads its own slice)
    np.testing.assert_allclose(res.plan.predicted_displacements(maps), targets, atol=1e-12)
    assert res.plan.meta["drive_grid"]["duties" if with_duty else "amplitudes_T"] == ([0.3, 0.5] if with_duty
                                                                                      else [5e-3, 10e-3])
    # whole cycles: 1 Hz phases of 1000 and 500 cycles hit the targets exactly
    wc = plan_motion(maps, starts, targets, whole_cycles=True)
    assert sorted(p.n_cycles for p in wc.plan.phases) == [500, 1000]
    # a phase off the surface's grid is refused, not silently interpolated
    off = Plan(phases=[Phase(axis="x", frequency_Hz=1.0, amplitude_T=6e-3, duration_s=1.0)], robots=["a", "b"])
    with pytest.raises(ValueError, match="off the speed surface's grid"):
        off.speed_matrix(maps)


def test_surfaces_on_different_drive_grids_are_refused():
    f = np.array([1.0, 2.0])
    a = make_speed_surface("a", f, [5e-3, 10e-3], [0.5], np.ones((1, 2, 2)) * UM)
    b = make_speed_surface("b", f, [5e-3, 12e-3], [0.5], np.ones((1, 2, 2)) * UM)
    with pytest.raises(ValueError, match="different amplitude or duty grids"):
        plan_motion([a, b], np.zeros((2, 3)), np.ones((2, 3)) * 1e-3)


def test_a_phase_carries_its_duty_into_the_drive_the_export_and_the_toml():
    p = Phase(axis="+x", frequency_Hz=2.0, n_cycles=3, amplitude_T=14e-3, duty=0.3)
    assert p.drive.duty == 0.3 and p.drive.amplitude_T == 14e-3
    plan = Plan(phases=[p], robots=["r"])
    back = Plan.from_toml(plan.to_toml())
    assert back.phases[0].duty == 0.3 and back == plan
    assert phase_table(plan)[0]["duty"] == 0.3
    ds = sample_field(plan, 1000.0)
    bx = ds["Bx"].values
    assert np.mean(bx > 0) == pytest.approx(0.3, abs=2e-3)  # +B0 for 30 % of each period
    assert np.max(bx) == pytest.approx(14e-3)
    with pytest.raises(ValueError, match="no duty cycle"):
        Phase(axis="x", waveform="sine", frequency_Hz=1.0, duration_s=1.0, duty=0.3)


def _hand_solved_map(robot, freqs, field):
    """The hand-solved speeds of :func:`_two_robot_surface` as a speed-map function: robot1 = a,
    robot2 = b, the 10 mT slice above 7 mT (frequencies 1 and 2 Hz)."""
    hi = field.amplitude_T > 7e-3
    table = {("robot1", False): [1.0, 0.5], ("robot1", True): [2.0, 0.0],
             ("robot2", False): [1.0, 0.5], ("robot2", True): [0.0, 1.0]}
    return make_speed_map(robot.name, freqs, np.array(table[(robot.name, hi)]) * UM)


def _request(tmp_path: Path, extra: str) -> Path:
    cfg = (EX / "robots" / "robot1.toml").as_posix()
    cfg2 = (EX / "robots" / "robot2.toml").as_posix()
    req = tmp_path / "grid.toml"
    req.write_text(
        f'[[robots]]\nname = "A"\nconfig = "{cfg}"\nstart_mm = [0.0, 0.0, 0.0]\ntarget_mm = [2.0, 0.0, 0.0]\n'
        f'[[robots]]\nname = "B"\nconfig = "{cfg2}"\nstart_mm = [0.0, 1.0, 0.0]\ntarget_mm = [1.0, 1.0, 0.0]\n'
        f'[planner]\nwhole_cycles = true\n{extra}\n'
        '[planner.frequencies_Hz]\nmin = 1.0\nmax = 2.0\ncount = 2\nspacing = "linear"\n[export]\nsample_rate_Hz = 100.0\n')
    return req


def test_plan_request_with_an_amplitude_grid_computes_one_map_per_amplitude_and_plans_over_them(tmp_path, monkeypatch):
    import paddlebot.workflows.plan as wplan

    seen = []

    def fake(robot, freqs, field=None, **kw):
        seen.append((robot.name, field.amplitude_T, field.duty))
        return _hand_solved_map(robot, freqs, field)

    monkeypatch.setattr(wplan, "speed_map", fake)
    req = _request(tmp_path, "amplitudes_T = [10e-3, 5e-3]")
    res = CliRunner().invoke(app, ["plan", str(req), "--out", str(tmp_path / "out"), "--no-verify", "--workers", "1"])
    assert res.exit_code == 0, res.output
    assert sorted(set(seen)) == [("robot1", 5e-3, 0.5), ("robot1", 10e-3, 0.5), ("robot2", 5e-3, 0.5),
                                 ("robot2", 10e-3, 0.5)]
    plan = Plan.from_toml(tmp_path / "out" / "plan.toml")
    assert plan.total_duration_s == pytest.approx(1500.0)
    assert sorted(p.amplitude_T for p in plan.phases) == [5e-3, 10e-3]
    csv_head = (tmp_path / "out" / "speed_maps.csv").read_text().splitlines()
    assert csv_head[0].startswith("frequency_Hz,amplitude_T,duty,A_m_per_s") and len(csv_head) == 1 + 4
    assert "| amplitude (mT) | duty |" in (tmp_path / "out" / "summary.md").read_text()


@pytest.mark.parametrize("extra, words", [
    ("amplitudes_T = [5e-3, 30e-3]", ["amplitudes_T", "0.03", "max_amplitude_T"]),
    ("duties = [0.5, 0.95]", ["duties", "0.95", "[0.1, 0.9]"]),
    ('waveform = "sine"\nduties = [0.3, 0.5]', ["duties", "sine"]),
    ("amplitudes_T = [5e-3, 5e-3]", ["amplitudes_T", "distinct"]),
])
def test_a_bad_drive_grid_is_one_line_naming_the_key(tmp_path, extra, words):
    res = CliRunner().invoke(app, ["plan", str(_request(tmp_path, extra)), "--out", str(tmp_path / "o"), "--no-verify"])
    assert res.exit_code == 2, res.output
    err = [ln for ln in res.output.splitlines() if ln.startswith("error: ")]
    assert len(err) == 1 and "Traceback" not in res.output
    for w in words:
        assert w in err[0], err[0]


@dataclass
class AmplitudePoint:
    """SyntheticPoint whose speed grows with the amplitude by a power that differs between designs
    (1 + disk time constant in s), so a drive grid separates them; picklable for the sweep engine.
    ``swing_grows``: the tip's swing is proportional to the amplitude (its value at 5 mT)."""

    swing_grows: bool = False

    def __call__(self, robot, field, settings):
        out = SyntheticPoint()(robot, field, settings)
        out["mean_speed_m_s"] *= (field.amplitude_T / 7e-3) ** (1.0 + robot.disk.time_constant_s)
        if self.swing_grows:  # the stroke widens with the torque
            half = (out["tip_angle_max_deg"] - out["tip_angle_min_deg"]) / 2 * field.amplitude_T / 5e-3
            out["tip_angle_min_deg"], out["tip_angle_max_deg"] = 90.0 - half, 90.0 + half
        return out


def test_a_design_run_over_an_amplitude_grid_simulates_every_column_and_writes_surfaces(tmp_path):
    vary = {"disk.radius_m": (5e-6, 30e-6), "disk.time_constant_s": (0.01, 1.0)}
    space = DesignSpace(vary=vary, n_robots=2, targets=Targets(random_sets=3),
                        drive=Drive(frequency_min_Hz=1.0, frequency_max_Hz=10.0, frequency_count=4,
                                    amplitudes_T=[10e-3, 5e-3]),
                        search=Search(library_size=8, single_popsize=2, single_maxiter=1, refine_maxiter=0,
                                      search_sets=2, candidates=5, scatter_candidates=0))
    f, B, D = space.drive.columns()
    assert f.size == 8 and B.tolist() == [5e-3] * 4 + [10e-3] * 4 and set(D) == {0.5}
    ev = evaluate_designs(space, [{"disk.radius_m": 15e-6, "disk.time_constant_s": 0.25}], client="serial",
                          cache_dir=tmp_path / "c", point_fn=AmplitudePoint())
    # each column simulated in its own drive: the 10 mT half is (10/5)^1.25 times the 5 mT half
    np.testing.assert_allclose(ev.U[0, 4:] / ev.U[0, :4], 2.0 ** 1.25, rtol=1e-9)
    # a tip beyond the margin at 10 mT only (the base band is 5 mT, nearest amplitude_T = 7 mT): the design stays
    # valid and that 10 mT point is unusable (NaN); beyond it at the base band too: invalid
    tight = space.model_copy(update={"limits": space.limits.model_copy(update={"tip_margin_deg": 30.0})})
    ev2 = evaluate_designs(tight, [{"disk.radius_m": 15e-6, "disk.time_constant_s": 0.25}], client="serial",
                           cache_dir=tmp_path / "c2", point_fn=AmplitudePoint(swing_grows=True))
    # (the swing is widest at 1 Hz: 133 deg at 10 mT leaves the (30, 150) deg band, 81 deg at 2.2 Hz does not)
    assert ev2.valid.all() and np.isnan(ev2.U[0, 4]) and np.isfinite(ev2.U[0, :4]).all()
    assert np.isfinite(ev2.U[0, 5:]).all()
    tighter = space.model_copy(update={"limits": space.limits.model_copy(update={"tip_margin_deg": 60.0})})
    ev3 = evaluate_designs(tighter, [{"disk.radius_m": 15e-6, "disk.time_constant_s": 0.25}], client="serial",
                           cache_dir=tmp_path / "c2", point_fn=AmplitudePoint(swing_grows=True))
    assert not ev3.valid.any() and "5 mT" in ev3.reasons[0]
    s = read_speed_surface(ev.speed_map(0, "d", space.drive))
    assert s.speeds_m_s.shape == (1, 2, 4) and s.amplitudes_T.tolist() == [5e-3, 10e-3]
    res = run_design(space, tmp_path / "out", client="serial", cache_dir=tmp_path / "c", point_fn=AmplitudePoint(),
                     final_point_fn=AmplitudePoint(), verify=False)
    req = (tmp_path / "out" / "plan_request.toml").read_text()
    assert "amplitudes_T = [0.005, 0.01]" in req and "duties = [0.5]" in req
    assert (tmp_path / "out" / "speed_maps.csv").read_text().startswith("frequency_Hz,amplitude_T,duty,")
    if not np.isfinite(res["final"].U).all():  # the drive points the design's plan could not use travel with it
        assert "exclude = [[" in req
    md = (tmp_path / "out" / "design.md").read_text()
    assert "5 / 10 mT x duty 0.5" in md and "## Bound: the ideal set" in md
    env = res["envelope"]  # the bound is the paper-free sets' displacement over the envelope's fastest speed
    assert env.n_designs >= 8 and np.all(res["ideal_time_s"] > 0)
    if res["plan"]["feasible"]:
        assert {p.amplitude_T for p in res["plan"]["plan"].phases} <= {5e-3, 10e-3}
    with pytest.raises(ValueError, match="max_amplitude_T"):
        Drive(amplitudes_T=[5e-3, 30e-3])


def test_the_design_objective_turns_robots_round_with_signed_axes():
    """Robot 1 is faster than robot 2 at both columns, yet both must move 1 mm along y: infeasible
    along +y only; with the robots turned round, a s at (2, 1) um/s plus b s of -(3, 1): a = 2000,
    b = 1000 on the exact targets (the other pairs are collinear or need negative durations), and
    within the planner's band beta = 10 um / sqrt(3) per robot a + b = 3000 s - 7 beta / (1 um/s)."""
    from paddlebot.design.coset import Box, TargetSet, box_check, set_times

    U = np.array([[2.0, 3.0], [1.0, 1.0]]) * UM
    starts, targets = np.zeros((2, 3)), np.array([[0, 1e-3, 0], [0, 1e-3, 0]])
    assert np.isinf(set_times(U, [TargetSet("t", starts, targets)])[0])
    t = set_times(U, [TargetSet("t", starts, targets, signed=True)])[0]
    assert t == pytest.approx(3000.0 - 7 * 10 / np.sqrt(3), rel=1e-6)
    assert not box_check(U, Box(1e-3)).feasible and box_check(U, Box(1e-3, signed=True)).feasible
    space = DesignSpace(vary={"disk.radius_m": (5e-6, 30e-6)}, n_robots=2, targets=Targets(random_sets=2),
                        planner={"directions": "signed-axes"})
    from paddlebot.design.coset import space_box, target_sets
    assert all(ts.signed for ts in target_sets(space)) and space_box(space).signed


def test_the_ideal_set_bound_is_the_displacement_over_the_fastest_speed_and_no_plan_beats_it():
    from paddlebot.design.bound import ideal_set_time, speed_envelope
    from paddlebot.design.coset import TargetSet, set_times
    from paddlebot.design.evaluate import Evaluated

    rng = np.random.default_rng(3)
    f = np.geomspace(1, 25, 6)
    U = rng.normal(0, 1, (12, 6)) * UM
    U[0, 2] = 5 * UM  # the fastest forward speed of any design
    U[1, 4] = -4 * UM  # ... and backward
    ev = Evaluated([{}] * 12, f, U, np.zeros_like(U), np.zeros_like(U), np.zeros_like(U), [None] * 11 + ["bad"])
    env = speed_envelope(ev)
    assert env.n_designs == 11 and np.nanmax(env.forward_m_s) == 5 * UM and np.nanmax(env.backward_m_s) == 4 * UM
    e = np.array([[2e-3, -1e-3, 0.0], [1e-3, 0.0, 3e-3], [0.5e-3, -2e-3, 0.0]])
    axes = TargetSet("t", np.zeros((3, 3)), e)
    signed = TargetSet("t", np.zeros((3, 3)), e, signed=True)
    # axes only: x 2 mm at 5 um/s; y 2 mm backward at 4 um/s; z 3 mm at 5 um/s
    assert ideal_set_time(env, [axes])[0] == pytest.approx(400 + 500 + 600)
    # signed: every direction at 5 um/s
    assert ideal_set_time(env, [signed])[0] == pytest.approx(400 + 400 + 600)
    # no set of these designs plans faster than the bound (1 %: the planner's 10 um band on mm moves)
    finite = 0
    for idx in itertools.combinations(range(11), 3):
        t = set_times(U[list(idx)], [signed])[0]
        finite += int(np.isfinite(t))
        assert not t < ideal_set_time(env, [signed])[0] * (1 - 1e-2)
    assert finite > 20


def test_verification_names_a_long_phase_in_which_a_robot_never_settled():
    import xarray as xr

    from paddlebot.control.openloop.execute import Execution
    from paddlebot.control.openloop.verify import Verification

    plan = Plan(phases=[Phase(axis="x", frequency_Hz=2.0, n_cycles=5000),
                        Phase(axis="-x", frequency_Hz=25.0, n_cycles=40000, amplitude_T=20e-3, duty=0.3),
                        Phase(axis="y", frequency_Hz=1.0, n_cycles=200)], robots=["a", "b"])
    sim = np.array([[11, 40000, 200], [9, 120, 200]])  # a: every cycle of phase 1; phase 2 is short anyway
    ds = xr.Dataset({"position": (("robot", "point", "xyz"), np.zeros((2, 4, 3))),
                     "cycles_simulated": (("robot", "phase"), sim)}, attrs={"mode": "smart"})
    v = Verification(robots=["a", "b"], targets_m=np.zeros((2, 3)), predicted_m=np.zeros((2, 3)),
                     simulated_m=np.zeros((2, 3)), tolerance_m=10e-6, execution=Execution(ds), plan=plan)
    assert v.unsettled() == [(1, ["a"])]
    assert "Phase 1 (-x, 25 Hz, 20 mT, duty 0.3): a never settled" in v.verdict()
    brute = Verification(robots=["a", "b"], targets_m=np.zeros((2, 3)), predicted_m=np.zeros((2, 3)),
                         simulated_m=np.zeros((2, 3)), tolerance_m=10e-6,
                         execution=Execution(ds.assign_attrs(mode="brute")), plan=plan)
    assert brute.unsettled() == [] and "never settled" not in brute.verdict()


def test_a_drive_point_excluded_after_verification_is_unknown_on_every_map_of_that_drive():
    from paddlebot.params import Field
    from paddlebot.control.openloop.request import without_drive_points as _without

    f = np.array([1.0, 2.0, 25.0])

    def fn(cp, freqs, field=None):
        return make_speed_map("r", freqs, np.array([1.0, 2.0, 3.0]) * UM)

    wrapped = _without(fn, [(25.0, 20e-3, 0.3)], Field(amplitude_T=7e-3))
    hit = wrapped("r.toml", f, Field(amplitude_T=20e-3, duty=0.3))
    assert np.isnan(hit.values[2]) and np.isfinite(hit.values[:2]).all()
    for other in (Field(amplitude_T=20e-3, duty=0.5), Field(amplitude_T=7e-3, duty=0.3), None):
        assert np.isfinite(wrapped("r.toml", f, other).values).all()
    assert _without(fn, [], Field()) is fn


def test_a_request_excludes_drive_points_it_may_not_use(tmp_path, monkeypatch):
    """The hand-solved case without (1 Hz, 5 mT): (1 Hz, 10 mT) (2, 0) and (2 Hz, 10 mT) (0, 1) for
    1000 s each = 2000 s (dual y = (0.5, 1) s/um: (0.5, 0.5) prices at 0.75 <= 1)."""
    import paddlebot.workflows.plan as wplan

    monkeypatch.setattr(wplan, "speed_map", lambda robot, freqs, field=None, **kw: _hand_solved_map(robot, freqs, field))
    req = _request(tmp_path, "amplitudes_T = [10e-3, 5e-3]\nexclude = [[1.0, 5e-3, 0.5]]")
    res = CliRunner().invoke(app, ["plan", str(req), "--out", str(tmp_path / "out"), "--no-verify", "--workers", "1"])
    assert res.exit_code == 0, res.output
    plan = Plan.from_toml(tmp_path / "out" / "plan.toml")
    assert plan.total_duration_s == pytest.approx(2000.0)
    assert all(p.amplitude_T == 10e-3 for p in plan.phases)
    bad = CliRunner().invoke(app, ["plan", str(_request(tmp_path, "exclude = [[1.0, 5e-3]]")), "--out",
                                   str(tmp_path / "o2"), "--no-verify"])
    assert bad.exit_code == 2 and "exclude" in bad.output and "Traceback" not in bad.output
