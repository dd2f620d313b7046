"""The ray backend: same episodes as local, a two-node cluster, a killed worker, Ctrl-C.

The tests start their own Ray instances (2 CPUs locally; a loopback cluster of two 1-CPU
nodes in a private temp dir) and stop only what they started."""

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
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

# One Ray instance at a time on the machine (pyproject: --dist loadgroup).
pytestmark = pytest.mark.xdist_group("ray")

from merge_eval.evaluation.backends import TaskSpec  # noqa: E402
from merge_eval.evaluation.backends.ray_backend import RayBackend  # noqa: E402
from merge_eval.evaluation.fanout import evaluate  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def local_ray():
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    try:
        yield
    finally:
        ray.shutdown()


def _episodes(result: dict) -> str:
    return json.dumps(result["episodes"])


# The MPC's case is -m slow: the rule's covers Ray against local, and the MPC's records are
# worker-count independent locally (tests/test_eval_workers.py); here it costs two compiles.
@pytest.mark.parametrize(("policy", "scenario", "n"), [
    ("rule", "random", 4), pytest.param("mpc", "paper-1", 2, marks=pytest.mark.slow)])
def test_ray_gives_the_same_episodes_as_local(local_ray, policy: str, scenario: str,
                                              n: int) -> None:
    local = evaluate(policy, scenario, n, seed=5, workers=1, progress=False)
    with RayBackend() as backend:  # joins the fixture's instance, does not stop it
        on_ray = evaluate(policy, scenario, n, seed=5, workers=2, progress=False,
                          backend=backend)
    assert ray.is_initialized()
    assert _episodes(local) == _episodes(on_ray)
    assert json.dumps(local["summary"]) == json.dumps(on_ray["summary"])
    t = on_ray["timing"]["summary"]
    assert t["backend"] == "ray" and t["workers"] == 2
    assert len({e["worker"] for e in on_ray["timing"]["episodes"]}) == 2  # both actors ran


def test_a_killed_ray_worker_reruns_its_episodes(local_ray) -> None:
    seeds = list(range(10, 18))
    reference = evaluate("rule", "random", len(seeds), seed=10, workers=1, progress=False)
    killed: list[str] = []

    def kill_one(record: dict) -> None:
        if not killed:  # the actor of the first episode still has queued seeds
            os.kill(int(record["_worker"].split(":")[1]), signal.SIGKILL)
            killed.append(record["_worker"])

    with RayBackend() as backend:
        records, _ = backend.run(TaskSpec("rule", "random", 10), seeds, 2, kill_one)
    assert killed
    assert [r["seed"] for r in records] == seeds  # never a shorter list
    from merge_eval.evaluation.episode import EPISODE_FIELDS

    got = [{k: r[k] for k in EPISODE_FIELDS} for r in records]
    assert json.dumps(got) == _episodes(reference)
    # Some episodes ran on the restarted actor (a new process).
    assert len({r["_worker"] for r in records}) == 3


def test_interrupting_a_ray_run_frees_its_workers(local_ray) -> None:
    def interrupt(record: dict) -> None:
        raise KeyboardInterrupt

    with RayBackend() as backend, pytest.raises(KeyboardInterrupt):
        backend.run(TaskSpec("rule", "random"), list(range(200)), 2, interrupt)
    deadline = time.time() + 20
    while ray.available_resources().get("CPU", 0) < 2 and time.time() < deadline:
        time.sleep(0.2)
    assert ray.available_resources().get("CPU", 0) == 2  # the actors are gone


# --------------------------------------------------------------------------- two nodes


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


@pytest.mark.xdist_group("ray-cluster")  # its own cluster: beside the others' instance
def test_two_node_loopback_cluster_runs_an_evaluation_on_both_nodes(tmp_path: Path) -> None:
    if ray.is_initialized():
        ray.shutdown()
    # Ray's unix sockets live under the temp dir; keep its path short.
    temp = tempfile.mkdtemp(prefix="mr", dir="/tmp")
    port = _free_port()
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    common = ["--num-cpus", "1", "--include-dashboard=false", "--disable-usage-stats",
              "--block"]
    popens: list[subprocess.Popen] = []
    try:
        popens.append(subprocess.Popen(
            [_ray_cli(), "start", "--head", "--port", str(port), "--temp-dir", temp,
             "--node-ip-address", "127.0.0.1", *common], env=env,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        address = f"127.0.0.1:{port}"
        deadline = time.time() + 60
        while time.time() < deadline:  # the head's GCS is up once it accepts connections
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                time.sleep(0.3)
        popens.append(subprocess.Popen(
            [_ray_cli(), "start", "--address", address, "--node-ip-address", "127.0.0.1",
             *[c for c in common if c != "--include-dashboard=false"]], env=env,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        out = tmp_path / "two-nodes.json"
        cmd = [sys.executable, "-m", "merge_eval.cli", "evaluate", "--policy", "rule",
               "--scenario", "random", "--episodes", "6", "--seed", "2", "--workers", "2",
               "--backend", "ray", "--address", address, "--json", str(out)]
        # The second node registers asynchronously: wait until the cluster has 2 CPUs.
        probe = ("import ray, time, sys\n"
                 f"ray.init(address={address!r}, logging_level='ERROR')\n"
                 "t = time.time()\n"
                 "while ray.cluster_resources().get('CPU', 0) < 2 and time.time() - t < 60:\n"
                 "    time.sleep(0.3)\n"
                 "sys.exit(0 if ray.cluster_resources().get('CPU', 0) >= 2 else 1)\n")
        subprocess.run([sys.executable, "-c", probe], env=env, cwd=ROOT, check=True,
                       timeout=90, capture_output=True)
        run = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True,
                             timeout=180)
        assert run.returncode == 0, run.stderr[-2000:]
        res = json.loads(out.read_text())
        nodes = {e["worker"].split(":")[0] for e in res["timing"]["episodes"]}
        assert len(nodes) == 2, nodes  # the episodes ran on both nodes
        local = evaluate("rule", "random", 6, seed=2, workers=1, progress=False)
        assert _episodes(local) == _episodes(res)
    finally:
        _kill_our_processes(popens, temp)
        shutil.rmtree(temp, ignore_errors=True)


def test_an_unreachable_address_is_one_line_exit_2(tmp_path: Path, capsys) -> None:
    from merge_eval.cli import main

    port = _free_port()  # nothing listens there
    rc = main(["evaluate", "--policy", "rule", "--scenario", "random", "--episodes", "1",
               "--backend", "ray", "--address", f"127.0.0.1:{port}",
               "--json", str(tmp_path / "x.json")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and f"127.0.0.1:{port}" in err
    assert not (tmp_path / "x.json").exists()
