"""The built wheel works on its own: installed into a fresh venv, run from a directory outside the
checkout, it finds its own example configs (package data) and simulates.

No download: the fresh venv gets the project's dependencies through a ``.pth`` file naming the
test venv's site-packages as a plain path line. Python does not process ``.pth`` files inside a
directory added that way, so the checkout's editable install (a ``.pth`` there pointing at src/)
stays invisible and the wheel's ``paddlebot`` is the one imported; the test asserts so.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = json.loads((ROOT / "tests" / "data" / "numbers_m9.json").read_text())


def _venv_python(venv: Path) -> Path:
    """The interpreter of ``venv`` from its layout (not sys.executable: that is the test venv's)."""
    for p in (venv / "bin" / "python", venv / "Scripts" / "python.exe"):
        if p.exists():
            return p
    raise AssertionError(f"no python in {venv}")


def _run(argv: list, cwd: Path, timeout: float = 900.0) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    env.update(PYTHONNOUSERSITE="1", PADDLEBOT_CACHE_DIR=str(cwd / "cache"), COLUMNS="200")
    return subprocess.run([str(a) for a in argv], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow  # builds a wheel, makes a venv, and the fresh install compiles the numba kernels (~1-2 min)
def test_the_wheel_installs_into_a_fresh_venv_and_runs_from_anywhere(tmp_path):
    # the wheel, built from the checkout with the test venv's pip and hatchling (no isolation: no download)
    dist = tmp_path / "dist"
    res = _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", dist, ROOT],
               cwd=tmp_path, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    (wheel,) = dist.glob("paddlebot-*.whl")
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
    assert "paddlebot/cli/__init__.py" in names and "paddlebot/examples/robots/default.toml" in names
    assert {"paddlebot/lab/static/dashboard.html", "paddlebot/lab/static/dashboard.js"} <= names  # the lab's page

    # a fresh venv; the wheel installed before the dependencies' path is added (pip sees no other paddlebot)
    venv = tmp_path / "venv"
    res = _run([sys.executable, "-m", "venv", "--without-pip", venv], cwd=tmp_path, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
    py = _venv_python(venv)
    res = _run([sys.executable, "-m", "pip", "--python", py, "install", "--no-deps", "-q", wheel], cwd=tmp_path,
               timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    res = _run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], cwd=tmp_path)
    site = Path(res.stdout.strip())
    assert site.is_dir() and venv in site.parents
    deps = dict.fromkeys(sysconfig.get_paths()[k] for k in ("purelib", "platlib"))  # the test venv's
    (site / "zz_paddlebot_test_deps.pth").write_text("".join(f"{d}\n" for d in deps))

    work = tmp_path / "work"  # outside the checkout: no examples/ or src/ to fall back on
    work.mkdir()
    res = _run([py, "-c", "import sys, paddlebot, numpy, paddlebot.resources as r; "
                          "print(paddlebot.__file__); print(r.EXAMPLES); print(str(%r) in sys.path)" % str(ROOT / "src")],
               cwd=work)
    assert res.returncode == 0, res.stdout + res.stderr
    pkg_file, examples, src_on_path = res.stdout.split("\n")[:3]
    assert venv in Path(pkg_file).resolve().parents, pkg_file  # the wheel's, not the checkout's src/
    assert venv in Path(examples).resolve().parents and (Path(examples) / "robots" / "default.toml").is_file()
    assert src_on_path == "False"

    bin_dir = py.parent
    cli = bin_dir / ("paddlebot.exe" if os.name == "nt" else "paddlebot")
    res = _run([cli, "--help"], cwd=work)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "simulate" in res.stdout and "examples" in res.stdout

    # `paddlebot examples DIR` copies the package's configs out
    res = _run([cli, "examples", work / "ex"], cwd=work)
    assert res.returncode == 0, res.stdout + res.stderr
    robot = work / "ex" / "robots" / "default.toml"
    assert robot.is_file() and robot.read_text() == (Path(examples) / "robots" / "default.toml").read_text()
    assert (work / "ex" / "plans" / "paper_sec25_signed.toml").is_file()

    # and simulates the copied robot: the mean speed printed is the reference number (5 digits)
    res = _run([cli, "simulate", robot, "--out", work / "sim"], cwd=work)
    assert res.returncode == 0, res.stdout + res.stderr
    ref = next(p for p in GOLDEN["points"] if p["robot"] == "default")
    assert f"{ref['mean_speed_m_s'] * 1e6:.5g} um/s" in res.stdout, res.stdout
    assert (work / "sim" / "simulation_default_0.7Hz.nc").is_file()
    assert sorted(p.name for p in (work / "sim").glob("fig*_default_0.7Hz.png")) == [
        "fig3_cycle_default_0.7Hz.png", "fig4_shapes_default_0.7Hz.png"]
    # the first run cached the numba kernels where this install can write, beside its sources (or in
    # NUMBA_CACHE_DIR when set): the next run loads them instead of compiling (README, install)
    if not os.environ.get("NUMBA_CACHE_DIR"):
        cached = {p.name.split(".py3")[0] for p in (site / "paddlebot").rglob("__pycache__/*.nbi")}
        assert len(cached) >= 30, sorted(cached)
