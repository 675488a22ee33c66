"""Crank-speed studies: parameter sweeps on dask.distributed and Floquet stability charts.

A sweep runs one simulation per parameter point on a Dask cluster: by default a LocalCluster
of worker processes on this machine, or an existing cluster at ``--scheduler`` (or the
DASK_SCHEDULER_ADDRESS environment variable), unchanged. Results land in the output Parquet
file as points finish, rewritten atomically each time; an interrupted sweep resumes and
recomputes nothing that finished; a point that fails or diverges is a row with its reason
(a failed one is run again when the sweep resumes).

Every row carries its study (``study_of``: the case's values, the solver and its code,
grid, dt, revolutions, the swept fields and the sampling; ``floquet_study_of`` likewise),
and a file is resumed only by the same study: another is refused with one line naming the
difference (``restart`` starts over). One study writes a file at a time (a lock beside
it); a second waits, then resumes. Floquet studies run on the same engine (``run_study``).
"""

from __future__ import annotations

import functools
import itertools
import json
import math
import os
import sys
from dataclasses import fields
from pathlib import Path

import numpy as np
import pandas as pd

from qrbench import registry
from qrbench.cases import load_case
from qrbench.identity import floquet_study_key, study_identity
from qrbench.io import atomic_write, atomic_write_table
from qrbench.registry import solver_for
from qrbench.solvers import floquet
from qrbench.solvers.base import SolverError
from qrbench.solvers.mechanism import Mechanism, field_label
from qrbench.solvers.progress import Progress
from qrbench.solvers.signal import spectrum
from qrbench.timing import within_limit

PEAKS = 3  # dominant spectral peaks recorded per point
MAX_POINTS = 100_000  # per study, over every swept parameter together
CONNECT_TIMEOUT = "5s"  # to an existing Dask scheduler
SWEEPABLE = {f.name for f in fields(Mechanism) if f.name not in ("units", "name")}


class SweepError(SolverError):
    """Bad sweep input; one line for the user (exit 2, like any solver input)."""


def parse_param(spec: str) -> tuple[str, np.ndarray]:
    """'theta_dot=20:400:2' -> ('theta_dot', [20, 22, ..., 400]); 'r=0.01' -> one value."""
    name, sep, rng = spec.partition("=")
    if not sep or name not in SWEEPABLE:
        raise SweepError(f"--param: expected FIELD=START:STOP:STEP with FIELD one of "
                         f"{', '.join(sorted(SWEEPABLE))}, got {spec!r}")  # fmt: skip
    try:
        parts = [float(p) for p in rng.split(":")]
    except ValueError:
        raise SweepError(f"--param {name}: {rng!r} is not START:STOP:STEP") from None
    if not all(math.isfinite(p) for p in parts):
        raise SweepError(f"--param {name}: values must be finite numbers, got {rng!r}")
    if len(parts) == 1:
        values = np.array(parts)
    else:
        if len(parts) != 3 or not parts[2] > 0 or parts[1] < parts[0]:
            raise SweepError(f"--param {name}: need START <= STOP and STEP > 0, got {rng!r}")
        start, stop, step = parts
        count = math.floor((stop - start) / step + 1e-9) + 1
        if count > MAX_POINTS:  # before the values are made
            raise SweepError(f"--param {name}: {count} values, more than {MAX_POINTS}")
        values = start + step * np.arange(count)
    if name == "theta_dot" and values.min() <= 0.0:
        raise SweepError(f"--param theta_dot: every value must be > 0 (a crank revolution "
                         f"is the unit of a run), got {values.min():g}")  # fmt: skip
    return name, values


def grid_points(specs: list[str]) -> list[dict[str, float]]:
    axes = [parse_param(s) for s in specs]
    names = [n for n, _ in axes]
    if len(set(names)) != len(names):
        raise SweepError("--param: each field at most once")
    total = math.prod(v.size for _, v in axes)
    if total > MAX_POINTS:
        raise SweepError(f"--param: {' x '.join(str(v.size) for _, v in axes)} = {total} "
                         f"points, more than {MAX_POINTS}")  # fmt: skip
    return [dict(zip(names, map(float, combo), strict=True))
            for combo in itertools.product(*(v for _, v in axes))]  # fmt: skip


