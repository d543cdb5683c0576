"""A sweep's on-disk store: metadata, one checksummed record per finished point (written
atomically), the assembled dataset exported as a consolidated Zarr v3 group, and a lock so that
one driver at a time writes it. Layout and semantics: ``docs/sweeps.md``."""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import shutil
import socket
import time
import uuid
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import xarray as xr

from paddlebot._version import VERSION_STAMP
from paddlebot.studies.assemble import assemble
from paddlebot.studies.spec import SweepSpec, canonical_json, json_sha256

__all__ = [
    "SweepStore", "StoreError", "StoreMismatchError", "StoreLockedError", "StoreRepairWarning",
    "STORE_FORMAT", "META_DIR", "atomic_write", "read_meta", "record_checksum", "utc_now",
]

STORE_FORMAT = "paddlebot-sweep/1"
META_DIR = ".sweep"
_META_KEYS = ("format", "config", "paddlebot_version", "created")
_CONFIG_KEYS = ("name", "mode", "axes", "robot", "field", "solver")
_OVERWRITE_HINT = "use another store path, or overwrite=True (CLI: --overwrite) to discard it"


class StoreError(ValueError):
    """A sweep store that cannot be used as it is; the message names the store and what to do."""


class StoreMismatchError(StoreError):
    """The store holds a different sweep (config or package version) than the one requested."""


class StoreLockedError(StoreError):
    """Another driver holds the store's lock (``.sweep/lock``)."""


class StoreRepairWarning(UserWarning):
    """A store's records or Zarr export were damaged and are being recomputed or re-exported."""


def utc_now() -> str:
    """The current UTC time, ISO 8601 to the second."""
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def atomic_write(path: Path, text: str, durable: bool = False) -> None:
    """Write-to-temp then rename: a killed process leaves either the old file or the new one.

    Point records are not fsynced (``durable=False``): a process kill cannot lose data that the
    OS has accepted, and fsync on every point cost ~2 ms of the driver's time per point (the
    driver shares the cores with the workers). After an OS crash a torn record fails its
    checksum and is recomputed. The store's metadata is written durably."""
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)
        if durable:
            fh.flush()
            os.fsync(fh.fileno())
    os.replace(tmp, path)


def record_checksum(rec: dict[str, Any]) -> str:
    """SHA-256 of the canonical JSON of a point record without its ``checksum`` field."""
    return json_sha256({k: v for k, v in rec.items() if k != "checksum"})


def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(d, dict):
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(_flatten(v, f"{prefix}{k}."))
        return out
    return {prefix.rstrip("."): d}


def _diff(a: dict, b: dict, limit: int = 6) -> str:
    """The differing dotted keys of two nested dicts, ``key: store A vs spec B``."""
    fa, fb = _flatten(a), _flatten(b)
    diffs = []
    for k in sorted(set(fa) | set(fb)):
        if fa.get(k, "<absent>") != fb.get(k, "<absent>"):
            diffs.append(f"{k}: store {fa.get(k, '<absent>')!r} vs spec {fb.get(k, '<absent>')!r}")
    more = f" (+{len(diffs) - limit} more)" if len(diffs) > limit else ""
    return "; ".join(diffs[:limit]) + more


