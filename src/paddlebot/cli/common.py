"""The CLI's shared parts: the typer app, the console, one-line failures, output folders, the cluster options."""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.text import Text


# no_args_is_help: `paddlebot` alone prints the help (exit 2, as typer and click do for a missing command)
app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Simulate magnetic paddle microrobots and plan their control.")
console = Console()


def _print_version(value: bool) -> None:
    if value:
        from .._version import MODEL_REVISION, __version__

        console.print(f"paddlebot {__version__} (model revision {MODEL_REVISION})", highlight=False)
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_print_version, is_eager=True,
                                 help="print the version and exit"),
) -> None:
    """paddlebot: magnetic paddle microrobots."""


def fail(msg: str) -> None:
    # soft_wrap: the message stays one line however long (paths, value lists); no markup parsing of it
    console.print(Text.assemble(("error: ", "red"), msg), soft_wrap=True, highlight=False)
    raise typer.Exit(2)


def writable_error(directory: Path) -> str | None:
    """Why no file can be created in ``directory`` (the OS's reason), or None. Found by creating (and
    removing) a file: permission bits alone do not tell (root ignores them; read-only mounts, ACLs)."""
    import os
    import tempfile

    try:
        fd, name = tempfile.mkstemp(dir=directory, prefix=".paddlebot-write-check-")
    except OSError as err:
        return err.strerror or str(err)
    os.close(fd)
    os.unlink(name)
    return None


def checked_dir(out: Path, option: str = "--out", create: bool = True) -> Path:
    """Check the output directory before any computing and create it (``create``; a command that
    connects to a scheduler first checks, then creates it once connected): a path that is (or lies
    under) a file, that cannot be created, or where no file can be written ends the command in one line."""
    for p in [out, *out.parents]:
        if p.exists():
            if not p.is_dir():
                what = "is a file" if p == out else f"lies under {p}, which is a file"
                fail(f"{option} {out}: {what}; give a directory")
            why = writable_error(p)
            if why and p == out:
                fail(f"{option} {out}: cannot write files into the directory ({why}); give a directory you can write")
            if why:
                fail(f"{option} {out}: cannot create the directory ({why} in {p})")
            break
    if create:
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            fail(f"{option} {out}: cannot create the directory ({err.strerror})")
    return out


def cluster_options(scheduler: Optional[str], workers: Optional[int]) -> None:
    """Check --scheduler's form and --workers (>= 1; None: one per core) before any work: one line."""
    from ..cluster import ClusterError, check_scheduler, check_workers

    try:
        check_scheduler(scheduler)
        check_workers(workers)
    except ClusterError as err:
        fail(f"--{err}")


@contextlib.contextmanager
def cluster_errors() -> Iterator[None]:
    """A scheduler that does not answer (paddlebot.cluster.ClusterError) ends the command in one line."""
    from ..cluster import ClusterError

    try:
        yield
    except ClusterError as err:
        fail(f"--{err}")


@contextlib.contextmanager
def scheduler_client(scheduler: Optional[str]) -> Iterator[object]:
    """A client connected to --scheduler (None without one), so that a scheduler that does not answer
    ends the command before any output folder is made; use inside :func:`cluster_errors`."""
    if scheduler is None:
        yield None
        return
    from ..cluster import dask_client

    with dask_client(scheduler) as client:
        yield client


@contextlib.contextmanager
def one_line_warnings() -> Iterator[None]:
    """Print store repairs (studies.store.StoreRepairWarning) as one line each, ``warning: <message>``,
    not as Python's ``file:line: Category: message`` plus a source line; other warnings as before."""
    from ..studies.store import StoreRepairWarning

    shown = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):  # noqa: ANN001
        if issubclass(category, StoreRepairWarning):
            text = " ".join(str(message).split())
            console.print(Text.assemble(("warning: ", "yellow"), text), soft_wrap=True, highlight=False)
        else:
            shown(message, category, filename, lineno, file, line)

    with warnings.catch_warnings():
        warnings.filterwarnings("always", category=StoreRepairWarning)
        warnings.showwarning = show
        yield


def in_range_of(model: type, field_name: str, value: float, scale: float, option: str, unit: str) -> None:
    """Check a CLI value given in the user's unit (value * scale is SI) against the model field's range."""
    from ..params import range_of

    lo, hi = range_of(model, (field_name,))
    if not (lo <= value * scale <= hi):  # also rejects NaN
        fail(f"{option} = {value:g} is outside the allowed range [{lo / scale:g}, {hi / scale:g}] {unit}")
