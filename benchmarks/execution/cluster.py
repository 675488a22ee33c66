"""The Dask side of a study: a client of an existing scheduler (checked to be one first) or
of a LocalCluster of worker processes on this machine, points cut into batches, outcomes as
batches finish (a cluster left without workers fails the points left), and a quiet close."""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time

from qrbench.solvers.base import SolverError


class SweepError(SolverError):
    """Bad sweep or cluster input; one line for the user (exit 2, like any solver input)."""


CONNECT_TIMEOUT = "5s"  # to an existing Dask scheduler


def _check_scheduler(address: str) -> None:
    """Ask ``address`` who it is, within CONNECT_TIMEOUT in all: anything but a Dask
    scheduler's answer is one line. (Client's own timeout does not bound its handshake: an
    HTTP server on the port held it for minutes; a garbage answer asked for 3 EiB.) Only
    plain TCP addresses are asked: a TLS one needs the cluster's credentials first."""
    import asyncio

    from dask.utils import parse_timedelta
    from distributed.comm import connect

    if "://" in address and not address.startswith("tcp://"):
        return
    limit = parse_timedelta(CONNECT_TIMEOUT)

    async def identity():
        comm = await connect(address, timeout=limit)
        try:
            await comm.write({"op": "identity"})
            return await comm.read()
        finally:
            comm.abort()

    try:
        reply = asyncio.run(asyncio.wait_for(identity(), limit))
    except Exception as exc:  # noqa: BLE001 - whatever a wrong peer does, one line
        raise SweepError(f"--scheduler: cannot connect to {address!r} within "
                         f"{CONNECT_TIMEOUT} ({type(exc).__name__}: {str(exc)[:80]})") from None
    if not (isinstance(reply, dict) and reply.get("type") == "Scheduler"):
        raise SweepError(f"--scheduler: {address!r} answered, but not as a Dask scheduler")


def early_cancel(record) -> bool:
    """False for the one error distributed logs when Ctrl-C lands before its ``sync`` has a
    future to cancel (its ``cancel`` reads the unassigned ``future``: a NameError that the
    client's loop thread logs through tornado, a traceback above "qrbench: interrupted"
    when the interrupt comes early enough); every other record passes."""
    exc = record.exc_info[1] if record.exc_info else None
    return not (isinstance(exc, NameError) and "'future'" in str(exc))


def scheduler_address(given: str | None) -> str | None:
    """The Dask scheduler to use: ``given`` (``--scheduler``), else DASK_SCHEDULER_ADDRESS,
    else None (this machine)."""
    return given or os.environ.get("DASK_SCHEDULER_ADDRESS") or None


def client_for(scheduler: str | None, workers: int | None = None):
    """A Dask client: the given scheduler, DASK_SCHEDULER_ADDRESS, or a LocalCluster of
    ``workers`` single-threaded worker processes (default: one per core) whose dashboard
    listens on loopback, its link printed. The LocalCluster speaks TLS with temporary
    credentials only this process holds: no other local process can run code on its
    workers (over plain TCP on loopback any could)."""
    import logging

    from dask.distributed import Client, LocalCluster

    tornado_log = logging.getLogger("tornado.application")
    if early_cancel not in tornado_log.filters:
        tornado_log.addFilter(early_cancel)
    address = scheduler_address(scheduler)
    if address:
        _check_scheduler(address)
        try:
            return Client(address, timeout=CONNECT_TIMEOUT)
        except (OSError, TimeoutError, ValueError, TypeError) as exc:
            raise SweepError(f"--scheduler: cannot connect to {address!r} within "
                             f"{CONNECT_TIMEOUT} ({type(exc).__name__}: {exc})") from None
    import signal
    import threading

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1
    # the worker processes start with Ctrl-C ignored (inherited): the sweep handles it and
    # closes the cluster (each worker printed a KeyboardInterrupt traceback, and warnings
    # about the tasks the close cancels: the sweep's rows say what failed)
    main = threading.current_thread() is threading.main_thread()
    old = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        cluster = LocalCluster(n_workers=workers or cores, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address="127.0.0.1:0",
                               security=True, silence_logs=logging.ERROR)  # fmt: skip
    except (RuntimeError, OSError, TimeoutError) as exc:  # e.g. its workers killed at start
        raise SweepError(f"could not start a local Dask cluster ({type(exc).__name__}: "
                         f"{exc}); try again, or give --scheduler") from None
    finally:
        if main:
            signal.signal(signal.SIGINT, old)
    client = Client(cluster)
    if client.dashboard_link:
        print(f"qrbench: Dask dashboard at {client.dashboard_link}", file=sys.stderr, flush=True)
    return client