def swept(params: list[str]) -> list[str]:
    """The fields a study's parameters sweep."""
    return [parse_param(p)[0] for p in params]


def point_key(point: dict[str, float]) -> str:
    """A point's identity: its values exactly (JSON writes a float's shortest repr, which
    reads back to the same float), so points 1e-13 apart are two points."""
    return json.dumps(dict(sorted(point.items())))


SAMPLES_PER_REV = 2000  # tip samples per crank revolution of each point
def study_of(mech: Mechanism, solver: str, grid: str, dt: float, revolutions: float,
             params: list[str]) -> dict:  # fmt: skip
    """The identity of a sweep: ``identity.study_identity`` with its step, length and sampling."""
    return study_identity(mech, solver, grid, swept(params), dt=float(dt),
                          revolutions=float(revolutions), samples_per_rev=SAMPLES_PER_REV)


def _difference(done: pd.DataFrame, study: dict) -> str | None:
    """The first study field in which the file's rows differ from ``study``."""
    for name in study:
        if name not in done.columns:
            return f"{name}: not recorded in the file"
        held = set(done[name])
        if len(held) != 1 or not _same(held.pop(), study[name]):
            shown = ", ".join(sorted({str(v) for v in done[name]}))
            return f"{name}: {shown} in the file, {study[name]} now"
    return None


def _same(held, now) -> bool:
    """A stored study value equal to this study's: numbers by value (a CSV gives back 2.0
    written with %.17g as the integer 2, and a rerun of the same sweep was refused as
    another study), everything else by its text."""
    numbers = (int, float, np.integer, np.floating)
    if isinstance(held, numbers) and isinstance(now, numbers):
        return not isinstance(held, bool | np.bool_) and float(held) == float(now)
    return str(held) == str(now)


def run_point(case: str, mech: Mechanism, solver: str, grid: str, dt: float,
              revolutions: float, point: dict[str, float],
              study: dict | None = None) -> dict:  # fmt: skip
    """One simulation of the case ``case`` (its values ``mech``, read once for the whole
    study: editing the file meanwhile changes no point) with ``point`` changed; every
    outcome, a failure included, is a row (with the seconds of setup, such as table
    building, and of compilation it cost, zero once the worker has paid them)."""
    row: dict = {"key": point_key(point), **point, "case": case, "solver": solver,
                 "grid": grid, "dt": dt, "revolutions": revolutions,
                 **(study or {})}  # fmt: skip
    try:
        mech = mech.with_(**point)
        row.update(units=mech.units, length_unit=mech.length_unit)
        s = solver_for(solver, ())  # the worker's instance: tables and compilation once
        T = mech.period
        sol = within_limit(s.solve, mech, grid, dt, revolutions * T,
                           samples=int(SAMPLES_PER_REV * revolutions) + 1)  # fmt: skip
        row.update(status=sol.status, reason="" if sol.completed else
                   f"diverged at t = {sol.t_diverged:.6g} s", cpu_s=sol.cpu_s,
                   setup_s=sol.setup_s, compile_s=sol.compile_s)  # fmt: skip
        last = sol.t >= sol.t[-1] - T
        v_last = sol.v_tip[last]
        row["max_abs_v_tip_last_rev"] = float(np.max(np.abs(v_last))) if v_last.size else np.nan
        row["rms_v_tip_last_rev"] = float(np.sqrt(np.mean(v_last**2))) if v_last.size else np.nan
        settled = sol.t >= min(T, sol.t[-1] / 2)  # skip the first revolution's transient
        f, amp = spectrum(sol.t[settled], sol.v_tip[settled]) if settled.sum() > 4 else ([], [])
        order = np.argsort(amp)[::-1][:PEAKS] if len(amp) else []
        for i in range(PEAKS):
            row[f"f{i + 1}_hz"] = float(f[order[i]]) if i < len(order) else np.nan
            row[f"a{i + 1}"] = float(amp[order[i]]) if i < len(order) else np.nan
    except Exception as exc:  # noqa: BLE001 - a failed point is a result, not a crash
        row.update(status="failed", reason=f"{type(exc).__name__}: {exc}", cpu_s=np.nan)
    return row


