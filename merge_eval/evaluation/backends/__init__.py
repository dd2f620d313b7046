"""Execution backends: run seeded episodes of one task in worker processes, here or on Ray.

One interface, :func:`open_backend` giving a :class:`Backend` (a context manager) whose
``run(task, seeds, workers, on_record)`` returns one record per seed, in seed order. Each
worker builds its env and policy once from the :class:`TaskSpec` and then runs episodes by
seed; an episode depends on (task, seed) alone (merge_eval.evaluation.runner.prepare_policy), so the
records are byte-identical for any backend and any number of workers (timing fields aside).

Every record carries two private keys the caller pops: ``_worker`` (``"<node>:<pid>"``, where
it ran) and, on each worker's first episode, ``_setup`` ([(env_setup_s, policy_setup_s)]).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from merge_eval.evaluation.backends.task import TaskSpec

BACKENDS = ("local", "ray")
DISTRIBUTED_HINT = 'pip install "merge_env[distributed]"'

__all__ = ["BACKENDS", "Backend", "BackendUnavailable", "Collector", "RunStats", "TaskSpec",
           "WorkerLost", "check_backend", "check_workers", "open_backend"]


class BackendUnavailable(RuntimeError):
    """The backend's package is not installed (the message names the extra to install)."""


class WorkerLost(RuntimeError):
    """A worker died and its episodes could not be re-run: the run has no result."""


@dataclass
class RunStats:
    """What one ``run`` cost beyond the episodes themselves."""

    # From the call until the first episode began on a worker: process start, imports, env
    # and policy set-up (Ray: actor start-up), as the caller waits for it.
    startup_s: float = 0.0
    workers: int = 1


def check_workers(workers: int, n_seeds: int) -> int:
    """ValueError for fewer than one worker; no more workers than seeds."""
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    return min(workers, n_seeds)


class Collector:
    """A run's records as they arrive, in any order: each is passed on to ``on_record``; at
    the end :meth:`result` gives them in seed order with the run's start-up (from this
    collector's creation until the first episode began on a worker)."""

    def __init__(self, seeds: list[int],
                 on_record: Callable[[dict[str, Any]], None] | None = None) -> None:
        self.seeds = seeds
        self.on_record = on_record
        self.by_seed: dict[int, dict[str, Any]] = {}
        self._t0 = time.perf_counter()
        self._first_start: float | None = None

    def add(self, seed: int, record: dict[str, Any]) -> None:
        if self._first_start is None:
            self._first_start = time.perf_counter() - record["wall_time_s"]
        self.by_seed[seed] = record
        if self.on_record is not None:
            self.on_record(record)

    def progress(self) -> str:
        """``k of n episodes finished`` (for a failed run's message)."""
        return f"{len(self.by_seed)} of {len(self.seeds)} episodes finished"

    def result(self, workers: int) -> tuple[list[dict[str, Any]], RunStats]:
        missing = [s for s in self.seeds if s not in self.by_seed]
        if missing:
            raise WorkerLost(f"no record for seeds {missing[:5]}; {self.progress()}")
        first = self._first_start if self._first_start is not None else self._t0  # no seeds
        return ([self.by_seed[s] for s in self.seeds],
                RunStats(startup_s=first - self._t0, workers=workers))


class Backend(Protocol):
    name: str
    startup_s: float  # the backend's own start-up (a Ray instance), once per session

    def __enter__(self) -> Backend: ...

    def __exit__(self, *exc: object) -> None: ...

    def run(self, task: TaskSpec, seeds: list[int], workers: int,
            on_record: Callable[[dict[str, Any]], None] | None = None
            ) -> tuple[list[dict[str, Any]], RunStats]: ...


def check_backend(name: str, address: str | None = None) -> None:
    """ValueError for an unknown backend or a misplaced address; BackendUnavailable if the
    backend's package is missing. Cheap: it does not start anything."""
    if name not in BACKENDS:
        raise ValueError(f"backend must be one of {list(BACKENDS)}, got {name!r}")
    if address is not None and name != "ray":
        raise ValueError(f"address is only used by the ray backend (got backend {name!r})")
    if name == "ray":
        import importlib.util

        try:
            found = importlib.util.find_spec("ray") is not None
        except (ImportError, ValueError):  # ValueError: a module set to None in sys.modules
            found = False
        if not found:
            raise BackendUnavailable(f"the ray backend needs Ray: {DISTRIBUTED_HINT}")


def open_backend(name: str = "local", address: str | None = None, workers: int = 1) -> Backend:
    """A backend session: ``with open_backend("ray") as b: b.run(...)``. ``address`` (ray only)
    joins an existing cluster (``"auto"`` or ``"HOST:PORT"``); without it a local Ray instance
    starts on entry (with at least ``workers`` CPUs) and stops on exit."""
    check_backend(name, address)
    if name == "local":
        from merge_eval.evaluation.backends.local import LocalBackend

        return LocalBackend()
    from merge_eval.evaluation.backends.ray_backend import RayBackend

    return RayBackend(address, num_cpus=workers)
