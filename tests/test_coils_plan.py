"""Coil systems in plans: `paddlebot coils`, `paddlebot plan` with [coils] for the paper's
robots and the 10 cm triad (realized waves, local amplitudes), limits as one-line errors, exports."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from paddlebot.cli import app
from paddlebot.coils.config import load_coils
from paddlebot.coils.planning import (
    CoilDrive,
    CoilLimitError,
    check_phase,
    limit_text,
    playable,
)
from paddlebot.control.openloop.coil_export import write_coil_program
from paddlebot.control.openloop.execute import execute
from paddlebot.control.openloop.plan import Phase, Plan
from paddlebot.drive import rise_time_s
from paddlebot.params import Robot

EX = Path(__file__).resolve().parents[1] / "examples"
runner = CliRunner()


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("PADDLEBOT_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "coils-plan-cache"))


def _request(path: Path, amplitude_T: float = 7e-3, count: int = 16, directions: str = "signed-axes") -> Path:
    robots = "".join(
        f'[[robots]]\nname = "robot{i}"\nconfig = "{(EX / "robots" / f"robot{i}.toml").as_posix()}"\n'
        f"start_mm = {s}\ntarget_mm = {t}\n"
        for i, s, t in ((1, [0.0, 1.0, 0.0], [7.0, 11.0, 15.0]), (2, [1.0, 0.0, 3.0], [3.0, 10.0, 13.0]),
                        (3, [1.0, 3.0, 0.0], [1.0, 5.0, 10.0])))
    path.write_text(
        robots + f'[planner]\ndirections = "{directions}"\nwhole_cycles = true\nposition_tol_m = 10e-6\nmax_phases = 3\n'
        f"amplitude_T = {amplitude_T!r}\nmax_amplitude_T = {max(amplitude_T, 20e-3)!r}\n"
        f"[planner.frequencies_Hz]\nmin = 0.3\nmax = 25.0\ncount = {count}\n"
        '[export]\nsample_rate_Hz = 500.0\nwrite_samples = false\n'
        f'[coils]\nconfig = "{(EX / "coils" / "helmholtz_10cm.toml").as_posix()}"\n')
    return path


def _check_phase_table(rows: list[dict], plan: Plan, system) -> None:
    """coil_phase_table.csv against the plan and the coil file: the phases in order (axis, sign,
    frequency, cycles, start, duration summing to the plan's total), the current amplitude
    B0 / (T per A at the centre), the drivers' limits and the rise within the envelope."""
    assert [int(r["index"]) for r in rows] == list(range(plan.n_phases)) and plan.n_phases > 0
    starts = np.cumsum([0.0] + [float(r["duration_s"]) for r in rows])
    bounds = [*map(float, plan.start_times_s), plan.total_duration_s]
    for r, p, t0, t1 in zip(rows, plan.phases, bounds[:-1], bounds[1:]):
        a = r["axis"]
        assert f"{'-' if int(r['sign']) < 0 else '+'}{a}" == p.label
        assert float(r["frequency_Hz"]) == p.frequency_Hz and float(r["cycles"]) == p.cycles
        assert float(r["amplitude_T"]) == p.amplitude_T
        assert float(r["start_s"]) == pytest.approx(t0, rel=1e-12, abs=1e-9)
        assert float(r["duration_s"]) == pytest.approx(t1 - t0, rel=1e-9)
        I0 = float(r["current_A"])
        assert I0 == pytest.approx(p.amplitude_T / system.centre_T_per_A[a], rel=1e-12)
        d = system.driver(a)
        assert (float(r["current_limit_A"]), float(r["voltage_limit_V"]), r["mode"]) == (
            d.current_limit_A, d.voltage_limit_V, d.mode)
        assert I0 <= d.current_limit_A and I0 * d.resistance_ohm <= d.voltage_limit_V
        assert 0.0 < float(r["peak_voltage_V"]) <= d.voltage_limit_V + 1e-9
        half_ms = 0.5e3 / p.frequency_Hz
        assert 0.0 < float(r["rise_ms"]) <= system.envelope.max_rise_fraction * half_ms * (1 + 1e-9)
    np.testing.assert_allclose([float(r["start_s"]) for r in rows], starts[:-1], rtol=1e-12, atol=1e-9)
    assert starts[-1] == pytest.approx(plan.total_duration_s, rel=1e-12)


@pytest.mark.slow  # real physics: 3 robots' realized speed maps on 3 axes (~40 s on 2 workers)
def test_paper_plan_with_the_10cm_triad_lands_within_tolerance_or_says_which_limit_prevents_it(tmp_path):
    req = _request(tmp_path / "req.toml")
    res = runner.invoke(app, ["plan", str(req), "--out", str(tmp_path / "out"), "--workers", "2"])
    assert res.exit_code == 0, res.output
    out = tmp_path / "out"
    # per-axis realized speed maps, only playable frequencies (the 10 cm z axis stops near 11 Hz at 7 mT)
    zmap = list(csv.DictReader((out / "speed_maps_z.csv").read_text().splitlines()))
    assert max(float(r["frequency_Hz"]) for r in zmap) < 11.3
    # the program as currents and voltages: one row per phase of plan.toml, within the drivers' limits
    system = load_coils(EX / "coils" / "helmholtz_10cm.toml")
    plan = Plan.from_toml(out / "plan.toml")
    rows = list(csv.DictReader((out / "coil_phase_table.csv").read_text().splitlines()))
    _check_phase_table(rows, plan, system)
    for a in ("x", "y", "z"):  # every frequency the plan uses is one the axis's driver can play
        f = [p.frequency_Hz for p in plan.phases if p.label[1] == a]
        assert playable(system, a, np.array(f), 7e-3).all(), (a, f)
    # verified with the realized waves at local amplitudes: met, or the reason is named per robot
    ver = list(csv.DictReader((out / "verification.csv").read_text().splitlines()))
    text = (out / "coils_verification.md").read_text()
    for r in ver:
        line = next(ln for ln in text.splitlines() if ln.startswith(f"| {r['robot']} |"))
        if r["met"] == "yes":
            assert "within the tolerance" in line
        else:
            assert any(k in line for k in ("non-uniformity", "error bound", "switch transients"))
    assert "every phase plays within the drivers'" in text


def test_coil_program_samples_are_the_plans_phases_on_their_axes_within_the_limits(tmp_path):
    """coil_program.npz/.csv and coil_phase_table.csv for a short plan on the 10 cm triad: in phase k
    only its axis's coil carries current; B = sign B0-wave, I = B / (T per A), |I| <= I0 <= limit,
    |V| <= V_max, V = R I where the current is flat; the CSV is the NPZ; the table is the plan."""
    system = load_coils(EX / "coils" / "helmholtz_10cm.toml")
    assert (system.driver("y").resistance_ohm, system.driver("z").resistance_ohm) == (7.4, 8.8)  # the file's R
    plan = Plan(phases=[Phase(axis="x", frequency_Hz=2.0, n_cycles=3), Phase(axis="-y", frequency_Hz=5.0, n_cycles=4),
                        Phase(axis="z", frequency_Hz=1.0, n_cycles=2, amplitude_T=5e-3)], robots=["a"])
    fs = 2000.0
    files = write_coil_program(plan, system, tmp_path, fs)
    rows = list(csv.DictReader(files["coil_phase_table"].read_text().splitlines()))
    _check_phase_table(rows, plan, system)
    with np.load(files["coil_program_npz"]) as z:
        data = {k: z[k] for k in z.files}
    N = round(plan.total_duration_s * fs)
    assert data["time"].size == N and float(data["sample_rate_Hz"]) == fs
    np.testing.assert_allclose(data["time"], np.arange(N) / fs, rtol=0, atol=1e-12)
    counts = np.bincount(data["phase"])
    assert counts.tolist() == [round(p.duration_s * fs) for p in plan.phases] and np.all(np.diff(data["phase"]) >= 0)
    for k, (p, r) in enumerate(zip(plan.phases, rows)):
        sl = data["phase"] == k
        a, sign, B0, I0 = r["axis"], int(r["sign"]), p.amplitude_T, float(r["current_A"])
        d = system.driver(a)
        for other in {"x", "y", "z"} - {a}:
            assert not any(np.any(data[q + other][sl]) for q in "IVB"), (k, other)
        B, I, V = data["B" + a][sl], data["I" + a][sl], data["V" + a][sl]
        np.testing.assert_allclose(I, B / system.centre_T_per_A[a], rtol=1e-12, atol=1e-15)
        assert np.abs(I).max() <= I0 * (1 + 1e-9) and np.abs(I).max() >= system.envelope.rise_level * I0
        assert np.abs(I).max() <= d.current_limit_A and np.abs(V).max() <= d.voltage_limit_V * (1 + 1e-12)
        # the commanded wave is +B0 along the phase's axis for the first half of each cycle
        half = np.mod((data["time"][sl] - plan.start_times_s[k]) * p.frequency_Hz, 1.0) < 0.5
        assert sign * B[half].mean() > 0.8 * B0 and sign * B[~half].mean() < -0.8 * B0
        # V = R i + L di/dt: where the current is flat, V = R i (R from the coil file)
        flat = np.r_[np.abs(np.diff(I)) < 1e-9 * I0, False]
        assert flat.sum() > 0.5 * flat.size
        np.testing.assert_allclose(V[flat], d.resistance_ohm * I[flat], rtol=1e-6, atol=1e-9)
    with open(files["coil_program_csv"]) as fh:
        header = fh.readline().strip().split(",")
    table = np.loadtxt(files["coil_program_csv"], delimiter=",", skiprows=1)
    assert table.shape == (N, len(header))
    for j, name in enumerate(header):
        key = name.split("_")[0]
        np.testing.assert_allclose(table[:, j], data[key], rtol=1e-8, atol=1e-12 * max(1.0, np.abs(data[key]).max()))


def test_an_amplitude_beyond_the_drivers_is_one_line_naming_axis_frequency_and_limit(tmp_path):
    req = _request(tmp_path / "req.toml", amplitude_T=30e-3, count=4)
    res = runner.invoke(app, ["plan", str(req), "--out", str(tmp_path / "out"), "--workers", "1"])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.startswith("error: ")]
    assert len(lines) == 1 and "Traceback" not in res.output
    assert "axis x, 0.3 Hz" in lines[0] and "voltage limit of 48 V" in lines[0]


