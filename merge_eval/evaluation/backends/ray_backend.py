"""The ``ray`` backend: one Ray actor per worker, each building its env and policy once.

Seeds are handed out two deep per actor as results come back, so a slow episode does not hold
up the others. An actor whose process dies is restarted by Ray (on any node with a free CPU)
and its outstanding episodes re-run there (``max_restarts`` / ``max_task_retries``): an
episode depends on its seed alone, so the re-run is the same episode. If the restarts run out
the run fails with :class:`WorkerLost`; it never returns fewer records than seeds.
"""

from __future__ import annotations

import functools
import os
import socket
import sys
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from merge_eval.evaluation.backends import (
    BackendUnavailable,
    Collector,
    RunStats,
    WorkerLost,
    check_workers,
)
from merge_eval.evaluation.backends.task import TaskSpec, run_episode_record

# Restarts of one worker (and re-runs of its episodes) before the run gives up.
MAX_RESTARTS = 2
IN_FLIGHT = 2  # episodes queued per actor: the next one is there when the current one ends


def _check_reachable(address: str) -> None:
    """Fail fast on a HOST:PORT nobody listens on: ray.init would retry it for minutes."""
    if address == "auto" or address.startswith(("ray://", "http")):
        return
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise BackendUnavailable(f"address must be auto or HOST:PORT, got {address!r}")
    try:
        socket.create_connection((host, int(port)), timeout=5.0).close()
    except OSError as exc:
        raise BackendUnavailable(
            f"cannot reach the Ray cluster at {address!r} ({exc}); start its head with "
            "`ray start --head --port PORT` (docs/scaling.md)") from None


@functools.cache
def _worker_class() -> Any:
    import ray

    @ray.remote(num_cpus=1, max_restarts=MAX_RESTARTS, max_task_retries=MAX_RESTARTS)
    class EpisodeWorker:
        def __init__(self, task: TaskSpec) -> None:
            self.where = f"{ray.get_runtime_context().get_node_id()[:16]}:{os.getpid()}"
            self.error: BaseException | None = None
            self.setup_reported = False
            try:
                self.runner = task.build_runner()
            except Exception as exc:  # noqa: BLE001  (reported by ready(), not as a crash)
                self.error = exc
                return
            if "torch" in sys.modules:  # the actors are the parallelism
                sys.modules["torch"].set_num_threads(1)

        def ready(self) -> tuple[str, BaseException | None]:
            return self.where, self.error

        def episode(self, seed: int) -> dict[str, Any]:
            # The set-up once per actor process (again after a restart).
            record = run_episode_record(self.runner, seed, self.where,
                                        first=not self.setup_reported)
            self.setup_reported = True
            return record

    return EpisodeWorker


class RayBackend:
    """A Ray session: joins ``address`` or starts (and on exit stops) a local instance."""

    name = "ray"

    def __init__(self, address: str | None = None, num_cpus: int | None = None) -> None:
        self.address = address
        self.num_cpus = num_cpus
        self.startup_s = 0.0
        self._started = False

    def __enter__(self) -> RayBackend:
        import ray

        t0 = time.perf_counter()
        if self.address:  # even when this process is already on a cluster: a wrong address
            _check_reachable(self.address)  # is an error, not silently the other cluster
        if not ray.is_initialized():
            os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
            # Ray starts its worker processes at nice 15 by default (RayConfig worker_niceness),
            # below everything else on the machine, Ray's own processes included: measured, an
            # MPC evaluation's compute ran 17 % slower than local's on an idle 2-core machine
            # and 9x slower beside two nice-5 training jobs. Our actors are the work, so they
            # run at normal priority. (Read when a local instance starts; a cluster started
            # with `ray start` takes it from that command's environment, docs/scaling.md.)
            os.environ.setdefault("RAY_worker_niceness", "0")
            opts: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                                    "logging_level": "ERROR"}
            if self.address:
                try:
                    ray.init(address=self.address, **opts)
                except ConnectionError as exc:  # e.g. "auto" with no cluster running here
                    raise BackendUnavailable(
                        f"cannot join the Ray cluster at {self.address!r}: {exc}") from None
            else:
                cpus = max(os.cpu_count() or 1, self.num_cpus or 1)
                ray.init(num_cpus=cpus, **opts)
            self._started = True
        self.startup_s = time.perf_counter() - t0
        return self

    def __exit__(self, *exc: object) -> None:
        if self._started:
            import ray

            ray.shutdown()
            self._started = False

    def run(self, task: TaskSpec, seeds: list[int], workers: int,
            on_record: Callable[[dict[str, Any]], None] | None = None
            ) -> tuple[list[dict[str, Any]], RunStats]:
        import ray
        from ray.exceptions import RayActorError

        workers = check_workers(workers, len(seeds))
        cpus = int(ray.cluster_resources().get("CPU", 0))
        if workers > cpus:
            # Each actor holds one CPU; more actors than CPUs would wait forever.
            raise ValueError(f"workers must be <= the Ray cluster's {cpus} CPUs, got {workers}")
        got = Collector(seeds, on_record)
        worker_cls = _worker_class().options(scheduling_strategy="SPREAD")
        actors = [worker_cls.remote(task) for _ in range(workers)]
        pending: dict[Any, tuple[int, int]] = {}
        try:
            for _, error in ray.get([a.ready.remote() for a in actors]):
                if error is not None:
                    raise error
            queue = deque(seeds)

            def feed(i: int) -> None:
                if queue:
                    s = queue.popleft()
                    pending[actors[i].episode.remote(s)] = (i, s)

            for _ in range(IN_FLIGHT):
                for i in range(workers):
                    feed(i)
            while pending:
                (ref,), _ = ray.wait(list(pending), num_returns=1)
                i, seed = pending.pop(ref)
                try:
                    rec = ray.get(ref)
                except RayActorError as exc:
                    raise WorkerLost(
                        f"a Ray worker died {MAX_RESTARTS + 1} times while seed {seed} was "
                        f"outstanding; {got.progress()}, no result written "
                        f"({type(exc).__name__})") from None
                got.add(seed, rec)
                feed(i)
        finally:
            # Done, interrupted or failed: cancel what is outstanding and free the CPUs.
            for a in actors:
                ray.kill(a, no_restart=True)
        return got.result(workers)
