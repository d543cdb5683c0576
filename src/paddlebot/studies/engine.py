"""Evaluation of sweep points on dask.distributed (or in-process) with a progress bar.

:func:`run_batch` is the one runner: it opens the stores of one or several sweeps, evaluates all
their pending points as one batch (chunks of points per dask task, results collected with
``as_completed``), stores each point as soon as it returns, and assembles each sweep's dataset.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import socket
import time
import uuid
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, is_dataclass
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from paddlebot.cluster import check_workers, dask_client, refuse_reimported_main
from paddlebot.params import Field, Robot, SolverSettings
from paddlebot.solver.batch import default_workers, submit_chunk
from paddlebot.studies.assemble import assemble
from paddlebot.studies.spec import SweepSpec, canonical_json
from paddlebot.studies.store import StoreMismatchError, SweepStore, utc_now

__all__ = ["run_batch", "default_point_fn"]


def default_point_fn(robot: Robot, field: Field, settings: SolverSettings) -> Any:
    """The real point function: :func:`paddlebot.simulation.steady_state` (imported lazily)."""
    from paddlebot.simulation import (
        steady_state,  # lazy: numba compiles on first use; test doubles skip it
    )

    return steady_state(robot, field, settings)


def _result_dict(res: Any) -> dict[str, Any]:
    """A point function's result as a flat JSON-able dict (numpy scalars unwrapped)."""
    if hasattr(res, "as_dict"):
        d = res.as_dict()
    elif is_dataclass(res) and not isinstance(res, type):
        d = asdict(res)
    elif isinstance(res, Mapping):
        d = dict(res)
    else:
        raise TypeError(f"point function returned {type(res).__name__}; expected SteadyState or a dict")
    out = {}
    for k, v in d.items():
        if isinstance(v, np.generic):
            v = v.item()
        out[str(k)] = v if isinstance(v, (int, float, str, bool)) or v is None else str(v)
    return out


def _evaluate(point_fn: Callable[..., Any], payload: dict[str, Any]) -> dict[str, Any]:
    """Run one point (on a worker): rebuild the models from the serialized config, call the point
    function and return a JSON-able record. Exceptions become a 'failed' record; warnings the
    point function raises are recorded (deduplicated) in ``warnings``."""
    t0 = time.perf_counter()
    rec: dict[str, Any] = {"index": payload["index"], "coords": payload["coords"], "host": socket.gethostname(), "pid": os.getpid()}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            cfg = payload["config"]
            robot = Robot.model_validate(cfg["robot"])
            fld = Field.model_validate(cfg["field"])
            settings = SolverSettings.model_validate(cfg["solver"])
            result = _result_dict(point_fn(robot, fld, settings))
            speed = result.get("mean_speed_m_s")
            if not isinstance(speed, (int, float)) or not math.isfinite(speed):
                raise ValueError(f"point function returned a non-finite or missing mean_speed_m_s ({speed!r})")
            rec.update(status="ok", error="", result=result)
        except Exception as err:  # noqa: BLE001 - every failure is recorded, the sweep goes on
            rec.update(status="failed", error=f"{type(err).__name__}: {err}", result={})
    rec["warnings"] = "; ".join(dict.fromkeys(f"{w.category.__name__}: {w.message}" for w in caught))
    rec["compute_time_s"] = time.perf_counter() - t0
    rec["finished"] = utc_now()
    return rec


