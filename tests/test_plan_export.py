"""Plan model round trips, sampled field programs, figures and PLAN_REQUEST files."""

from __future__ import annotations

import csv
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from paddlebot.control import Phase, Plan, make_speed_map, plan_motion
from paddlebot.control.openloop.export import (
    phase_table,
    sample_field,
    write_field_program,
)
from paddlebot.control.openloop.figures import (
    piecewise_linear_trajectories,
    plot_field_program,
    plot_trajectories_3d,
)
from paddlebot.control.openloop.request import load_plan_request, run_plan_request
from paddlebot.params import ConfigError

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "plans" / "paper_sec25.toml"


def _plan_whole() -> Plan:
    return Plan(
        phases=[
            Phase(axis="x", frequency_Hz=2.0, n_cycles=3),  # 1.5 s
            Phase(axis=(0.0, 1.0, 0.0), frequency_Hz=5.0, n_cycles=10),  # 2 s
            Phase(axis="-z", frequency_Hz=0.5, n_cycles=1, amplitude_T=5e-3),  # 2 s
        ],
        robots=["a", "b"],
        meta={"note": "test", "nested": {"k": [1, 2.5], "deep": {"x": True}}, "cond": float("inf"),
              "arr": np.array([1.0, 2.0]), "skip": None},
    )


def test_phase_validation():
    assert Phase(axis="+y", frequency_Hz=1, n_cycles=2).duration_s == 2.0
    assert Phase(axis="-x", frequency_Hz=1, duration_s=0.3).axis == (-1.0, 0.0, 0.0)
    with pytest.raises(ValidationError, match="unit vector"):
        Phase(axis=(1, 1, 0), frequency_Hz=1, n_cycles=1)
    with pytest.raises(ValidationError, match="disagrees"):
        Phase(axis="x", frequency_Hz=2, n_cycles=3, duration_s=2.0)
    with pytest.raises(ValidationError, match="n_cycles"):
        Phase(axis="x", frequency_Hz=2)
    with pytest.raises(ValidationError):
        Phase(axis="x", frequency_Hz=2, n_cycles=0)
    with pytest.raises(ValidationError):
        Phase(axis="w", frequency_Hz=2, n_cycles=1)
    with pytest.raises(ValidationError, match="unique"):
        Plan(phases=[], robots=["a", "a"])


def test_plan_round_trip(tmp_path):
    d = np.array([1.0, 2.0, 2.0]) / 3.0
    plan = Plan(
        phases=list(_plan_whole().phases) + [Phase(axis=tuple(d), frequency_Hz=3.3, duration_s=1.2345678901234567)],
        robots=["a", "b"], meta=_plan_whole().meta,
    )
    assert plan.meta["cond"] == "inf" and "skip" not in plan.meta  # cleaned for TOML/JSON
    for back in (Plan.from_toml(plan.to_toml()), Plan.from_json(plan.to_json())):
        assert back == plan
    plan.to_toml(tmp_path / "p.toml")
    plan.to_json(tmp_path / "p.json")
    assert Plan.from_toml(tmp_path / "p.toml") == plan
    assert Plan.from_json(str(tmp_path / "p.json")) == plan
    assert not plan.is_whole_cycle and _plan_whole().is_whole_cycle
    assert plan.total_duration_s == pytest.approx(1.5 + 2 + 2 + 1.2345678901234567, rel=1e-15)


def test_predicted_displacements():
    f = np.linspace(0.1, 10, 100)
    maps = [make_speed_map("a", f, 1e-6 * f), make_speed_map("b", f, -2e-6 * np.ones_like(f))]
    plan = _plan_whole()
    disp = plan.predicted_displacements(maps[::-1])  # matched by name, not position
    # a: x 2 Hz*1e-6*1.5 s; y 5e-6*2 s; -z 0.5e-6*2 s
    np.testing.assert_allclose(disp[0], [3e-6, 10e-6, -1e-6], rtol=1e-12)
    np.testing.assert_allclose(disp[1], [-3e-6, -4e-6, 4e-6], rtol=1e-12)


