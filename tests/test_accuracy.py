"""The controlled mean speed (solver.accuracy): its error estimate against finer references, the
tolerance it meets, and what it says when it cannot."""

import json
import math
import warnings

import numpy as np
import pytest
from test_fuzz import _design

from paddlebot.configfiles import load_robot
from paddlebot.params import ConfigError, Field, Robot, SolverSettings
from paddlebot.physics import geometry, packing
from paddlebot.simulation import SimulationError, steady_state
from paddlebot.solver.accuracy import (
    SCREENING_RTOL,
    STEP_ORDER,
    reference_displacement,
    solve_controlled,
    step_error,
    transfer_matrix,
)

ROBOTS = "examples/robots/"


def _tolerance(settings: SolverSettings, speed: float) -> float:
    return max(settings.accuracy_atol_m_s, settings.accuracy_rtol * abs(speed))


def _against_reference(robot, field, settings=None):
    """(controlled speed, its estimate, true error against the reference, tolerance), m/s."""
    settings = settings or SolverSettings()
    c = solve_controlled(robot, field, settings)
    f = field.frequency_Hz
    ref = reference_displacement(robot, field, settings, c) * f
    return c.displacement_m * f, c.error_m * f, abs(c.displacement_m * f - ref), _tolerance(settings, ref)


@pytest.mark.parametrize("name, f", [("robot1", 0.7), ("robot1", 25.0), ("robot2", 13.3)])
def test_the_estimate_brackets_the_true_error(name, f):
    """Low frequency (the step error dominates), high frequency (the mesh error: the finest mesh
    alone is 40 % off at 25 Hz), two robots. The reference is two meshes and two step doublings
    finer; the estimate must cover the true error and meet the tolerance (seen: true/tol 0.01-0.2,
    estimate/tol 0.1-0.9)."""
    robot, field = load_robot(ROBOTS + f"{name}.toml"), Field(frequency_Hz=f)
    speed, est, err, tol = _against_reference(robot, field)
    assert err <= est <= tol, (speed, est, err, tol)
    # it can fail: one resolution (the finest mesh and steps the control used) is not within it at 25 Hz
    if f == 25.0:
        fine = steady_state(robot, field, SolverSettings(accuracy="fixed")).mean_speed_m_s
        assert abs(fine - (-speed)) > 10 * tol


def test_the_tolerance_is_met_on_random_designs():
    """Two designs of the fuzz test's distribution (0.3-3x the default in eight parameters)."""
    rng = np.random.default_rng(15)  # -1.13 um/s at 1.36 Hz and -2.44 um/s at 0.38 Hz: true error 0.32, 0.04 tol
    checked = 0
    while checked < 2:
        try:
            robot, field = _design(rng)
        except ConfigError:
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            speed, est, err, tol = _against_reference(robot, field)
        assert err <= tol and est <= tol, (robot, field, speed, est, err, tol)
        checked += 1


def test_a_tighter_tolerance_gives_a_smaller_estimate_and_an_agreeing_speed():
    loose = steady_state(Robot(), Field(frequency_Hz=5.0))
    tight = steady_state(Robot(), Field(frequency_Hz=5.0), SolverSettings(accuracy_rtol=1e-4, accuracy_atol_m_s=1e-11))
    assert tight.mean_speed_error_m_s <= max(1e-11, 1e-4 * abs(tight.mean_speed_m_s)) < loose.mean_speed_error_m_s
    assert abs(tight.mean_speed_m_s - loose.mean_speed_m_s) <= loose.mean_speed_error_m_s + tight.mean_speed_error_m_s
    assert (tight.segments, tight.steps_per_stroke) > (loose.segments, loose.steps_per_stroke)


def test_a_tolerance_out_of_reach_raises_and_says_what_it_reached():
    s = SolverSettings(accuracy_rtol=1e-7, accuracy_atol_m_s=1e-15, max_segments=96, max_steps_per_stroke=64)
    with pytest.raises(SimulationError, match=r"speed error estimate .* um/s \(mesh .*, steps .*\) > tolerance .* at 96 "
                                              r"links and 64 steps per stroke .* raise solver.max_segments"):
        steady_state(load_robot(ROBOTS + "robot1.toml"), Field(frequency_Hz=13.3), s)


def test_the_summary_carries_the_estimate_and_the_resolution_and_stays_json():
    ctl = steady_state(Robot(), Field())
    fixed = steady_state(Robot(), Field(), SolverSettings(accuracy="fixed"))
    d = ctl.as_dict()
    assert 0.0 < d["mean_speed_error_m_s"] <= _tolerance(SolverSettings(), ctl.mean_speed_m_s)
    # the finest mesh and step count the control reached: 6/12/24 links, one step doubling (m6)
    assert (d["segments"], d["steps_per_stroke"]) == (24, 64)
    assert json.loads(json.dumps(d)) == d
    assert math.isnan(fixed.mean_speed_error_m_s) and fixed.segments == 48
    assert SolverSettings(accuracy="fixed").model_dump()["accuracy"] == "fixed"


