"""Worker processes (the scenes of a generation, the fits of a plan), and how a run ends: cleanly
on every path that allows it.

* SIGTERM on the parent raises :class:`Terminated` in its main thread (:func:`sigterm_unwinds`),
  so the normal cleanup runs; the previous handler is restored after.
* Pool workers end with their parent, kill -9 included (:func:`worker_init`: Linux's
  ``PR_SET_PDEATHSIG`` plus a watchdog thread), unwinding their work first; the parent stops
  them with SIGTERM, then SIGKILL (:func:`stop_pool`, :func:`stop_ray`).

Signal handlers are process-wide by nature: :data:`received_signals` records what this
process's handler received, for a library (Ray's ``wait``) that turns the raised exit into
another one on the way.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from types import FrameType
from typing import Any

PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
_PARENT_GRACE_S = 5.0  # a worker whose parent died exits hard after this long
STOP_GRACE_S = 10.0  # the parent waits this long for stopped workers before killing them


class Terminated(SystemExit):
    """A stop signal raised as an exit in the main thread, so that every cleanup on the way runs."""

    def __init__(self, signum: int) -> None:
        super().__init__(128 + signum)
        self.signum = signum


# The stop signals this process's handler received (a library may turn the Terminated raised
# into another exit on the way, as Ray's ``wait`` does).
received_signals: list[int] = []


def _ignore(signum: int, frame: FrameType | None) -> None:
    """The handler of a stop signal once the first has been taken: nothing."""


def terminating(signals: tuple[int, ...]) -> Callable[[int, FrameType | None], None]:
    """A signal handler raising :class:`Terminated` once: it ignores ``signals`` from then on,
    so that a second signal does not cut the cleanup short."""

    def handler(signum: int, frame: FrameType | None) -> None:
        for s in signals:   # a no-op, not SIG_IGN: Python raises "Signal N ignored due to race
            signal.signal(s, _ignore)   # condition" for a signal already pending under SIG_IGN
        received_signals.append(signum)
        raise Terminated(signum)

    return handler


@contextlib.contextmanager
def sigterm_unwinds(signals: tuple[int, ...] = (signal.SIGTERM,)) -> Iterator[None]:
    """Within: each of ``signals`` (SIGTERM; a command may add SIGINT, Ctrl-C) raises
    :class:`Terminated` in the main thread; the previous handlers are restored after. Off the main
    thread (where Python sets no handlers) it does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received_signals.clear()
    handler = terminating(signals)
    previous = {s: signal.signal(s, handler) for s in signals}
    try:
        yield
    finally:
        for s, old in previous.items():
            signal.signal(s, signal.SIG_DFL if old is None else old)


def exit_quietly(code: int) -> None:
    """End this (worker) process now with ``code``, with no traceback: a second stop signal that
    lands while it exits (Python then raises ``OSError: Signal 15 ignored due to race condition``
    at whatever line runs) is swallowed and the exit tried again."""
    while True:
        try:
            os._exit(code)
        except BaseException:  # noqa: BLE001 - whatever a late signal raised: exit all the same
            continue


def _signal_on_parent_death(signum: int) -> bool:
    """Have Linux send ``signum`` to this process when its parent dies; False where unavailable."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return int(libc.prctl(PR_SET_PDEATHSIG, signum, 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent: int, grace_s: float) -> None:
    """Worker thread: once ``parent`` is gone, stop the main thread (SIGTERM), exit hard ``grace_s`` later."""
    while os.getppid() == parent:
        time.sleep(0.2)
    with contextlib.suppress(OSError):
        signal.pthread_kill(threading.main_thread().ident, signal.SIGTERM)
    time.sleep(grace_s)
    os._exit(128 + signal.SIGKILL)


def worker_init(parent: int) -> None:
    """Initializer of a scene worker process: it ends with its parent ``parent``, cleaning up first.

    SIGTERM and SIGINT unwind the running scene (its temporary directory, a running SUMO tool
    and a partial write are removed) and end the worker. Linux sends the SIGTERM when the parent
    dies, even by kill -9; a watchdog thread does the same where that is unavailable (or the
    parent died before it was set), and exits hard if the unwinding takes more than a few seconds.
    """
    handler = terminating((signal.SIGTERM, signal.SIGINT))
    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
    _signal_on_parent_death(signal.SIGTERM)
    threading.Thread(target=_watch_parent, args=(parent, _PARENT_GRACE_S), name="oostraj-watch-parent",
                     daemon=True).start()


def stop_pool(ex: ProcessPoolExecutor, grace_s: float = STOP_GRACE_S) -> None:
    """End the workers: SIGTERM (they unwind), SIGKILL after ``grace_s``; the scenes not run fail.

    The futures are not cancelled first: the pool fails them itself once its workers are gone
    (and would stumble on cancelled ones, Python 3.11).
    """
    procs = list((getattr(ex, "_processes", None) or {}).values())  # private, but there since Python 3.2
    for p in procs:
        with contextlib.suppress(Exception):
            p.terminate()
    deadline = time.monotonic() + grace_s
    for p in procs:
        with contextlib.suppress(Exception):
            p.join(max(0.0, deadline - time.monotonic()))
            if p.exitcode is None:
                p.kill()
                p.join(1.0)
    ex.shutdown(wait=True, cancel_futures=True)


def stop_ray(ray: Any, pending: list[Any], grace_s: float = STOP_GRACE_S) -> None:
    """Cancel Ray tasks: first as an interrupt (the scene unwinds, its temporaries go), then by force."""
    for ref in pending:
        with contextlib.suppress(Exception):
            ray.cancel(ref, force=False)
    with contextlib.suppress(Exception):
        ray.wait(pending, num_returns=len(pending), timeout=grace_s)
    for ref in pending:
        with contextlib.suppress(Exception):
            ray.cancel(ref, force=True)


def reclaim_sigterm(handler: Any) -> None:
    """Put back the SIGTERM ``handler`` (:func:`sigterm_unwinds`'s) that ``ray.init`` replaced by its own."""
    if callable(handler) and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, handler)