def run_points(case, mech, solver, grid, dt, revolutions, points, study) -> list[dict]:
    """A batch of points in one task, so the scheduler's overhead per point stays small."""
    return [run_point(case, mech, solver, grid, dt, revolutions, p, study) for p in points]


def read_rows(out: Path) -> pd.DataFrame:
    """The sweep's rows so far (.parquet or .csv by suffix; none when absent)."""
    from qrbench.store import read_table

    if not out.exists():
        return pd.DataFrame()
    return read_table(out, dtype={"key": str, "grid": str, "reason": str})


def write_rows(out: Path, rows: list[dict]) -> None:
    atomic_write_table(out, pd.DataFrame(rows))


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
    address = scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS")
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


def close_quietly(client) -> None:
    """Close the client and a cluster it started; a heartbeat or comm error while the
    workers shut down is no result of the sweep and prints nothing."""
    import logging

    cluster = getattr(client, "cluster", None)
    quiet = [logging.getLogger(n) for n in ("distributed", "tornado", "asyncio")]
    levels = [q.level for q in quiet]
    for q in quiet:
        q.setLevel(logging.CRITICAL)
    try:
        client.close()
        if cluster is not None:
            cluster.close()
    except Exception:  # noqa: BLE001, S110 - every row is written before shutdown
        pass
    finally:
        for q, level in zip(quiet, levels, strict=True):
            q.setLevel(level)


def batches(points: list, workers: int) -> list[list]:
    """Points in tasks of a few each: about four tasks per worker, at most 16 points, so
    scheduling costs little and a killed sweep loses at most a batch per worker."""
    size = max(1, min(16, math.ceil(len(points) / (4 * max(1, workers)))))
    return [points[i : i + size] for i in range(0, len(points), size)]


def run_sweep(out: Path, case: str, solver: str, grid: str, dt: float, revolutions: float,
              params: list[str], scheduler: str | None = None, restart: bool = False,
              workers: int | None = None) -> pd.DataFrame:  # fmt: skip
    """Run every point of this sweep not yet in ``out`` (see ``run_study``)."""
    pts = grid_points(params)
    registry.get(solver)().parse_grid(grid)  # bad input fails here, before any cluster starts
    mech = load_case(case)
    study = study_of(mech, solver, grid, dt, revolutions, params)
    task = functools.partial(run_points, case, mech, solver, grid, dt, revolutions,
                             study=study)  # fmt: skip
    return run_study(out, task, pts, study, scheduler, restart, workers)


def run_study(out: Path, task, points: list[dict], study: dict, scheduler: str | None = None,
              restart: bool = False, workers: int | None = None) -> pd.DataFrame:  # fmt: skip
    """Every point not yet in ``out`` through ``task`` (points -> rows) on Dask; rows land
    as batches finish. A file of another study is refused (``restart``: its rows are
    dropped and the study starts over); a second writer of the same file waits for the
    first, then resumes; a worker that dies fails its batch's points with the reason."""
    from qrbench.store import BENCH_TABLES, exclusive

    out = out.resolve()  # once: a link replaced meanwhile does not split the rows
    if out.name in BENCH_TABLES and (out.parent / "rows").is_dir():
        raise SweepError(f"--out: {out} is a table of the bench in {out.parent}; choose "
                         "another name")  # fmt: skip

    def pending() -> tuple[list[dict], list[dict]]:
        """(rows kept, points to run), refusing a file of another study."""
        done = read_rows(out)
        if not done.empty and not restart:
            why = _difference(done, study)
            if why is not None:
                raise SweepError(f"{out}: holds another study ({why}); use --restart to start "
                                 "over or another --out")  # fmt: skip
        if restart or done.empty:
            return [], list(points)
        kept = done[done["status"] != "failed"]  # a failed point is run again; diverged is a result
        have = set(kept["key"])
        return kept.to_dict("records"), [p for p in points if point_key(p) not in have]

    order = {point_key(p): i for i, p in enumerate(points)}

    def in_order(rows: list[dict]) -> list[dict]:
        """Rows in the order of the study's points (by the swept values), however they
        finished: a chart joins its points in this order."""
        return sorted(rows, key=lambda r: order.get(r["key"], len(order)))

    rows, todo = pending()  # bad input is refused before a cluster starts or a lock is made
    if not todo:
        return pd.DataFrame(in_order(rows))
    client = client_for(scheduler, workers)
    try:
        # the folder's lock shared (a bench of this folder waits for the sweeps in it, and
        # they for it), the file's own held alone (one study writes a file at a time)
        with exclusive(out.parent, lock=out.parent / ".lock", what="bench or study",
                       shared=True), \
                exclusive(out, lock=out.with_name(out.name + ".lock"), what="study"):
            rows, todo = pending()  # what another writer finished meanwhile is kept
            count = len(client.scheduler_info().get("workers", {})) or 1
            futures = {client.submit(task, batch, pure=False): batch
                       for batch in batches(todo, count)}  # fmt: skip
            progress = Progress(len(todo), out.name, unit="point", every=10.0)
            for batch, new, why in _outcomes(client, futures):
                new = new or [{"key": point_key(p), **p, **study, "status": "failed",
                               "reason": f"worker failed: {why}"} for p in batch]
                rows = in_order(rows + new)
                write_rows(out, rows)
                progress.update(f"{new[-1]['key']} {new[-1]['status']}",
                                done=progress.done + len(new))  # fmt: skip
            progress.close()
    finally:
        close_quietly(client)
    return pd.DataFrame(rows)


