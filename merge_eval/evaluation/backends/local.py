"""The ``local`` backend: this process (one worker) or a stdlib process pool.

Each pool process builds its env and policy once, in the pool's initializer. Seeds are
submitted in order, one task each, so a free worker always takes the next seed; the caller
gets the records back in seed order. A worker that dies breaks the pool
(``BrokenProcessPool``): that is reported as :class:`WorkerLost` and nothing is returned.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
import sys
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from merge_eval.evaluation.backends import Collector, RunStats, WorkerLost, check_workers
from merge_eval.evaluation.backends.task import TaskSpec, local_worker_id, run_episode_record

# Modules the forkserver imports once; each worker is forked from it with them loaded. torch is
# deliberately absent (it is not fork-safe once its thread pools exist; RL workers import it).
PRELOAD = ["merge_eval.evaluation.backends._forkserver_preload"]

_RUNNER: Any = None
_INIT_ERROR: BaseException | None = None
_SETUP_REPORTED = False


def pool_context() -> mp.context.BaseContext:
    """forkserver where available: a fresh server process (not a fork of this one, which may
    hold threads, a tqdm monitor or a pygame surface) that pays the imports once; spawn
    elsewhere. The server starts here, deaf to Ctrl-C (:func:`start_forkserver`)."""
    if "forkserver" in mp.get_all_start_methods():
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(PRELOAD)
        start_forkserver()
        return ctx
    return mp.get_context("spawn")


def start_forkserver() -> None:
    """Start multiprocessing's forkserver (if it is not running) with SIGINT ignored, so the
    server and every worker forked from it ignore it from their first instruction: an ignored
    signal stays ignored across fork and exec, and Python keeps an inherited "ignore". A
    Ctrl-C (which a terminal sends to every process of the job) then never reaches a worker,
    not even while its interpreter boots or imports, where a handler installed later could
    not help and a traceback would be printed; the parent handles it and stops its workers
    (merge_eval.cli). (A blocked signal would be pending instead, but the process spawn resets
    the child's mask.) In this process SIGINT is blocked meanwhile and the handler put back
    before it is unblocked, which leaves a window of the spawn's few milliseconds in which a
    Ctrl-C is lost. Training's SubprocVecEnv workers come from the same server."""
    if "forkserver" not in mp.get_all_start_methods():
        return
    from multiprocessing import forkserver

    if not hasattr(signal, "pthread_sigmask"):
        forkserver.ensure_running()
        return
    old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        try:
            old_handler = signal.signal(signal.SIGINT, signal.SIG_IGN)
        except ValueError:  # not the main thread: no handler to change, start it as it is
            forkserver.ensure_running()
            return
        try:
            forkserver.ensure_running()
        finally:
            signal.signal(signal.SIGINT, old_handler)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)


def _ignore_sigint() -> None:
    # The parent handles Ctrl-C and stops the pool; workers must not die mid-episode first.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _stop_pool(pool: Any, ours: list[Any], clean: bool) -> None:
    """Done (``clean``): let the workers exit. Interrupted or failed: nothing more will be
    read, so stop this pool's processes now rather than wait for their current episodes."""
    pool.shutdown(wait=clean, cancel_futures=True)
    if not clean:
        for proc in ours:
            proc.terminate()
        for proc in ours:
            proc.join(timeout=5.0)


def process_map(fn: Callable[[Any], Any], jobs: Iterable[Any], workers: int) -> Iterator[Any]:
    """``fn(job)`` for every job, in job order, in ``workers`` processes of this backend's
    kind (``workers == 1``: here). For studies whose unit of work is not a seeded episode of
    one task (merge-env paper-check's cases); ``fn`` must be a module-level function. The
    workers ignore Ctrl-C, which the parent handles; an interrupted or failed map stops them."""
    jobs = list(jobs)
    if workers <= 1 or len(jobs) <= 1:
        yield from map(fn, jobs)
        return
    before = set(mp.active_children())
    pool = ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=pool_context(),
                               initializer=_ignore_sigint)
    clean = False
    ours: list = []
    try:
        futures = [pool.submit(fn, job) for job in jobs]
        ours = [p for p in mp.active_children() if p not in before]
        for fut in futures:
            try:
                yield fut.result()
            except BrokenProcessPool:
                raise WorkerLost("a local worker process died; no result written") from None
        clean = True
    finally:
        _stop_pool(pool, ours, clean)


def _init_worker(task: TaskSpec) -> None:
    global _RUNNER, _INIT_ERROR
    _ignore_sigint()
    try:
        _RUNNER = task.build_runner()
    except Exception as exc:  # noqa: BLE001
        # An initializer that raises breaks the whole pool with an anonymous BrokenProcessPool;
        # keep the error and raise it from the first task instead, so the caller sees it.
        _INIT_ERROR = exc
        return
    if "torch" in sys.modules:  # one intra-op thread per worker: the workers are the parallelism
        sys.modules["torch"].set_num_threads(1)


def _worker_episode(seed: int) -> dict[str, Any]:
    global _SETUP_REPORTED
    if _INIT_ERROR is not None:
        raise _INIT_ERROR
    record = run_episode_record(_RUNNER, seed, local_worker_id(), first=not _SETUP_REPORTED)
    _SETUP_REPORTED = True  # each worker reports its set-up once
    return record


class LocalBackend:
    """Worker processes on this machine (``workers == 1``: this process, no pool)."""

    name = "local"
    startup_s = 0.0

    def __enter__(self) -> LocalBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def run(self, task: TaskSpec, seeds: list[int], workers: int,
            on_record: Callable[[dict[str, Any]], None] | None = None
            ) -> tuple[list[dict[str, Any]], RunStats]:
        workers = check_workers(workers, len(seeds))
        if workers <= 1:
            return self._run_here(task, seeds, on_record)
        return self._run_pool(task, seeds, workers, on_record)

    @staticmethod
    def _run_here(task: TaskSpec, seeds: list[int],
                  on_record: Callable[[dict[str, Any]], None] | None
                  ) -> tuple[list[dict[str, Any]], RunStats]:
        got = Collector(seeds, on_record)
        runner = task.build_runner()
        try:
            for k, s in enumerate(seeds):
                got.add(s, run_episode_record(runner, s, local_worker_id(), first=k == 0))
        finally:
            runner.close()
        return got.result(1)

    @staticmethod
    def _run_pool(task: TaskSpec, seeds: list[int], workers: int,
                  on_record: Callable[[dict[str, Any]], None] | None
                  ) -> tuple[list[dict[str, Any]], RunStats]:
        got = Collector(seeds, on_record)
        before = set(mp.active_children())
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=pool_context(),
                                   initializer=_init_worker, initargs=(task,))
        ours: list = []
        clean = False
        try:
            pending = {pool.submit(_worker_episode, s): s for s in seeds}
            # The pool starts its processes as tasks arrive: with >= workers tasks, all of them.
            ours = [p for p in mp.active_children() if p not in before]
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    seed = pending.pop(fut)
                    try:
                        rec = fut.result()
                    except BrokenProcessPool:
                        codes = sorted({p.exitcode for p in ours if p.exitcode is not None})
                        raise WorkerLost(
                            f"a local worker process died (exit code {codes or '?'}) while "
                            f"seed {seed} was outstanding; {got.progress()}, no result "
                            "written") from None
                    got.add(seed, rec)
            clean = True
        finally:
            _stop_pool(pool, ours, clean)
        return got.result(workers)
