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

# The timed runs one after the other on one test worker (pyproject: --dist loadgroup), so
# two of them do not load the machine at once.
pytestmark = pytest.mark.xdist_group("interrupt")


def test_check_raises_a_deferred_interrupt_once(monkeypatch) -> None:
    monkeypatch.setattr(interrupt, "_presses", 1)
    assert interrupt.pending()
    with pytest.raises(KeyboardInterrupt):
        interrupt.check()
    assert not interrupt.pending()
    interrupt.check()  # nothing pending: no-op


def test_the_clis_exit_code_is_the_interrupt_modules() -> None:
    from merge_eval import cli

    assert cli.EXIT_INTERRUPTED == interrupt.EXIT_CODE == 130


# Every process of a run (the CLI's, the forkserver's, its workers', Ray's) loads this
# sitecustomize from PYTHONPATH. It writes to the file MERGE_ENV_TEST_ANNOUNCE when
# * the MPC's tenth solve starts in that process ("mpc solving"): the signal then lands while
#   the compiled objective runs (the case that used to be swallowed);
# * it is about to import the module MERGE_ENV_TEST_SLOW_IMPORT ("importing NAME"), and then
#   sleeps 3 s, so the signal lands during start-up's imports.
_SITECUSTOMIZE = """
import os, sys, time

_ANNOUNCE = os.environ.get("MERGE_ENV_TEST_ANNOUNCE")
_SLOW = os.environ.get("MERGE_ENV_TEST_SLOW_IMPORT")


def _say(text):
    with open(_ANNOUNCE, "a") as fh:
        fh.write(text + "\\n")


class _Hook:
    def find_spec(self, name, path=None, target=None):
        if name == _SLOW:
            _say("importing " + name)
            time.sleep(3.0)
            return None
        if name != "merge_agents.mpc.policy":
            return None
        from importlib.machinery import PathFinder

        spec = PathFinder.find_spec(name, path)
        run_module = spec.loader.exec_module

        def exec_module(module):
            run_module(module)
            act, calls = module.MPCPolicy.act, [0]

            def announce(self, obs, slot):
                calls[0] += 1
                if calls[0] == 10:
                    _say("mpc solving")
                return act(self, obs, slot)

            module.MPCPolicy.act = announce

        spec.loader.exec_module = exec_module
        return spec


if _ANNOUNCE:
    sys.meta_path.insert(0, _Hook())
"""
# SIGINT is reset to Python's default first: a test run started in the background by a
# non-interactive shell inherits "ignore SIGINT", which the CLI rightly keeps.
_CLI = """
import signal, sys
signal.signal(signal.SIGINT, signal.default_int_handler)
from merge_eval.cli import run
sys.argv[0] = 'merge-env'
run()
"""

# Where the Ctrl-C lands: (what the announce file says then, extra flags, env).
_MOMENTS = {
    # start-up: the CLI process imports the simulator (gymnasium), before any handler exists
    "start-up": ("importing gymnasium", ["--workers", "1"],
                 {"MERGE_ENV_TEST_SLOW_IMPORT": "gymnasium"}),
    # the MPC solving in this process
    "solving": ("mpc solving", ["--workers", "1"], {}),
    # a worker starting: the forkserver imports what every worker starts with
    "worker start-up": ("importing merge_eval.evaluation.backends._forkserver_preload",
                        ["--workers", "2"],
                        {"MERGE_ENV_TEST_SLOW_IMPORT":
                         "merge_eval.evaluation.backends._forkserver_preload"}),
    # the MPC solving in a worker
    "worker": ("mpc solving", ["--workers", "2"], {}),
    # the MPC solving in a Ray actor (-m slow: Ray's start-up makes it a minute here)
    "ray worker": ("mpc solving", ["--workers", "2", "--backend", "ray"], {}),
}


def _wait_for(path: Path, text: str, timeout_s: float, log: Path) -> None:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if path.exists() and text in path.read_text(errors="replace"):
            return
        time.sleep(0.05)
    raise AssertionError(f"{text!r} never announced: {log.read_text()[-2000:]}")


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.mark.parametrize("moment", [
    pytest.param(m, marks=pytest.mark.slow) if m.startswith("ray") else m for m in _MOMENTS])
def test_ctrl_c_prints_one_line_and_exits_130(tmp_path, moment: str) -> None:
    """Ctrl-C as a terminal sends it, to every process of the run: one line, exit code 130
    within 2 s, no traceback from any process (the CLI, the forkserver, a worker, Ray), and
    no result file."""
    if moment.startswith("ray"):
        pytest.importorskip("ray")
    text, flags, extra_env = _MOMENTS[moment]
    out_json = tmp_path / "out.json"
    log = tmp_path / "log.txt"
    announce = tmp_path / "announce.txt"
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(_SITECUSTOMIZE)
    env = {**os.environ, "PYTHONPATH": f"{site}{os.pathsep}{ROOT}", "MPLBACKEND": "Agg",
           "MERGE_ENV_TEST_ANNOUNCE": str(announce), "RAY_USAGE_STATS_ENABLED": "0",
           **extra_env}
    cmd = [sys.executable, "-c", _CLI, "evaluate", "--policy", "mpc", "--scenario", "paper-1",
           "--episodes", "50", *flags, "--json", str(out_json)]
    with open(log, "w") as fh:
        # A new session and process group, as a terminal's job: the test sends the group the
        # signal and cleans up every process of the run afterwards.
        proc = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=fh, stderr=subprocess.STDOUT,
                                start_new_session=True)
    try:
        _wait_for(announce, text, 180.0, log)
        t0 = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)
        rc = proc.wait(timeout=30)
        elapsed = time.monotonic() - t0
        # What the other processes print while they wind down counts too.
        t_end = time.monotonic() + 8.0
        while _group_alive(proc.pid) and time.monotonic() < t_end:
            time.sleep(0.1)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    output = log.read_text(errors="replace")
    assert rc == 130, output[-2000:]
    assert elapsed < 2.0, elapsed
    assert "Traceback" not in output and "KeyboardInterrupt" not in output, output[-3000:]
    assert [line for line in output.splitlines() if "interrupted" in line] == [
        "merge-env: interrupted"], output[-2000:]
    assert not out_json.exists() and not list(tmp_path.glob(".out.json*"))
