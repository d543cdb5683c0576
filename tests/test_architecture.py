"""The package's structure: one-way layers (import-linter), no private names across modules, and
paddlebot imports at module top (the CLI excepted, so that ``paddlebot --help`` stays fast)."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import paddlebot

PKG = Path(paddlebot.__file__).parent


def _modules() -> list[tuple[str, ast.Module, Path]]:
    out = []
    for p in sorted(PKG.rglob("*.py")):
        parts = p.relative_to(PKG.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out.append((name, ast.parse(p.read_text()), p))
    return out


def _absolute(module: str, path: Path, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def test_layers_and_no_cycles_per_import_linter() -> None:
    exe = shutil.which("lint-imports", path=str(Path(sys.executable).parent))
    if exe is None:
        pytest.skip("import-linter is not installed (make test installs it)")
    root = PKG.parent.parent
    if not (root / "pyproject.toml").is_file():
        pytest.skip("not a source checkout: the contracts live in pyproject.toml")
    res = subprocess.run([exe, "--config", str(root / "pyproject.toml")], capture_output=True, text=True, cwd=root)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-2000:]
    assert "2 kept, 0 broken" in res.stdout


def test_no_private_name_is_imported_from_another_module() -> None:
    bad = []
    for module, tree, path in _modules():
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                target = _absolute(module, path, node)
                if not target.startswith("paddlebot"):
                    continue
                for a in node.names:
                    if a.name.startswith("_") and not a.name.startswith("__"):
                        bad.append(f"{module}: from {target} import {a.name}")
    assert bad == []


def test_paddlebot_imports_sit_at_module_top_except_in_the_cli() -> None:
    """An import inside a function is allowed in the CLI (``--help`` stays fast) and where the line
    says why (a ``# lazy:`` comment), nowhere else: the others existed to dodge import cycles."""
    inner = []
    for module, tree, path in _modules():
        if module == "paddlebot.cli" or module.startswith("paddlebot.cli."):
            continue
        lines = path.read_text().splitlines()
        for fn in ast.walk(tree):
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for node in ast.walk(fn):
                    if isinstance(node, ast.ImportFrom) and _absolute(module, path, node).startswith("paddlebot"):
                        if not any("# lazy:" in ln for ln in lines[node.lineno - 1:node.end_lineno]):
                            inner.append(f"{module}.{fn.name}: {ast.unparse(node)}")
    assert inner == [], inner


def test_the_check_catches_a_private_import() -> None:
    """The private-name check is not vacuous: it flags a relative import of a private name."""
    tree = ast.parse("from .params import _hidden\n")
    node = tree.body[0]
    assert _absolute("paddlebot.cli.common", PKG / "cli" / "common.py", node) == "paddlebot.cli.params"
    assert _absolute("paddlebot.units", PKG / "units.py", node) == "paddlebot.params"
    assert node.names[0].name.startswith("_")
