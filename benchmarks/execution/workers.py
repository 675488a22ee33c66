"""The bench's worker processes: one per core, each pinned to its own core with one BLAS
thread, dying with the bench, killed at once on Ctrl-C."""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager


@contextmanager
def stopped_on_interrupt(pool: ProcessPoolExecutor):
    """The pool, shut down on leaving; on Ctrl-C its workers (which ignore SIGINT, so no
    traceback of theirs is printed) are killed at once instead of finishing their tasks
    (a task killed mid-run leaves no row: rows are written whole)."""
    interrupted = False
    try:
        yield pool
    except KeyboardInterrupt:
        interrupted = True
        for proc in list(pool._processes.values()):  # no public way to stop a running task
            proc.kill()
        raise
    finally:
        pool.shutdown(wait=not interrupted, cancel_futures=interrupted)


# ---- the whole bench --------------------------------------------------------------------
def die_with_parent(parent: int) -> None:
    """End this process when ``parent`` ends, however it ends (a bench killed with kill -9
    once left its workers measuring and writing rows without the folder's lock): the
    kernel's parent-death signal on Linux, else a thread watching the parent's pid."""
    import signal

    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(1, signal.SIGKILL, 0, 0, 0) != 0:  # PR_SET_PDEATHSIG
            raise OSError(ctypes.get_errno(), "prctl")
    except (OSError, AttributeError):
        import threading

        def watch() -> None:
            while os.getppid() == parent:
                time.sleep(0.5)
            os._exit(1)

        threading.Thread(target=watch, daemon=True).start()
    if os.getppid() != parent:  # the parent ended before the signal was asked for
        os._exit(1)


def pin(cores, lock_fd, parent: int) -> None:
    """Worker initializer: die with the bench; take one core for this process alone, and
    one BLAS thread (the pool the fork inherits has a thread per core of the machine;
    pinned to one core, they spin against each other, and a scipy-mol run whose Radau
    factorizes its matrices took a hundred times its CPU time); drop the folder
    lock's descriptor (the parent holds the lock)."""
    import signal

    from threadpoolctl import threadpool_limits

    die_with_parent(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the bench's to handle
    if lock_fd is not None:
        os.close(lock_fd)
    core = cores.get()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {core})
    threadpool_limits(1)


def worker_name() -> str:
    """Who times a run: the Dask worker's address, else host, process and core."""
    import socket
    import sys

    dask = sys.modules.get("distributed")  # a Dask worker has it imported; nothing else needs it
    if dask is not None:
        try:
            return dask.get_worker().address
        except ValueError:  # not inside a worker's task
            pass
    cores = ",".join(map(str, usable_cores()))
    return f"{socket.gethostname()} pid {os.getpid()} core {cores}"


def usable_cores() -> list[int]:
    """The cores this process may run on."""
    return sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else [0]


# ---- Ctrl-C across a fork ---------------------------------------------------------------
_forking = False  # the main thread is between its fork's before and after hooks
_deferred = False  # a Ctrl-C landed there, to be raised once the fork is done
_hooked = False  # the fork hooks are registered (once per process)


def _interrupt(signum, frame) -> None:
    """SIGINT: KeyboardInterrupt, as Python's own handler, except inside a fork's hooks,
    where Python prints the exception as "ignored" and drops it (logging's lock release:
    a bench then ran on to its end); there it is only noted (``raise_deferred``)."""
    global _deferred
    if _forking:
        _deferred = True
        return
    raise KeyboardInterrupt


def _fork_hook(forking: bool, child: bool = False):
    def hook() -> None:
        import threading

        global _forking, _deferred
        if threading.current_thread() is threading.main_thread():
            _forking = forking
            if child:
                _deferred = False  # the parent's to raise
    return hook


