"""Command line: ``paddlebot simulate | sweep | reproduce | plan | coils | control | design | lab | examples``.

Each command parses and checks its options, calls one job of :mod:`paddlebot.workflows` (or the
library function that is that job) and prints the result. Imports of the heavy layers stay inside
the commands so that ``paddlebot --help`` starts fast.
"""

from . import closed_loop, planning, studies  # noqa: F401  (importing a module registers its commands)
from .common import app

__all__ = ["app", "main"]


def main() -> None:  # pragma: no cover
    app()
