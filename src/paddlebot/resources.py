"""The package's own data: the example robot, study, plan, coil and design configs.

They ship inside the package (``paddlebot/examples``), so an installed wheel finds them wherever it
runs; a clone also has them at ``examples/`` (a link to the same files). ``paddlebot examples DIR``
copies them out for editing (:func:`copy_examples`).
"""

from __future__ import annotations

import shutil
from importlib.resources import files
from pathlib import Path

__all__ = ["EXAMPLES", "copy_examples"]

#: The examples folder inside the installed package (robots/, studies/, plans/, coils/, design/).
EXAMPLES: Path = Path(str(files("paddlebot") / "examples"))


def copy_examples(dest: str | Path) -> list[Path]:
    """Copy every example config into ``dest`` (created; existing files are not overwritten); return
    the files written. Relative paths between them (a plan's ``../robots/``) keep working."""
    dest = Path(dest)
    written = []
    for src in sorted(EXAMPLES.rglob("*.toml")):
        target = dest / src.relative_to(EXAMPLES)
        if target.exists():
            continue
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, target)
        written.append(target)
    return written
