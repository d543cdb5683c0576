"""The numbers the package printed before the layer restructuring stay the same, within what the
solver itself resolves.

tests/data/numbers_m9.json was computed by the package at commit c866336 (the last commit before the
restructuring into layers, MODEL_REVISION m9): for examples/robots/default.toml at its own field
(0.7 Hz) and for robot1/2/3.toml at 0.5, 2 and 8 Hz (each file's field, frequency replaced), the
steady state's mean speed, its error estimate and the tip's swing; and (added later, see its
``levels``) the finest resolution the solve reached and how much the tip range moves one level
coarser.

The numbers are not bit-for-bit machine independent: numba compiles for the CPU it runs on
(vector width, FMA contraction), and each adaptive decision of the solve (a Newton stop, a level
refined, a step ratio observed) can carry a last-bit difference into the 7th digit (measured: a
generic x86-64 build against an AMD EPYC's, rel 2.2e-7 in the speed at most, 1e-4 in the
estimate, 4e-10 in the tip angles; docs/testing.md). So the check is against what the solver
guarantees on any machine (:func:`_tolerances`), and bit-for-bit equality is asserted only where
it holds: two solves in one process (:func:`test_a_solve_repeats_bit_for_bit_in_one_process`).
A bit-for-bit refactoring check runs :func:`compute` at both commits on one machine.
Any difference beyond the tolerances is a physics or numerics change and needs a MODEL_REVISION
bump and a new reference, not an edit of this file.

(The Sec 2.5 signed-axes plan's total time is not checked here: its 600 speed-map points take
~80 s on one core from a cold cache; it was 226032 s = 62.79 h at c866336.)

To rebuild the reference (only with a MODEL_REVISION bump): ``git worktree add /tmp/base <commit>``
and run :func:`compute` with ``PYTHONPATH=/tmp/base/src``.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = json.loads((ROOT / "tests" / "data" / "numbers_m9.json").read_text())
KEYS = tuple(GOLDEN["keys"])
#: How much a one-level change of the step ratio or the resolution can move the error estimate:
#: refining once divides the mesh part by >= 4 and the step part by up to 2^STEP_ORDER = 8, and an
#: observed halving ratio q in [1.25, 8] instead of the assumed 3 scales the step part by
#: (3 - 1) / (q - 1), 0.29 to 8 (solver.accuracy.step_error).
ESTIMATE_FACTOR = 8.0


def compute(robot_name: str, frequency_Hz: float | None):
    """The reference's steady state with the installed package (the same calls the reference made)
    and the solver settings it used."""
    from paddlebot.configfiles import load_config
    from paddlebot.simulation import steady_state

    robot, field, settings = load_config(ROOT / "examples" / "robots" / f"{robot_name}.toml")
    if frequency_Hz is not None:
        field = field.model_copy(update={"frequency_Hz": frequency_Hz})
    return steady_state(robot, field, settings), settings


def _frequency(point: dict) -> float | None:
    return None if point["robot"] == "default" else point["frequency_Hz"]


def _tolerances(point: dict, got, settings) -> tuple[float, float]:
    """The speed (m/s) and tip-angle (deg) tolerances of a solve ``got`` against the reference ``point``.

    Same finest resolution (segments and steps per stroke): the value comes from the same three
    meshes at the same steps, so only the shooting's convergence differs. Each level's per-period
    displacement repeats to ``speed_rtol`` at the shooting's stop (relative to max(|d|, the levels'
    floor 0.01 accuracy_atol / (f speed_rtol)): ``accuracy._Levels._system``); each machine's level
    is within that of the exact discrete orbit (a Newton step contracts the change 5x or more, so
    what remains is below the last change; measured: rel 1.4e-7 at most against a 1e4 times tighter
    solve), two machines twice that, and the extrapolant (4 d_n - d_{n/2}) / 3 carries 4/3 + 1/3 of
    it: 10/3 max(speed_rtol |U|, 0.01 accuracy_atol) (rel 3.3e-4 at the default speed_rtol = 1e-4;
    measured across CPUs 2.2e-7). The orbit's start state repeats to ``state_tol`` times the tip
    swing, and the period's tip range with it (measured: at most 0.02 of that against the tighter
    solve): 2 state_tol swing (1e-4 deg for the default robot; measured across CPUs 4e-8 deg).

    Another finest resolution (a decision went the other way on this CPU): both speeds are within
    their own error estimates of the exact steady speed (the controlled solve's contract), so
    they differ by at most the sum of the estimates; the tip range moves by up to the change one
    level coarser (``tip_angle_level_change_deg``: the next-coarser mesh plus its step change).
    """
    speed = 10.0 / 3.0 * max(settings.speed_rtol * abs(point["mean_speed_m_s"]), 0.01 * settings.accuracy_atol_m_s)
    tip = 2.0 * settings.state_tol * (point["tip_angle_max_deg"] - point["tip_angle_min_deg"])
    if (got.segments, got.steps_per_stroke) != (point["segments"], point["steps_per_stroke"]):
        speed += point["mean_speed_error_m_s"] + got.mean_speed_error_m_s
        tip += point["tip_angle_level_change_deg"]
    return speed, tip


def test_the_reference_covers_the_documented_points():
    pts = [(p["robot"], p["frequency_Hz"]) for p in GOLDEN["points"]]
    assert pts == [("default", 0.7)] + [(f"robot{i}", f) for i in (1, 2, 3) for f in (0.5, 2.0, 8.0)]
    assert all(math.isfinite(p[k]) for p in GOLDEN["points"] for k in KEYS)
    assert all(p["tip_angle_level_change_deg"] > 0 for p in GOLDEN["points"])
    # the README's default robot: 0.6333 um/s, tip 77 <-> 131 deg
    d = GOLDEN["points"][0]
    assert round(d["mean_speed_m_s"] * 1e6, 4) == 0.6333
    assert (round(d["tip_angle_min_deg"]), round(d["tip_angle_max_deg"])) == (77, 131)


@pytest.mark.parametrize("point", GOLDEN["points"], ids=lambda p: f"{p['robot']}@{p['frequency_Hz']:g}Hz")
def test_steady_state_numbers_are_those_before_the_refactoring(point):
    """Speed and tip range within :func:`_tolerances`; the error estimate within the contract
    (at most max(accuracy_atol, accuracy_rtol |U|)) and within ESTIMATE_FACTOR of the reference's."""
    got, settings = compute(point["robot"], _frequency(point))
    speed_tol, tip_tol = _tolerances(point, got, settings)
    where = (point["robot"], point["frequency_Hz"], got.segments, got.steps_per_stroke)
    assert abs(got.mean_speed_m_s - point["mean_speed_m_s"]) <= speed_tol, (where, got.mean_speed_m_s, speed_tol)
    for k in ("tip_angle_min_deg", "tip_angle_max_deg"):
        assert abs(getattr(got, k) - point[k]) <= tip_tol, (where, k, getattr(got, k), point[k], tip_tol)
    e, e_ref = got.mean_speed_error_m_s, point["mean_speed_error_m_s"]
    assert 0.0 < e <= max(settings.accuracy_atol_m_s, settings.accuracy_rtol * abs(got.mean_speed_m_s)), (where, e)
    assert e_ref / ESTIMATE_FACTOR <= e <= ESTIMATE_FACTOR * e_ref, (where, e, e_ref)


def test_a_solve_repeats_bit_for_bit_in_one_process():
    """Same machine, same build, same inputs: the same numbers to the last bit (what a same-machine
    refactoring check relies on); a point whose solve refined the mesh (48 links) and that differed
    most across CPUs (docs/testing.md)."""
    point = next(p for p in GOLDEN["points"] if (p["robot"], p["frequency_Hz"]) == ("robot2", 8.0))
    first, _ = compute(point["robot"], _frequency(point))
    again, _ = compute(point["robot"], _frequency(point))
    assert asdict(again) == asdict(first)


def test_numba_compiles_for_the_cpu_it_is_told():
    """``make test``'s second pass sets NUMBA_CPU_NAME=generic and its own NUMBA_CACHE_DIR: the kernels
    are then compiled for that CPU with no host features (what numba keys its cache on), and cached
    there, not beside the sources. Without NUMBA_CPU_NAME: for the host."""
    import llvmlite.binding as ll
    from numba.core import config
    from numba.core.registry import cpu_target

    compute("default", None)  # the kernels are compiled or loaded
    _triple, cpu, features = cpu_target.target_context.codegen().magic_tuple()
    told = os.environ.get("NUMBA_CPU_NAME")
    assert cpu == (told or ll.get_host_cpu_name())
    if told == "generic" and "NUMBA_CPU_FEATURES" not in os.environ:
        assert features == ""
    cache = os.environ.get("NUMBA_CACHE_DIR")
    if cache:
        assert Path(config.CACHE_DIR).resolve() == Path(cache).resolve()
        assert any(Path(cache).rglob("stepper.*.nbi")), f"no stepper kernel cached under {cache}"
