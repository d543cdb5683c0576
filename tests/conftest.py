import os
import warnings

import pytest

from paddlebot.params import Robot, set_dotted

if os.environ.get("PYTEST_XDIST_WORKER"):  # the runner already has a process per core: no pools of their own
    os.environ.setdefault("PADDLEBOT_WORKERS", "1")  # (tests of the pool pass workers= themselves)

#: The test modules whose numbers or flags ride on the floating-point path (adaptive stops, mesh
#: levels, orbit flags, convergence orders, analytic limits): marked ``numeric``, which `make test`
#: runs a second time with numba compiling for a generic x86-64 CPU (docs/testing.md).
NUMERIC_MODULES = frozenset({
    "test_numbers_unchanged.py", "test_orbits.py", "test_accuracy.py", "test_convergence.py",
    "test_rod_analytic.py", "test_ros34.py", "test_periodic.py", "test_fuzz.py",
})


@pytest.hookimpl(tryfirst=True)  # before `-m` selects
def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.path.name in NUMERIC_MODULES:
            item.add_marker(pytest.mark.numeric)


def make_bare_rod(**cilium) -> Robot:
    """The default cilium alone: no disk, body held fixed (U = 0)."""
    r = Robot()
    r = set_dotted(r, "disk.radius_m", 0.0)
    r = set_dotted(r, "body.drag_law", "fixed")
    for k, v in cilium.items():
        r = set_dotted(r, f"cilium.{k}", v)
    return r


@pytest.fixture(autouse=True, scope="session")
def _own_cache_per_process(tmp_path_factory):
    """Every test process (each pytest-xdist worker under `make test`'s -n 2) gets its own speed-map /
    design cache under its own base temp dir, so no test reads or writes the user's
    ~/.cache/paddlebot (or an exported PADDLEBOT_CACHE_DIR) and two workers never write one store
    at once. Tests that set PADDLEBOT_CACHE_DIR themselves (monkeypatch) still override it."""
    mp = pytest.MonkeyPatch()
    mp.setenv("PADDLEBOT_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "paddlebot-cache"))
    yield
    mp.undo()


@pytest.fixture(autouse=True)
def _no_warning_leaks():
    with warnings.catch_warnings():
        warnings.simplefilter("default")
        yield


@pytest.fixture
def bare_rod():
    return make_bare_rod