def read_meta(path: str | Path) -> dict[str, Any]:
    """The metadata of the store at ``path`` (``.sweep/sweep.json``).

    Raises :class:`StoreError` naming the file when it is missing, not JSON, or lacks a field."""
    meta_file = Path(path) / META_DIR / "sweep.json"
    fix = "delete the store, or run with overwrite=True (CLI: --overwrite) to start it again"
    try:
        meta = json.loads(meta_file.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise StoreMismatchError(f"{str(path)!r} is not a paddlebot sweep store (no {META_DIR}/sweep.json)") from None
    except (OSError, ValueError) as err:
        raise StoreError(f"{meta_file}: corrupt sweep metadata ({type(err).__name__}: {err}); {fix}") from None
    problem = None
    if not isinstance(meta, dict):
        problem = f"a JSON {type(meta).__name__}, not an object"
    elif missing := [k for k in _META_KEYS if k not in meta]:
        problem = f"missing field(s) {', '.join(missing)}"
    elif not isinstance(meta["config"], dict):
        problem = "field 'config' is not a table"
    elif missing := [k for k in _CONFIG_KEYS if k not in meta["config"]]:
        problem = f"field 'config' lacks {', '.join(missing)}"
    elif "axis_order" in meta and (not isinstance(meta["axis_order"], list)
                                   or sorted(meta["axis_order"]) != sorted(meta["config"]["axes"])):
        problem = f"field 'axis_order' = {meta['axis_order']!r} does not list the axes {sorted(meta['config']['axes'])}"
    if problem:
        raise StoreError(f"{meta_file}: corrupt sweep metadata ({problem}); {fix}")
    return meta


def _pid_alive(pid: int) -> bool:
    """Whether process ``pid`` runs on this host."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # EPERM: alive, owned by another user
        return True
    return True


class _Lock:
    """The store's lock file ``.sweep/lock`` ({pid, host, since, token}), created with O_EXCL.

    A lock left by a dead process on this host is taken over; any other held lock is refused."""

    def __init__(self, store_path: Path):
        self.store_path = store_path
        self.file = store_path / META_DIR / "lock"
        self.token: str | None = None

    def _read(self) -> tuple[str, dict[str, Any] | None]:
        """The lock's text and holder; retried briefly while its creator is still writing it."""
        text = ""
        for _ in range(20):
            try:
                text = self.file.read_text(encoding="utf-8")
                holder = json.loads(text)
                if isinstance(holder, dict) and isinstance(holder.get("pid"), int) and holder["pid"] > 0:
                    return text, holder
            except FileNotFoundError:
                return "", None
            except (OSError, ValueError):
                pass
            time.sleep(0.05)
        return text, None  # unreadable for 1 s: its creator died before writing it

    def _take_over(self, stale_text: str) -> None:
        """Remove a stale lock, unless another driver replaced it meanwhile (then put that back)."""
        moved = self.file.with_name(f"lock.{uuid.uuid4().hex[:8]}.stale")
        try:
            os.rename(self.file, moved)
        except FileNotFoundError:
            return
        try:
            if moved.read_text(encoding="utf-8") != stale_text:
                with contextlib.suppress(OSError):
                    os.link(moved, self.file)
        finally:
            moved.unlink(missing_ok=True)

    def acquire(self) -> None:
        """Create the lock file (held until :meth:`release`); :class:`StoreLockedError` if held."""
        if self.token is not None:
            return
        token = uuid.uuid4().hex
        body = json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "since": utc_now(), "token": token})
        for _ in range(5):
            try:
                fd = os.open(self.file, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                text, holder = self._read()
                if holder is not None and (holder.get("host") != socket.gethostname() or _pid_alive(holder["pid"])):
                    me = " (this process)" if holder["pid"] == os.getpid() and holder.get("host") == socket.gethostname() else ""
                    raise StoreLockedError(
                        f"store {str(self.store_path)!r} is in use by another driver (pid {holder['pid']}{me} on "
                        f"{holder.get('host')!r} since {holder.get('since')}); run one driver per store at a time, "
                        f"or delete {self.file} if that driver is gone"
                    ) from None
                self._take_over(text)
                continue
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                fh.write(body)
            self.token = token
            return
        raise StoreLockedError(f"store {str(self.store_path)!r}: could not take its lock {self.file} (contended)")

    def release(self) -> None:
        """Remove the lock file if it is still this holder's."""
        if self.token is None:
            return
        with contextlib.suppress(OSError, ValueError):
            if json.loads(self.file.read_text(encoding="utf-8")).get("token") == self.token:
                self.file.unlink()
        self.token = None


class SweepStore:
    """A sweep's on-disk store: a directory holding ``.sweep/sweep.json`` (config, axis order,
    version, created), ``.sweep/points/p<index>.json`` (one checksummed file per finished point,
    written atomically), ``.sweep/lock`` while a driver writes it and, once all points are done,
    the assembled dataset as a consolidated Zarr v3 group."""

    def __init__(self, path: str | Path, spec: SweepSpec, meta: dict[str, Any]):
        self.path = Path(path)
        self.spec = spec
        self.meta = meta
        self._lock = _Lock(self.path)

    @property
    def meta_dir(self) -> Path:
        return self.path / META_DIR

    @property
    def points_dir(self) -> Path:
        return self.meta_dir / "points"

    # -- opening -------------------------------------------------------------------------
    @classmethod
    def open(cls, path: str | Path, spec: SweepSpec, overwrite: bool = False) -> "SweepStore":
        """Open (resume) or create the store at ``path`` for ``spec``.

        Refuses (:class:`StoreMismatchError`) a store made for a different config, axis order or
        package version, and (:class:`StoreError`) one with corrupt metadata, unless ``overwrite``
        (which empties it first, under its lock); never deletes a directory that is not a sweep
        store. A store that is created or emptied is returned holding its lock."""
        path = Path(path)
        st = cls(path, spec, {})
        if (path / META_DIR / "sweep.json").is_file():
            try:
                meta = read_meta(path)
                problem = cls._mismatch(meta, spec)
            except StoreError:
                if not overwrite:
                    raise
            else:
                if problem is None:
                    st.meta = meta
                    return st
                if not overwrite:
                    raise StoreMismatchError(f"store {str(path)!r} holds a different sweep ({problem}); {_OVERWRITE_HINT}")
        elif path.exists() and (not path.is_dir() or any(p.name != META_DIR for p in path.iterdir())):
            raise StoreMismatchError(f"{str(path)!r} exists and is not a paddlebot sweep store; refusing to use it")
        st.meta_dir.mkdir(parents=True, exist_ok=True)
        st.acquire()
        try:
            st._clear(keep_meta_dir=False)
            st.points_dir.mkdir()
            st._set_meta(
                format=STORE_FORMAT, name=spec.name, config=json.loads(canonical_json(spec.config_dict())),
                axis_order=list(spec.axes), config_hash=spec.config_hash(), paddlebot_version=VERSION_STAMP,
                n_points=spec.n_points, created=utc_now(), complete=False,
            )
        except BaseException:
            st.release()
            raise
        return st

    @staticmethod
    def _mismatch(meta: dict[str, Any], spec: SweepSpec) -> str | None:
        """Why the store's metadata does not belong to ``spec`` (None: it does)."""
        config = json.loads(canonical_json(spec.config_dict()))
        if meta["format"] != STORE_FORMAT:
            return f"store format {meta['format']!r} is not {STORE_FORMAT!r}"
        if meta["config"] != config:
            return "its config differs from the spec: " + _diff(meta["config"], config)
        if meta.get("axis_order", list(spec.axes)) != list(spec.axes):  # stores before axis_order: any
            return f"its axes are in the order {meta['axis_order']}, the spec's in {list(spec.axes)}"
        if meta["paddlebot_version"] != VERSION_STAMP:
            return f"it was made by paddlebot {meta['paddlebot_version']}, this is {VERSION_STAMP}"
        return None

    def _clear(self, keep_meta_dir: bool) -> None:
        """Delete the Zarr export (everything outside ``.sweep/``) and, unless ``keep_meta_dir``,
        everything in ``.sweep/`` but the lock."""
        for p in self.path.iterdir():
            if p.name == META_DIR:
                if keep_meta_dir:
                    continue
                for q in p.iterdir():
                    if q.name != "lock":
                        shutil.rmtree(q) if q.is_dir() and not q.is_symlink() else q.unlink()
            elif p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()

    # -- lock ----------------------------------------------------------------------------
    def acquire(self) -> None:
        """Take the store's lock; :class:`StoreLockedError` if another live driver holds it."""
        self._lock.acquire()

    def release(self) -> None:
        """Release the lock if this object holds it."""
        self._lock.release()

    @contextlib.contextmanager
    def locked(self) -> Iterator[None]:
        """Hold the lock for the block (re-entrant for this object)."""
        held = self._lock.token is not None
        self.acquire()
        try:
            yield
        finally:
            if not held:
                self.release()

    # -- records -------------------------------------------------------------------------
    def _point_file(self, index: int) -> Path:
        return self.points_dir / f"p{index:09d}.json"

    def load_records(self, clean: bool = False) -> tuple[dict[int, dict[str, Any]], list[Path]]:
        """The stored point records that pass their checksum, by index, and the point files that
        do not (unreadable, edited, or from an older store without checksums). ``clean`` (only
        with the lock held) also removes temp files of interrupted writes.

        Raises :class:`StoreMismatchError` for a valid record that is not the spec's point."""
        recs: dict[int, dict[str, Any]] = {}
        bad: list[Path] = []
        if not self.points_dir.is_dir():
            return recs, bad
        for p in sorted(self.points_dir.iterdir()):
            if p.name.endswith(".tmp"):
                if clean:
                    p.unlink(missing_ok=True)
                continue
            if not (p.name.startswith("p") and p.suffix == ".json"):
                continue
            try:
                rec = json.loads(p.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                bad.append(p)
                continue
            if not isinstance(rec, dict) or rec.get("checksum") != record_checksum(rec):
                bad.append(p)
                continue
            i = rec.get("index")
            if (not isinstance(i, int) or not 0 <= i < self.spec.n_points or p.name != self._point_file(i).name
                    or rec.get("coords") != json.loads(canonical_json(self.spec.point_coords(i)))):
                raise StoreMismatchError(f"store {str(self.path)!r}: point file {p.name} does not match the spec's point {i}")
            recs[i] = rec
        return recs, bad

    def warn_bad(self, bad: list[Path], fate: str) -> None:
        """Warn (:class:`StoreRepairWarning`) about point files that fail their checksum."""
        if bad:
            names = ", ".join(p.name for p in bad[:5]) + (f" (+{len(bad) - 5} more)" if len(bad) > 5 else "")
            warnings.warn(
                f"store {str(self.path)!r}: {len(bad)} point record(s) fail their checksum (edited, corrupt, or "
                f"from an older store without checksums) and {fate}: {names}", StoreRepairWarning, stacklevel=3,
            )

    def write_record(self, rec: dict[str, Any]) -> None:
        """Store one finished point atomically (write to a temp file, rename), with its checksum."""
        atomic_write(self._point_file(int(rec["index"])), json.dumps({**rec, "checksum": record_checksum(rec)}))

    def resume(self, retry_failed: bool = False) -> dict[int, dict[str, Any]]:
        """The valid records to keep, before computing the missing points.

        A finished store whose records are all valid and whose export reads back is only read.
        Otherwise the lock is taken (:class:`StoreLockedError` if another driver holds it), point
        files that fail their checksum are removed with a warning (so they are recomputed), and
        so are failed points with ``retry_failed``; the export is then rewritten when every point
        is done."""
        records, bad = self.load_records()
        failed = [i for i, r in records.items() if r["status"] != "ok"] if retry_failed else []
        if not bad and not failed and self.meta.get("complete") and len(records) == self.spec.n_points:
            if self.export_ok(assemble(self.spec, records, self.meta["created"])):
                return records
        self.acquire()
        records, bad = self.load_records(clean=True)  # again: another driver may have written meanwhile
        self.warn_bad(bad, "are recomputed")
        for p in bad:
            p.unlink(missing_ok=True)
        for i in [i for i, r in records.items() if r["status"] != "ok"] if retry_failed else []:
            self._point_file(i).unlink(missing_ok=True)
            del records[i]
        self.points_dir.mkdir(exist_ok=True)
        self._set_meta(complete=False, axis_order=list(self.spec.axes))
        return records

    # -- metadata and export ---------------------------------------------------------------
    def _set_meta(self, **kw: Any) -> None:
        if all(self.meta.get(k) == v for k, v in kw.items()):
            return
        self.meta.update(kw)
        atomic_write(self.meta_dir / "sweep.json", json.dumps(self.meta, indent=1), durable=True)

    def export_ok(self, ds: xr.Dataset) -> bool:
        """Whether the Zarr export reads back and equals ``ds`` (assembled from the records);
        warns (:class:`StoreRepairWarning`, naming the store) when it does not."""
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                with xr.open_dataset(self.path, engine="zarr", chunks=None, consolidated=True) as on_disk:
                    ok = on_disk.load().equals(ds) and on_disk.attrs.get("config_hash") == ds.attrs["config_hash"]
        except Exception:  # noqa: BLE001 - any read failure (missing, corrupt chunk or metadata) means re-export
            ok = False
        if not ok:
            warnings.warn(
                f"store {str(self.path)!r}: its Zarr export does not read back or does not match the point "
                "records; re-exporting it from the records", StoreRepairWarning, stacklevel=3,
            )
        return ok

    def write_result(self, ds: xr.Dataset) -> None:
        """Write the assembled dataset as a consolidated Zarr group at the store root, replacing
        any previous export (hold the lock)."""
        self._set_meta(complete=False)
        self._clear(keep_meta_dir=True)
        out = ds.copy()
        for v in out.variables.values():
            v.encoding = {}
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*not recognized as a component of a Zarr hierarchy.*")
            warnings.filterwarnings("ignore", message=".*Consolidated metadata.*")
            out.to_zarr(self.path, mode="a", consolidated=True)
        self._set_meta(complete=True, completed=utc_now())
