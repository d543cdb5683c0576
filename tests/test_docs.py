"""The Python examples of docs/tutorial.md run as written."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_tutorial_code_blocks_run(tmp_path, monkeypatch):
    monkeypatch.setenv("PADDLEBOT_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.chdir(ROOT)
    text = (ROOT / "docs" / "tutorial.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) == 3
    namespace: dict = {}
    for code in blocks:
        exec(compile(code, "docs/tutorial.md", "exec"), namespace)
    assert namespace["check"].errors_m(namespace["targets"]).max() < 0.05 * 0.1e-3
