"""Atomic result files: a reader never sees half a JSON, an interrupted run leaves none."""

from __future__ import annotations

import json
import math
import os
import stat
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any


def plain(obj: Any, finite: bool = True) -> Any:
    """``obj`` as JSON-native values: numpy scalars and arrays as Python numbers and lists,
    tuples as lists. ``finite``: inf and NaN become None (the result files: JSON has neither);
    False keeps them (Python's JSON round-trips them, as the episode journal needs)."""
    if finite and isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: plain(v, finite) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v, finite) for v in obj]
    if hasattr(obj, "tolist"):
        return plain(obj.tolist(), finite)
    if hasattr(obj, "item"):
        return plain(obj.item(), finite)
    return obj


def _umask_mode() -> int:
    """rw for whoever the process's umask lets read a new file (mkstemp itself gives 0600)."""
    mask = os.umask(0)
    os.umask(mask)
    return (stat.S_IRUSR | stat.S_IWUSR | stat.S_IRGRP | stat.S_IWGRP | stat.S_IROTH
            | stat.S_IWOTH) & ~mask


def json_text(data: Any) -> str:
    """``data`` as indented JSON; non-finite floats become ``null`` (JSON has no inf/NaN)."""
    return json.dumps(plain(data), indent=2)


def write_json_atomic(path: str | Path, data: Any) -> Path:
    """Write ``data`` as JSON atomically (see :func:`write_text_atomic`), as :func:`json_text`
    encodes it."""
    return write_text_atomic(path, json_text(data) + "\n")


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` to a temp file beside ``path``, fsync, then rename over it: a reader never
    sees half a file, and an interrupted write leaves the old file (or none) in place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, _umask_mode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


@contextmanager
def atomic_output(path: str | Path) -> Iterator[Path]:
    """A temp path beside ``path`` (same suffix, so writers pick the format) for a writer that
    wants a file name (``savefig``); renamed over ``path`` only if the block succeeds."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix or ".tmp",
                               dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, _umask_mode())
        os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)


def check_writable(path: str | Path, directory: bool = False) -> None:
    """Raise ValueError naming ``path`` if a file (or, with ``directory``, files inside it)
    could not be created there: checked before a long run, not after it. Nothing is created
    but a temp file that is removed at once (missing parent directories are not made)."""
    path = Path(path)
    if not directory and path.is_dir():
        raise ValueError(f"{str(path)!r} is a directory, give a file name")
    base = path if directory else path.parent
    existing = base if str(base) else Path(".")
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise ValueError(f"cannot write {str(path)!r}: {str(existing)!r} is not a directory")
    try:
        with tempfile.TemporaryFile(dir=existing):
            pass
    except OSError as exc:
        raise ValueError(f"cannot write {str(path)!r}: {str(existing)!r} is not writable "
                         f"({exc.strerror or exc})") from None
