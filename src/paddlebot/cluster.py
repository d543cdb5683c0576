"""One place that makes the Dask client every parallel job runs on."""

from __future__ import annotations

import contextlib
import os
import warnings
from collections.abc import Iterator
from typing import Any

__all__ = ["dask_client"]


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None) -> Iterator[Any]:
    """A ``dask.distributed.Client`` on ``scheduler`` (e.g. ``tcp://host:8786``), or on a new local
    process cluster of ``workers`` single-threaded workers (default: one per core), closed on exit."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        with Client(scheduler) as c:
            yield c
        return
    n = workers or os.cpu_count() or 1
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*Port .* is already in use.*")
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None)
    with cluster, Client(cluster) as c:
        yield c