def test_sample_field_counts_boundaries_amplitude():
    plan = _plan_whole()
    fs = 1000.0
    ds = sample_field(plan, fs, calibration_T_per_A=(2e-3, 4e-3, 1e-3))
    # phases of whole cycles whose durations are multiples of 1/fs: exact sample counts
    assert ds.sizes["time"] == 5500
    counts = np.bincount(ds.phase.values)
    assert counts.tolist() == [1500, 2000, 2000]
    Bx, By, Bz = ds.Bx.values, ds.By.values, ds.Bz.values
    assert np.count_nonzero(Bx) == 1500 and np.count_nonzero(By) == 2000 and np.count_nonzero(Bz) == 2000
    # bipolar amplitude, 50 % duty within every phase
    assert set(np.unique(Bx)) == {-7e-3, 0.0, 7e-3}
    assert set(np.unique(Bz)) == {-5e-3, 0.0, 5e-3}
    assert np.count_nonzero(Bx > 0) == 750 and np.count_nonzero(By > 0) == 1000
    assert np.count_nonzero(Bz < 0) == 1000  # -z axis: +B0 along -z for the first half
    # phase boundaries land on whole cycles: cycle phase is an integer and the field restarts at +B0
    for start in (0, 1500, 3500):
        assert ds.cycle_phase.values[start] == pytest.approx(round(ds.cycle_phase.values[start]), abs=1e-9)
    assert Bx[0] > 0 and By[1500] > 0 and Bz[3500] < 0
    assert ds.cycle_phase.values[1500] == pytest.approx(3.0) and ds.cycle_phase.values[3500] == pytest.approx(13.0)
    # currents = B / calibration
    np.testing.assert_allclose(ds.Iy.values, By / 4e-3)
    assert np.abs(ds.Ix.values).max() == pytest.approx(7e-3 / 2e-3)
    assert ds.time.values[-1] == pytest.approx(5.499)


def test_sample_field_phase_continuous_and_sine():
    plan = Plan(phases=[Phase(axis="x", frequency_Hz=2.0, duration_s=0.3, waveform="sine"),
                        Phase(axis="y", frequency_Hz=3.0, duration_s=0.45, waveform="sine")], robots=["a"])
    fs = 2000.0
    ds = sample_field(plan, fs)
    th = ds.cycle_phase.values
    # continuous: the increment per sample is f/fs everywhere, no jump at the 0.3 s boundary
    np.testing.assert_allclose(np.diff(th), np.where(ds.phase.values[:-1] == 0, 2.0, 3.0) / fs, atol=1e-9)
    B = np.hypot(ds.Bx.values, ds.By.values) * np.sign(ds.Bx.values + ds.By.values)
    np.testing.assert_allclose(B, 7e-3 * np.sin(2 * np.pi * th), atol=1e-15)
    assert "Ix" not in ds
    with pytest.raises(ValueError, match="exceed 2 x"):
        sample_field(plan, 5.0)
    with pytest.raises(ValueError, match="max_samples"):
        sample_field(plan, fs, max_samples=10)


def test_write_field_program(tmp_path):
    plan = _plan_whole()
    paths = write_field_program(plan, tmp_path, 200.0, calibration_T_per_A=(1e-3, 1e-3, 1e-3))
    with open(paths["csv"]) as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["time_s", "Bx_T", "By_T", "Bz_T", "Ix_A", "Iy_A", "Iz_A", "phase", "frequency_Hz"]
    assert len(rows) == 1 + 1100
    with np.load(paths["npz"]) as npz:
        assert npz["Bx"].shape == (1100,) and float(npz["sample_rate_Hz"]) == 200.0
    with open(paths["phase_table"]) as fh:
        table = list(csv.DictReader(fh))
    assert [r["axis"] for r in table] == ["+x", "+y", "-z"]
    assert [int(r["cycles"]) for r in table] == [3, 10, 1]
    assert [float(r["start_s"]) for r in table] == [0.0, 1.5, 3.5]
    assert [float(r["end_s"]) for r in table] == [1.5, 3.5, 5.5]
    assert [float(r["duration_s"]) for r in table] == [1.5, 2.0, 2.0]
    assert phase_table(plan)[1]["frequency_Hz"] == 5.0


def _bump_maps(freqs, scale=20e-6):
    """Robot i is fast in its own band (peaks at 1, 4, 16 Hz) and slightly backward far from it, so the
    cone of speed columns is all of R^3 (every target is reachable on the axes)."""
    peaks = (1.0, 4.0, 16.0)
    return [make_speed_map(f"robot{i + 1}", freqs, scale * (np.exp(-np.log(freqs / p) ** 2 / 0.5) - 0.05))
            for i, p in enumerate(peaks)]


