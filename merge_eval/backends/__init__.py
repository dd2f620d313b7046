"""Execution backends: run seeded episodes of one task in worker processes, here or on Ray.

One interface, :func:`open_backend` giving a :class:`Backend` (a context manager) whose
``run(task, seeds, workers, on_record)`` returns one record per seed, in seed order. Each
worker builds its env and policy once from the :class:`TaskSpec` and then runs episodes by
seed; an episode depends on (task, seed) alone (merge_eval.evaluation.prepare_policy), so the
records are byte-identical for any backend and any number of workers (timing fields aside).

Every record carries two private keys the caller pops: ``_worker`` (``"<node>:<pid>"``, where
it ran) and, on each worker's first episode, ``_setup`` ([(env_setup_s, policy_setup_s)]).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from merge_eval.backends.task import TaskSpec

BACKENDS = ("local", "ray")
DISTRIBUTED_HINT = 'pip install "merge_env[distributed]"'

__all__ = ["BACKENDS", "Backend", "BackendUnavailable", "RunStats", "TaskSpec", "WorkerLost",
           "check_backend", "open_backend"]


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
        from merge_eval.backends.local import LocalBackend

        return LocalBackend()
    from merge_eval.backends.ray_backend import RayBackend

    return RayBackend(address, num_cpus=workers)
