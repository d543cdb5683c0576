"""A sweep's on-disk store: metadata, one atomically written record per finished point, and the
assembled dataset exported as a consolidated Zarr v3 group. Layout: ``docs/sweeps.md``."""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import shutil
import uuid
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import xarray as xr

from paddlebot._version import VERSION_STAMP
from paddlebot.studies.spec import SweepSpec, canonical_json

__all__ = ["SweepStore", "StoreMismatchError", "STORE_FORMAT", "META_DIR", "atomic_write", "utc_now"]

STORE_FORMAT = "paddlebot-sweep/1"
META_DIR = ".sweep"


class StoreMismatchError(ValueError):
    """The store holds a different sweep (config or package version) than the one requested."""


def utc_now() -> str:
    """The current UTC time, ISO 8601 to the second."""
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def atomic_write(path: Path, text: str, durable: bool = False) -> None:
    """Write-to-temp then rename: a killed process leaves either the old file or the new one.

    Point records are not fsynced (``durable=False``): a process kill cannot lose data that the
    OS has accepted, and fsync on every point cost ~2 ms of the driver's time per point (the
    driver shares the cores with the workers). After an OS crash a torn record fails to parse and
    is recomputed. The store's metadata is written durably."""
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)
        if durable:
            fh.flush()
            os.fsync(fh.fileno())
    os.replace(tmp, path)


def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(d, dict):
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(_flatten(v, f"{prefix}{k}."))
        return out
    return {prefix.rstrip("."): d}


def _diff(a: dict, b: dict, limit: int = 6) -> str:
    fa, fb = _flatten(a), _flatten(b)
    diffs = []
    for k in sorted(set(fa) | set(fb)):
        if fa.get(k, "<absent>") != fb.get(k, "<absent>"):
            diffs.append(f"{k}: store {fa.get(k, '<absent>')!r} vs spec {fb.get(k, '<absent>')!r}")
    more = f" (+{len(diffs) - limit} more)" if len(diffs) > limit else ""
    return "; ".join(diffs[:limit]) + more


class SweepStore:
    """A sweep's on-disk store: a directory holding ``.sweep/sweep.json`` (config, version,
    created), ``.sweep/points/p<index>.json`` (one file per finished point, written atomically)
    and, once all points are done, the assembled dataset as a consolidated Zarr v3 group."""

    def __init__(self, path: str | Path, spec: SweepSpec, meta: dict[str, Any]):
        self.path = Path(path)
        self.spec = spec
        self.meta = meta

    @property
    def meta_dir(self) -> Path:
        return self.path / META_DIR

    @property
    def points_dir(self) -> Path:
        return self.meta_dir / "points"

    @classmethod
    def open(cls, path: str | Path, spec: SweepSpec, overwrite: bool = False) -> "SweepStore":
        """Open (resume) or create the store at ``path`` for ``spec``.

        Refuses (:class:`StoreMismatchError`) a store made for a different config or package
        version, unless ``overwrite`` (which deletes it first); never deletes a directory that is
        not a sweep store."""
        path = Path(path)
        meta_file = path / META_DIR / "sweep.json"
        version = VERSION_STAMP
        if meta_file.is_file():
            meta = json.loads(meta_file.read_text())
            problem = None
            if meta.get("format") != STORE_FORMAT:
                problem = f"store format {meta.get('format')!r} is not {STORE_FORMAT!r}"
            elif meta.get("config") != json.loads(canonical_json(spec.config_dict())):
                problem = "its config differs from the spec: " + _diff(meta.get("config", {}), json.loads(canonical_json(spec.config_dict())))
            elif meta.get("paddlebot_version") != version:
                problem = f"it was made by paddlebot {meta.get('paddlebot_version')}, this is {version}"
            if problem is None:
                return cls(path, spec, meta)
            if not overwrite:
                raise StoreMismatchError(
                    f"store {str(path)!r} holds a different sweep ({problem}); use another store path, "
                    "or overwrite=True (CLI: --overwrite) to discard it"
                )
            shutil.rmtree(path)
        elif path.exists() and (not path.is_dir() or any(path.iterdir())):
            raise StoreMismatchError(f"{str(path)!r} exists and is not a paddlebot sweep store; refusing to use it")
        (path / META_DIR / "points").mkdir(parents=True, exist_ok=True)
        meta = {
            "format": STORE_FORMAT,
            "name": spec.name,
            "config": json.loads(canonical_json(spec.config_dict())),
            "config_hash": spec.config_hash(),
            "paddlebot_version": version,
            "n_points": spec.n_points,
            "created": utc_now(),
            "complete": False,
        }
        atomic_write(meta_file, json.dumps(meta, indent=1), durable=True)
        return cls(path, spec, meta)

    def _point_file(self, index: int) -> Path:
        return self.points_dir / f"p{index:09d}.json"

    def load_records(self) -> dict[int, dict[str, Any]]:
        """All stored point records by index (temp files of interrupted writes are removed)."""
        recs: dict[int, dict[str, Any]] = {}
        for p in self.points_dir.iterdir():
            if p.name.endswith(".tmp"):
                with contextlib.suppress(OSError):
                    p.unlink()
                continue
            if not (p.name.startswith("p") and p.suffix == ".json"):
                continue
            try:
                rec = json.loads(p.read_text())
            except (OSError, ValueError):  # cannot happen with atomic writes; treat as missing
                p.unlink(missing_ok=True)
                continue
            i = int(rec["index"])
            if p.name != self._point_file(i).name or rec.get("coords") != json.loads(canonical_json(self.spec.point_coords(i))):
                raise StoreMismatchError(f"store {str(self.path)!r}: point file {p.name} does not match the spec's point {i}")
            recs[i] = rec
        return recs

    def write_record(self, rec: dict[str, Any]) -> None:
        """Store one finished point atomically (write to a temp file, rename)."""
        atomic_write(self._point_file(int(rec["index"])), json.dumps(rec))

    def drop_records(self, indices: Iterator[int] | Sequence[int]) -> None:
        for i in indices:
            self._point_file(i).unlink(missing_ok=True)
        self._set_meta(complete=False)

    def _set_meta(self, **kw: Any) -> None:
        if all(self.meta.get(k) == v for k, v in kw.items()):
            return
        self.meta.update(kw)
        atomic_write(self.meta_dir / "sweep.json", json.dumps(self.meta, indent=1), durable=True)

    def write_result(self, ds: xr.Dataset) -> None:
        """Write the assembled dataset as a consolidated Zarr group at the store root."""
        self._set_meta(complete=False)
        out = ds.copy()
        for v in out.variables.values():
            v.encoding = {}
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*not recognized as a component of a Zarr hierarchy.*")
            warnings.filterwarnings("ignore", message=".*Consolidated metadata.*")
            out.to_zarr(self.path, mode="a", consolidated=True)
        self._set_meta(complete=True, completed=utc_now())