@pytest.fixture
def drawn(monkeypatch):
    """The figures the plotting functions save (matplotlib Figures, then plotly Figures), kept for
    their data: the functions return only paths and close their figures."""
    import matplotlib.figure
    import plotly.graph_objects as go

    seen = {"mpl": [], "plotly": []}
    real_save, real_html = matplotlib.figure.Figure.savefig, go.Figure.write_html

    def save(fig, *a, **kw):
        seen["mpl"].append(fig)
        return real_save(fig, *a, **kw)

    def html(fig, *a, **kw):
        seen["plotly"].append(fig)
        return real_html(fig, *a, **kw)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", save)
    monkeypatch.setattr(go.Figure, "write_html", html)
    return seen


def _step_values(line) -> tuple[np.ndarray, np.ndarray]:
    """A step line's corner points (x, y): the data it was given, checked to be drawn as post steps."""
    assert line.get_drawstyle() == "steps-post"
    x, y = line.get_data()
    return np.asarray(x, float), np.asarray(y, float)


def test_figures_and_trajectories(tmp_path, drawn):
    f = np.geomspace(0.3, 25, 60)
    maps = _bump_maps(f)
    starts = np.array([[0, 1, 0], [1, 0, 3], [1, 3, 0]]) * 1e-3
    targets = np.array([[7, 11, 15], [3, 10, 13], [1, 5, 10]]) * 1e-3
    res = plan_motion(maps, starts, targets)
    plan = res.plan
    traj = piecewise_linear_trajectories(plan, maps, starts)
    for i, r in enumerate(res.robots):
        assert traj[r].shape == (plan.n_phases + 1, 3)
        np.testing.assert_allclose(traj[r][0], starts[i])
        np.testing.assert_allclose(traj[r][-1], res.predicted_final_m[i], rtol=0, atol=1e-15)
    # each corner is the previous one plus U_i(f_p) t_p axis_p, from the speed maps
    speeds = {m.attrs.get("robot", m.name): m for m in maps}
    for p, ph in enumerate(plan.phases):
        for r in res.robots:
            U = float(np.interp(ph.frequency_Hz, f, np.asarray(speeds[r].values)))
            np.testing.assert_allclose(traj[r][p + 1] - traj[r][p], U * ph.duration_s * np.asarray(ph.axis),
                                       rtol=1e-9, atol=1e-18)

    # the field program (Fig 9): frequency and axis steps at the phases' start times
    png = plot_field_program(plan, tmp_path / "fp.png")
    assert png.is_file() and len(drawn["mpl"]) == 1
    a1, a2 = drawn["mpl"][0].axes
    t, fr = _step_values(a1.lines[0])
    scale = 3600.0 if plan.total_duration_s > 3 * 3600 else 60.0 if plan.total_duration_s > 300 else 1.0
    np.testing.assert_allclose(t * scale, list(plan.start_times_s) + [plan.total_duration_s], rtol=1e-12)
    assert fr[:-1].tolist() == [ph.frequency_Hz for ph in plan.phases] and fr[-1] == fr[-2]
    _, cat = _step_values(a2.lines[0])
    ticks = [tk.get_text() for tk in a2.get_yticklabels()]
    assert [ticks[int(c)] for c in cat[:-1]] == [ph.label for ph in plan.phases]
    assert f"{plan.n_phases} phases" in a1.get_title()

    # the trajectories (Figs 10-11): the lines drawn (mm) are the corner points, ending at the finals
    p3, html = plot_trajectories_3d(traj, tmp_path / "t.png", tmp_path / "t.html")
    assert p3.is_file() and len(drawn["mpl"]) == 2
    ax3 = drawn["mpl"][1].axes[0]
    assert [ln.get_label() for ln in ax3.lines] == list(res.robots)
    (gfig,) = drawn["plotly"]
    assert [tr.name for tr in gfig.data] == list(res.robots)
    for i, (r, ln, tr) in enumerate(zip(res.robots, ax3.lines, gfig.data)):
        xyz = np.column_stack(ln.get_data_3d())
        np.testing.assert_allclose(xyz, traj[r] * 1e3, rtol=1e-12)
        np.testing.assert_allclose(xyz[-1], res.predicted_final_m[i] * 1e3, rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.column_stack([tr.x, tr.y, tr.z]), traj[r] * 1e3, rtol=1e-12)
    text = html.read_text()
    # plotly.js embedded, not fetched: the HTML opens offline
    scripts = re.findall(r"<script([^>]*)>(.*?)</script>", text, flags=re.S)
    assert not any(re.search(r"\bsrc\s*=", attrs) for attrs, _ in scripts)
    assert any(re.search(r"plotly\.js v\d", body) for _, body in scripts)

    # a plan along arbitrary directions: the lower panel steps the three direction components
    anyres = plan_motion(maps, starts, targets, directions="any")
    plot_field_program(anyres.plan, tmp_path / "fp_any.png")
    lower = drawn["mpl"][-1].axes[1]
    assert [ln.get_label() for ln in lower.lines[:3]] == ["d_x", "d_y", "d_z"]
    for c in range(3):
        _, comp = _step_values(lower.lines[c])
        np.testing.assert_array_equal(comp[:-1], [ph.axis[c] for ph in anyres.plan.phases])