def test_any_direction_with_coils_is_refused(tmp_path):
    req = _request(tmp_path / "req.toml", count=4, directions="any")
    res = runner.invoke(app, ["plan", str(req), "--out", str(tmp_path / "out"), "--workers", "1"])
    assert res.exit_code == 2
    assert "'any'" in [ln for ln in res.output.splitlines() if ln.startswith("error: ")][0]


def test_check_phase_names_the_rise_limit():
    s = load_coils(EX / "coils" / "helmholtz_10cm.toml")
    check_phase(s, Phase(axis="z", frequency_Hz=5.0, n_cycles=1))
    with pytest.raises(CoilLimitError, match=r"axis -z, 20 Hz: 7 mT takes .* ms to reach 95%"):
        check_phase(s, Phase(axis="-z", frequency_Hz=20.0, n_cycles=1))


def test_execute_feels_the_field_fn_and_local_amplitude():
    s = load_coils(EX / "coils" / "helmholtz_5cm.toml")
    plan = Plan(phases=[Phase(axis="x", frequency_Hz=2.0, n_cycles=3)], robots=["a"])
    starts = np.array([[0.0, 0.0, 0.0]])
    ideal = execute(plan, [Robot(name="a")], starts)
    same = execute(plan, [Robot(name="a")], starts, field_fn=lambda p, pos: p.drive)
    np.testing.assert_array_equal(ideal.final_positions_m, same.final_positions_m)
    d = CoilDrive(s)
    assert d(plan.phases[0], np.zeros(3)).amplitude_T == pytest.approx(7e-3, rel=1e-12)
    far = d(plan.phases[0], np.array([0.0, 0.016, 0.0]))
    assert far.amplitude_T != pytest.approx(7e-3, rel=1e-4)  # the 5 cm pair at 16 mm off axis
    assert far.amplitude_T / far.driver.tesla_per_amp == pytest.approx(7e-3 / s.centre_T_per_A["x"])  # same current


