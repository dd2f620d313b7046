"""Ctrl-C that works while numba-compiled code runs: a deferred ``KeyboardInterrupt``.

Why: Python runs a signal handler at the next point it checks for signals. During an MPC solve
that point is inside the compiled objective (numba's ``_numba_unpickle`` callback that boxes its
result, or a C-API call that checks signals); a ``KeyboardInterrupt`` raised there is dropped or
turned into ``SystemError: ... returned a result with an exception set``, which the MPC's
solver guard then treated as a failed solve, so the run carried on (reproduced: SIGINT at 2 s,
all 50 episodes finished with exit code 0; docs/interrupts.md).

How: :func:`install` replaces the SIGINT handler with one that raises nothing: it sets a flag.
:func:`check`, called before every MPC solve and every env step of an episode, raises
``KeyboardInterrupt`` from plain Python. For loops that never call :func:`check` (training,
start-up), a watchdog thread re-sends the signal after :data:`GRACE_S`, and the handler then
raises directly; the flag stays set until it is consumed, so an interrupt lost inside compiled
code is raised again at the next :func:`check`. Whatever the command does while it unwinds
(a worker pool waiting for a booting worker, a slow interpreter exit), the watchdog ends the
process :data:`DEADLINE_S` after the first Ctrl-C: it terminates the worker processes this
process started and exits with code 130. Results are only ever written atomically
(merge_eval/io.py), so a forced exit leaves the old file or none. A third Ctrl-C exits at once.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from collections.abc import Callable
from types import FrameType

EXIT_CODE = 130  # 128 + SIGINT, the shell's convention
GRACE_S = 0.3  # [s] time for a check() to consume the interrupt before the handler raises
DEADLINE_S = 1.0  # [s] after the first Ctrl-C the process is gone, whatever it is doing

_presses = 0  # the user's Ctrl-Cs not yet consumed
_raise_now = threading.Event()  # set by the watchdog: the next delivery raises in the handler
_watchdog: threading.Thread | None = None
_reported = False


def kill_forkserver() -> None:
    """Kill multiprocessing's forkserver, if this process started one. After an interrupt it
    would otherwise go on to fork the workers already asked for (their requests hold its
    lifeline open), which then fail noisily with their parent gone."""
    forkserver = sys.modules.get("multiprocessing.forkserver")
    pid = getattr(getattr(forkserver, "_forkserver", None), "_forkserver_pid", None)
    if pid:
        try:
            os.kill(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass


def _force_exit() -> None:
    """Terminate the worker processes this process started, then exit with code 130."""
    mp = sys.modules.get("multiprocessing")
    if mp is not None:
        for child in mp.active_children():
            child.kill()
    kill_forkserver()
    report()
    os._exit(EXIT_CODE)


def _watch() -> None:
    """After the grace period, if nobody consumed the interrupt, make the handler raise it;
    at the deadline, end the process."""
    threading.Event().wait(GRACE_S)
    if _presses:
        _raise_now.set()
        os.kill(os.getpid(), signal.SIGINT)
    threading.Event().wait(DEADLINE_S - GRACE_S)
    _force_exit()


def _handler(signum: int, frame: FrameType | None) -> None:
    global _presses, _watchdog
    if _raise_now.is_set():  # the watchdog's own signal
        _raise_now.clear()
        if _presses:
            raise KeyboardInterrupt
        return
    _presses += 1
    if _presses >= 3:
        _force_exit()  # the user insists
    if _watchdog is None:
        _watchdog = threading.Thread(target=_watch, name="sigint-watchdog", daemon=True)
        _watchdog.start()


def install() -> Callable[[], None]:
    """Use the deferring handler for SIGINT (main thread only); returns a function that puts
    the previous handler back. An inherited 'ignore' (a job started with ``&`` by a
    non-interactive shell, ``nohup``) is kept, as POSIX intends."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    previous = signal.getsignal(signal.SIGINT)
    if previous is signal.SIG_IGN or previous is None:
        return lambda: None
    signal.signal(signal.SIGINT, _handler)
    return lambda: signal.signal(signal.SIGINT, previous)


def report(prog: str = "merge-env") -> None:
    """Print ``PROG: interrupted`` on stderr, once per process."""
    global _reported
    if not _reported:
        _reported = True
        sys.stderr.write(f"{prog}: interrupted\n")
        sys.stderr.flush()


def pending() -> bool:
    """A Ctrl-C arrived and has not been consumed yet."""
    return _presses > 0


def clear() -> None:
    """Forget a consumed interrupt (the CLI calls this once it has stopped the command)."""
    global _presses
    _presses = 0


def check() -> None:
    """Raise the pending ``KeyboardInterrupt``, if any (cheap: call it in every loop)."""
    if _presses:
        clear()
        raise KeyboardInterrupt
