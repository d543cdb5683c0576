"""The docs' code blocks run as written, from a directory outside the clone, and print what they show.

Every ```python block of docs/*.md runs, in order, in one namespace per doc (as in a notebook, with
``__name__ == "__main__"`` as in a script), in a fresh directory that holds the example configs
(``paddlebot examples examples``, as the tutorial tells a new user to do); a ```console block runs
each ``$ `` command there, in bash, with the installed ``paddlebot``. ```sh blocks are sketches
(placeholders, clusters) and do not run.

Shown output: the ```text block right after a python block (at most one line of prose between), or
the lines after a ``$ `` command. What the block prints (stdout) must match it line by line, blank
lines and whitespace aside, every number within ``TOLERANCE_UNITS`` units of its last shown digit
(``55.1`` matches 54.9-55.3, ``54`` 52-56: a rounding flip and a CPU's last bits), so a doc holds
on any CPU; a line ``...`` stands for any number of lines.

Markers, an HTML comment on the line before the opening fence, items separated by ``;``:
``<!-- doc-test: skip (why) -->`` the block does not run; ``<!-- doc-test: slow (~N s) -->`` it
runs, and its doc's test is marked slow; ``<!-- doc-test: tol=N -->`` its numbers within N units.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = sorted((ROOT / "docs").glob("*.md"))
BIN = Path(sys.executable).parent
TOLERANCE_UNITS = 2  # a last shown digit may differ by this much (a rounding flip is 1)
EXAMPLES = "paddlebot examples examples"
COMMAND_TIMEOUT_S = 300  # a console command that serves (`paddlebot lab`) belongs in a sh block

_FENCE = re.compile(r"^```(\w*)\s*$")
_MARKER = re.compile(r"^<!--\s*doc-test:(.*?)-->\s*$")
_NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


@dataclass
class Block:
    doc: Path
    line: int  # 1-based line of the block's first code line
    lang: str
    code: str
    expected: str | None = None  # python: the following ```text block
    marks: dict[str, str] = field(default_factory=dict)

    @property
    def where(self) -> str:
        return f"{self.doc.relative_to(ROOT)}:{self.line}"


def parse(doc: Path) -> list[Block]:
    """The fenced blocks of ``doc``; a ```text block after a python block becomes its ``expected``."""
    lines = doc.read_text().splitlines()
    blocks: list[Block] = []
    i, last, since_close = 0, "", None
    while i < len(lines):
        m = _FENCE.match(lines[i])
        if not m:
            if lines[i].strip():
                last = lines[i].strip()
                since_close = None if since_close is None else since_close + 1
            i += 1
            continue
        j = i + 1
        while j < len(lines) and lines[j].rstrip() != "```":
            j += 1
        lang, body = m[1], "\n".join(lines[i + 1:j]) + "\n"
        prev = blocks[-1] if blocks else None
        if (lang == "text" and prev is not None and prev.lang == "python" and prev.expected is None
                and since_close is not None and since_close <= 1):
            prev.expected = body
        else:
            marker = _MARKER.match(last)
            marks = {}
            for item in (marker[1].split(";") if marker else []):
                key, _, rest = item.strip().partition(" ")
                key, eq, val = key.partition("=")
                marks[key] = val if eq else rest.strip()
            blocks.append(Block(doc, i + 2, lang, body, None, marks))
        i, last, since_close = j + 1, "", 0
    return blocks


def _runnable(b: Block) -> bool:
    return b.lang in ("python", "console") and "skip" not in b.marks


def _number_unit(s: str) -> float:
    mant, _, exp = s.lower().partition("e")
    decimals = len(mant.partition(".")[2])
    return 10.0 ** (int(exp or 0) - decimals)


def _line_matches(shown: str, got: str, units: float) -> bool:
    sn, gn = _NUMBER.findall(shown), _NUMBER.findall(got)
    st = ["".join(p.split()) for p in _NUMBER.split(shown)]
    gt = ["".join(p.split()) for p in _NUMBER.split(got)]
    if st != gt or len(sn) != len(gn):
        return False
    return all(abs(float(g) - float(s)) <= units * _number_unit(s) * (1 + 1e-9) for s, g in zip(sn, gn))


def _lines(text: str) -> list[str]:
    return [ln.strip() for ln in text.splitlines() if ln.strip()]


def output_matches(shown: str, got: str, units: float = TOLERANCE_UNITS) -> bool:
    """``got`` matches ``shown`` line by line (numbers within ``units`` of the last shown digit);
    a shown line ``...`` stands for any lines."""
    segments: list[list[str]] = [[]]
    for ln in _lines(shown):
        if ln == "...":
            segments.append([])
        else:
            segments[-1].append(ln)
    g = _lines(got)

    def at(seg: list[str], s: int) -> bool:
        return 0 <= s and s + len(seg) <= len(g) and all(_line_matches(a, b, units) for a, b in zip(seg, g[s:]))

    if len(segments) == 1:
        return len(segments[0]) == len(g) and at(segments[0], 0)
    if not at(segments[0], 0):
        return False
    pos = len(segments[0])
    for seg in segments[1:-1]:  # the earliest match of each leaves the most room to the rest
        s = next((s for s in range(pos, len(g) - len(seg) + 1) if at(seg, s)), None)
        if s is None:
            return False
        pos = s + len(seg)
    return len(g) - len(segments[-1]) >= pos and at(segments[-1], len(g) - len(segments[-1]))


