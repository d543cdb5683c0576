import warnings

import pytest

from paddlebot.params import Robot, set_dotted


def make_bare_rod(**cilium) -> Robot:
    """The default cilium alone: no disk, body held fixed (U = 0)."""
    r = Robot()
    r = set_dotted(r, "disk.radius_m", 0.0)
    r = set_dotted(r, "body.drag_law", "fixed")
    for k, v in cilium.items():
        r = set_dotted(r, f"cilium.{k}", v)
    return r


@pytest.fixture(autouse=True)
def _no_warning_leaks():
    with warnings.catch_warnings():
        warnings.simplefilter("default")
        yield


@pytest.fixture
def bare_rod():
    return make_bare_rod