QUIET_LOGGERS = ("distributed", "tornado", "asyncio")


def _quiet_logs() -> dict[str, int]:
    """Log only CRITICAL records of dask's loggers from now on, those under them with a level
    of their own too (Dask's configuration gives distributed.client one); returns the levels
    they had, by name."""
    import logging

    names = [n for n in logging.root.manager.loggerDict
             if any(n == q or n.startswith(q + ".") for q in QUIET_LOGGERS)]  # fmt: skip
    levels = {n: logging.getLogger(n).level for n in {*QUIET_LOGGERS, *names}}
    for name in levels:
        logging.getLogger(name).setLevel(logging.CRITICAL)
    return levels


@contextlib.contextmanager
def quiet_logs():
    """Only CRITICAL records of dask's loggers for the block, their levels restored after."""
    import logging

    levels = _quiet_logs()
    try:
        yield
    finally:
        for name, level in levels.items():
            logging.getLogger(name).setLevel(level)


def close_quietly(client) -> None:
    """Close the client and a cluster it started; a heartbeat or comm error while the
    workers shut down is no result of the sweep and prints nothing. The workers of a
    cluster it started are quieted first: one serving a result to the client when Ctrl-C
    closed it logged "failed during get data" with a traceback, above "qrbench:
    interrupted" (a user's own cluster's logging is left alone)."""
    cluster = getattr(client, "cluster", None)
    if cluster is not None:
        try:
            client.run(_quiet_logs)
        except Exception:  # noqa: BLE001, S110 - a worker that cannot be reached says nothing
            pass
    with quiet_logs():
        try:
            client.close()
            if cluster is not None:
                cluster.close()
        except Exception:  # noqa: BLE001, S110 - every row is written before shutdown
            pass


def batches(points: list, workers: int) -> list[list]:
    """Points in tasks of a few each: about four tasks per worker, at most 16 points, so
    scheduling costs little and a killed sweep loses at most a batch per worker."""
    size = max(1, min(16, math.ceil(len(points) / (4 * max(1, workers)))))
    return [points[i : i + size] for i in range(0, len(points), size)]


NO_WORKER_S = 60.0  # a cluster without a worker this long fails the points left


def no_worker_s() -> float:
    """How long a cluster may have no worker before what waits on it fails [s]."""
    from qrbench.timing.protocol import seconds_from_env

    return seconds_from_env("QRBENCH_NO_WORKER_S", NO_WORKER_S)


def outcomes(client, futures: dict):
    """(points, rows, None) for each task as it finishes, (points, None, reason) for one that
    raised or that waits on a cluster which has had no worker for NO_WORKER_S seconds
    (QRBENCH_NO_WORKER_S): a sweep that lost every worker once waited forever."""

    limit = no_worker_s()
    pending = set(futures)
    alone_since = None
    while pending:
        done = {f for f in pending if f.done()}
        pending -= done
        for fut in done:
            try:
                yield futures[fut], fut.result(), None
            except Exception as exc:  # noqa: BLE001 - a lost worker fails its points
                yield futures[fut], None, f"{type(exc).__name__}: {exc}"
        if done or not pending:
            continue
        if client.scheduler_info().get("workers"):
            alone_since = None
        elif alone_since is None:
            alone_since = time.monotonic()
        elif time.monotonic() - alone_since > limit:
            for fut in pending:
                fut.cancel()
                yield futures[fut], None, f"no Dask worker for {limit:g} s"
            return
        time.sleep(0.1)
