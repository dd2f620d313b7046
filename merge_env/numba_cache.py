"""Keep numba's on-disk cache honest across source edits.

numba's ``cache=True`` keys a compiled function on its *own* source file, but a caller's cached
machine code contains every njit callee it inlined from other modules (the observation builder
inlines the geometry, the MPC's objective inlines the dynamics, ...). After editing a callee's
file, the stale caller would be loaded. So each package stamps its cache with a digest of the
sources it compiles from, and drops its cache files when the digest changes. Called at import,
before any compiled function runs (numba reads the cache at first call, not at decoration).
A package's subpackages (``merge_env.safety``) count as its sources and share its stamp: their
kernels inline the package's, and the package's metrics inline theirs.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterable
from pathlib import Path

STAMP = "numba-sources.sha256"


def sources_digest(dirs: Iterable[Path]) -> str:
    h = hashlib.sha256()
    for d in dirs:
        d = Path(d)
        for path in sorted(d.rglob("*.py"), key=lambda p: p.relative_to(d).as_posix()):
            h.update(path.relative_to(d).as_posix().encode())
            h.update(path.read_bytes())
    return h.hexdigest()


def purge_stale_cache(package_dir: Path, dependency_dirs: Iterable[Path] = ()) -> bool:
    """Delete the ``*.nbi|*.nbc`` files of every ``__pycache__`` under ``package_dir`` if the
    sources changed; True if purged.

    A no-op when NUMBA_CACHE_DIR redirects the cache (numba's own rules apply there)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return False
    package_dir = Path(package_dir)
    cache = package_dir / "__pycache__"
    digest = sources_digest([package_dir, *dependency_dirs])
    stamp = cache / STAMP
    try:
        if stamp.read_text() == digest:
            return False
    except OSError:
        pass
    try:
        cache.mkdir(exist_ok=True)
        for path in [*package_dir.rglob("__pycache__/*.nbi"),
                     *package_dir.rglob("__pycache__/*.nbc")]:
            path.unlink(missing_ok=True)
        tmp = cache / f".{STAMP}.{os.getpid()}"
        tmp.write_text(digest)
        os.replace(tmp, stamp)
    except OSError:  # read-only install: numba falls back to compiling in memory
        return False
    return True
