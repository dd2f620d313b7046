"""Ctrl-C stops a command within 2 s with exit code 130 and writes nothing, even while the MPC's
compiled objective runs (merge_env/interrupt.py)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from merge_env import interrupt

ROOT = Path(__file__).resolve().parent.parent


def test_check_raises_a_deferred_interrupt_once(monkeypatch) -> None:
    monkeypatch.setattr(interrupt, "_presses", 1)
    assert interrupt.pending()
    with pytest.raises(KeyboardInterrupt):
        interrupt.check()
    assert not interrupt.pending()
    interrupt.check()  # nothing pending: no-op


# A line printed after the MPC's tenth solve in every process (the CLI's and, with
# --workers 2, each worker's: workers start from a fresh interpreter, so the patch goes in a
# sitecustomize module on PYTHONPATH), so the signal is sent while the compiled objective runs
# (the case that used to be swallowed), not during start-up.
_SITECUSTOMIZE = """
import os
if os.environ.get("MERGE_ENV_TEST_ANNOUNCE"):
    from merge_agents.mpc.policy import MPCPolicy
    act, calls = MPCPolicy.act, [0]
    def announce(self, obs, slot):
        calls[0] += 1
        if calls[0] == 10:
            print("mpc solving", flush=True)
        return act(self, obs, slot)
    MPCPolicy.act = announce
"""
# SIGINT is reset to Python's default first: a test run started in the background by a
# non-interactive shell inherits "ignore SIGINT", which the CLI rightly keeps.
_ANNOUNCE_SOLVES = """
import signal, sys
signal.signal(signal.SIGINT, signal.default_int_handler)
from merge_eval.cli import run
sys.argv[0] = 'merge-env'
run()
"""


def _wait_for(path: Path, text: str, timeout_s: float) -> None:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if path.exists() and text in path.read_text(errors="replace"):
            return
        time.sleep(0.05)
    raise AssertionError(f"{text!r} never appeared in {path}: {path.read_text()[-2000:]}")


@pytest.mark.parametrize("workers", [1, 2])
def test_sigint_during_mpc_evaluation_exits_130_within_2s(tmp_path, workers: int) -> None:
    out_json = tmp_path / "out.json"
    log = tmp_path / "log.txt"
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(_SITECUSTOMIZE)
    env = {**os.environ, "PYTHONPATH": f"{site}{os.pathsep}{ROOT}", "MPLBACKEND": "Agg",
           "MERGE_ENV_TEST_ANNOUNCE": "1"}
    cmd = [sys.executable, "-c", _ANNOUNCE_SOLVES, "evaluate", "--policy", "mpc",
           "--scenario", "paper-1", "--episodes", "50", "--workers", str(workers),
           "--json", str(out_json)]
    with open(log, "w") as fh:
        # A new session: the test can clean up every process of the run afterwards.
        proc = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=fh, stderr=subprocess.STDOUT,
                                start_new_session=True)
    try:
        # Interrupt while the MPC solves (not during start-up): after the first solves.
        _wait_for(log, "mpc solving", 120.0)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=30)
        elapsed = time.monotonic() - t0
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    assert rc == 130, log.read_text()[-2000:]
    assert elapsed < 2.0, elapsed
    assert "merge-env: interrupted" in log.read_text()
    assert not out_json.exists() and not list(tmp_path.glob(".out.json*"))