NO_WORKER_S = 60.0  # a cluster without a worker this long fails the points left


def _outcomes(client, futures: dict):
    """(points, rows, None) for each task as it finishes, (points, None, reason) for one that
    raised or that waits on a cluster which has had no worker for NO_WORKER_S seconds
    (QRBENCH_NO_WORKER_S): a sweep that lost every worker once waited forever."""
    import time

    limit = float(os.environ.get("QRBENCH_NO_WORKER_S", NO_WORKER_S))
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


def default_steps(solver, mech: Mechanism, grid) -> int:
    """Steps per crank period that resolve the top retained mode (omega dt <= 0.5), at
    least 200."""
    w_max = solver.highest_frequency(mech, solver.parse_grid(grid)) or 0.0
    return max(200, int(math.ceil(mech.period * w_max / 0.5)))


def floquet_study_of(mech: Mechanism, solver: str, grid: str, params: list[str],
                     steps: int | None) -> dict:  # fmt: skip
    """The identity of a Floquet study: ``identity.study_identity`` with its steps per period."""
    return study_identity(mech, solver, grid, swept(params),
                          steps="default" if steps is None else int(steps))


def floquet_point(case: str, mech: Mechanism, solver: str, grid: str, steps: int | None,
                  point: dict, study: dict) -> dict:  # fmt: skip
    """Spectral radius and periodic-response amplitude of the case (values ``mech``, read
    once per study) at one parameter point; a failure is a row with its reason."""
    s = solver_for(solver, ())  # the worker's instance: tables and compilation once
    mech = mech.with_(**point)
    n = steps or default_steps(s, mech, grid)
    row = {"key": point_key(point), **point, "case": mech.name or case, "solver": solver,
           "grid": grid, "dt": mech.period / n, "steps_per_period": n, "units": mech.units,
           "length_unit": mech.length_unit, **study}  # fmt: skip
    try:
        pm = within_limit(floquet.period_map, s, mech, grid, n)
        _, tip = floquet.periodic_tip(s, mech, grid, pm)
        amplitude = float(np.max(np.abs(tip)))
        if not np.isfinite(amplitude):
            raise SolverError("no periodic response: I - Phi is singular (a resonance of the "
                              "undamped rod) or a run diverged")  # fmt: skip
        # beyond |v| = L the linear small-deflection model no longer holds: flagged
        row.update(spectral_radius=pm.spectral_radius, periodic_max_abs_v_tip=amplitude,
                   periodic_beyond_bound=amplitude > s.divergence_bound(mech),
                   status="completed", reason="")  # fmt: skip
    except Exception as exc:  # noqa: BLE001 - a failed point is recorded
        row.update(spectral_radius=np.nan, periodic_max_abs_v_tip=np.nan,
                   periodic_beyond_bound=False, status="failed",
                   reason=f"{type(exc).__name__}: {exc}")  # fmt: skip
    return row


def floquet_points(case, mech, solver, grid, steps, points, study) -> list[dict]:
    return [floquet_point(case, mech, solver, grid, steps, p, study) for p in points]