def test_a_level_starts_from_the_coarser_orbit_interpolated_along_the_arc():
    """transfer_matrix carries link angles between nested zoned meshes: linear in arc length
    between the clamp and the midpoints, extrapolated past the last one, so a uniformly curved
    cilium (alpha linear in s) maps exactly; the disk angle is copied."""
    robot = load_robot(ROBOTS + "robot3.toml")
    b, m = packing.resolved_zones(robot, 1.0, 7e-3, 12)
    P_c, P_f = packing.pack(robot, b + m, m), packing.pack(robot, 2 * (b + m), 2 * m)
    a0, kappa = P_c[packing.I_ALPHA0], -2.0 / robot.cilium.length_m

    def arc(P):
        s = geometry.joint_positions(P)
        return np.concatenate([a0 + kappa * 0.5 * (s[1:] + s[:-1]), [0.7]])

    T, c = transfer_matrix(P_c, P_f)
    np.testing.assert_allclose(T @ arc(P_c) + c * a0, arc(P_f), rtol=0, atol=1e-14)


def test_the_step_estimate_uses_the_observed_halving_ratio_capped_at_the_method_order():
    """d(M) = D + c M^-p: with M and M/2 only, half the change (exact for p = log2 3, conservative
    above); with M/4 too, the observed ratio 2^p, exact for 1.6 <= p <= 3; a pre-asymptotic M/4
    (ratio 30) is capped at 2^3, so the estimate stays >= the error of an order-3 tail; a step error
    that does not shrink (ratio 1) is taken as four times the change."""
    D, c = 1.0, 5.0
    for p in (math.log2(3.0), 2.0, 3.0):
        d = {m: D + c * m**-p for m in (16, 32, 64)}
        two = step_error({32: d[32], 16: d[16]}, 32)
        assert two == pytest.approx(0.5 * abs(d[32] - d[16]), rel=1e-12) and two >= abs(d[32] - D) * (1 - 1e-12)
        assert step_error(d, 64) == pytest.approx(abs(d[64] - D), rel=1e-9)
    assert STEP_ORDER == 3
    d = {16: D + 30 * 8e-4, 32: D + 8e-4 + 1e-4, 64: D + 1e-4}  # 30x then 8x-like: capped at 8
    assert step_error(d, 64) == pytest.approx(8e-4 / 7, rel=1e-12)
    assert step_error({16: D, 32: D + 1e-4, 64: D}, 64) == pytest.approx(4e-4, rel=1e-12)


def _synthetic_levels(monkeypatch, d_of, fail=lambda n, m: False):
    """Replace every level's solve by d_of(links, steps) (m per period); ``fail`` marks the levels
    that find no steady state. Returns the (links, steps) solved, in order."""
    from types import SimpleNamespace

    from paddlebot.solver import accuracy

    solved = []

    def solve(self, k, s):
        n, m = s.segments, s.steps_per_stroke
        solved.append((n, m))
        if fail(n, m):
            raise SimulationError(f"no periodic steady state on {n} links at {m} steps")
        system = SimpleNamespace(n=n, settings=s, periods_integrated=4)
        return system, SimpleNamespace(displacement_m=d_of(n, m))

    monkeypatch.setattr(accuracy._Levels, "_solve", solve)
    return solved


def test_a_middle_mesh_without_its_quarter_step_solve_observes_its_ratio_before_doubling(monkeypatch):
    """d(M) = D + B / M^3 on every mesh: no mesh error, a step error of order 3. Started at 64
    steps, the middle mesh has 32 and 64 only, so the assumed ratio 3 gives half the change, 2 tol;
    its solve at 16 steps shows the ratio 8 (change / 7 = 0.57 tol), within the tolerance: the speed
    stops at 64 steps, where it used to double to 128 (a step doubling costs ~10x that solve)."""
    from paddlebot.solver.accuracy import _Levels

    D = 1e-6
    settings = SolverSettings(steps_per_stroke=64)
    tol = settings.accuracy_rtol * D  # the speed is far above the absolute tolerance
    change = 4.0 * tol  # the middle mesh's change 32 -> 64 steps
    B = change / (1 / 32**3 - 1 / 64**3)
    solved = _synthetic_levels(monkeypatch, lambda n, m: D + B / m**3)
    c = solve_controlled(Robot(), Field(), settings)
    n_mid = _Levels(Robot(), Field(), settings).segments(1)
    assert c.steps_per_stroke == 64 and (n_mid, 16) in solved and all(m <= 64 for _, m in solved)
    assert c.step_error_m == pytest.approx(change / 7, rel=1e-9) and c.step_error_m < tol < change / 2
    assert c.space_error_m == pytest.approx(0.0, abs=1e-9 * D)
    assert c.displacement_m == pytest.approx(D + B / 64**3, rel=1e-12)


