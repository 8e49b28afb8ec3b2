"""The campaign's journal, `runs.jsonl`: one JSON line per finished run,
appended and flushed as the run finishes, the resume point of a campaign."""
from __future__ import annotations

import json
import logging
import os
from pathlib import Path

from clutch_ilc.campaign.plan import row_key
from clutch_ilc.errors import OutputError

log = logging.getLogger(__name__)

JOURNAL = "runs.jsonl"


class Journal:
    """Append-only JSON-lines store of finished runs (`runs.jsonl`).

    Each row is written and flushed to disk as soon as its run finishes, so
    a kill loses at most the runs in flight.  A torn last line (killed while
    writing) is cut off when the journal is opened again.  `rows` maps a
    run's key (`plan.run_key`) to its latest row, in the order first seen."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.rows: dict[tuple, dict] = {}
        self._load()
        self._fh = None

    def _load(self) -> None:
        if not self.path.exists():
            return
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            cut = data.rfind(b"\n") + 1
            log.warning("%s: dropping a torn last line (%d bytes) of an interrupted campaign",
                        self.path, len(data) - cut)
            with open(self.path, "r+b") as fh:
                fh.truncate(cut)
            data = data[:cut]
        for n, line in enumerate(data.decode().splitlines(), start=1):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
                key = row_key(row)
            except (ValueError, KeyError, TypeError):
                log.warning("%s:%d: not a campaign row, ignored", self.path, n)
                continue
            self.rows[key] = row  # a later line (a retried run) replaces an earlier one

    def append(self, row: dict) -> None:
        if self._fh is None:
            try:
                self._fh = open(self.path, "a")
            except OSError as exc:
                raise OutputError(f"cannot write {self.path}: {exc.strerror}") from None
        self._fh.write(json.dumps(row) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self.rows[row_key(row)] = row

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None
