"""The run's output folder, which may fail at any moment: disk full, read-only, quota, I/O.

A flight never stops because its outputs cannot be written: the drones would be left flying
with nobody watching. Every periodic write of ``sweepsearch run`` goes through one
:class:`RunOutputs`:

1. a file (``run_state.json``, ``result.json``) is written whole or not at all
   (:func:`write_atomic`); when a write fails, the file's latest content is kept in memory and
   written again on the next write of any file, or by :meth:`RunOutputs.poll` (the supervisor
   calls it), so the folder holds the newest state as soon as it accepts writes again;
2. the tlog (:class:`gcs.tlog.TlogWriter`) keeps the records it could not write in its own
   bounded buffer and reports its failures, recoveries and dropped records here;
3. the first failure logs ONE warning naming the folder and the error (not one per write);
   when every output is written again, one line says the folder recovered;
4. at the end, :meth:`RunOutputs.summary` (``result.json``'s ``outputs``) and
   :meth:`RunOutputs.end_lines` say what could not be written.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import os
import time
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

RETRY_PERIOD_S = 1.0
"""Wall seconds between two retries of the files waiting in memory, when nothing else writes."""


def describe(exc: OSError) -> str:
    """``ENOSPC (No space left on device)``: the errno's name, then its text."""
    name = errno.errorcode.get(exc.errno or 0, "") if exc.errno else ""
    text = exc.strerror or str(exc)
    return f"{name} ({text})" if name else text


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` so that a crash leaves the old or the new file, whole.

    The temporary file is removed if its write fails (a full disk must not keep a 0-byte or
    partial temporary file): the folder holds the old file, or the new one, nothing else.
    """
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    data = text.encode("utf-8")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)
    try:
        try:
            view = memoryview(data)
            while view:  # a short write (a nearly full disk) goes on until ENOSPC is raised
                view = view[os.write(fd, view):]
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


class RunOutputs:
    """The one owner of "the output folder may fail" for a run (see the module's account)."""

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        self._pending: dict[str, str] = {}  # file name -> the latest content not yet written
        self._failing: dict[str, str] = {}  # output name -> its last error
        self.failed_writes: dict[str, int] = {}  # output name -> writes that failed
        self.dropped: dict[str, int] = {}  # output name -> records lost for good
        self.lost: dict[str, str] = {}  # output name -> why it was never written
        self.first_error: str | None = None
        self._last_retry_s = -float("inf")

    # ------------------------------------------------------------------ writing
    def write_text(self, name: str, text: str) -> bool:
        """Write the file ``name`` with ``text`` (and every file still waiting); True if
        ``name`` is on disk now. Never raises an OSError."""
        self._pending[name] = text
        self.retry()
        return name not in self._pending

    def retry(self) -> None:
        """Try once more every file whose latest content waits in memory."""
        self._last_retry_s = time.monotonic()
        for name, text in list(self._pending.items()):
            try:
                write_atomic(self.folder / name, text)
            except OSError as exc:
                self.failed(name, exc)
                return  # the folder still fails: the others wait for the next try
            del self._pending[name]
            self.written(name)

    def poll(self) -> None:
        """Retry the waiting files, at most every :data:`RETRY_PERIOD_S`."""
        if self._pending and time.monotonic() - self._last_retry_s >= RETRY_PERIOD_S:
            self.retry()

    # ------------------------------------------------------------------ what happened
    def failed(self, name: str, exc: OSError) -> None:
        """A write of output ``name`` failed with ``exc`` (its content is kept by the caller)."""
        self.failed_writes[name] = self.failed_writes.get(name, 0) + 1
        if not self._failing:  # one warning per episode, not one per write
            log.warning("cannot write to the output folder %s: %s on %s; the flight goes on, "
                        "the outputs are kept in memory and written when the folder accepts "
                        "them again", self.folder, describe(exc), name)
        self._failing[name] = describe(exc)
        if self.first_error is None:
            self.first_error = describe(exc)

    def written(self, name: str) -> None:
        """A write of output ``name`` succeeded (everything it had waiting is on disk)."""
        if self._failing.pop(name, None) is not None and not self._failing:
            log.info("the output folder %s accepts writes again: every output is up to date "
                     "(%d write(s) had failed)", self.folder, sum(self.failed_writes.values()))

    def drop(self, name: str, records: int) -> None:
        """``records`` of output ``name`` are lost for good (a full buffer, the run's end)."""
        self.dropped[name] = self.dropped.get(name, 0) + records

    def give_up(self, name: str, exc: OSError) -> None:
        """Output ``name`` (written once, at the end) could not be written."""
        self.failed(name, exc)
        self.lost[name] = describe(exc)

    @property
    def pending(self) -> list[str]:
        return sorted(self._pending)

    @property
    def complete(self) -> bool:
        """Every output is on disk, whole and up to date (nothing waits, nothing was lost)."""
        return not (self._pending or self._failing or self.dropped or self.lost)

    def summary(self) -> dict[str, Any]:
        """For ``result.json``: what failed, what is still not written, what was lost."""
        return {"complete": self.complete, "failed_writes": dict(self.failed_writes),
                "unwritten": self.pending, "dropped_records": dict(self.dropped),
                "lost": dict(self.lost), "error": self.first_error}

    def end_lines(self) -> list[str]:
        """The run's last words on its outputs: nothing when every write succeeded."""
        if not self.failed_writes:
            return []
        if self.complete:
            return [f"the output folder {self.folder} failed for a while ({self.first_error}): "
                    f"every output was written again"]
        parts = [f"{name} (its latest content was never written; the file holds an older "
                 f"one)" for name in self.pending]
        parts += [f"{name} ({n} record(s) dropped)" for name, n in sorted(self.dropped.items())]
        parts += [f"{name} ({why})" for name, why in sorted(self.lost.items())]
        return [f"could not write to {self.folder} ({self.first_error}): " + "; ".join(parts)]