def test_coils_command_writes_the_field_map_envelope_and_waveforms(tmp_path):
    res = runner.invoke(app, ["coils", str(EX / "coils" / "helmholtz_5cm.toml"), "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    for f in ("field_map.png", "envelope.png", "waveforms.png"):
        assert (tmp_path / f).is_file()
    system = load_coils(EX / "coils" / "helmholtz_5cm.toml")
    env = system.envelope
    rows = list(csv.DictReader((tmp_path / "envelope.csv").read_text().splitlines()))
    md = (tmp_path / "coils.md").read_text()
    head = next(ln for ln in md.splitlines() if ln.startswith("| axis |"))
    col = {c.strip(): i for i, c in enumerate(head.strip("|").split("|"))}
    for a in ("x", "y", "z"):
        d = system.driver(a)
        k = d.tesla_per_amp
        ax = [r for r in rows if r["axis"] == a]
        f = np.array([float(r["frequency_Hz"]) for r in ax])
        b = np.array([float(r["max_amplitude_T"]) for r in ax])
        assert f.size > 10 and np.all(np.diff(f) > 0) and np.all(np.diff(b) <= 1e-15)  # falls with frequency
        for r, fr, bm in zip(ax, f, b):  # each row's amplitude is the limit it names
            if r["limit"] == "current":
                assert bm == pytest.approx(d.current_limit_A * k, rel=1e-12)
            elif r["limit"] == "voltage":
                assert bm == pytest.approx(d.voltage_limit_V / d.resistance_ohm * k, rel=1e-12)
            else:
                assert r["limit"] == "rise time", r
                if bm > 0:  # at that amplitude the rise takes the envelope's share of the half period
                    tr = rise_time_s(d, bm / k, fr, env.rise_level)
                    assert tr == pytest.approx(env.max_rise_fraction * 0.5 / fr, rel=1e-3), (a, fr)
        assert ax[0]["limit"] == "current"  # 5 A x 2 mT/A ~ 10 mT at low frequency
        # coils.md: the current at 7 mT and the highest frequency the envelope allows it
        line = next(ln for ln in md.splitlines() if ln.startswith(f"| {a} | helmholtz |"))
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert float(cells[col["mT/A"]]) == pytest.approx(k * 1e3, abs=5e-4)
        assert float(cells[col["I at B0 (A)"]]) == pytest.approx(7e-3 / k, abs=5e-3)
        f_hi = float(cells[col["highest f at B0 (Hz)"]])
        assert np.all(b[f < 0.99 * f_hi] >= 7e-3) and np.all(b[f > 1.01 * f_hi] < 7e-3)
        assert limit_text(system, a, 0.99 * f_hi, 7e-3) is None and limit_text(system, a, 1.01 * f_hi, 7e-3)


def test_coils_command_mistakes_are_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[axes.x]\nradius_m = 0.1\nturns = 10\nresistance_ohm = 1.0\ninductance_H = 0.01\n')
    res = runner.invoke(app, ["coils", str(bad), "--out", str(tmp_path / "o")])
    lines = [ln for ln in res.output.splitlines() if ln.startswith("error: ")]
    assert res.exit_code == 2 and len(lines) == 1 and "axes.y" in lines[0] and str(bad) in lines[0]
