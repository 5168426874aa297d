"""Worker processes and interrupts: workers die with their parent, Ctrl-C and SIGTERM stop a run cleanly.

The stages that share work among processes (:func:`pipeline.schedule.schedule_along`, the
simulation campaign) fork them through :func:`worker_pool`. Each worker

- asks the kernel to kill it when its parent dies (Linux ``prctl(PR_SET_PDEATHSIG, SIGKILL)``),
  so that a ``kill -9`` of ``pipeline run`` leaves no worker running or blocked on a pipe;
- ignores SIGINT: Ctrl-C goes to the whole foreground process group, and only the parent acts
  on it (it kills the workers and exits with one line).

The parent's handlers (:func:`install_handlers`, called first thing by the CLI) turn SIGINT and
SIGTERM into :class:`Interrupted`, and remember that they fired: an import that swallows the
``KeyboardInterrupt`` (some optional-dependency probes catch every exception) cannot make the
run go on to write its outputs, because :func:`check_interrupted` (called by
:mod:`pipeline.output` before it replaces a file) raises again. A signal that arrives while a
module is being imported is raised a moment after the import (a timer, SIGALRM): an exception
raised inside the import machinery could leave an extension module half initialised, and the
interpreter then crashed (SIGSEGV, nothing printed) on about one Ctrl-C in a hundred.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import multiprocessing
import os
import signal
import sys
from contextlib import contextmanager

__all__ = ["Interrupted", "install_handlers", "check_interrupted", "worker_pool", "can_fork", "exit_now"]


class Interrupted(KeyboardInterrupt):
    """The run was stopped by SIGINT (Ctrl-C) or SIGTERM; ``signum`` says which."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


_FIRED: list[int] = []  # the signals received by this process (the parent), in order
_KILLED: list[bool] = []  # a pool whose workers were killed: its manager thread must not be joined at exit


DEFER_SECONDS = 0.02
"""A signal that arrives during an import is raised this long after, once the import is over."""


def _importing(frame) -> bool:
    """Whether ``frame`` or one of its callers is the import machinery's: an exception raised
    there can leave an extension module half initialised, and the interpreter then crashed
    (SIGSEGV, nothing printed) on about one Ctrl-C in a hundred during the CLI's imports."""
    while frame is not None:
        if frame.f_code.co_filename.startswith("<frozen importlib"):
            return True
        frame = frame.f_back
    return False


def _handler(signum, frame):
    if signum != signal.SIGALRM:
        _FIRED.append(signum)
    if not _FIRED:
        return
    if _importing(frame):  # raise once the import is over
        signal.setitimer(signal.ITIMER_REAL, DEFER_SECONDS)
        return
    _raise()


def _raise():
    signal.setitimer(signal.ITIMER_REAL, 0.0)  # a deferred raise still pending: this is it
    raise Interrupted(_FIRED[0])


def install_handlers() -> None:
    """Turn SIGINT and SIGTERM into :class:`Interrupted` in this (the main) process (deferred
    while an import is under way, :func:`_importing`)."""
    signal.signal(signal.SIGINT, _handler)
    signal.signal(signal.SIGTERM, _handler)
    signal.signal(signal.SIGALRM, _handler)


def check_interrupted() -> None:
    """Raise :class:`Interrupted` again if a signal arrived, even if its exception was swallowed."""
    if _FIRED:
        _raise()


def exit_now(code: int) -> None:
    """End the process with ``code`` at once when a worker pool was killed (the interpreter's
    exit would join the pool's manager thread, which can fail on the dead workers' pipes and
    print a traceback); otherwise return."""
    if _KILLED:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


def can_fork() -> bool:
    """Whether work may be shared among forked processes: Linux only (macOS's system libraries
    are not safe to fork, and spawning re-imports everything per worker)."""
    return sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods()


_PR_SET_PDEATHSIG = 1


def _worker_start(parent: int) -> None:
    """Initialiser of every worker: die with the parent, leave Ctrl-C to it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _FIRED.clear()
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):  # not Linux's libc: the pool's own shutdown still applies
        pass
    if os.getppid() != parent:  # the parent died before the request took effect
        os._exit(1)
    _one_blas_thread()


_BLAS_LIMIT: list = []  # threadpoolctl's limiter of this process, kept alive


def _one_blas_thread() -> None:
    """One BLAS thread in this process. The workers' matrices are small (6 columns, hundreds of
    rows): a second OpenBLAS thread gains nothing, and it spins while it waits, which on two
    cores shared by three workers cost the square peg's run about a tenth of its time
    (0.3 to 0.5 s of CPU in 5 to 6 s; ``benchmarks/schedule.py`` prints ``pipeline run``'s)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # an older environment: the default threads
        return
    _BLAS_LIMIT.append(threadpool_limits(limits=1, user_api="blas"))


@contextmanager
def worker_pool(workers: int):
    """A fork-based :class:`~concurrent.futures.ProcessPoolExecutor` whose workers die with this process.

    On any exception leaving the block (an error, Ctrl-C, SIGTERM) the workers are killed at
    once instead of being waited for, and the pending work is cancelled.

    Parameters
    ----------
    workers : int
        The number of processes.
    """
    from concurrent.futures import ProcessPoolExecutor

    ctx = multiprocessing.get_context("fork")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_start,
                               initargs=(os.getpid(),))
    try:
        yield pool
    except BaseException:
        _KILLED.append(True)
        for p in list(getattr(pool, "_processes", {}).values()):
            try:
                p.kill()
            except (OSError, AttributeError, ValueError):
                pass
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    else:
        pool.shutdown(wait=True)
