"""More than one periodic orbit: the levels of a controlled solve that settle on different orbits
are flagged (SteadyState.orbit_consistent, a RuntimeWarning), and ordinary points are not
(docs/model.md, *More than one orbit*)."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest

from paddlebot.configfiles import load_config
from paddlebot.params import Field, Robot, set_dotted, validate
from paddlebot.simulation import steady_state

ROOT = Path(__file__).resolve().parents[1]

#: A short thin cilium under 20 mT at 0.57 Hz (a draw of the fuzz test's ranges with the
#: reviewer's length and diameter): the 28- and 14-link meshes at 64 and 32 steps swing the tip
#: 122.9 <-> 124.4 deg, the 14-link mesh at 16 steps (the step estimate's quarter-step solve)
#: settles at 165.4 <-> 167.0 deg.
TWO_ORBITS = {
    "cilium.length_m": 21e-6,
    "cilium.magnetized_length_m": 2.179221122234818e-06,
    "cilium.diameter_m": 0.24e-6,
    "cilium.youngs_modulus_Pa": 186595.40791216507,
    "cilium.magnetization_A_per_m": 6303.984354917418,
    "disk.radius_m": 3.0160314129962777e-05,
    "disk.time_constant_s": 0.06918280808367984,
}


def _solve(robot, field):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        st = steady_state(robot, field)
    return st, [str(w.message) for w in caught if "different periodic orbits" in str(w.message)]


def test_levels_on_different_orbits_are_flagged_and_warned():
    robot = set_dotted(Robot(), TWO_ORBITS)
    field = validate(Field, {"amplitude_T": 20e-3, "frequency_Hz": 0.57})
    st, msgs = _solve(robot, field)
    assert not st.orbit_consistent
    assert "122.9 <-> 124.4 deg on 28 links" in st.orbit_note and "165.4 <-> 167.0 deg on 14 links" in st.orbit_note
    assert len(msgs) == 1 and "0.57 Hz" in msgs[0] and st.orbit_note in msgs[0]
    # the flag stays out of the stores' records
    assert "orbit_consistent" not in st.as_dict() and "orbit_note" not in st.as_dict()


@pytest.mark.parametrize("name", ["default", "robot1", "robot3"])
@pytest.mark.parametrize("frequency_Hz", [0.3, 2.0, 8.0])
def test_the_example_robots_are_on_one_orbit(name, frequency_Hz):
    robot, field, _ = load_config(ROOT / "examples" / "robots" / f"{name}.toml")
    st, msgs = _solve(robot, field.model_copy(update={"frequency_Hz": frequency_Hz}))
    assert st.orbit_consistent and st.orbit_note == "" and not msgs
