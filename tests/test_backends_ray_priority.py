"""The ray backend's own local instance runs its workers at normal priority: Ray's default
starts them at nice 15, below every other process (docs/scaling.md, "Worker priority")."""

from __future__ import annotations

import os

import pytest

ray = pytest.importorskip("ray")

# One Ray instance at a time on the machine (pyproject: --dist loadgroup).
pytestmark = pytest.mark.xdist_group("ray")

from merge_eval.evaluation.backends.ray_backend import RayBackend  # noqa: E402


def test_workers_of_a_local_instance_run_at_normal_priority(monkeypatch) -> None:
    if ray.is_initialized():
        pytest.skip("a Ray instance is already running in this process")
    monkeypatch.delenv("RAY_worker_niceness", raising=False)
    base = os.nice(0)

    @ray.remote(num_cpus=1)
    def niceness() -> int:
        return os.nice(0)

    with RayBackend(num_cpus=1):
        assert ray.get(niceness.remote()) == base
    assert not ray.is_initialized()  # it stopped the instance it started
