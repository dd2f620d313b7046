"""The episode journal: a run that stops (Ctrl-C, a lost node, a killed job) loses no episode.

Every command that writes ``--json FILE`` appends each finished episode's full record to
``FILE.journal.jsonl`` as it arrives, one JSON line, flushed. When the command finishes, the
result file is written atomically and the journal removed. ``--resume`` reads the journal
of an interrupted run of the *same* command (its identity line: the command, policies,
scenario or conditions, first seed, env), runs only the missing episodes, and writes the same
result as an uninterrupted run: the episode records are byte-identical, because each depends
on (policy, scenario, seed) only (docs/evaluation.md). Only the timing section differs, since
the episodes ran in two sessions. The episode count is not part of the identity, so
``--resume`` with a larger ``--episodes`` extends a finished cell.

Every record, new or resumed, goes through the same JSON round trip before it is summarised.
So the summary cannot depend on whether a record came from this process or from the journal.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from merge_eval.io import plain

JOURNAL_SUFFIX = ".journal.jsonl"
_VERSION = 1


def journal_path(result_path: str | Path) -> Path:
    """Where the journal of the result file ``result_path`` lives."""
    p = Path(result_path)
    return p.with_name(p.name + JOURNAL_SUFFIX)


def _plain(obj: Any) -> Any:
    return plain(obj, finite=False)


def round_trip(record: dict[str, Any]) -> dict[str, Any]:
    """``record`` as the journal stores and returns it."""
    return json.loads(json.dumps(_plain(record)))


class JournalMismatch(ValueError):
    """The journal on disk belongs to a different command."""


class Journal:
    """Append-only episode records of one command, keyed by (cell, seed).

    ``identity`` is a JSON-able description of the command (without the episode count). With
    ``resume`` an existing journal must have the same identity; without it an existing journal
    is refused (its episodes would be lost), so the caller can tell the user to resume or
    delete it."""

    def __init__(self, path: str | Path, identity: dict[str, Any], resume: bool) -> None:
        self.path = Path(path)
        self.identity = json.loads(json.dumps(_plain(identity)))
        self._done: dict[str, dict[int, dict[str, Any]]] = {}
        if self.path.exists():
            if not resume:
                n = sum(1 for _ in self._lines()) - 1
                raise JournalMismatch(
                    f"{self.path} holds {max(n, 0)} episode(s) of an interrupted run: add "
                    f"--resume to continue it, or delete the file to start again")
            self._load()
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with open(self.path, "w", encoding="utf-8") as fh:
                fh.write(json.dumps({"journal": _VERSION, "identity": self.identity}) + "\n")
                fh.flush()
                os.fsync(fh.fileno())
        self._fh = open(self.path, "a", encoding="utf-8")  # noqa: SIM115 (closed in close())

    def _lines(self):
        with open(self.path, encoding="utf-8") as fh:
            for line in fh:
                if line.strip():
                    yield line

    def _load(self) -> None:
        lines = self._lines()
        try:
            head = json.loads(next(lines))
        except (StopIteration, json.JSONDecodeError):
            raise JournalMismatch(f"{self.path} is not an episode journal") from None
        if head.get("journal") != _VERSION or head.get("identity") != self.identity:
            raise JournalMismatch(
                f"{self.path} belongs to a different run ({head.get('identity')}); "
                f"this one is {self.identity}: delete it or rerun that command")
        for line in lines:
            try:
                entry = json.loads(line)
            except json.JSONDecodeError:
                break  # a line cut short by the interruption: that episode runs again
            rec = entry["record"]
            self._done.setdefault(entry["cell"], {})[int(rec["seed"])] = rec

    def done(self, cell: str) -> dict[int, dict[str, Any]]:
        """The journalled records of ``cell`` by seed (already round-tripped)."""
        return dict(self._done.get(cell, {}))

    def count(self) -> int:
        """Episodes journalled by the interrupted run (read when the journal was opened)."""
        return sum(len(v) for v in self._done.values())

    def add(self, cell: str, record: dict[str, Any]) -> None:
        """Append one finished episode (flushed, so a kill loses at most the line in flight).
        Not added to :meth:`done`: a cell reads that once, before its episodes run."""
        self._fh.write(json.dumps({"cell": cell, "record": _plain(record)}) + "\n")
        self._fh.flush()

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()

    def finish(self) -> None:
        """The result is written: the journal is no longer needed."""
        self.close()
        self.path.unlink(missing_ok=True)
