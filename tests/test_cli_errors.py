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
