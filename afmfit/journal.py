"""The journal of a batch fit: finished work written as it completes, so that nothing is lost.

``afmfit fit ... --out results.csv`` appends every finished unit of work (a file, or one curve
of a file) to ``results.csv.journal`` as one JSON line, flushed at once (a killed process loses
nothing) and synced to disk at most once per :data:`SYNC_INTERVAL_S` (an fsync costs about as
much as fitting a small curve); the CSV itself
appears atomically when the batch is complete, and the journal is then removed. An interrupted
batch (Ctrl-C, a killed client, lost workers) leaves the journal; ``--resume`` reads it back and
fits only what is missing. The journal's first line records the batch's settings and paths:
resuming with other ones is refused, since the rows would not belong together.
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path
from typing import Any

from .errors import InputError

FORMAT = "afmfit-fit-journal"
VERSION = 1
#: least seconds between two syncs of the journal to disk (the records in between are written
#: and flushed: only a crash of the machine itself can lose them)
SYNC_INTERVAL_S = 1.0


def batch_fingerprint(settings, entries, version: str) -> dict:
    """What a journal of a batch must match to be resumed: the settings
    (:class:`~afmfit.fitting.settings.FitSettings`), the paths and afmfit's `version`."""
    plain = {k: (list(v) if isinstance(v, tuple) else v)
             for k, v in settings.as_dict().items()}
    return {"settings": plain, "paths": [str(p) for p, _ in entries],
            "afmfit_version": version}


def journal_path(out) -> Path:
    """The journal beside the output file `out`."""
    return Path(str(out) + ".journal")


class Journal:
    """Append-only record of finished units: ``{"unit": key, "rows": [...]}`` per line.

    Parameters
    ----------
    path : path-like
        The journal file.
    fingerprint : dict
        JSON-able description of the batch (settings, paths); a resumed journal must match.
    resume : bool
        Continue the journal at `path` (an error if it was written for another batch); without
        it an existing journal is an error too, so that an interrupted batch is never
        silently thrown away.
    """

    def __init__(self, path, fingerprint: dict[str, Any], *, resume: bool = False):
        self.path = Path(path)
        self.fingerprint = json.loads(json.dumps(fingerprint))
        self.done: dict[str, list[dict]] = {}
        self._synced = -math.inf        # time.monotonic() of the last fsync
        if self.path.exists():
            if not resume:
                raise InputError(f"{self.path} holds an interrupted batch: rerun with --resume "
                                 "to continue it, or delete it to start again")
            self._read()
        elif not self.path.parent.is_dir():
            raise InputError(f"cannot write {self.path}: the folder {self.path.parent} does "
                             "not exist")
        if not self.path.exists():
            self._append({"format": FORMAT, "version": VERSION,
                          "fingerprint": self.fingerprint})

    def _read(self) -> None:
        lines = self.path.read_bytes().split(b"\n")
        try:
            head = json.loads(lines[0])
        except (ValueError, IndexError):
            raise InputError(f"{self.path} is not an afmfit journal; delete it to start "
                             "again") from None
        if head.get("format") != FORMAT or head.get("version") != VERSION:
            raise InputError(f"{self.path} is not an afmfit journal of version {VERSION}; "
                             "delete it to start again")
        if head.get("fingerprint") != self.fingerprint:
            raise InputError(f"{self.path} was written by a batch with other settings or "
                             "files: resume with the same command, or delete it to start again")
        good = len(lines[0]) + 1
        for line in lines[1:]:
            if not line.strip():
                good += len(line) + 1
                continue
            try:
                entry = json.loads(line)
            except ValueError:
                break  # the last line of a killed run, half written: that unit is redone
            self.done[entry["unit"]] = entry["rows"]
            good += len(line) + 1
        with open(self.path, "r+b") as fh:  # drop a half-written tail before appending
            fh.truncate(min(good, os.path.getsize(self.path)))

    def _append(self, obj) -> None:
        data = (json.dumps(obj, allow_nan=False) + "\n").encode()
        with open(self.path, "ab") as fh:
            fh.write(data)
            fh.flush()
            now = time.monotonic()
            if now - self._synced >= SYNC_INTERVAL_S:
                os.fsync(fh.fileno())
                self._synced = now

    def get(self, unit: str) -> list[dict] | None:
        """The rows of a finished unit, or None."""
        return self.done.get(unit)

    def holds_any(self, units) -> bool:
        """Whether any of `units` is finished (a batch resumed with ``jobs`` on another
        machine shares its work out as the journal's units were: whole files or curves)."""
        return any(u in self.done for u in units)

    def record(self, unit: str, rows: list[dict]) -> None:
        """Write a finished unit: in the file before this returns (a killed process loses
        nothing); synced to disk with it when the last sync is :data:`SYNC_INTERVAL_S` old."""
        self._append({"unit": unit, "rows": rows})  # not kept here: memory stays flat

    def remove(self) -> None:
        """The batch is complete and its output written: the journal is no longer needed."""
        self.path.unlink(missing_ok=True)
