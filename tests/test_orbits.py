"""More than one periodic orbit: the levels of a controlled solve that settle on different orbits
are flagged (SteadyState.orbit_consistent, a RuntimeWarning), and ordinary points are not
(docs/model.md, *More than one orbit*).

Which orbit a level settles on can hang on the last bits of the arithmetic (docs/testing.md): each
test here asserts a decision far from the flag's threshold (ORBIT_TOL_DEG = 20 deg between the tip
ranges), and measures its margin on the levels the solve actually checked (:func:`_checked`).
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import pytest

import paddlebot.solver.accuracy as accuracy
import paddlebot.solver.orbits as orbits
from paddlebot.configfiles import load_config
from paddlebot.params import Field, Robot, SolverSettings, set_dotted, validate
from paddlebot.simulation import steady_state

ROOT = Path(__file__).resolve().parents[1]

#: A short thin cilium under 20 mT at 0.57 Hz (a draw of the fuzz test's ranges with the
#: reviewer's length and diameter) whose 14-link mesh at 16 steps per stroke (the step estimate's
#: quarter-step solve) can settle at 165.4 <-> 167.0 deg where the other levels of the estimate swing
#: the tip 118.7-123.1 <-> 120.2-124.6 deg. Whether that level is solved, and where it lands, depends on
#: the CPU: numba for an AMD EPYC (znver5) finds no steady state at 16 steps within 100 periods
#: (the levels then agree within 4.2 deg: one orbit), for a generic x86-64 it lands on the other
#: orbit, 42.6 deg from the finest level's range (flagged).
TWO_ORBITS = {
    "cilium.length_m": 21e-6,
    "cilium.magnetized_length_m": 2.179221122234818e-06,
    "cilium.diameter_m": 0.24e-6,
    "cilium.youngs_modulus_Pa": 186595.40791216507,
    "cilium.magnetization_A_per_m": 6303.984354917418,
    "disk.radius_m": 3.0160314129962777e-05,
    "disk.time_constant_s": 0.06918280808367984,
}

#: How far the constructed case moves the coarsest level's tip range (deg): about the smallest
#: distance between two orbits seen (40 deg; docs/model.md), twice the flag's threshold.
MOVED_DEG = 45.0


def _solve(robot, field):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        st = steady_state(robot, field)
    return st, [str(w.message) for w in caught if "different periodic orbits" in str(w.message)]


def _checked(monkeypatch, moved_deg: float = 0.0) -> list[dict]:
    """Record each orbit check of the solves that follow: the tip range of every level it compares
    (``ranges``, (links, steps) -> (min, max) deg), the finest level and the farthest distance;
    ``moved_deg``: the coarsest mesh at the finest steps (the first level of every estimate) reports
    its range moved by that much (a stand-in for a level on another orbit)."""
    checks: list[dict] = []
    real_check, real_range = accuracy.orbit_check, orbits.tip_range_deg

    def check(lv, keys, finest):
        moved = lv.solved[keys[0]][0]
        ranges: dict[tuple[int, int], tuple[float, float]] = {}

        def tip_range(system, orbit):
            lo, hi = real_range(system, orbit)
            if system is moved:
                lo, hi = lo + moved_deg, hi + moved_deg
            ranges[(system.n, system.settings.steps_per_stroke)] = (lo, hi)
            return lo, hi

        monkeypatch.setattr(orbits, "tip_range_deg", tip_range)
        try:
            result = real_check(lv, keys, finest)
        finally:
            monkeypatch.setattr(orbits, "tip_range_deg", real_range)
        ref = ranges[(lv.segments(finest[0]), finest[1])]
        dist = {k: max(abs(r[0] - ref[0]), abs(r[1] - ref[1])) for k, r in ranges.items()}
        checks.append({"ranges": ranges, "finest": (lv.segments(finest[0]), finest[1]), "dist": dist,
                       "far": max(dist.values()), "result": result})
        return result

    monkeypatch.setattr(accuracy, "orbit_check", check)
    return checks


def test_levels_on_different_orbits_are_flagged_and_warned(monkeypatch):
    """A constructed case: the default robot's solve, with its coarsest level reported MOVED_DEG
    further round (the solve itself and every number unchanged). Margin: the real levels lie within
    2.1 deg of the finest (the 6-link mesh; the others 0.43 deg; both CPUs of the module doc), so
    the moved one is 42.9-47.1 deg away (47.1 measured), 23 deg beyond the threshold, and every
    other one 19.5 deg inside it."""
    robot, field, _ = load_config(ROOT / "examples" / "robots" / "default.toml")
    plain, _ = _solve(robot, field)
    checks = _checked(monkeypatch, MOVED_DEG)
    st, msgs = _solve(robot, field)
    (c,) = checks
    (moved,) = [k for k, d in c["dist"].items() if d > orbits.ORBIT_TOL_DEG]
    assert min(c["dist"][moved] - orbits.ORBIT_TOL_DEG,
               *(orbits.ORBIT_TOL_DEG - d for k, d in c["dist"].items() if k != moved)) >= 15.0, c["dist"]
    assert not st.orbit_consistent
    (lo, hi), (mlo, mhi) = c["ranges"][c["finest"]], c["ranges"][moved]
    assert (f"tip {lo:.1f} <-> {hi:.1f} deg on {c['finest'][0]} links at {c['finest'][1]} steps per stroke, "
            f"{mlo:.1f} <-> {mhi:.1f} deg on {moved[0]} links at {moved[1]}") in st.orbit_note
    assert len(msgs) == 1 and "0.7 Hz" in msgs[0] and st.orbit_note in msgs[0]
    # the flag changes no number, and stays out of the stores' records
    assert st.mean_speed_m_s == plain.mean_speed_m_s and st.mean_speed_error_m_s == plain.mean_speed_error_m_s
    assert "orbit_consistent" not in st.as_dict() and "orbit_note" not in st.as_dict()


def test_a_design_with_two_orbits_is_flagged_exactly_when_they_both_enter(monkeypatch):
    """TWO_ORBITS, whichever levels this CPU solves: the flag separates its orbits by 10 deg or more
    on either side of the threshold (measured 4.2 deg, one orbit; 42.6 deg, two: module doc), and
    the warning and the note come with the flag."""
    checks = _checked(monkeypatch)
    st, msgs = _solve(set_dotted(Robot(), TWO_ORBITS), validate(Field, {"amplitude_T": 20e-3, "frequency_Hz": 0.57}))
    (c,) = checks
    assert abs(c["far"] - orbits.ORBIT_TOL_DEG) >= 10.0, c["dist"]
    assert st.orbit_consistent == (c["far"] <= orbits.ORBIT_TOL_DEG)
    assert (st.orbit_note == "") == st.orbit_consistent and len(msgs) == (0 if st.orbit_consistent else 1)


@pytest.mark.parametrize("name", ["default", "robot1", "robot3"])
@pytest.mark.parametrize("frequency_Hz", [0.3, 2.0, 8.0])
def test_the_example_robots_are_on_one_orbit(monkeypatch, name, frequency_Hz):
    """Margin: every level checked lies within 3.4 deg of the finest (robot3 at 2 Hz, its 7-link
    mesh; the same to 1e-11 deg on both CPUs of the module doc), under half the threshold."""
    checks = _checked(monkeypatch)
    robot, field, _ = load_config(ROOT / "examples" / "robots" / f"{name}.toml")
    st, msgs = _solve(robot, field.model_copy(update={"frequency_Hz": frequency_Hz}))
    (c,) = checks
    assert c["far"] <= orbits.ORBIT_TOL_DEG / 2, c["dist"]
    assert st.orbit_consistent and st.orbit_note == "" and not msgs


def test_levels_on_another_orbit_than_the_march_from_rest_are_solved_again_from_it(monkeypatch):
    """The orbit rule, constructed: the default robot's levels report their tip ranges 130 deg lower
    (a contact orbit, tip ~ -40..-28 deg, the case a coarse level's Newton fell onto on another CPU),
    the finest mesh marched from rest and the levels started from its orbit their own. The solve
    marches from rest, sees another orbit (130 deg > ORBIT_TOL_DEG away), solves again from it and
    returns that solve: the same speed as the plain solve within 1e-3 of its estimate (the same
    orbit, other starts), flagged ``resolved_from_rest``, with both solves' periods counted."""
    robot, field, _ = load_config(ROOT / "examples" / "robots" / "default.toml")
    settings = SolverSettings()
    plain = accuracy.solve_controlled(robot, field, settings)
    real_range, real_solve = orbits.tip_range_deg, accuracy._Levels._solve
    cold: set[int] = set()

    def solve(self, k, s):
        system, orbit = real_solve(self, k, s)
        if self.seed is None:
            cold.add(id(system))
        return system, orbit

    def tip_range(system, orbit):
        lo, hi = real_range(system, orbit)
        return (lo - 130.0, hi - 130.0) if id(system) in cold else (lo, hi)

    monkeypatch.setattr(accuracy._Levels, "_solve", solve)
    monkeypatch.setattr(orbits, "tip_range_deg", tip_range)
    c = accuracy.solve_controlled(robot, field, settings)
    assert c.resolved_from_rest and c.orbit_consistent and c.orbit_note == ""
    assert id(c.system) not in cold
    assert abs(c.displacement_m - plain.displacement_m) <= 1e-3 * plain.error_m
    assert c.periods > plain.periods and c.link_steps > plain.link_steps
    assert not plain.resolved_from_rest


def test_the_march_from_rest_reaches_the_orbit_the_solve_returns_on_the_two_orbit_design():
    """TWO_ORBITS' finest level (28 links at 64 steps on this machine) against its mesh marched from
    rest (_Levels.from_rest): the same orbit, tip ranges within 0.01 deg (one orbit, the march's end
    shot to it), 1000x inside ORBIT_TOL_DEG."""
    robot = set_dotted(Robot(), TWO_ORBITS)
    field = validate(Field, {"amplitude_T": 20e-3, "frequency_Hz": 0.57})
    c = accuracy.solve_controlled(robot, field, SolverSettings())
    lv = accuracy._Levels(robot, field, SolverSettings())
    k = round(math.log2(c.segments / lv.segments(0)))
    rest = lv.from_rest(k, c.steps_per_stroke)
    a, b = orbits.tip_range_deg(c.system, c.orbit), orbits.tip_range_deg(*rest)
    assert max(abs(a[0] - b[0]), abs(a[1] - b[1])) <= 0.01, (a, b)
