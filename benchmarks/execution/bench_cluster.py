"""The bench's tasks on a Dask cluster (``qrbench bench --scheduler``): each worker pinned
to a core of its own with one BLAS thread, as the local pool's workers are; tasks
submitted whole and their outcomes handed back as they finish. Rows are written by the
workers into the bench's folder through the same row store, identity and per-run locks as
a local bench, so the workers must see that folder (the same machine, or a shared
mount). Dask reruns the tasks of a worker that dies on another; rows it had finished are
in the store and are reused, not measured again."""

from __future__ import annotations

from contextlib import contextmanager

from distributed.diagnostics.plugin import WorkerPlugin

from qrbench.timing.protocol import conditions, under


class PinnedWorker(WorkerPlugin):
    """Pin the worker's process to a core no other qrbench worker of this machine holds
    (a lock file per core, held for the process's life), with one BLAS thread."""

    name = "qrbench-pinned"

    def setup(self, worker) -> None:
        import fcntl
        import os
        import tempfile
        from pathlib import Path

        from threadpoolctl import threadpool_limits

        from qrbench.execution.workers import usable_cores

        cores = usable_cores()  # once pinned (a later bench registers again), its own core
        folder = Path(tempfile.gettempdir()) / "qrbench-cores"
        folder.mkdir(exist_ok=True)
        for core in cores:  # none free (more workers than cores): left unpinned
            fd = os.open(folder / f"core{core}.lock", os.O_RDWR | os.O_CREAT, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                continue
            self._fd = fd  # held while the worker lives; the kernel frees it at its exit
            if hasattr(os, "sched_setaffinity"):
                os.sched_setaffinity(0, {core})
            break
        threadpool_limits(1)


class ClusterPool:
    """What ``references.reference`` asks of the local pool, ``map`` (a case's two
    reference levels), on a Dask client; ``in_cluster`` submits the tasks."""

    def __init__(self, client, solvers: tuple[str, ...] = (), code: dict | None = None):
        self.client, self.solvers = client, solvers
        self.code = code if code is not None else code_fingerprint(solvers)

    def submit(self, fn, *args):
        """``fn(*args)`` on a worker running the client's code (``on_the_same_code``)."""
        return self.client.submit(on_the_same_code, self.code, self.solvers, fn, *args,
                                  pure=False)  # fmt: skip

    def map(self, fn, *iterables):
        return self.client.gather([self.submit(fn, *args) for args in zip(*iterables,
                                                                          strict=True)])


def check_workers(client) -> None:
    """Every worker runs one task at a time, or timings would be taken beside each other."""
    from qrbench.execution.cluster import SweepError

    info = client.scheduler_info().get("workers", {})
    many = [a for a, w in info.items() if w.get("nthreads", 1) != 1]
    if many:
        raise SweepError(f"--scheduler: worker {many[0]} runs {info[many[0]]['nthreads']} "
                         "threads; a bench's workers run one timed task at a time (start "
                         "them with dask worker --nthreads 1)")  # fmt: skip


def wait_for_a_worker(client) -> None:
    """Return once the cluster has a worker; said on stderr while it has none, and one line
    (SweepError) after NO_WORKER_S seconds (QRBENCH_NO_WORKER_S) without one: a bench sent
    to a scheduler with no workers once waited silently for ever."""
    import sys

    from qrbench.execution.cluster import SweepError, no_worker_s

    if client.scheduler_info().get("workers"):
        return
    limit = no_worker_s()
    address = client.scheduler.address
    print(f"qrbench: {address} has no Dask worker yet; waiting up to {limit:g} s "
          f"(start one with: dask worker {address} --nthreads 1)", file=sys.stderr,
          flush=True)  # fmt: skip
    try:
        client.wait_for_workers(1, timeout=limit)
    except TimeoutError:
        raise SweepError(f"--scheduler: no Dask worker joined {address} within {limit:g} s "
                         "(QRBENCH_NO_WORKER_S)") from None


def code_fingerprint(solvers: tuple[str, ...]) -> dict:
    """What of a process's qrbench decides the rows a bench writes: the timing protocol,
    the error metric, the reference's fem and each solver's code (``identity``), as that
    process loaded them."""
    from qrbench.records.identity import METRIC, PROTOCOL, code_digest

    return {"protocol": PROTOCOL, "metric": METRIC, "reference fem": code_digest("fem", True),
            **{f"solver {n}": code_digest(n) for n in solvers}}  # fmt: skip


def _difference(mine: dict, theirs: dict) -> str:
    return next(k for k in mine if mine[k] != theirs.get(k))


def check_code(client, solvers: tuple[str, ...]) -> dict:
    """This client's code fingerprint, after checking that every worker runs the same: a
    long-lived cluster started from another checkout would write rows of other code under
    keys of its own, and the client would take them for its code's."""
    from qrbench.execution.cluster import SweepError

    mine = code_fingerprint(solvers)
    for address, theirs in client.run(code_fingerprint, solvers).items():
        if theirs != mine:
            raise SweepError(f"--scheduler: worker {address} runs other qrbench code than this "
                             f"client ({_difference(mine, theirs)} differs); start the workers "
                             "from this checkout")  # fmt: skip
    return mine


def on_the_same_code(expected: dict, solvers: tuple[str, ...], fn, *args):
    """``fn(*args)`` on a worker, once its code is the client's (a worker that joined after
    ``check_code`` is checked here)."""
    from qrbench.execution.cluster import SweepError

    mine = code_fingerprint(solvers)
    if mine != expected:
        raise SweepError(f"this worker runs other qrbench code than the client "
                         f"({_difference(expected, mine)} differs)")  # fmt: skip
    return fn(*args)


@contextmanager
def cluster_pool(scheduler: str | None, solvers: tuple[str, ...] = ()):
    """A ``ClusterPool`` on the scheduler (or DASK_SCHEDULER_ADDRESS), its workers pinned
    and running this client's code for ``solvers``; closed on leaving."""
    from qrbench.execution.cluster import client_for, close_quietly, quiet_logs

    client = client_for(scheduler)
    try:
        wait_for_a_worker(client)
        check_workers(client)
        pool_code = check_code(client, solvers)
        client.register_plugin(PinnedWorker())
        # what goes wrong on the cluster (a scheduler killed mid-bench) is said once, in the
        # bench's own line; Dask's client logged it first as a 35-line traceback
        with quiet_logs():
            yield ClusterPool(client, solvers, pool_code)
    finally:
        close_quietly(client)


def in_cluster(pool: ClusterPool, tasks: list, done, failed) -> None:
    """Run ``tasks`` (function, arguments) on the cluster, handing each outcome to ``done``
    as it finishes and each task that raised (its worker died more often than Dask retries,
    or a bug) to ``failed`` with the reason; on Ctrl-C the tasks left are cancelled."""
    from qrbench.execution.cluster import outcomes

    handed = conditions()  # the bench's own, read once: every task runs under them
    futures = {pool.submit(under, handed, fn, *args): (fn, args) for fn, args in tasks}
    try:
        for (fn, args), result, why in outcomes(pool.client, futures):
            if why is not None:  # it raised, or the cluster had no worker for too long
                failed(fn, args, why[:160])
                continue
            done(fn, args, *result)
    except KeyboardInterrupt:
        pool.client.cancel(list(futures))
        raise
