"""The lab server's log of refused requests, bounded: ``rejected.csv`` and ``server_errors.log``.

Every refused request is counted; the first ``max_rows`` are logged in ``rejected.csv`` (wall time,
endpoint, status, one-line reason, the body's first 300 characters), then one row says the log is
full, and later refusals are only counted (``unlogged``). A looping client can so add at most about
``max_rows`` x 0.4 kB to the disk. An internal error (a bug, never a client's mistake) is a refusal
too, with its traceback in ``server_errors.log`` (the first ``ERROR_TRACEBACKS``), never on stderr.
"""

from __future__ import annotations

import csv
import threading
import time
import traceback
from pathlib import Path

__all__ = ["RejectLog", "REJECTED_LOG_ROWS", "ERROR_TRACEBACKS", "wall_now"]

#: rejected.csv keeps this many refused requests (~4 MB at most), then one row saying it is full
REJECTED_LOG_ROWS = 10_000
ERROR_TRACEBACKS = 20  # server_errors.log keeps the first this many internal errors' tracebacks
_FULL = "-"  # the status column of the "the log is full" row
_HEADER = ["wall", "endpoint", "status", "reason", "body"]


class RejectLog:
    """Refused requests of a session logged in ``log_dir`` (module docstring); thread-safe."""

    def __init__(self, log_dir: Path, max_rows: int = REJECTED_LOG_ROWS) -> None:
        self.path = Path(log_dir) / "rejected.csv"
        self.errors_path = Path(log_dir) / "server_errors.log"
        self.max_rows = int(max_rows)
        self.count = 0  # refused requests (logged, or beyond the cap only counted)
        self.unlogged = 0
        self.internal_errors = 0
        self._rows = 0  # rows in rejected.csv (the "full" row included)
        self._lock = threading.Lock()
        if self.path.exists():  # a resumed session: the refusals logged before (the unlogged ones are not kept)
            with open(self.path, newline="") as fh:
                rows = list(csv.reader(fh))[1:]
            self._rows = len(rows)
            self.count = sum(1 for r in rows if len(r) < 3 or r[2] != _FULL)

    def reject(self, where: str, status: int, reason: str, body: bytes | str = b"") -> None:
        """Count a refused request and log it (module docstring)."""
        with self._lock:
            self.count += 1
            if self._rows > self.max_rows:
                self.unlogged += 1
                return
            if self._rows == self.max_rows:
                row = [wall_now(), "-", _FULL, f"the log is full ({self.max_rows} rows): later refused requests are "
                                           f"counted in the state (rejected, rejected_unlogged), not logged", ""]
                self.unlogged += 1
            else:
                text = (body[:1200].decode("utf-8", "replace") if isinstance(body, bytes) else str(body))[:300]
                if text[:1] in ("=", "+", "-", "@", "\t", "\r"):  # not a formula when a spreadsheet opens the log
                    text = "'" + text
                row = [wall_now(), where, status, reason, text]
            new = not self.path.exists()
            with open(self.path, "a", newline="") as fh:
                w = csv.writer(fh)
                if new:
                    w.writerow(_HEADER)
                w.writerow(row)
            self._rows += 1

    def internal_error(self, where: str, err: BaseException) -> str:
        """A request the server failed on: counted and logged as a 500, its traceback kept in
        server_errors.log (the first ERROR_TRACEBACKS). Returns the one-line reason."""
        reason = f"internal error: {type(err).__name__}: {str(err)[:200]} (see {self.errors_path.name})"
        with self._lock:
            self.internal_errors += 1
            keep = self.internal_errors <= ERROR_TRACEBACKS
            if keep:
                with open(self.errors_path, "a") as fh:
                    fh.write(f"{wall_now()} {where}\n{''.join(traceback.format_exception(err))}\n")
        self.reject(where, 500, reason)
        return reason


def wall_now() -> str:
    """The wall clock, UTC, to the millisecond (the logs' "wall" column)."""
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime()) + f".{int(time.time() * 1000) % 1000:03d}Z"