def test_a_half_step_solve_without_a_steady_state_doubles_the_steps(monkeypatch):
    """Seen at 27 Hz: 16 steps per stroke are too coarse for the middle mesh to find an orbit, and
    the march fallback spent 2000 periods to fail. The half-step solve is capped like a coarse
    mesh; without it the steps double (32 -> 64, whose half is the solved 32), and with no room to
    double the error says which solve failed and what to raise."""
    D = 1e-6
    solved = _synthetic_levels(monkeypatch, lambda n, m: D + 1e-3 * D / n**2, fail=lambda n, m: m == 16)
    c = solve_controlled(Robot(), Field(), SolverSettings())
    assert c.steps_per_stroke == 64 and c.error_m <= 1e-3 * D
    assert sorted({m for _, m in solved}) == [16, 32, 64]
    _synthetic_levels(monkeypatch, lambda n, m: D, fail=lambda n, m: m == 16)
    with pytest.raises(SimulationError, match=r"half-step solve.*max_steps_per_stroke = 32"):
        solve_controlled(Robot(), Field(), SolverSettings(max_steps_per_stroke=32))


# --- solver.accuracy = "screening" (docs/model.md, *Screening*) ---

SCREENING = SolverSettings(accuracy="screening")


@pytest.mark.parametrize("name", ["default", "robot1", "robot2", "robot3"])
def test_screening_speeds_agree_with_controlled_within_their_estimate_and_cost_less(name):
    """The example robots at 0.5-20 Hz: the screening speed is within max(atol, 1e-2 |U|) of the
    controlled one (seen: 0.01-0.14 of it), its estimate covers the difference (seen: 2-50x it; the
    controlled speed's own error is <= 1e-3 |U|) and stays within the tolerance, at fewer link-steps
    (seen: 0.35-0.9x)."""
    robot = load_robot(ROBOTS + f"{name}.toml")
    for f in (0.5, 2.0, 8.0, 20.0):
        field = Field(frequency_Hz=f)
        scr, ctl = solve_controlled(robot, field, SCREENING), solve_controlled(robot, field, SolverSettings())
        u_scr, u_ctl, est = scr.displacement_m * f, ctl.displacement_m * f, scr.error_m * f
        tol = max(SCREENING.accuracy_atol_m_s, SCREENING_RTOL * abs(u_ctl))
        assert abs(u_scr - u_ctl) <= tol, (name, f, u_scr, u_ctl, tol)
        assert abs(u_scr - u_ctl) <= est <= max(SCREENING.accuracy_atol_m_s, SCREENING_RTOL * abs(u_scr)), (name, f, est)
        assert scr.link_steps < ctl.link_steps, (name, f, scr.link_steps, ctl.link_steps)


def test_screening_starts_on_the_two_coarsest_meshes_at_half_the_steps():
    """The default robot at 0.7 Hz: 6 and 12 links at 16 steps per stroke (and the 12-link mesh at 8
    for the step part) before anything is refined; the tolerance is 1e-2 even though accuracy_rtol
    is the controlled 1e-3, and a looser accuracy_rtol is kept."""
    c = solve_controlled(Robot(), Field(), SCREENING)
    assert [(n, m) for n, m, _ in c.levels][:3] == [(6, 16), (12, 16), (12, 8)]
    assert 1e-3 * abs(c.displacement_m) < c.error_m <= SCREENING_RTOL * abs(c.displacement_m)  # not the 1e-3
    loose = solve_controlled(Robot(), Field(), SCREENING.model_copy(update={"accuracy_rtol": 0.05}))
    assert loose.error_m <= 0.05 * abs(loose.displacement_m) and loose.link_steps <= c.link_steps


def test_screening_through_steady_state_and_a_speed_map(tmp_path):
    """End to end on robot 1: steady_state reports the screening speed and estimate (as controlled
    does), and speed_map stores them under its own cache key."""
    from paddlebot.studies.speedmap import speed_map, speed_map_key

    robot = load_robot(ROBOTS + "robot1.toml")
    st = steady_state(robot, Field(frequency_Hz=2.0), SCREENING)
    ctl = steady_state(robot, Field(frequency_Hz=2.0))
    assert 0.0 < st.mean_speed_error_m_s <= SCREENING_RTOL * abs(st.mean_speed_m_s)
    assert abs(st.mean_speed_m_s - ctl.mean_speed_m_s) <= st.mean_speed_error_m_s
    sm = speed_map(robot, [0.5, 2.0], settings=SCREENING, client="serial", cache_dir=tmp_path)
    assert sm.values[1] == st.mean_speed_m_s
    assert speed_map_key(robot, [0.5, 2.0], settings=SCREENING) != speed_map_key(robot, [0.5, 2.0])
    # the defaults' dump (part of every cache key) is unchanged: no new key
    assert list(SolverSettings().model_dump()) == list(SCREENING.model_dump())


def test_an_unknown_accuracy_is_refused_naming_the_allowed_values():
    from pydantic import ValidationError

    from paddlebot.params import validate

    with pytest.raises(ValidationError, match=r"'controlled', 'screening' or 'fixed'"):
        SolverSettings(accuracy="nope")
    with pytest.raises(ConfigError) as err:
        validate(SolverSettings, {"accuracy": "nope"}, "solver.")
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith("solver.accuracy") and all(
        v in msg for v in ("'controlled'", "'screening'", "'fixed'")), msg