def _check(b: Block, shown: str | None, got: str) -> None:
    if shown is not None:
        units = float(b.marks.get("tol", TOLERANCE_UNITS))
        assert output_matches(shown, got, units), (
            f"{b.where} prints what its doc does not show (numbers within {units:g} units of the last "
            f"digit shown):\n--- shown\n{shown}--- printed\n{got}")


def _commands(b: Block) -> list[tuple[str, str]]:
    """(command, shown output) of each ``$ `` line of a console block."""
    out: list[tuple[str, list[str]]] = []
    for ln in b.code.splitlines():
        if ln.startswith("$ "):
            out.append((ln[2:], []))
        elif out:
            out[-1][1].append(ln)
    return [(c, "\n".join(s) + "\n" if any(x.strip() for x in s) else None) for c, s in out]


def _env(cache: Path) -> dict[str, str]:
    env = dict(os.environ, PATH=f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}", COLUMNS="80", NO_COLOR="1",
               TERM="dumb", PADDLEBOT_CACHE_DIR=str(cache))
    env.pop("FORCE_COLOR", None)
    return env


def run_doc(doc: Path, workdir: Path, cache: Path) -> None:
    """Run the runnable blocks of ``doc`` in ``workdir`` (the current directory) and check their output."""
    blocks = [b for b in parse(doc) if _runnable(b)]
    if not any(b.lang == "console" and EXAMPLES in b.code for b in blocks):
        subprocess.run(EXAMPLES, shell=True, cwd=workdir, env=_env(cache), check=True, capture_output=True)
    namespace: dict = {"__name__": "__main__"}
    for b in blocks:
        if b.lang == "python":
            code = compile("\n" * (b.line - 1) + b.code, str(b.doc), "exec")  # tracebacks name the doc line
            buf = io.StringIO()
            with contextlib.redirect_stdout(buf):
                exec(code, namespace)
            _check(b, b.expected, buf.getvalue())
            continue
        for cmd, shown in _commands(b):
            p = subprocess.run(["bash", "-c", cmd], cwd=workdir, env=_env(cache), capture_output=True, text=True,
                               timeout=COMMAND_TIMEOUT_S)
            assert p.returncode == 0, f"{b.where}: `{cmd}` exited {p.returncode}:\n{p.stdout}\n{p.stderr}"
            _check(b, shown, p.stdout)


def _params() -> list:
    out = []
    for doc in DOCS:
        blocks = [b for b in parse(doc) if _runnable(b)]
        if blocks:
            slow = any("slow" in b.marks for b in blocks)
            out.append(pytest.param(doc, id=doc.name, marks=[pytest.mark.slow] if slow else []))
    return out


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("cache")


@pytest.mark.parametrize("doc", _params())
def test_doc_blocks_run_and_print_what_the_doc_shows(doc, tmp_path, cache, monkeypatch):
    monkeypatch.setenv("PADDLEBOT_CACHE_DIR", str(cache))
    work = tmp_path / "user"
    work.mkdir()
    monkeypatch.chdir(work)
    run_doc(doc, work, cache)


def test_every_skipped_block_says_why():
    for doc in DOCS:
        for b in parse(doc):
            if "skip" in b.marks:
                assert b.marks["skip"].strip("() "), f"{b.where}: a skipped block must say why"


@pytest.mark.parametrize("shown, got, ok", [
    ("55.1 um", "55.3 um", True),          # within 2 units of the last shown digit
    ("55.1 um", "55.4 um", False),
    ("55.10 um", "55.13 um", False),
    ("[0.3 0.6] um", "[ 0.3  0.6] um", True),   # whitespace aside
    ("[0.3 0.6] um", "[0.3 0.6 0.1] um", False),
    ("54 periods", "56 periods", True),
    ("54 periods", "57 periods", False),
    ("1.5e-05 m", "1.52e-05 m", True),
    ("1.5e-05 m", "1.8e-05 m", False),
    ("converged", "diverged", False),
    ("a\n...\nc", "a\nb\nb\nc", True),     # '...' stands for any lines
    ("a\n...\nc", "a\nb\nc\nd", False),
    ("a\nb", "a\nb\nc", False),             # no '...': nothing printed beyond what is shown
])
def test_the_comparison_of_printed_and_shown_output(shown, got, ok):
    assert output_matches(shown, got) is ok


def test_a_script_that_starts_a_local_cluster_unguarded_ends_in_one_line(tmp_path):
    """The docs/sweeps.md example without its ``if __name__ == "__main__":`` guard: the workers re-run
    the script; it fails in one line naming the script and the guard, not a StoreLockedError."""
    script = tmp_path / "unguarded.py"
    script.write_text(
        "from paddlebot.studies import SweepSpec, run_sweep\n"
        "spec = SweepSpec(name='r', axes={'field.frequency_Hz': [1.0, 2.0]})\n"
        "run_sweep(spec, store='out/r.zarr', workers=1, progress=False)\n")
    p = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=_env(tmp_path / "cache"),
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 1
    last = p.stderr.strip().splitlines()[-1]
    assert last == (f"paddlebot.cluster.ClusterError: script {str(script)!r}: starts a local cluster at its top "
                    "level: the cluster's worker processes re-run the main script when they start (Python's "
                    "'spawn' start method), and so start it again; put the script's top-level code under "
                    "`if __name__ == \"__main__\":`")
    assert "StoreLockedError" not in p.stderr and "Nanny" not in p.stderr
    assert not (tmp_path / "out" / "r.zarr" / ".sweep" / "lock").exists()