def floquet_chart(case: str, solver: str, grid: str, params: list[str],
                  steps: int | None = None) -> pd.DataFrame:  # fmt: skip
    """Every point of a Floquet study in this process (the report's small studies)."""
    mech = load_case(case)
    study = floquet_study_of(mech, solver, grid, params, steps)
    return pd.DataFrame(floquet_points(case, mech, solver, grid, steps, grid_points(params),
                                       study))  # fmt: skip


def run_floquet(out: Path, case: str, solver: str, grid: str, params: list[str],
                steps: int | None = None, scheduler: str | None = None, restart: bool = False,
                workers: int | None = None) -> pd.DataFrame:  # fmt: skip
    """A Floquet study on Dask, written and resumed as a sweep is (``run_study``)."""
    pts = grid_points(params)
    mech = load_case(case)
    study = floquet_study_of(mech, solver, grid, params, steps)
    task = functools.partial(floquet_points, case, mech, solver, grid, steps, study=study)
    return run_study(out, task, pts, study, scheduler, restart, workers)


def swept_fields(frame: pd.DataFrame) -> list[str]:
    """The parameters a study swept (its mechanism-field columns that take more than one
    value, or all of them if none does), in the order given."""
    fields_ = [c for c in frame.columns if c in SWEEPABLE]
    return [c for c in fields_ if frame[c].nunique() > 1] or fields_


def draw_chart(frame: pd.DataFrame, path: Path, title: str, unit: str) -> Path:
    """The stability chart and the periodic amplitude against the parameters, as PNG."""
    from qrbench.pictures import save_figure

    return save_figure(chart_figure(frame, title, unit), path, dpi=90, tight=True)


def chart_figure(frame: pd.DataFrame, title: str, unit: str):
    from qrbench.pictures import pyplot

    plt = pyplot()
    params = swept_fields(frame)
    frame = frame.sort_values(params[::-1])  # a line joins the points in the swept order
    units = frame["units"].iloc[0] if "units" in frame and not frame.empty else ""
    label = {p: field_label(p, units) for p in params}
    fig, axes = plt.subplots(2, 1, figsize=(11, 7), sharex=len(params) == 1)
    if len(params) == 1:
        x = frame[params[0]]
        radius = frame["spectral_radius"]
        axes[0].plot(x, radius, "-", lw=1, label="spectral radius")
        unstable = radius > 1.0 + 1e-6
        if unstable.any():  # a legend entry only for what is drawn
            axes[0].fill_between(x, 1.0, radius, where=unstable, color="r",
                                 alpha=0.3, label="parametric resonance (> 1)")  # fmt: skip
        axes[0].axhline(1.0, color="k", lw=0.6)
        axes[0].set_ylabel("spectral radius")
        off = float(radius.sub(1.0).abs().max())
        if off < 1e-3:  # all at 1 but round-off (L0's 1e-8 drew 9-decimal ticks): 1 +- 1 %
            axes[0].set_ylim(0.99, 1.01)
            axes[0].text(0.01, 0.05, f"every radius within {off:.1e} of 1: neutrally stable",
                         transform=axes[0].transAxes, fontsize=8)  # fmt: skip
        axes[0].ticklabel_format(axis="y", useOffset=False)
        axes[0].legend(fontsize=8, loc="upper left")
        axes[1].semilogy(x, frame["periodic_max_abs_v_tip"], "-", lw=1)
        axes[1].set_ylabel(f"periodic max |v_tip| [{unit}]")
        axes[1].set_xlabel(label[params[0]])
    else:
        a, b = params[:2]
        piv = frame.pivot_table(index=b, columns=a, values="spectral_radius")
        im = axes[0].pcolormesh(piv.columns, piv.index, piv.to_numpy(), shading="auto")
        axes[0].contour(piv.columns, piv.index, piv.to_numpy(), levels=[1.0 + 1e-6], colors="r")
        fig.colorbar(im, ax=axes[0], label="spectral radius")
        axes[0].set_xlabel(label[a])
        axes[0].set_ylabel(label[b])
        amp = frame.pivot_table(index=b, columns=a, values="periodic_max_abs_v_tip")
        im2 = axes[1].pcolormesh(amp.columns, amp.index, np.log10(amp.to_numpy()), shading="auto")
        fig.colorbar(im2, ax=axes[1], label=f"log10 periodic max |v_tip| [{unit}]")
        axes[1].set_xlabel(label[a])
        axes[1].set_ylabel(label[b])
    axes[0].set_title(title)
    for ax in axes:
        ax.grid(alpha=0.3)
    return fig


