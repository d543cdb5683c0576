"""Declarative parameter sweeps run in parallel on dask.distributed, stored incrementally, resumable.

:func:`run_sweep` evaluates every point of a :class:`~paddlebot.studies.spec.SweepSpec` with a
*point function* ``point_fn(robot, field, settings)`` (default:
:func:`paddlebot.simulation.steady_state`) on a dask cluster (a local one by default) and returns a
labelled :class:`xarray.Dataset`. With a ``store`` every finished point is written at once,
atomically, to a point log inside the store directory; re-running the same sweep with the same
store computes only the missing points. When every point is done the assembled dataset is also
written to the store directory as a consolidated Zarr (v3) group, so ``xarray.open_zarr(store)``
opens it. :func:`load_sweep` assembles a store's dataset from its point log at any time. Layout
and resume semantics: ``docs/sweeps.md``.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import xarray as xr

from paddlebot.studies.assemble import assemble
from paddlebot.studies.engine import run_batch
from paddlebot.studies.spec import SweepSpec
from paddlebot.studies.store import (
    META_DIR,
    StoreError,
    StoreLockedError,
    SweepStore,
    read_meta,
)

__all__ = ["run_sweep", "load_sweep"]


def run_sweep(
    spec: SweepSpec | str | Path,
    store: str | Path | None = None,
    client: Any = None,
    scheduler: str | None = None,
    workers: int | None = None,
    point_fn: Callable[..., Any] | None = None,
    progress: bool = True,
    overwrite: bool = False,
    retry_failed: bool = False,
) -> xr.Dataset:
    """Run a sweep and return its labelled dataset.

    Parameters
    ----------
    spec: a :class:`SweepSpec` or the path of a study TOML.
    store: directory of the resumable store (None: keep results in memory only). Re-running with
        the same store computes only the missing points.
    client: a ``dask.distributed.Client`` to run on, or ``"serial"`` (in-process, same point
        function, for references and debugging). None: ``scheduler`` or a new local cluster.
    scheduler: address of a running dask scheduler (``"tcp://host:8786"``).
    workers: worker processes of the local cluster (default: all cores).
    point_fn: ``f(robot, field, settings) -> SteadyState | dict``; must be importable by the
        workers (module level). Default: :func:`paddlebot.studies.engine.default_point_fn`.
    progress: show a rich progress bar on stderr.
    overwrite: discard a store that holds a different sweep instead of refusing it.
    retry_failed: recompute points stored as failed (default: failed points count as done).
    """
    if not isinstance(spec, SweepSpec):
        spec = SweepSpec.from_toml(spec)
    return run_batch([(spec, store)], client=client, scheduler=scheduler, workers=workers, point_fn=point_fn,
                     progress=progress, label=spec.name, overwrite=overwrite, retry_failed=retry_failed)[0]


def load_sweep(store: str | Path) -> xr.Dataset:
    """Assemble the dataset of a (possibly incomplete, or still running) store from its point log;
    points not yet computed have status 'missing'.

    Point files that fail their checksum count as missing (with a warning; the next run
    recomputes them). The Zarr export of a finished store that does not read back or does not
    match the records is rewritten from them (with a warning), unless another driver holds the
    store. Raises :class:`StoreError` naming the file for a store with corrupt metadata."""
    path = Path(store)
    meta = read_meta(path)
    config = meta["config"]
    if "axis_order" not in meta and len(config["axes"]) > 1:
        raise StoreError(
            f"{path / META_DIR / 'sweep.json'}: written by an older paddlebot that did not record the order of "
            f"the axes {sorted(config['axes'])}; run the sweep again to rebuild the store"
        )
    spec = SweepSpec.from_config(config, meta.get("axis_order"))
    st = SweepStore(path, spec, meta)
    records, bad = st.load_records()
    st.warn_bad(bad, "count as missing until the sweep is run again")
    ds = assemble(spec, records, meta["created"])
    if not bad and meta.get("complete") and ds.attrs["n_missing"] == 0 and not st.export_ok(ds):
        with contextlib.suppress(StoreLockedError):  # the driver holding it rewrites the export itself
            with st.locked():
                st.write_result(ds)
    return ds