def _speed_map_fn(config_path, freqs):
    i = int(Path(config_path).stem[-1]) - 1
    return _bump_maps(freqs)[i]


def test_example_request_loads():
    req, configs = load_plan_request(EXAMPLE)
    assert [r.name for r in req.robots] == ["robot1", "robot2", "robot3"]
    assert all(c.exists() and c.name == f"robot{i + 1}.toml" for i, c in enumerate(configs))
    np.testing.assert_allclose(req.starts_m()[1], [1e-3, 0, 3e-3])
    f = req.planner.frequencies_Hz.values()
    assert f[0] == pytest.approx(0.3) and f[-1] == pytest.approx(25.0) and f.size == 200


def test_run_plan_request(tmp_path):
    req_dir = tmp_path / "plans"
    req_dir.mkdir()
    shutil.copytree(REPO / "examples" / "robots", tmp_path / "robots")
    text = EXAMPLE.read_text().replace("sample_rate_Hz = 500.0", "sample_rate_Hz = 60.0")
    text = text.replace("# calibration_T_per_A", "calibration_T_per_A")
    (req_dir / "req.toml").write_text(text)
    with pytest.warns(UserWarning, match="below 20 x"):  # 60 Hz keeps the test fast; edges quantised
        out = run_plan_request(req_dir / "req.toml", tmp_path / "out", _speed_map_fn)
    files = out["files"]
    for k in ("plan_toml", "plan_json", "field_program_csv", "field_program_npz", "phase_table",
              "field_program_png", "trajectories_png", "trajectories_html", "speed_maps_png", "summary"):
        assert files[k].exists(), k
    plan = Plan.from_toml(files["plan_toml"])
    assert plan == out["plan"] == Plan.from_json(files["plan_json"])
    assert plan.is_whole_cycle and plan.robots == ["robot1", "robot2", "robot3"]
    res = out["result"]
    assert res.error_norms_m.max() <= 10e-6 + 1e-12
    summary = files["summary"].read_text()
    assert "| robot1 |" in summary and "predicted final" in summary and "not verified" in summary
    with np.load(files["field_program_npz"]) as npz:
        assert "Ix" in npz and npz["time"].size == math.ceil(round(plan.total_duration_s * 60.0, 6))


def test_request_validation_messages(tmp_path):
    base = EXAMPLE.read_text().replace("../robots/", str(REPO / "examples" / "robots") + "/")

    def bad(text, match):
        p = tmp_path / "bad.toml"
        p.write_text(text)
        with pytest.raises(ConfigError, match=match):
            load_plan_request(p)

    bad(base.replace('directions = "axes"', 'directions = "diagonal"'), r"planner\.directions")
    bad(base.replace("position_tol_m = 10e-6", "position_tol_m = 10.0"),
        r"planner\.position_tol_m = 10\.0 is outside the allowed range \[1e-09, 0\.01\] m")
    bad(base.replace("count = 200", "count = 1"), r"planner\.frequencies_Hz\.count")
    bad(base.replace("max = 25.0", "max = 0.2"), r"min = 0\.3 Hz must be < max")
    bad(base.replace("sample_rate_Hz = 500.0", "sample_rate_Hz = 30.0"), r"export\.sample_rate_Hz")
    bad(base.replace("travel_penalty = 0.0", "travel_penalty = 0.0\nfoo = 1"), r"planner\.foo: unknown key")
    bad(base.replace('start_mm = [0.0, 1.0, 0.0]', 'start_mm = [0.0, 1.0]'), r"robots\.0\.start_mm")
    bad(base.replace(str(REPO / "examples" / "robots") + "/robot2.toml", "nope.toml"), r"robots\[1\]\.config")