def loss_figure(frames: dict[str, dict[float, pd.DataFrame]]):
    """The designer's view: per case (a column), the periodic tip amplitude and the
    spectral radius against the crank speed, one line per loss factor."""
    from qrbench.pictures import pyplot

    fig, axes = pyplot().subplots(2, len(frames), figsize=(6 * len(frames), 7), sharex="col",
                                  squeeze=False)  # fmt: skip
    for col, (case, by_loss) in enumerate(frames.items()):
        for loss, frame in sorted(by_loss.items()):
            label = f"loss factor {loss:.1%}" if loss else "undamped (the paper)"
            axes[0, col].semilogy(frame["theta_dot"], frame["periodic_max_abs_v_tip"], lw=1,
                                  label=label)  # fmt: skip
            axes[1, col].plot(frame["theta_dot"], frame["spectral_radius"], lw=1, label=label)
        first = frame.iloc[0]
        axes[0, col].set_title(f"{case}: periodic response by shooting ({first['solver']} "
                               f"{first['grid']})")  # fmt: skip
        axes[0, col].set_ylabel(f"periodic max |v_tip| [{first['length_unit']}]")
        axes[1, col].axhline(1.0, color="k", lw=0.6)
        axes[1, col].set_ylabel("spectral radius (> 1: parametric resonance)")
        axes[1, col].set_xlabel("theta_dot [rad/s]")
        for ax in axes[:, col]:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    return fig


# the report's crank-speed studies, name -> (case, solver, grid, sweep in full and in quick
# mode, loss factor at the first mode: ``overhang.loss_factor_eta``): the Floquet charts of
# the paper's undamped rod, and the designer's curves at each loss factor, which step
# 2 rad/s so that the resonance peaks of a 0.5 % rod (half-width zeta omega_1, 2 rad/s on
# S0) show
LOSS_FACTORS = (0.0, 0.005, 0.02)
CHARTS = {
    "S0": ("S0", "galerkin", "4", "theta_dot=20:2000:10", "theta_dot=100:2000:100", 0.0),
    "L0": ("L0", "galerkin", "4", "theta_dot=20:400:5", "theta_dot=50:400:50", 0.0),
}
DESIGN = {
    f"{case} loss {loss:.1%}": (case, "galerkin", "4", "theta_dot=20:2000:2",
                                "theta_dot=100:2000:100", loss)
    for case in ("S0", "S1") for loss in LOSS_FACTORS
}  # fmt: skip
STUDIES = {**CHARTS, **DESIGN}


def study_params(case: str, sweep: str, loss: float) -> list[str]:
    """A report study's parameters: the sweep, and the eta of its loss factor if damped."""
    from qrbench.solvers.overhang import loss_factor_eta

    return [sweep, f"eta={float(loss_factor_eta(load_case(case), loss))!r}"] if loss else [sweep]


def studies(out: Path, quick: bool, fresh_after: float = 0.0) -> dict[str, Path]:
    """Floquet charts for the report, cached as CSV files named by their identity; a file
    made before ``fresh_after`` (a time stamp, for ``--refresh``) is made again. Which file
    is current for each study is recorded in ``out/studies.json``."""
    paths = {}
    for name, (case, solver, grid, full, coarse, loss) in STUDIES.items():
        params = study_params(case, coarse if quick else full, loss)
        key = floquet_study_key(load_case(case), solver, grid, params)
        path = out / f"floquet_{case}_{key}.csv"
        if not path.exists() or path.stat().st_mtime < fresh_after:
            frame = floquet_chart(case, solver, grid, params)
            atomic_write(path, lambda tmp, frame=frame: frame.to_csv(tmp, index=False))
        paths[name] = path
    text = json.dumps({name: p.name for name, p in paths.items()}, indent=1)
    atomic_write(out / "studies.json", lambda tmp: tmp.write_text(text))
    return paths
