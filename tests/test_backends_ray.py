"""The ray backend on a loopback cluster of two 1-CPU nodes: the same episodes as local, on
both nodes, from the CLI; a killed worker; Ctrl-C; an unreachable address.

One cluster serves the module (starting one costs about 20 s of the suite): its nodes are
`ray start` processes in a private temp dir, and the module stops them, and only them. The
instance that RayBackend starts on its own is tested in tests/test_backends_ray_priority.py."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

# One Ray instance at a time on the machine (pyproject: --dist loadgroup).
pytestmark = pytest.mark.xdist_group("ray")

from merge_eval.evaluation.backends import TaskSpec  # noqa: E402
from merge_eval.evaluation.backends.ray_backend import RayBackend  # noqa: E402
from merge_eval.evaluation.fanout import evaluate  # noqa: E402


def _episodes(result: dict) -> str:
    return json.dumps(result["episodes"])


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ray_cli() -> str:
    exe = Path(sys.executable).parent / "ray"
    return str(exe) if exe.exists() else (shutil.which("ray") or "ray")


def _kill_our_processes(popens: list[subprocess.Popen], marker: str) -> None:
    """Stop the nodes this test started, and only them: the `ray start --block` processes
    (which take their node's processes down), then anything left whose command line names our
    private temp dir. Never `ray stop`, which would stop every Ray on the machine."""
    for p in popens:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in popens:
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()
    for pid in os.listdir("/proc"):
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")
        except OSError:
            continue
        if marker in cmd:
            try:
                os.kill(int(pid), signal.SIGKILL)
            except OSError:
                pass


def _wait_for_port(port: int, deadline: float) -> None:
    while time.time() < deadline:  # the head's GCS is up once it accepts connections
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            return
        except OSError:
            time.sleep(0.3)
    raise RuntimeError(f"the Ray head did not listen on port {port}")


@pytest.fixture(scope="module")
def cluster() -> Iterator[str]:
    """A loopback cluster of two 1-CPU nodes; this process joins it. Yields its address."""
    if ray.is_initialized():
        ray.shutdown()
    # Ray's unix sockets live under the temp dir; keep its path short.
    temp = tempfile.mkdtemp(prefix="mr", dir="/tmp")
    port = _free_port()
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    # Neither node needs a log monitor (the drivers run with log_to_driver=False) nor the head
    # the autoscaler's monitor (a fixed cluster): measured, the two nodes' processes take
    # about 13 s of CPU to start, of which these three are 2.8 s.
    common = ["--num-cpus", "1", "--disable-usage-stats", "--include-log-monitor=false",
              "--block"]
    popens: list[subprocess.Popen] = []
    address = f"127.0.0.1:{port}"
    try:
        popens.append(subprocess.Popen(
            [_ray_cli(), "start", "--head", "--port", str(port), "--temp-dir", temp,
             "--node-ip-address", "127.0.0.1", "--include-dashboard=false", "--no-monitor",
             *common], env=env,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        _wait_for_port(port, time.time() + 60)
        popens.append(subprocess.Popen(
            [_ray_cli(), "start", "--address", address, "--node-ip-address", "127.0.0.1",
             *common], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        ray.init(address=address, log_to_driver=False, logging_level="ERROR")
        deadline = time.time() + 60  # the second node registers asynchronously
        while ray.cluster_resources().get("CPU", 0) < 2 and time.time() < deadline:
            time.sleep(0.3)
        assert ray.cluster_resources().get("CPU", 0) == 2, ray.cluster_resources()
        yield address
    finally:
        if ray.is_initialized():
            ray.shutdown()
        _kill_our_processes(popens, temp)
        shutil.rmtree(temp, ignore_errors=True)


def test_the_cli_on_a_two_node_cluster_gives_the_same_episodes_as_local(
        cluster: str, tmp_path: Path) -> None:
    """`merge-env evaluate --backend ray --address`: both nodes ran episodes, and the records
    and summary are those of a local run (the CLI joins the cluster this process is on, and
    leaves it running)."""
    from merge_eval.cli import main

    out = tmp_path / "two-nodes.json"
    rc = main(["evaluate", "--policy", "rule", "--scenario", "random", "--episodes", "6",
               "--seed", "2", "--workers", "2", "--backend", "ray", "--address", cluster,
               "--json", str(out)])
    assert rc == 0
    assert ray.is_initialized()
    res = json.loads(out.read_text())
    t = res["timing"]["summary"]
    assert t["backend"] == "ray" and t["workers"] == 2
    nodes = {e["worker"].split(":")[0] for e in res["timing"]["episodes"]}
    assert len(nodes) == 2, nodes  # the episodes ran on both nodes
    local = evaluate("rule", "random", 6, seed=2, workers=1, progress=False)
    assert _episodes(local) == _episodes(res)
    assert json.dumps(local["summary"]) == json.dumps(res["summary"])


# The rule's case covers Ray against local; the MPC's records are worker-count independent
# locally (tests/test_eval_workers.py), and here they cost a compile in each actor.
@pytest.mark.slow
def test_ray_gives_the_same_mpc_episodes_as_local(cluster: str) -> None:
    local = evaluate("mpc", "paper-1", 2, seed=5, workers=1, progress=False)
    with RayBackend(cluster) as backend:
        on_ray = evaluate("mpc", "paper-1", 2, seed=5, workers=2, progress=False,
                          backend=backend)
    assert _episodes(local) == _episodes(on_ray)


def test_a_killed_ray_worker_reruns_its_episodes(cluster: str) -> None:
    """One actor, killed after its first episode while it still holds queued seeds: Ray
    restarts it (a new process) and its outstanding episodes re-run there. (One actor, not
    two: each actor process costs about 3.5 s of CPU to start; the CLI case runs two.)"""
    seeds = list(range(10, 18))
    reference = evaluate("rule", "random", len(seeds), seed=10, workers=1, progress=False)
    killed: list[str] = []

    def kill_one(record: dict) -> None:
        if not killed:  # the actor of the first episode still has queued seeds
            os.kill(int(record["_worker"].split(":")[1]), signal.SIGKILL)
            killed.append(record["_worker"])

    with RayBackend(cluster) as backend:
        records, _ = backend.run(TaskSpec("rule", "random", 10), seeds, 1, kill_one)
    assert killed
    assert [r["seed"] for r in records] == seeds  # never a shorter list
    from merge_eval.evaluation.episode import EPISODE_FIELDS

    got = [{k: r[k] for k in EPISODE_FIELDS} for r in records]
    assert json.dumps(got) == _episodes(reference)
    # The first episode ran on the killed actor, the others on its restart (a new process).
    assert len({r["_worker"] for r in records}) == 2


def test_interrupting_a_ray_run_frees_its_workers(cluster: str) -> None:
    def interrupt(record: dict) -> None:
        raise KeyboardInterrupt

    with RayBackend(cluster) as backend, pytest.raises(KeyboardInterrupt):
        backend.run(TaskSpec("rule", "random"), list(range(200)), 1, interrupt)
    deadline = time.time() + 20
    while ray.available_resources().get("CPU", 0) < 2 and time.time() < deadline:
        time.sleep(0.2)
    assert ray.available_resources().get("CPU", 0) == 2  # the actor is gone


def test_an_unreachable_address_is_one_line_exit_2(tmp_path: Path, capsys) -> None:
    from merge_eval.cli import main

    port = _free_port()  # nothing listens there
    rc = main(["evaluate", "--policy", "rule", "--scenario", "random", "--episodes", "1",
               "--backend", "ray", "--address", f"127.0.0.1:{port}",
               "--json", str(tmp_path / "x.json")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and f"127.0.0.1:{port}" in err
    assert not (tmp_path / "x.json").exists()
