"""One place that makes the Dask client every parallel job runs on."""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import sys
import tempfile
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

__all__ = ["dask_client", "ClusterError", "check_scheduler", "check_workers", "refuse_reimported_main",
           "CONNECT_TIMEOUT_S"]

#: Seconds to wait for a scheduler to answer before giving up (dask's own default is 30 s).
CONNECT_TIMEOUT_S = 10

#: ``[PROTOCOL://]HOST:PORT`` (HOST a name, IPv4 or [IPv6]) or ``inproc://ADDRESS``.
_NET_ADDRESS = re.compile(r"^(?:(?:tcp|tls|ws|wss|ucx)://)?(?:\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9](?:[A-Za-z0-9.-]*[A-Za-z0-9])?)"
                          r":(?P<port>\d{1,5})$")
_INPROC_ADDRESS = re.compile(r"^inproc://\S+$")
ALLOWED_SCHEDULERS = "tcp://HOST:PORT (or tls://, ws://, wss://, ucx://; HOST:PORT means tcp), or inproc://ADDRESS"

#: While a local cluster starts, its worker processes find here a directory in which a worker that
#: re-ran an unguarded main script leaves a note, so that the driver can say why they failed.
_NOTES_ENV = "PADDLEBOT_LOCAL_CLUSTER_NOTES"
_UNGUARDED = ("starts a local cluster at its top level: the cluster's worker processes re-run the main script "
              "when they start (Python's 'spawn' start method), and so start it again; put the script's "
              "top-level code under `if __name__ == \"__main__\":`")


class ClusterError(ValueError):
    """A scheduler address or worker count that cannot work, or a scheduler that does not answer.
    ``subject`` names what is wrong (``scheduler ADDRESS`` or ``workers N``), ``reason`` why, in one line."""

    def __init__(self, subject: str, reason: str):
        super().__init__(f"{subject}: {reason}")
        self.subject, self.reason = subject, reason


def check_scheduler(address: str | None) -> str | None:
    """``address`` if it has the form of a Dask scheduler address (see ``ALLOWED_SCHEDULERS``;
    None: a local cluster), else :class:`ClusterError`. Nothing is contacted."""
    if address is None:
        return None
    a = address.strip()
    m = _NET_ADDRESS.match(a)
    if m is not None and 1 <= int(m["port"]) <= 65535:
        return a
    if _INPROC_ADDRESS.match(a):
        return a
    if m is not None:
        why = "the port must be 1-65535"
    elif _NET_ADDRESS.match(a + ":1"):
        why = "missing :PORT"
    else:
        why = "not a Dask scheduler address"
    raise ClusterError(f"scheduler {address!r}", f"{why}; give {ALLOWED_SCHEDULERS}")


def check_workers(workers: int | None) -> int | None:
    """``workers`` if it is None (one per core) or >= 1, else :class:`ClusterError`."""
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ClusterError(f"workers {workers!r}", "must be a whole number >= 1 (leave it out for one per core)")
    return workers


def _reimported_main_script() -> str | None:
    """The main script's path when the caller runs inside its re-import by a spawned process
    (multiprocessing runs it as ``__mp_main__``), else None."""
    frame = sys._getframe(1)
    while frame is not None:
        if frame.f_code.co_name == "<module>" and frame.f_globals.get("__name__") == "__mp_main__":
            return str(frame.f_globals.get("__file__", "the main script"))
        frame = frame.f_back
    return None


def refuse_reimported_main() -> None:
    """Stop a spawned worker that is re-running a main script whose top level starts a local cluster
    (no ``if __name__ == "__main__":`` guard), before it takes a store's lock or starts a cluster of
    its own: quietly when its driver is starting that cluster (the driver raises the
    :class:`ClusterError`), else with it."""
    script = _reimported_main_script()
    if script is None:
        return
    notes = os.environ.get(_NOTES_ENV)
    if notes and os.path.isdir(notes):
        Path(notes, str(os.getpid())).write_text(script)
        raise SystemExit(1)
    raise ClusterError(f"script {script!r}", _UNGUARDED)


@contextlib.contextmanager
def _spawn_notes() -> Iterator[str]:
    """A notes directory named in the environment the local cluster's workers are spawned with."""
    notes, before = tempfile.mkdtemp(prefix="paddlebot-spawn-"), os.environ.get(_NOTES_ENV)
    os.environ[_NOTES_ENV] = notes
    try:
        yield notes
    finally:
        if before is None:
            os.environ.pop(_NOTES_ENV, None)
        else:
            os.environ[_NOTES_ENV] = before
        shutil.rmtree(notes, ignore_errors=True)


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None) -> Iterator[Any]:
    """A ``dask.distributed.Client`` on ``scheduler`` (e.g. ``tcp://host:8786``), or on a new local
    process cluster of ``workers`` single-threaded workers (default: one per core), closed on exit.
    A malformed address, a worker count < 1, or a scheduler that does not answer within
    ``CONNECT_TIMEOUT_S`` raise :class:`ClusterError` (one line, naming the address); so does a
    local cluster started by a script's top level without the ``__main__`` guard (naming the script)."""
    from dask.distributed import Client, LocalCluster

    scheduler = check_scheduler(scheduler or None)
    check_workers(workers)
    if scheduler:
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except OSError:  # refused, unreachable, timed out (TimeoutError is an OSError)
            raise ClusterError(f"scheduler {scheduler!r}",
                               f"no Dask scheduler answered within {CONNECT_TIMEOUT_S} s (connect timeout); check the "
                               f"address and that `dask scheduler` runs there and is reachable") from None
        except Exception as err:  # noqa: BLE001 - something answered, but not as a Dask scheduler
            first = (str(err).splitlines() or [""])[0][:120]
            raise ClusterError(f"scheduler {scheduler!r}",
                               f"what answered there is not a Dask scheduler ({type(err).__name__}: {first}); "
                               f"check the address and port") from None
        with client as c:
            yield c
        return
    refuse_reimported_main()
    n = workers or os.cpu_count() or 1
    with warnings.catch_warnings(), _spawn_notes() as notes:
        warnings.filterwarnings("ignore", message=".*Port .* is already in use.*")
        try:
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address=None)
        except Exception:
            scripts = sorted({p.read_text() for p in Path(notes).iterdir()})
            if scripts:
                raise ClusterError(f"script {scripts[0]!r}", _UNGUARDED) from None
            raise
    with cluster, Client(cluster) as c:
        yield c
