"""The ray backend's own local instance runs its workers at normal priority: Ray's default
starts them at nice 15, below every other process (docs/scaling.md, "Worker priority").

The fast test checks the backend's side of it (what it hands Ray when it starts an instance,
and that it stops what it started); the slow one starts a real instance and asks a worker."""

from __future__ import annotations

import os
from typing import Any

import pytest

ray = pytest.importorskip("ray")

# One Ray instance at a time on the machine (pyproject: --dist loadgroup).
pytestmark = pytest.mark.xdist_group("ray")

from merge_eval.evaluation.backends.ray_backend import RayBackend  # noqa: E402


def test_a_local_instance_is_started_at_normal_worker_priority_and_stopped(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("RAY_worker_niceness", raising=False)
    state: dict[str, Any] = {"up": False, "init": [], "shutdowns": 0}

    def fake_init(**kwargs: Any) -> None:
        state["init"].append((kwargs, os.environ.get("RAY_worker_niceness")))
        state["up"] = True

    def fake_shutdown() -> None:
        state["shutdowns"] += 1
        state["up"] = False

    monkeypatch.setattr(ray, "init", fake_init)
    monkeypatch.setattr(ray, "shutdown", fake_shutdown)
    monkeypatch.setattr(ray, "is_initialized", lambda: state["up"])
    with RayBackend(num_cpus=1):
        assert state["up"]
    (kwargs, niceness), = state["init"]
    assert niceness == "0"  # in the environment when Ray reads it, at its start
    assert "address" not in kwargs and kwargs["num_cpus"] >= 1
    assert state["shutdowns"] == 1 and not state["up"]  # it stopped the instance it started

    # Joining a running instance starts nothing and stops nothing.
    state["init"].clear()
    state["up"] = True
    with RayBackend():
        pass
    assert state["init"] == [] and state["shutdowns"] == 1 and state["up"]


@pytest.mark.slow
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