def _evaluate_many(point_fn: Callable[..., Any], payloads: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Evaluate a chunk of points on one worker (see :func:`_evaluate`)."""
    return [_evaluate(point_fn, p) for p in payloads]


@dataclass
class _Job:
    """One sweep of a batch: its store (None: in memory), records by index, pending points."""

    spec: SweepSpec
    store: SweepStore | None
    records: dict[int, dict[str, Any]]
    pending: list[int]
    created: str


def _open_job(spec: SweepSpec, store: str | Path | None, overwrite: bool, retry_failed: bool) -> _Job:
    """Open (or create) the sweep's store and list the points still to compute; the store's lock
    is held when anything is to be written (release it with ``job.store.release()``)."""
    if store is None:
        return _Job(spec, None, {}, list(range(spec.n_points)), utc_now())
    st = SweepStore.open(store, spec, overwrite=overwrite)
    try:
        records = st.resume(retry_failed)
    except BaseException:
        st.release()
        raise
    pending = [i for i in range(spec.n_points) if i not in records]
    return _Job(spec, st, records, pending, st.meta["created"])


@contextlib.contextmanager
def _executor(client: Any, scheduler: str | None, workers: int | None) -> Iterator[Any]:
    """Yield a dask Client: ``client`` itself, or one from :func:`paddlebot.cluster.dask_client`
    (``scheduler`` or a local cluster); None for ``client="serial"`` (in-process); for
    ``client="processes"`` the solver's process pool (:class:`_LocalPool`; one worker: in-process)."""
    if isinstance(client, str):
        if client not in ("serial", "processes"):
            raise ValueError(f"client must be a dask.distributed.Client, 'serial', 'processes' or None, got {client!r}")
        w = check_workers(workers) or default_workers()
        yield _LocalPool(w) if client == "processes" and w > 1 else None
    elif client is not None:
        yield client
    else:
        with dask_client(scheduler, workers) as c:
            yield c


class _LocalPool:
    """The solver's persistent process pool (:mod:`paddlebot.solver.batch`) behind the few Client
    methods :func:`_run_jobs` uses: no cluster to start, so a speed map's points on every core cost
    about what they cost on one divided by the cores."""

    def __init__(self, workers: int) -> None:
        self.workers = workers

    def scheduler_info(self) -> dict[str, Any]:
        return {"workers": dict.fromkeys(range(self.workers))}

    def submit(self, fn: Callable[..., Any], *args: Any, key: str = "", pure: bool = False) -> Any:
        return submit_chunk(fn, *args, workers=self.workers)

    def cancel(self, futures: Sequence[Any]) -> None:
        for fut in futures:
            fut.cancel()


class _Progress:
    """A rich progress bar on stderr (points done/total, rate, failures, elapsed, ETA)."""

    def __init__(self, enabled: bool, total: int, label: str):
        self.enabled = enabled and total > 0
        self.total, self.label = total, label
        self._p = None

    def __enter__(self) -> "_Progress":
        if self.enabled:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                ProgressColumn,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )
            from rich.text import Text

            class _Rate(ProgressColumn):
                def render(self, task: Any) -> Text:
                    s = task.finished_speed or task.speed
                    return Text(f"{s:.2f} pt/s" if s else "-- pt/s")

            console = Console(stderr=True)
            # On a non-terminal (CI log) rich draws no live bar: only the final state is printed.
            self._p = Progress(
                TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), _Rate(),
                TextColumn("failed {task.fields[failed]}"), TimeElapsedColumn(), TextColumn("ETA"),
                TimeRemainingColumn(), console=console, transient=False,
            )
            self._p.__enter__()
            self._task = self._p.add_task(self.label, total=self.total, failed=0)
            self._failed = 0
        return self

    def advance(self, failed: bool) -> None:
        if self._p is not None:
            self._failed += bool(failed)
            self._p.update(self._task, advance=1, failed=self._failed)

    def __exit__(self, *exc: Any) -> None:
        if self._p is not None:
            self._p.__exit__(*exc)


def _coords(spec: SweepSpec, index: int) -> dict[str, Any]:
    """Point ``index``'s axis values as they read back from JSON (the record's ``coords``)."""
    return json.loads(canonical_json(spec.point_coords(index)))


def _payload(spec: SweepSpec, index: int, tables: dict) -> dict[str, Any]:
    """What a worker needs to evaluate a point: index, coords and the full configuration."""
    return {"index": index, "coords": _coords(spec, index), "config": spec.point_config(index, tables)}


