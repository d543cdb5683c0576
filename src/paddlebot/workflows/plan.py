"""Plan and verify: plan a request, simulate the whole plan, draw what was simulated.

One function, :func:`plan_and_verify`, used by the ``plan`` command, ``reproduce``, the coil report and
the design run.
"""

from __future__ import annotations

from pathlib import Path

from ..resources import EXAMPLES

__all__ = ["quick_request"]


def quick_request(req_path: Path, plan_dir: Path) -> Path:
    """A copy of a request with a coarser frequency grid and absolute robot configs (quick runs)."""
    text = req_path.read_text().replace("count = 200", "count = 40")
    text = text.replace('config = "../robots/', f'config = "{(EXAMPLES / "robots").as_posix()}/')
    quick_path = plan_dir / f"{req_path.stem}_quick.toml"
    quick_path.write_text(text)
    return quick_path