@contextmanager
def ctrl_c_noted():
    """Within the block, SIGINT is ``_interrupt``: registered last, the fork hooks that
    mark a fork run first before it and last after it, around every other module's. Off
    the main thread (a program calling the CLI's ``main`` from another), where no signal
    handler can be set, nothing changes."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    global _hooked
    if not _hooked:
        os.register_at_fork(before=_fork_hook(True), after_in_parent=_fork_hook(False),
                            after_in_child=_fork_hook(False, child=True))  # fmt: skip
        _hooked = True
    previous = signal.signal(signal.SIGINT, _interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def raise_deferred(child: int | None = None) -> None:
    """After a fork: a Ctrl-C that landed in its hooks is raised now, as KeyboardInterrupt
    here, or passed on to the ``child`` (a solve made apart ends interrupted)."""
    global _deferred
    if _deferred:
        _deferred = False
        if child is None:
            raise KeyboardInterrupt
        import signal

        os.kill(child, signal.SIGINT)


class _Pool(ProcessPoolExecutor):
    def submit(self, fn, /, *args, **kwargs):
        future = super().submit(fn, *args, **kwargs)  # where the pool forks its workers
        raise_deferred()
        return future


def pool_of(count: int, lock_fd: int | None) -> ProcessPoolExecutor:
    """A pool of ``count`` forked workers, each pinned to its own core of ``usable_cores``
    (round robin), holding no copy of the folder lock's descriptor ``lock_fd``."""
    ctx = mp.get_context("fork")
    cores = ctx.Queue()
    available = usable_cores()
    for i in range(count):
        cores.put(available[i % len(available)])
    return _Pool(count, mp_context=ctx, initializer=pin, initargs=(cores, lock_fd, os.getpid()))


# ---- one call apart ---------------------------------------------------------------------
class Crashed(Exception):
    """A call made apart (``apart``) ended its process without a result: killed by the
    signal ``signal_name``, or exited with ``code``."""

    def __init__(self, signal_name: str | None, code: int):
        super().__init__(signal_name or f"exit code {code}")
        self.signal_name, self.code = signal_name, code


class _Kept:
    """A child's stream that is no file descriptor: written as before (the child's copy of
    it) and kept, for the parent's to be given when the child ends."""

    def __init__(self, stream):
        import io

        self.stream, self.text = stream, io.StringIO()

    def write(self, text: str) -> int:
        self.text.write(text)
        return self.stream.write(text)

    def __getattr__(self, name):  # flush, isatty, encoding: the stream's
        return getattr(self.stream, name)


def apart(fn, *args):
    """``fn(*args)`` in a forked child process, its value or the exception it raised sent
    back pickled: a crash in compiled code (a plug-in's segfault, an abort) ends the
    child, not this process, and is ``Crashed``. Ctrl-C reaches both; this process waits
    for the child, which ends as ``fn`` ends on it. What the child writes to a Python
    stream that is no file descriptor (a test's capture, a notebook's) reaches that stream
    when the child ends; writes to a real stream go straight through."""
    import pickle
    import signal
    import sys
    import threading

    sys.stdout.flush()
    sys.stderr.flush()
    parent = os.getpid()
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: never returns
        os.close(read)
        die_with_parent(parent)
        held = {}
        for name in ("stdout", "stderr"):
            stream = getattr(sys, name)
            try:
                stream.fileno()
            except (AttributeError, OSError, ValueError):
                held[name] = _Kept(stream)
                setattr(sys, name, held[name])
        try:
            outcome = ("value", fn(*args))
        except BaseException as exc:  # noqa: BLE001 - raised again in the parent
            outcome = ("raised", exc)
        texts = {name: kept.text.getvalue() for name, kept in held.items()}
        try:
            data = pickle.dumps((outcome, texts))
        except Exception as exc:  # noqa: BLE001 - a value or exception that cannot travel
            data = pickle.dumps((("raised", RuntimeError(f"{type(exc).__name__}: {exc}")),
                                 texts))  # fmt: skip
        with os.fdopen(write, "wb") as f:
            f.write(data)
        os._exit(0)
    os.close(write)
    raise_deferred(child=pid)
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        with os.fdopen(read, "rb") as f:
            data = f.read()
        _, status = os.waitpid(pid, 0)
    finally:
        if main:
            signal.signal(signal.SIGINT, previous)
    if not data:
        code = os.waitstatus_to_exitcode(status)
        raise Crashed(signal.Signals(-code).name if code < 0 else None, code)
    (kind, value), texts = pickle.loads(data)
    for name, text in texts.items():
        getattr(sys, name).write(text)
    if kind == "raised":
        raise value
    return value