def _run_jobs(
    jobs: Sequence[_Job], client: Any, scheduler: str | None, workers: int | None,
    point_fn: Callable[..., Any], progress: bool, label: str,
) -> None:
    """Evaluate the pending points of all jobs in one batch; store each record as it arrives
    (no cluster is started when nothing is pending)."""
    total = sum(len(j.pending) for j in jobs)
    if total == 0:
        return
    if point_fn is default_point_fn:
        # fail fast instead of recording every point as failed (failed points count as done)
        try:
            import paddlebot.simulation  # noqa: F401
        except ImportError as err:
            raise RuntimeError(f"the default point function needs paddlebot.simulation, which does not import: {err}") from err

    def accept(job: _Job, rec: dict[str, Any]) -> None:
        if job.store is not None:
            job.store.write_record(rec)
        job.records[int(rec["index"])] = rec

    tables = [j.spec.base_tables() for j in jobs]
    with _executor(client, scheduler, workers) as ex, _Progress(progress, total, label) as bar:
        if ex is None:
            for job, tab in zip(jobs, tables):
                for i in job.pending:
                    rec = _evaluate(point_fn, _payload(job.spec, i, tab))
                    accept(job, rec)
                    bar.advance(rec["status"] != "ok")
            return
        if isinstance(ex, _LocalPool):
            from concurrent.futures import as_completed
        else:
            from dask.distributed import as_completed

        token = uuid.uuid4().hex[:8]
        futures: dict[Any, list[tuple[_Job, int]]] = {}
        items = [(job, i, tab) for job, tab in zip(jobs, tables) for i in job.pending]
        # A steady state takes ~10 ms; dask's per-task cost is of that order, so points go in
        # chunks of up to 16 (about 4 chunks per worker), each stored as soon as its chunk returns.
        n_workers = max(1, len(ex.scheduler_info().get("workers", {})))
        chunk = max(1, min(16, math.ceil(len(items) / (4 * n_workers))))
        if isinstance(ex, _LocalPool):
            chunk = 1  # a pool task costs ~0.3 ms, and points differ 1000x in cost (solver.batch.chunks)
        try:
            for c0 in range(0, len(items), chunk):
                group = items[c0:c0 + chunk]
                job0, i0, _ = group[0]
                fut = ex.submit(
                    _evaluate_many, point_fn, [_payload(job.spec, i, tab) for job, i, tab in group],
                    # the chunk's offset in this batch makes the key unique: two sweeps of one name
                    # (e.g. speed maps of two robots named alike) must not share a task
                    key=f"paddlebot-{job0.spec.name}-{i0}-{c0}-{len(group)}-{token}", pure=False,
                )
                futures[fut] = [(job, i) for job, i, _ in group]
            for fut in as_completed(list(futures)):
                members = futures.pop(fut)
                try:
                    recs = fut.result()
                except Exception as err:  # worker lost repeatedly (KilledWorker), cancelled...
                    recs = [{
                        "index": i, "coords": _coords(job.spec, i),
                        "status": "failed", "error": f"{type(err).__name__}: {err}", "result": {},
                        "finished": utc_now(),
                    } for job, i in members]
                for (job, _), rec in zip(members, recs):
                    accept(job, rec)
                    bar.advance(rec["status"] != "ok")
                getattr(fut, "release", lambda: None)()  # (a dask future; the local pool's need not)
        finally:
            if futures:
                with contextlib.suppress(Exception):
                    ex.cancel(list(futures))


def _finish(job: _Job) -> xr.Dataset:
    """Assemble the job's dataset; export it to the store once every point is done."""
    ds = assemble(job.spec, job.records, job.created)
    if job.store is not None and ds.attrs["n_missing"] == 0 and not job.store.meta.get("complete"):
        job.store.write_result(ds)
    return ds


def run_batch(
    sweeps: Sequence[tuple[SweepSpec, str | Path | None]],
    client: Any = None,
    scheduler: str | None = None,
    workers: int | None = None,
    point_fn: Callable[..., Any] | None = None,
    progress: bool = True,
    label: str = "sweep",
    overwrite: bool = False,
    retry_failed: bool = False,
) -> list[xr.Dataset]:
    """Run the pending points of several sweeps as one batch; one dataset per ``(spec, store)``.

    ``store`` None keeps the results in memory only; the same store given twice (the same sweep)
    is run once. ``client``, ``scheduler``, ``workers``, ``point_fn`` (default
    :func:`default_point_fn`), ``progress`` (bar titled ``label``), ``overwrite`` and
    ``retry_failed`` are as in :func:`paddlebot.studies.sweep.run_sweep`. Every store written
    is locked from opening to the export of its dataset.
    """
    if client is None and not scheduler:
        refuse_reimported_main()  # before a store's lock: the driver of an unguarded script holds it
    jobs: list[_Job] = []  # one per distinct store
    order: list[_Job] = []  # one per entry of ``sweeps``
    by_store: dict[Path, _Job] = {}
    try:
        for spec, store in sweeps:
            where = Path(store).resolve() if store is not None else None
            job = by_store.get(where) if where is not None else None
            if job is None:
                job = _open_job(spec, store, overwrite, retry_failed)
                jobs.append(job)
                if where is not None:
                    by_store[where] = job
            elif job.spec.config_hash() != spec.config_hash():
                raise StoreMismatchError(f"store {str(store)!r} is given twice in one batch, for two different sweeps")
            order.append(job)
        _run_jobs(jobs, client, scheduler, workers, point_fn or default_point_fn, progress, label)
        results = {id(job): _finish(job) for job in jobs}
    finally:
        for job in jobs:
            if job.store is not None:
                job.store.release()
    return [results[id(job)] for job in order]
