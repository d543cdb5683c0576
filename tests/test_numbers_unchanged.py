"""The numbers the package printed before the layer restructuring stay the same.

tests/data/numbers_m9.json was computed by the package at commit c866336 (the last commit before the
restructuring into layers, MODEL_REVISION m9): for examples/robots/default.toml at its own field
(0.7 Hz) and for robot1/2/3.toml at 0.5, 2 and 8 Hz (each file's field, frequency replaced), the
steady state's mean speed, its error estimate and the tip's swing. A refactoring moves code, it
does not change arithmetic: the aim is bit-for-bit equality; the assertion allows rel 1e-12 only so
that a harmless reordering of a sum does not fail it. Any larger difference is a physics or
numerics change and needs a MODEL_REVISION bump and a new reference, not an edit of this file.

(The Sec 2.5 signed-axes plan's total time is not checked here: its 600 speed-map points take
~80 s on one core from a cold cache; it was 226032 s = 62.79 h at c866336.)

To rebuild the reference (only with a MODEL_REVISION bump): ``git worktree add /tmp/base <commit>``
and run :func:`compute` with ``PYTHONPATH=/tmp/base/src``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = json.loads((ROOT / "tests" / "data" / "numbers_m9.json").read_text())
KEYS = tuple(GOLDEN["keys"])


def compute(robot_name: str, frequency_Hz: float | None) -> dict[str, float]:
    """The reference's numbers with the installed package (the same calls the reference made)."""
    from paddlebot.configfiles import load_config
    from paddlebot.simulation import steady_state

    robot, field, settings = load_config(ROOT / "examples" / "robots" / f"{robot_name}.toml")
    if frequency_Hz is not None:
        field = field.model_copy(update={"frequency_Hz": frequency_Hz})
    st = steady_state(robot, field, settings)
    return {k: getattr(st, k) for k in KEYS}


def test_the_reference_covers_the_documented_points():
    pts = [(p["robot"], p["frequency_Hz"]) for p in GOLDEN["points"]]
    assert pts == [("default", 0.7)] + [(f"robot{i}", f) for i in (1, 2, 3) for f in (0.5, 2.0, 8.0)]
    assert all(math.isfinite(p[k]) for p in GOLDEN["points"] for k in KEYS)
    # the README's default robot: 0.6333 um/s, tip 77 <-> 131 deg
    d = GOLDEN["points"][0]
    assert round(d["mean_speed_m_s"] * 1e6, 4) == 0.6333
    assert (round(d["tip_angle_min_deg"]), round(d["tip_angle_max_deg"])) == (77, 131)


@pytest.mark.parametrize("point", GOLDEN["points"], ids=lambda p: f"{p['robot']}@{p['frequency_Hz']:g}Hz")
def test_steady_state_numbers_are_those_before_the_refactoring(point):
    got = compute(point["robot"], None if point["robot"] == "default" else point["frequency_Hz"])
    for k in KEYS:
        assert got[k] == pytest.approx(point[k], rel=1e-12, abs=0.0), (k, got[k], point[k])
