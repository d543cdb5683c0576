"""A user's mistake ends in one clear line (file/field, value, what is allowed), never a traceback."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from paddlebot.cli import app

EX = Path(__file__).resolve().parents[1] / "examples"
DEFAULT = (EX / "robots" / "default.toml").read_text()
REQUEST = (EX / "plans" / "paper_sec25_signed.toml").read_text().replace(
    'config = "../robots/', f'config = "{(EX / "robots").as_posix()}/')
runner = CliRunner()


def _write(tmp: Path, name: str, text: str) -> str:
    p = tmp / name
    p.write_text(text)
    return str(p)


def _robot_without(key: str) -> str:
    return "\n".join(line for line in DEFAULT.splitlines() if not line.startswith(f"{key} ="))


# (case id, argv builder (tmp -> argv), regex the single error line must match)
CASES = [
    ("malformed TOML", lambda t: ["simulate", _write(t, "bad.toml", DEFAULT.replace("length_m = 60e-6", "length_m = 60e-6 x"))],
     r"bad\.toml: invalid TOML: .*\(at line \d+, column \d+\)"),
    ("empty robot file", lambda t: ["simulate", _write(t, "empty.toml", "")],
     r"empty\.toml: no \[robot\] table"),
    ("missing physical key", lambda t: ["simulate", _write(t, "nolen.toml", _robot_without("length_m"))],
     r"nolen\.toml: missing required key\(s\) robot\.cilium\.length_m \("),
    ("number as a string", lambda t: ["simulate", _write(t, "str.toml", DEFAULT.replace("length_m = 60e-6", 'length_m = "60e-6"'))],
     r"robot\.cilium\.length_m = '60e-6' must be a number .* in \[1e-06, 0\.01\] m"),
    ("NaN parameter", lambda t: ["simulate", _write(t, "nan.toml", DEFAULT.replace("radius_m = 15e-6", "radius_m = nan"))],
     r"robot\.disk\.radius_m = nan must be a finite number"),
    ("unknown key", lambda t: ["simulate", _write(t, "unk.toml", DEFAULT.replace("[robot.disk]", "[robot.disk]\nradius = 1"))],
     r"robot\.disk\.radius: unknown key"),
    ("field in mT out of range", lambda t: ["simulate", str(EX / "robots" / "default.toml"), "--field-mT", "7000"],
     r"--field-mT = 7000 is outside the allowed range \[0, 1000\] mT"),
    ("frequency out of range", lambda t: ["simulate", str(EX / "robots" / "default.toml"), "--frequency", "0"],
     r"--frequency = 0 is outside the allowed range \[0\.001, 10000\] Hz"),
    ("--out is a file", lambda t: ["simulate", str(EX / "robots" / "default.toml"), "--out", _write(t, "afile", "")],
     r"--out .*afile: is a file; give a directory"),
    ("--out under a file", lambda t: ["simulate", str(EX / "robots" / "default.toml"), "--out",
                                      str(Path(_write(t, "afile", "")) / "sub" / "dir")],
     r"--out .*afile/sub/dir: lies under .*afile, which is a file"),
    ("NaN plan target", lambda t: ["plan", _write(t, "req.toml", REQUEST.replace("target_mm = [7.0, 11.0, 15.0]",
                                                                                    "target_mm = [nan, 11.0, 15.0]"))],
     r"req\.toml: robots\.0\.target_mm\.0 = nan must be a finite number"),
    ("plan config missing", lambda t: ["plan", _write(t, "req.toml", REQUEST.replace("robot1.toml", "nope.toml"))],
     r"req\.toml: robots\[0\]\.config = .*nope\.toml.*no such file"),
    ("plan --out is a file", lambda t: ["plan", _write(t, "req.toml", REQUEST), "--out", _write(t, "afile", "")],
     r"--out .*afile: is a file"),
    ("reproduce --out is a file", lambda t: ["reproduce", "--out", _write(t, "afile", "")],
     r"--out .*afile: is a file"),
    ("reproduce --control-trials negative", lambda t: ["reproduce", "--control-trials", "-1", "--out", str(t / "o")],
     r"--control-trials -1: must lie in \[0, 1000\]"),
    ("robot file missing", lambda t: ["simulate", str(t / "nope.toml")], r"nope\.toml: no such file"),
    ("plan request missing", lambda t: ["plan", str(t / "nope.toml")], r"nope\.toml: no such file"),
    ("robot file is a directory", lambda t: ["simulate", str(t)], r": is a directory, not a TOML file"),
    ("sweep study missing", lambda t: ["sweep", str(t / "nope.toml")], r"nope\.toml.*(not found|no such file)"),
    ("sweep study malformed", lambda t: ["sweep", _write(t, "study.toml", "[sweep\nname = 'x'\n")],
     r"study\.toml.*(invalid TOML|cannot parse TOML).*line \d+"),
]


@pytest.mark.parametrize("argv, pattern", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_ends_in_one_clear_line(tmp_path, argv, pattern):
    res = runner.invoke(app, argv(tmp_path))
    assert res.exit_code != 0
    assert "Traceback" not in res.output
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1, res.output
    assert lines[0].startswith("error: ")
    assert re.search(pattern, lines[0]), lines[0]


def test_sweep_base_follows_the_robot_file_rules(tmp_path):
    base = tmp_path / "partial.toml"
    base.write_text("[robot.cilium]\nlength_m = 60e-6\n")
    study = _write(tmp_path, "study.toml", f'[sweep]\nname = "s"\nbase = "{base.as_posix()}"\n'
                                           '[sweep.axes]\n"field.frequency_Hz" = [1.0]\n')
    res = runner.invoke(app, ["sweep", study, "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "Traceback" not in res.output
    line = res.output.strip()
    assert line.startswith("error: ") and "\n" not in line
    assert "partial.toml: missing required key(s) robot.n_paddles" in line


# ------------------------------------------------------------------------------------------
# each case below used to end in a traceback, a hang, raw pydantic text or silent acceptance;
# every check fires before any speed map, sweep point or cluster is computed or started
# ------------------------------------------------------------------------------------------
STUDY = (EX / "studies" / "fig5_disk_radius.toml").read_text().replace(
    'base = "../robots/', f'base = "{(EX / "robots").as_posix()}/')
COILS = (EX / "coils" / "helmholtz_10cm.toml").read_text()
ALLOWED_SCHEDULER = r"give tcp://HOST:PORT"


def _study(t: Path, text: str = STUDY) -> str:
    return _write(t, "study.toml", text)


def _request(t: Path, text: str) -> str:
    return _write(t, "req.toml", text)


def _same_targets_request() -> str:
    out = []
    start = None
    for line in REQUEST.splitlines():
        if line.startswith("start_mm ="):
            start = line.split("=", 1)[1].strip()
        if line.startswith("target_mm =") and start is not None:
            line = f"target_mm = {start}"
        out.append(line)
    return "\n".join(out) + "\n"


def _robot_dir_request(t: Path, robot1_text: str) -> str:
    """REQUEST with robot1 taken from a copy in ``t`` (edited to ``robot1_text``)."""
    (t / "robot1.toml").write_text(robot1_text)
    text = REQUEST.replace(f'config = "{(EX / "robots").as_posix()}/robot1.toml"', 'config = "robot1.toml"')
    return _request(t, text)


CASES2 = [
    # tracebacks
    ("sweep --out is a file", lambda t: ["sweep", _study(t), "--out", _write(t, "afile", "")],
     r"^error: --out .*afile: is a file; give a directory$"),
    ("sweep --out cannot be created", lambda t: ["sweep", _study(t), "--out", "/proc/x"],
     r"^error: --out /proc/x: cannot create the directory \("),
    ("sweep --scheduler not an address", lambda t: ["sweep", _study(t), "--scheduler", "notaurl", "--out", str(t / "o")],
     rf"^error: --scheduler 'notaurl': missing :PORT; {ALLOWED_SCHEDULER}"),
    ("plan --scheduler not an address", lambda t: ["plan", _request(t, REQUEST), "--scheduler", "notaurl", "--out", str(t / "o")],
     rf"^error: --scheduler 'notaurl': missing :PORT; {ALLOWED_SCHEDULER}"),
    ("plan --scheduler bad port", lambda t: ["plan", _request(t, REQUEST), "--scheduler", "tcp://h:0", "--out", str(t / "o")],
     rf"^error: --scheduler 'tcp://h:0': the port must be 1-65535; {ALLOWED_SCHEDULER}"),
    ("control --seed negative", lambda t: ["control", _request(t, REQUEST), "--seed", "-1", "--out", str(t / "o")],
     r"^error: --seed -1: must be >= 0$"),
    # hangs / inconsistent
    ("sweep --workers -1", lambda t: ["sweep", _study(t), "--workers", "-1", "--out", str(t / "o")],
     r"^error: --workers -1: must be a whole number >= 1 \(leave it out for one per core\)$"),
    ("plan --workers -1", lambda t: ["plan", _request(t, REQUEST), "--workers", "-1", "--out", str(t / "o")],
     r"^error: --workers -1: must be a whole number >= 1"),
    ("sweep --workers 0", lambda t: ["sweep", _study(t), "--workers", "0", "--out", str(t / "o")],
     r"^error: --workers 0: must be a whole number >= 1"),
    ("control --workers 0", lambda t: ["control", _request(t, REQUEST), "--workers", "0", "--out", str(t / "o")],
     r"^error: --workers 0: must be a whole number >= 1"),
    ("reproduce --workers 0", lambda t: ["reproduce", "--workers", "0", "--out", str(t / "o")],
     r"^error: --workers 0: must be a whole number >= 1"),
    ("design --workers 0", lambda t: ["design", str(EX / "design" / "paper_targets.toml"), "--workers", "0",
                                      "--out", str(t / "o")],
     r"^error: --workers 0: must be a whole number >= 1"),
    # wrong or raw text
    ("coils --field-mT beyond the drivers", lambda t: ["coils", str(EX / "coils" / "helmholtz_10cm.toml"),
                                                       "--field-mT", "100", "--out", str(t / "o")],
     r"^error: --field-mT = 100 \(.*helmholtz_10cm\.toml\): axis x needs 50\.1 A .*above its driver's "
     r"voltage_limit_V = 48 V .*; allowed \(0, [\d.]+\] mT for this coil system$"),
    ("coil turns = 0", lambda t: ["coils", _write(t, "c.toml", COILS.replace("turns = 222 ", "turns = 0 ")),
                                  "--out", str(t / "o")],
     r"^error: .*c\.toml: axes\.x\.turns = 0 is outside the allowed range \[1, 1e\+06\] turns$"),
    ("coil negative resistance", lambda t: ["coils", _write(t, "c.toml", COILS.replace("resistance_ohm = 7.4", "resistance_ohm = -1.0")),
                                            "--out", str(t / "o")],
     r"^error: .*c\.toml: axes\.y\.resistance_ohm = -1\.0 is outside the allowed range \[0\.0001, 100000\] ohm$"),
    ("coil radius 0", lambda t: ["coils", _write(t, "c.toml", COILS.replace("radius_m = 0.100", "radius_m = 0.0")),
                                 "--out", str(t / "o")],
     r"^error: .*c\.toml: axes\.x\.radius_m = 0\.0 is outside the allowed range \[0\.001, 10\] m"),
    ("coil voltage limit 0", lambda t: ["coils", _write(t, "c.toml", COILS.replace("voltage_limit_V = 48.0", "voltage_limit_V = 0.0")),
                                        "--out", str(t / "o")],
     r"^error: .*c\.toml: driver\.voltage_limit_V = 0\.0 is outside the allowed range \[0\.001, 100000\] V$"),
    ("model check quotes no table", lambda t: ["simulate", _write(t, "ml.toml", DEFAULT.replace("magnetized_length_m = 2.5e-6",
                                                                                                  "magnetized_length_m = 80e-6"))],
     r"^error: .*ml\.toml: robot\.cilium: magnetized_length_m = 8e-05 must be <= length_m = 6e-05 m$"),
    ("coil model check quotes no table", lambda t: ["coils", _write(t, "c.toml", COILS.replace('kind = "helmholtz"\nradius_m = 0.100',
                                                                                                'kind = "custom"\nradius_m = 0.100')),
                                                    "--out", str(t / "o")],
     r"^error: .*c\.toml: axes\.x: spacing_m is required for kind = 'custom'"),
    ("sweep model check quotes no table", lambda t: ["sweep", _study(t, STUDY + "\n[robot.cilium]\nmagnetized_length_m = 80e-6\n"),
                                                     "--out", str(t / "o")],
     r"^error: .*study\.toml: sweep 'fig5_disk_radius': robot\.cilium: magnetized_length_m = 8e-05 must be <= "
     r"length_m = 6e-05 m$"),
    ("sweep override out of range names unit", lambda t: ["sweep", _study(t, STUDY + "\n[robot.cilium]\nlength_m = 60\n"),
                                                          "--out", str(t / "o")],
     r"^error: .*study\.toml: sweep 'fig5_disk_radius': robot\.cilium\.length_m = 60 is outside the allowed range "
     r"\[1e-06, 0\.01\] m"),
    ("request's robot file named", lambda t: ["plan", _robot_dir_request(t, (EX / "robots" / "robot1.toml").read_text()
                                                                          .replace("length_m = 60e-6", "length_m = 60")),
                                              "--out", str(t / "o")],
     r"^error: .*req\.toml: robots\[0\] \(robot1\), config .*robot1\.toml: robot\.cilium\.length_m = 60 is outside "
     r"the allowed range \[1e-06, 0\.01\] m"),
    ("misspelt key suggested", lambda t: ["simulate", _write(t, "typo.toml", DEFAULT.replace("\nlength_m = 60e-6", "\nlenght_m = 60e-6"))],
     r"^error: .*typo\.toml: robot\.cilium\.lenght_m: unknown key; did you mean length_m\?$"),
    ("unknown key lists the allowed", lambda t: ["simulate", _write(t, "unk.toml", DEFAULT.replace("[robot.disk]", "[robot.disk]\nfoo = 1"))],
     r"^error: .*unk\.toml: robot\.disk\.foo: unknown key \(allowed: radius_m, time_constant_s, .*\)$"),
    # accepted silently
    ("sweep bound as a string", lambda t: ["sweep", _study(t, STUDY.replace("start = 0.0", 'start = "0.0"')), "--out", str(t / "o")],
     r"^error: .*study\.toml: sweep 'fig5_disk_radius': axis 'robot\.disk\.radius_m': start = '0\.0' must be a finite "
     r"number \(not a string"),
    ("plan target beyond the workspace", lambda t: ["plan", _request(t, REQUEST.replace("target_mm = [7.0, 11.0, 15.0]",
                                                                                        "target_mm = [7000.0, 11.0, 15.0]")),
                                                    "--out", str(t / "o")],
     r"^error: .*req\.toml: robots\.0: target_mm = \[7000, 11, 15\] \(robot1\) is outside the workspace: each "
     r"coordinate must lie in \[-100, 100\] mm"),
    ("plan start beyond the workspace", lambda t: ["plan", _request(t, REQUEST.replace("start_mm = [1.0, 0.0, 3.0]",
                                                                                       "start_mm = [1.0, 0.0, -300.0]")),
                                                   "--out", str(t / "o")],
     r"^error: .*req\.toml: robots\.1: start_mm = \[1, 0, -300\] \(robot2\) is outside the workspace"),
    ("plan with nothing to do", lambda t: ["plan", _request(t, _same_targets_request()), "--out", str(t / "o")],
     r"^error: .*req\.toml: robots: every target equals its start: nothing to plan$"),
    ("control with nothing to do", lambda t: ["control", _request(t, _same_targets_request()), "--out", str(t / "o")],
     r"^error: .*req\.toml: robots: every target equals its start: nothing to plan$"),
]


@pytest.mark.parametrize("argv, pattern", [c[1:] for c in CASES2], ids=[c[0] for c in CASES2])
def test_more_bad_input_ends_in_one_clear_line_before_any_work(tmp_path, argv, pattern, monkeypatch):
    import paddlebot.studies.speedmap

    def no_work(*a, **k):
        raise AssertionError("the check must fire before any cluster is started or speed map computed")

    monkeypatch.setattr("dask.distributed.LocalCluster", no_work)  # dask_client imports it when called
    monkeypatch.setattr("dask.distributed.Client", no_work)
    monkeypatch.setattr(paddlebot.studies.speedmap, "speed_map", no_work)
    monkeypatch.setattr(paddlebot.studies.speedmap, "speed_maps", no_work)
    res = runner.invoke(app, argv(tmp_path))
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output and (res.exception is None or isinstance(res.exception, SystemExit))
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1, res.output
    assert re.search(pattern, lines[0]), lines[0]
    assert "{" not in lines[0] and len(lines[0]) < 400, lines[0]  # never a whole table as the value


def test_unreachable_scheduler_is_one_line_after_a_short_timeout(tmp_path, monkeypatch):
    import socket
    import time

    import paddlebot.cluster

    monkeypatch.setattr(paddlebot.cluster, "CONNECT_TIMEOUT_S", 1)  # the CLI's is 10 s
    with socket.socket() as s:  # a free port with nothing listening
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    t0 = time.perf_counter()
    res = runner.invoke(app, ["sweep", _study(tmp_path), "--scheduler", address, "--out", str(tmp_path / "o")])
    assert time.perf_counter() - t0 < 20
    assert res.exit_code == 2 and "Traceback" not in res.output, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert lines == [f"error: --scheduler '{address}': no Dask scheduler answered within 1 s (connect timeout); "
                     "check the address and that `dask scheduler` runs there and is reachable"], res.output


def test_no_periodic_steady_state_names_robot_and_frequency(tmp_path):
    robot = _write(tmp_path, "march.toml", DEFAULT + '\n[solver]\nmethod = "march"\nmax_periods = 3\naccuracy = "fixed"\n')
    res = runner.invoke(app, ["simulate", robot, "--frequency", "10", "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "Traceback" not in res.output, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and re.match(r"error: robot 'default' at 10 Hz, 0\.007 T: no periodic steady state after 3 "
                                        r"periods .*raise solver\.max_periods", lines[0]), res.output


def test_store_repair_is_one_warning_line(tmp_path):
    from paddlebot.studies import SweepSpec, run_sweep
    from paddlebot.testing import SyntheticPoint

    study = _study(tmp_path, STUDY.replace("num = 11", "num = 3"))
    spec = SweepSpec.from_toml(study)
    store = tmp_path / "o" / f"{spec.name}.zarr"
    run_sweep(spec, store=store, client="serial", point_fn=SyntheticPoint(), progress=False)
    chunks = [p for p in (store / "mean_speed" / "c").rglob("*") if p.is_file()]
    chunks[0].write_bytes(b"\x00garbage\xff" * 5)  # a damaged export: re-exported from the (intact) records
    res = runner.invoke(app, ["sweep", study, "--out", str(tmp_path / "o")])  # every point done: nothing computed
    assert res.exit_code == 0, res.output
    warned = [ln for ln in res.output.splitlines() if ln.startswith("warning: ")]
    assert len(warned) == 1 and "Zarr export does not read back" in warned[0] and str(store) in warned[0], res.output
    assert "StoreRepairWarning" not in res.output and "warnings.warn" not in res.output, res.output


def _fake_verified_run(monkeypatch, errors_um):
    """plan_and_verify replaced by a run whose verification has these simulated errors (no maps, no cluster)."""
    import contextlib
    import types

    import numpy as np

    import paddlebot.cluster
    import paddlebot.workflows.plan
    from paddlebot.control.openloop.verify import Verification

    n = len(errors_um)
    targets = np.zeros((n, 3)) + 1e-3
    simulated = targets + np.array([[e * 1e-6, 0.0, 0.0] for e in errors_um])
    ver = Verification(robots=[f"robot{i + 1}" for i in range(n)], targets_m=targets, predicted_m=targets,
                       simulated_m=simulated, tolerance_m=10e-6, execution=None)
    run = types.SimpleNamespace(verification=ver, coils=None, coils_text="",
                                result=types.SimpleNamespace(starts_m=np.zeros((n, 3))))
    monkeypatch.setattr(paddlebot.workflows.plan, "plan_and_verify", lambda *a, **k: run)
    monkeypatch.setattr(paddlebot.cluster, "dask_client", lambda *a, **k: contextlib.nullcontext(None))


@pytest.mark.parametrize("strict", [False, True])
def test_failed_verification_says_why_in_one_line_and_exits_1_under_strict(tmp_path, monkeypatch, strict):
    """A plan that misses in simulation is a result (exit 0, the line says so) unless --strict (exit 1)."""
    _fake_verified_run(monkeypatch, [55.0, 3.0, 230.0])
    res = runner.invoke(app, ["plan", _request(tmp_path, REQUEST), "--out", str(tmp_path / "o")]
                        + (["--strict"] if strict else []))
    assert res.exit_code == (1 if strict else 0), res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert lines[-1].startswith("verification: tolerance missed: 2 of 3 robots (robot1, robot3) end outside the "
                                "request's tolerance of 10 um (worst 230.0 um)"), res.output
    assert lines[-1].endswith("Exit 1 (--strict)." if strict else "--strict exits 1."), res.output
    assert "tolerance missed" not in "\n".join(lines[:-1])  # one reason line, after the table
    assert any("verification by simulation" in ln for ln in lines[:-1])


def test_met_verification_exits_0(tmp_path, monkeypatch):
    _fake_verified_run(monkeypatch, [5.0, 3.0, 9.0])
    res = runner.invoke(app, ["plan", _request(tmp_path, REQUEST), "--out", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    assert res.output.strip().splitlines()[-1] == "Every robot ends within the request's tolerance of 10 um."


# ------------------------------------------------------------------------------------------
# output folders, session logs, names, seeds, sizes and options: one line each, before any work
# (an unwritable --out/--log, a log that is no session's, a name that cannot name a file, a seed
# out of range, a sweep too large to run, an option's own name), and the command line's basics
# ------------------------------------------------------------------------------------------
DESIGN = (EX / "design" / "paper_targets.toml").read_text().replace(
    'base = "../robots/', f'base = "{(EX / "robots").as_posix()}/')
SYS_READ_ONLY = Path("/sys")  # an existing directory no one may create files in, root included (Linux)


def _free_port() -> str:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return str(s.getsockname()[1])


def _lab(t: Path, log: Path | str) -> list[str]:
    return ["lab", _request(t, REQUEST), "--log", str(log), "--port", _free_port()]


def _log_with(t: Path, files: dict[str, str]) -> Path:
    d = t / "log"
    d.mkdir()
    for name, text in files.items():
        (d / name).write_text(text)
    return d


def _unwritable_argv(command: str, t: Path, out: str) -> list[str]:
    return {
        "simulate": ["simulate", str(EX / "robots" / "default.toml"), "--out", out],
        "coils": ["coils", str(EX / "coils" / "helmholtz_10cm.toml"), "--out", out],
        "plan": ["plan", _request(t, REQUEST), "--out", out],
        "sweep": ["sweep", _study(t), "--out", out],
        "reproduce": ["reproduce", "--out", out],
        "lab": _lab(t, out),
    }[command]


CASES_INPUT = [
    ("session.json not JSON", lambda t: _lab(t, _log_with(t, {"session.json": "{not json"})),
     r"^error: --log .*log: session\.json is not a session log's \(not JSON: .*\); give a new --log directory to "
     r"start a new session$"),
    ("session.json without a session key", lambda t: _lab(t, _log_with(t, {"session.json": "[1, 2]"})),
     r"^error: --log .*log: session\.json is not a session log's \(no session key in it\); give a new --log"),
    ("a user's own positions.csv", lambda t: _lab(t, _log_with(t, {"positions.csv": "t,x\n0,1\n"})),
     r"^error: --log .*log: holds positions\.csv but no session\.json, so it is not a session log; give a new "
     r"--log directory to start a new session \(or the directory of a logged session to resume it\)$"),
    ("a user's own events.jsonl", lambda t: _lab(t, _log_with(t, {"events.jsonl": "{}\n", "notes.txt": "mine"})),
     r"^error: --log .*log: holds events\.jsonl but no session\.json, so it is not a session log"),
    ("robot name with a slash", lambda t: ["simulate", _write(t, "n.toml", DEFAULT.replace('name = "default"', 'name = "a/b"')),
                                           "--out", str(t / "o")],
     r"^error: .*n\.toml: robot\.name: 'a/b' must be a non-empty name without '/', '\\' or control characters "
     r"\(NUL, newline, \.\.\.\): it names output files$"),
    ("robot name with a NUL", lambda t: ["simulate", _write(t, "n.toml", DEFAULT.replace('name = "default"',
                                                                                          'name = "a\\u0000b"')),
                                         "--out", str(t / "o")],
     r"^error: .*n\.toml: robot\.name: 'a\\x00b' must be a non-empty name without"),
    ("request robot name with a slash", lambda t: ["plan", _request(t, REQUEST.replace('name = "robot1"', 'name = "../r1"')),
                                                   "--out", str(t / "o")],
     r"^error: .*req\.toml: robots\.0\.name: '\.\./r1' must be a non-empty name without '/'"),
    ("design --seed beyond 2**32 - 1", lambda t: ["design", str(EX / "design" / "paper_targets.toml"),
                                                  "--seed", "99999999999999999999999", "--out", str(t / "o")],
     r"^error: --seed 99999999999999999999999: must lie in \[0, 4294967295\] \(2\*\*32 - 1\)$"),
    ("design seed = 2**32 in the file", lambda t: ["design", _write(t, "d.toml", DESIGN.replace("\nseed = 0", "\nseed = 4294967296", 1)),
                                                   "--out", str(t / "o")],
     r"^error: .*d\.toml: design\.targets\.seed = 4294967296 is outside the allowed range \[0, 4294967295\]$"),
    ("sweep num = 10000000", lambda t: ["sweep", _study(t, STUDY.replace("num = 11", "num = 10000000")), "--out", str(t / "o")],
     r"^error: .*study\.toml: sweep 'fig5_disk_radius': axis 'robot\.disk\.radius_m': num = 10000000 is above the cap "
     r"of 10000 values per axis \(each point is a simulation\)$"),
    ("sweep grid of 10**6 points", lambda t: ["sweep", _study(t, STUDY.replace(
        '"robot.disk.radius_m" = { start = 0.0, stop = 30e-6, num = 11, spacing = "linear" }',
        '"robot.disk.radius_m" = { start = 0.0, stop = 30e-6, num = 1000 }\n'
        '"field.frequency_Hz" = { start = 0.1, stop = 10.0, num = 1000 }')), "--out", str(t / "o")],
     r"^error: .*study\.toml: sweep 'fig5_disk_radius': axes: the grid has 1000000 points \(1000 x 1000\), above the "
     r"cap of 100000 points \(each point is a simulation\); split it into several sweeps$"),
    ("--waveform triangle", lambda t: ["simulate", str(EX / "robots" / "default.toml"), "--waveform", "triangle",
                                       "--out", str(t / "o")],
     r"^error: --waveform 'triangle': allowed square, sine$"),
    ("--segments 0", lambda t: ["simulate", str(EX / "robots" / "default.toml"), "--segments", "0", "--out", str(t / "o")],
     r"^error: --segments = 0 is outside the allowed range \[4, 2000\] links$"),
    ("--segments above max_segments", lambda t: ["simulate", str(EX / "robots" / "default.toml"), "--segments", "1000",
                                                 "--out", str(t / "o")],
     r"^error: --segments 1000: with solver\.accuracy = 'controlled' \(.*default\.toml\) the first mesh must not exceed "
     r"solver\.max_segments = 384 links$"),
    ("a BOM is read past", lambda t: ["simulate", _write(t, "bom.toml", "\ufeff" + DEFAULT.replace("radius_m = 15e-6", "radius_m = nan")),
                                      "--out", str(t / "o")],
     r"^error: .*bom\.toml: robot\.disk\.radius_m = nan must be a finite number"),
    ("empty vary entry", lambda t: ["design", _write(t, "d.toml", DESIGN.replace('"cilium.length_m" = [40e-6, 200e-6]',
                                                                                   '"cilium.length_m" = []')),
                                    "--out", str(t / "o")],
     r"^error: .*d\.toml: design\.vary\.cilium\.length_m = \[\]: too few values \(0 given, 2 needed\)$"),
    ("vary entry of one value", lambda t: ["design", _write(t, "d.toml", DESIGN.replace('"cilium.length_m" = [40e-6, 200e-6]',
                                                                                         '"cilium.length_m" = [40e-6]')),
                                           "--out", str(t / "o")],
     r"^error: .*d\.toml: design\.vary\.cilium\.length_m = \[4e-05\]: too few values \(1 given, 2 needed\)$"),
]


@pytest.mark.parametrize("argv, pattern", [c[1:] for c in CASES_INPUT], ids=[c[0] for c in CASES_INPUT])
def test_bad_input_of_every_kind_is_one_line_before_any_work(tmp_path, argv, pattern, monkeypatch):
    test_more_bad_input_ends_in_one_clear_line_before_any_work(tmp_path, argv, pattern, monkeypatch)


UNWRITABLE_COMMANDS = ["simulate", "coils", "plan", "sweep", "reproduce", "lab"]


@pytest.mark.skipif(not SYS_READ_ONLY.is_dir(), reason="needs Linux's /sys")
@pytest.mark.parametrize("command", UNWRITABLE_COMMANDS)
def test_an_existing_directory_no_one_can_write_is_one_line(tmp_path, monkeypatch, command):
    """/sys exists and refuses new files even to root, so the check is the real one (by creating a file)."""
    option = "--log" if command == "lab" else "--out"
    pattern = (rf"^error: {option} /sys: cannot write files into the directory \((Permission denied|Read-only file "
               rf"system)\); give a directory you can write$")
    test_more_bad_input_ends_in_one_clear_line_before_any_work(
        tmp_path, lambda t: _unwritable_argv(command, t, str(SYS_READ_ONLY)), pattern, monkeypatch)


@pytest.mark.skipif(not SYS_READ_ONLY.is_dir(), reason="needs Linux's /sys")
def test_a_directory_that_cannot_be_made_under_one_no_one_can_write_is_one_line(tmp_path, monkeypatch):
    test_more_bad_input_ends_in_one_clear_line_before_any_work(
        tmp_path, lambda t: _unwritable_argv("sweep", t, "/sys/paddlebot/out"),
        r"^error: --out /sys/paddlebot/out: cannot create the directory \((Permission denied|Read-only file system) "
        r"in /sys\)$", monkeypatch)


def _permission_bits_apply(tmp: Path) -> bool:
    """Whether a directory of mode 0o500 refuses a new file here (root, or CAP_DAC_OVERRIDE, ignores the bits)."""
    d = tmp / "probe"
    d.mkdir()
    d.chmod(0o500)
    try:
        (d / "f").touch()
    except PermissionError:
        return True
    finally:
        d.chmod(0o700)
    return False


@pytest.mark.parametrize("command", ["simulate", "lab"])
def test_a_directory_without_write_permission_is_one_line(tmp_path, monkeypatch, command):
    if not _permission_bits_apply(tmp_path):
        pytest.skip("permission bits are ignored here (root): the /sys test checks the real refusal")
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        option = "--log" if command == "lab" else "--out"
        test_more_bad_input_ends_in_one_clear_line_before_any_work(
            tmp_path, lambda t: _unwritable_argv(command, t, str(locked)),
            rf"^error: {option} .*locked: cannot write files into the directory \(Permission denied\)", monkeypatch)
    finally:
        locked.chmod(0o700)


def test_a_bom_is_skipped_by_the_one_toml_loader(tmp_path):
    from paddlebot.configfiles import load_toml

    plain = _write(tmp_path, "plain.toml", DEFAULT)
    (tmp_path / "bom.toml").write_bytes(b"\xef\xbb\xbf" + DEFAULT.encode())
    assert load_toml(tmp_path / "bom.toml") == load_toml(plain)


@pytest.mark.parametrize("command", ["sweep", "plan", "design", "control", "reproduce"])
def test_an_unreachable_scheduler_leaves_no_output_folder(tmp_path, monkeypatch, command):
    import socket

    import paddlebot.cluster

    monkeypatch.setattr(paddlebot.cluster, "CONNECT_TIMEOUT_S", 1)
    with socket.socket() as s:  # a free port with nothing listening
        s.bind(("127.0.0.1", 0))
        address = f"tcp://127.0.0.1:{s.getsockname()[1]}"
    out = tmp_path / "new" / "out"
    first = {"sweep": [_study(tmp_path)], "plan": [_request(tmp_path, REQUEST)], "design": [str(EX / "design" / "paper_targets.toml")],
             "control": [_request(tmp_path, REQUEST)], "reproduce": []}[command]
    res = runner.invoke(app, [command, *first, "--scheduler", address, "--out", str(out)])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"error: --scheduler '{address}': no Dask scheduler answered"), res.output
    assert not (tmp_path / "new").exists()


def test_version():
    from paddlebot._version import MODEL_REVISION, __version__

    res = runner.invoke(app, ["--version"])
    assert res.exit_code == 0, res.output
    assert res.output.strip() == f"paddlebot {__version__} (model revision {MODEL_REVISION})"


def test_no_command_prints_the_help():
    """As typer and click do for a group given no command: the help, exit 2 (a script's mistake)."""
    res = runner.invoke(app, [])
    assert res.exit_code == 2
    assert "Missing command" not in res.output
    assert "Usage: " in res.output and "Commands" in res.output and "simulate" in res.output


def test_design_help_names_the_design_table():
    res = runner.invoke(app, ["design", "--help"], terminal_width=200)
    assert res.exit_code == 0
    assert "design space (a TOML file with a [design] table)" in res.output, res.output


# ------------------------------------------------------------------------------------------
# the plan request's [planner] drive keys (amplitudes_T, duties, max_amplitude_T, exclude): one
# line naming the file, key, value and what is allowed, before any speed map is computed; the
# closed loop (control, lab) takes them too and refuses, in one line, what it still cannot play
# ------------------------------------------------------------------------------------------
def _planner(t: Path, extra: str, text: str = REQUEST) -> str:
    """REQUEST (or ``text``) with ``extra`` lines at the top of its [planner] table, written to req.toml."""
    return _request(t, text.replace("[planner]\n", f"[planner]\n{extra}\n", 1))


TWO_FREQUENCIES = REQUEST.replace("count = 200", "count = 2")  # log-spaced 0.3 and 25 Hz
CLOSED_LOOP_REFUSAL = (r"planner\.max_speed_rel_error = 0\.05: the closed loop plans on the speeds it learns, whose "
                       r"error is its own, not the solver's; remove it to run the closed loop \(`paddlebot plan` uses it\)$")

CASES_DRIVE = [
    ("amplitudes_T empty", ["plan"], "amplitudes_T = []",
     r"req\.toml: planner: amplitudes_T = \[\]: give 1 to 50 amplitudes \(T\); omit it for one amplitude, amplitude_T$"),
    ("duties empty", ["plan"], "duties = []",
     r"req\.toml: planner: duties = \[\]: give 1 to 50 duties \(the fraction of each period at \+B0\); omit it for "
     r"50 % duty$"),
    ("amplitudes_T a number", ["plan"], "amplitudes_T = 7e-3",
     r"req\.toml: planner: amplitudes_T = 0\.007 must be a list of amplitudes \(T\), e\.g\. \[0\.007\]; omit it"),
    ("exclude a string", ["plan"], 'exclude = "none"',
     r"req\.toml: planner: exclude = 'none' must be a list of drive points \[frequency_Hz, amplitude_T, duty\], "
     r"e\.g\. \[\[25\.0, 0\.02, 0\.3\]\]; omit it to use every point of the grid$"),
    ("exclude entry of two numbers", ["plan"], "exclude = [[25.0, 7e-3]]",
     r"req\.toml: planner: exclude\[0\] = \[25\.0, 0\.007\] must be a drive point \[frequency_Hz, amplitude_T, duty\]"),
    ("51 amplitudes", ["plan"], "amplitudes_T = [" + ", ".join(f"{(i + 1) * 1e-4:.4g}" for i in range(51)) + "]",
     r"req\.toml: planner: amplitudes_T: 51 values: give 1 to 50 amplitudes \(T\); omit it"),
    ("max_amplitude_T below the amplitude", ["plan"], "max_amplitude_T = 5e-3",
     r"req\.toml: planner: amplitude_T = 0\.007 exceeds max_amplitude_T = 0\.005 T \(the coil system's limit; in T: "
     r"7 mT is 7e-3\): lower it or raise max_amplitude_T$"),
    ("amplitude above the default limit", ["plan"], "amplitude_T = 50e-3",
     r"req\.toml: planner: amplitude_T = 0\.05 exceeds max_amplitude_T = 0\.02 T \(the coil system's limit"),
    ("exclude in mT", ["plan"], "exclude = [[5.0, 7.0, 0.5]]",
     r"req\.toml: planner: exclude\[0\] = \[5, 7, 0\.5\] is not a drive point of the grid: frequency 5 Hz is not one "
     r"of the 200 grid frequencies \(log-spaced 0\.3-25 Hz; nearest 4\.93535\d+, 5\.04626\d+\); amplitude 7 T is "
     r"not one of \[0\.007\] T \(in T: 7 mT is 7e-3\)$"),
    ("exclude negative frequency", ["plan"], "exclude = [[-25.0, 7e-3, 0.5]]",
     r"req\.toml: planner: exclude\[0\] = \[-25, 0\.007, 0\.5\] is not a drive point of the grid: frequency -25 Hz "
     r"is not one of the 200 grid frequencies \(log-spaced 0\.3-25 Hz; nearest 0\.3\)$"),
    ("exclude off the duty grid", ["plan"], "exclude = [[25.0, 7e-3, 0.7]]",
     r"req\.toml: planner: exclude\[0\] = \[25, 0\.007, 0\.7\] is not a drive point of the grid: duty 0\.7 is not "
     r"one of \[0\.5\]$"),
    ("exclude every drive point", ["plan"], "exclude = [[0.3, 7e-3, 0.5], [25.0, 7e-3, 0.5]]\n# TWO_FREQUENCIES",
     r"req\.toml: planner: exclude covers all 2 drive points of the grid \(2 frequencies at amplitude_T = 0\.007 T, "
     r"duty 0\.5\): nothing is left to plan with$"),
    ("control with max_speed_rel_error", ["control"], "amplitudes_T = [3.5e-3, 7e-3]\nmax_speed_rel_error = 0.05",
     r"req\.toml: " + CLOSED_LOOP_REFUSAL),
    ("lab with max_speed_rel_error", ["lab"], "duties = [0.3, 0.5]\nmax_speed_rel_error = 0.05",
     r"req\.toml: " + CLOSED_LOOP_REFUSAL),
    ("control with exclude off the grid", ["control"], "duties = [0.3, 0.5]\nexclude = [[25.0, 7e-3, 0.7]]",
     r"req\.toml: planner: exclude\[0\] = \[25, 0\.007, 0\.7\] is not a drive point of the grid: duty 0\.7 is not "
     r"one of \[0\.3, 0\.5\]$"),
    ("lab with an amplitude above the limit", ["lab"], "amplitudes_T = [7e-3, 30e-3]",
     r"req\.toml: planner: amplitudes_T = \[0\.007, 0\.03\]: entry 0\.03 exceeds max_amplitude_T = 0\.02 T"),
]


@pytest.mark.parametrize("command, extra, pattern", [c[1:] for c in CASES_DRIVE], ids=[c[0] for c in CASES_DRIVE])
def test_a_bad_drive_key_is_one_line_before_any_work(tmp_path, monkeypatch, command, extra, pattern):
    text = TWO_FREQUENCIES if "# TWO_FREQUENCIES" in extra else REQUEST
    out = ["--log", str(tmp_path / "log")] if command == ["lab"] else ["--out", str(tmp_path / "o")]
    argv = lambda t: command + [_planner(t, extra, text)] + out  # noqa: E731
    test_more_bad_input_ends_in_one_clear_line_before_any_work(tmp_path, argv, r"^error: .*" + pattern, monkeypatch)


@pytest.mark.parametrize("extra", ["amplitudes_T = [3.5e-3, 7e-3]", "duties = [0.3, 0.5]\nexclude = [[25.0, 7e-3, 0.3]]",
                                   "exclude = [[25.0, 7e-3, 0.5]]"], ids=["amplitudes", "duties and exclude", "exclude"])
def test_the_closed_loop_takes_the_drive_grid_keys(tmp_path, extra):
    """`control` and `lab` play the whole drive (amplitudes_T, duties, exclude) as `plan` does: the closed
    loop's request check accepts them (tests/test_closed_loop_surface.py plays them)."""
    from paddlebot.control.closedloop.problem import load_closed_loop_request

    req, _ = load_closed_loop_request(_planner(tmp_path, extra))
    assert req.planner.drive_grid is not None or req.planner.exclude


def test_design_refuses_a_bad_drive_grid_in_the_plan_requests_words(tmp_path):
    """`design` and `plan` share one check of the drive: the same line for the same mistake."""
    spec = (EX / "design" / "paper_targets.toml").read_text().replace(
        'base = "../robots/', f'base = "{(EX / "robots").as_posix()}/')
    bad = _write(tmp_path, "spec.toml", spec.replace("amplitudes_T = [7e-3, 20e-3]", "amplitudes_T = []"))
    res = runner.invoke(app, ["design", bad, "--out", str(tmp_path / "o")])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in res.output, res.output
    assert re.match(r"^error: .*spec\.toml: design\.drive: amplitudes_T = \[\]: give 1 to 20 amplitudes \(T\); omit it "
                    r"for one amplitude, amplitude_T$", lines[0]), lines[0]


def test_a_request_may_exclude_a_whole_amplitude_of_its_grid(tmp_path, monkeypatch):
    """Every frequency of 5 mT excluded: the plan uses 10 mT only. At 10 mT robot A swims (2, 0) um/s
    and robot B (0, 1) um/s at 1 and 2 Hz; A must go 2 mm and B 1 mm along x: 1000 s at each
    frequency = 2000 s (5 mT, where both swim 1 um/s at 1 Hz, would save 500 s)."""
    import numpy as np

    import paddlebot.workflows.plan as wplan
    from paddlebot.control.openloop.plan import Plan
    from paddlebot.speedmap_format import make_speed_map

    table = {("robot1", False): [1.0, 0.5], ("robot1", True): [2.0, 0.0],
             ("robot2", False): [1.0, 0.5], ("robot2", True): [0.0, 1.0]}
    monkeypatch.setattr(wplan, "speed_map", lambda robot, freqs, field=None, **kw: make_speed_map(
        robot.name, freqs, np.array(table[(robot.name, field.amplitude_T > 7e-3)]) * 1e-6))
    cfg = [(EX / "robots" / f"robot{i}.toml").as_posix() for i in (1, 2)]
    req = _write(tmp_path, "grid.toml",
                 f'[[robots]]\nname = "A"\nconfig = "{cfg[0]}"\nstart_mm = [0.0, 0.0, 0.0]\ntarget_mm = [2.0, 0.0, 0.0]\n'
                 f'[[robots]]\nname = "B"\nconfig = "{cfg[1]}"\nstart_mm = [0.0, 1.0, 0.0]\ntarget_mm = [1.0, 1.0, 0.0]\n'
                 '[planner]\nwhole_cycles = true\namplitudes_T = [5e-3, 10e-3]\n'
                 'exclude = [[1.0, 5e-3, 0.5], [2.0, 5e-3, 0.5]]\n'
                 '[planner.frequencies_Hz]\nmin = 1.0\nmax = 2.0\ncount = 2\nspacing = "linear"\n'
                 '[export]\nsample_rate_Hz = 100.0\n')
    res = runner.invoke(app, ["plan", req, "--out", str(tmp_path / "o"), "--no-verify", "--workers", "1"])
    assert res.exit_code == 0 and "Traceback" not in res.output, res.output
    plan = Plan.from_toml(tmp_path / "o" / "plan.toml")
    assert plan.total_duration_s == pytest.approx(2000.0, rel=1e-6)  # whole cycles of 1 and 2 Hz: exact
    assert {p.amplitude_T for p in plan.phases} == {10e-3}

