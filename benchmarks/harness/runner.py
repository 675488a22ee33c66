"""A bench in three steps: ``plan`` (the selected matrix as tasks: search chains and fixed
runs), ``execute`` (each case's reference first, then the tasks in the local worker pool or
on a Dask cluster, a crashed worker's tasks again each alone) and ``persist`` (rows merged by
identity and with the folder's earlier rows that still hold; the tables, manifest, history
and references written). ``run_bench`` runs the three under the folder's lock (one bench
writes a folder at a time, ``store.exclusive``); the studies of a full bench are the API's
to add (``qrbench.api.full_bench``)."""

from __future__ import annotations

import dataclasses
import itertools
import json
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from qrbench import registry
from qrbench.execution.cluster import scheduler_address
from qrbench.execution.workers import pool_of, stopped_on_interrupt, usable_cores
from qrbench.harness.frontier import not_searched, option_axes, search_task
from qrbench.harness.matrix import (
    BenchCase,
    Run,
    SearchSpec,
    bench_case,
    fixed_runs,
    options_from_text,
    search_spec,
)
from qrbench.harness.references import METRICS, reference
from qrbench.harness.runs import fixed_task
from qrbench.records import store
from qrbench.records.identity import commit, error_key, reference_path, run_key
from qrbench.records.io import atomic_write, written_by_qrbench
from qrbench.solvers.base import SolverError
from qrbench.solvers.progress import Progress
from qrbench.timing.protocol import conditions, under


def _task_name(fn, args) -> str:
    if fn is search_task:
        metric = "" if args[7] == "tip" else f" for {args[7]}"
        return (f"search {args[0].label} {args[1]}" + "".join(f" {k}={v}" for k, v in args[2])
                + metric)  # fmt: skip
    return args[1].setting


def _in_pool(pool: ProcessPoolExecutor, tasks: list, done, crashed: bool = False) -> list:
    """Run ``tasks`` in ``pool``, handing each outcome to ``done``. A
    worker that dies (a plug-in's segfault) breaks the pool and every task still in it:
    those are returned, to be run again each alone; run alone (``crashed``), the task
    whose worker dies is the one that killed it, and its outcome says so."""
    left = []
    handed = conditions()  # the bench's own, read once: every task runs under them
    futures = {pool.submit(under, handed, fn, *args): (fn, args) for fn, args in tasks}
    for fut in as_completed(futures):
        fn, args = futures[fut]
        try:
            r, f = fut.result()
        except BrokenProcessPool as exc:
            if not crashed:
                left.append((fn, args))
                continue
            r, f = _lost(fn, args, f"its worker process died ({type(exc).__name__}: a crash, "
                                   "e.g. SIGSEGV)")  # fmt: skip
        done(fn, args, r, f)
    return left


def _lost(fn, args, reason: str) -> tuple[list, list]:
    """The outcome of a task its workers could not finish: a search chain's outcomes say
    why; a fixed run's loss ends the bench in one line."""
    if fn is not search_task:
        raise SolverError(f"{_task_name(fn, args)}: {reason}")
    case, solver_name, options, targets = args[:4]
    return [], not_searched(case, solver_name, options, targets, reason, args[7])


def _merge(rows: list[dict]) -> pd.DataFrame:
    """One row per run identity, with the union of the tags of every task that used it."""
    by_key: dict[str, dict] = {}
    for row in rows:
        if row["key"] in by_key:
            first = by_key[row["key"]]
            first["tags"] = " ".join(sorted(set(first["tags"].split()) | set(row["tags"].split())))
            first["measured"] = first["measured"] or row["measured"]
        else:
            by_key[row["key"]] = dict(row)
    return _ordered(pd.DataFrame(list(by_key.values())))


def _ordered(frame: pd.DataFrame) -> pd.DataFrame:
    """Rows in a fixed order (case, solver, options, grid, step), whatever order they
    finished in, so an unchanged bench writes an unchanged table."""
    if frame.empty:
        return frame
    grid = frame["grid"].map(lambda g: tuple(int(x) for x in str(g).split(",")))
    order = sorted(range(len(frame)), key=lambda i: (
        frame["case"].iat[i], frame["solver"].iat[i], frame["options"].iat[i], grid.iat[i],
        -frame["dt"].iat[i]))  # fmt: skip
    return frame.iloc[order].reset_index(drop=True)


def still_valid(frame: pd.DataFrame) -> pd.Series:
    """Which stored rows still describe the current code, case values and reference."""
    ok, handed = [], conditions()
    for row in frame.itertuples():
        try:
            case = bench_case(row.case_source)
            run = Run(case.label, row.solver, row.grid, float(row.dt),
                      options_from_text(row.options))
            ok.append(run_key(case, run, handed.key(row.solver)) == row.key
                      and row.error_key == error_key(case))  # fmt: skip
        except (SolverError, ValueError, OSError):
            ok.append(False)
    return pd.Series(ok, index=frame.index, dtype=bool)


def select(cases: list[str] | None, solvers: list[str] | None):
    """The cases and solver names taking part (default: the built-in matrix)."""
    from qrbench.cases import BUILTIN

    chosen = [bench_case(c) for c in (cases or BUILTIN)]
    names = list(dict.fromkeys(solvers or registry.builtin_names()))
    for name in names:
        registry.get(name)  # an unknown name is a one-line error here
    return chosen, names


def bench_folder(out: Path) -> Path:
    """The bench's folder, resolved once (a link to it replaced during the bench changes
    nothing); refused in one line when it is a file, or holds a table of another writer."""
    out = Path(out).resolve()
    if out.exists() and not out.is_dir():
        raise SolverError(f"--out: {out} is a file; a bench writes a folder")
    if out.is_dir() and not (out / "rows").is_dir():
        foreign = [n for n in store.BENCH_TABLES if (out / n).exists()]
        if foreign:
            raise SolverError(f"--out: {out / foreign[0]} was not written by a bench (the "
                              "folder has no rows/); choose another folder")  # fmt: skip
    return out


@dataclass(frozen=True)
class BenchPlan:
    """What a bench will do in its folder ``out``: the cases and solvers taking part, and
    the tasks (search chains and fixed runs, each ``(function, args)``) that measure them.
    Rows of a file older than ``fresh_after`` (a time stamp, for ``--refresh``) are measured
    again."""

    out: Path
    cases: list[BenchCase]
    solvers: list[str]
    tasks: list[tuple[Callable, tuple]]
    quick: bool
    fresh_after: float


def plan(out: Path, chosen: list[BenchCase], names: list[str], quick: bool = False,
         targets: tuple[float, ...] | None = None, max_run_s: float | None = None,
         fresh_after: float = 0.0, metrics: tuple[str, ...] = ()) -> BenchPlan:  # fmt: skip
    """The tasks of the selected matrix: a search chain per case, solver, option setting
    and quantity whose error it meets (``references.METRICS``: the matrix's and
    ``metrics``) (``targets`` and ``max_run_s`` override the settings of ``matrix.toml``),
    and the matrix's fixed runs of these cases and solvers. Where any search is for a
    load's error, every run of the bench makes its loads (``BenchCase.judges_loads``)."""
    specs = {}
    for name in names:
        spec = search_spec(name, quick)
        specs[name] = SearchSpec(targets if targets is not None else spec.targets,
                                 max_run_s or spec.max_run_s,
                                 tuple(m for m in METRICS if m in spec.metrics + metrics))
    if any(m != "tip" for spec in specs.values() if spec.targets for m in spec.metrics):
        chosen = [dataclasses.replace(c, judges_loads=True) for c in chosen]
    labels = {c.label: c for c in chosen}
    tasks: list[tuple[Callable, tuple]] = []
    for case in chosen:
        for name, spec in specs.items():
            if spec.targets:
                for opts, metric in itertools.product(option_axes(name), spec.metrics):
                    tasks.append((search_task, (case, name, opts, spec.targets,
                                                spec.max_run_s, out, fresh_after, metric)))
    for run in fixed_runs(quick):
        if run.case in labels and run.solver in names:
            tasks.append((fixed_task, (labels[run.case], run, out, fresh_after)))
    if not tasks:  # a bench of nothing would write empty tables over nothing measured
        matrix_name = "the quick matrix" if quick else "the matrix"
        raise SolverError(f"nothing to run: {matrix_name} has no search target and no fixed "
                          f"run for {', '.join(names)} on {', '.join(labels)} (matrix.toml); "
                          "give --targets" + (", or leave out --quick" if quick else ""))
    return BenchPlan(out, chosen, names, tasks, quick, fresh_after)


def execute(bench: BenchPlan, lock_fd: int, workers: int,
            scheduler: str | None = None) -> tuple[list[dict], list[dict]]:  # fmt: skip
    """Each case's reference, then the plan's tasks, in this machine's pool of ``workers``
    processes or on the Dask cluster at ``scheduler``; the rows and search outcomes."""
    rows: list[dict] = []
    found: list[dict] = []
    progress = Progress(len(bench.tasks), f"bench {bench.out}", unit="task")

    def done(fn, args, r, f) -> None:
        rows.extend(r)
        found.extend(f)
        progress.update(f"{_task_name(fn, args)} ({len(rows)} rows)")

    if scheduler:
        _on_cluster(scheduler, bench, done, progress.restart)
    else:
        with stopped_on_interrupt(pool_of(workers, lock_fd)) as pool:
            for case in bench.cases:
                reference(case, bench.out, bench.fresh_after, pool)
            progress.restart()  # the tasks' time to go, not the references'
            left = _in_pool(pool, bench.tasks, done)
        for task in left:  # a worker died and broke the pool: each of its tasks alone
            with stopped_on_interrupt(pool_of(1, lock_fd)) as alone:
                _in_pool(alone, [task], done, crashed=True)
    progress.close()
    return rows, found


def persist(bench: BenchPlan, rows: list[dict], found: list[dict]) -> dict:
    """The bench's rows merged by identity with the folder's earlier rows that still hold,
    written with the search outcomes, manifest, history and references; an older report
    page of qrbench's removed. Returns the results and search frames and the counts."""
    out, chosen, names = bench.out, bench.cases, bench.solvers
    frame = _merge(rows)
    counts = {"measured": int(frame["measured"].sum()), "runs": len(frame)}
    frame = _with_previous(out, frame.drop(columns="measured"), chosen, names)
    store.write_table(frame, out, "results")
    searched = _searched_with_previous(out, pd.DataFrame(found), frame, chosen, names)
    store.write_table(searched, out, "search")
    store.write_manifest(out, frame, searched)
    store.append_history(out, frame, commit()["label"])
    # the rows kept from earlier benches of other cases keep the references they were
    # measured against (a bench of S1 alone once dropped S0's and L0's from the report)
    cases = set(frame["case"])
    kept = {label: v for label, v in store.read_references(out).items() if label in cases}
    meta = {**kept, **{c.label: {"err": reference(c, out)["err"], "sample_dt": c.sample_dt,
                                 "settings": [r.setting for r in c.reference],
                                 "file": reference_path(c, out).name} for c in chosen}}
    text = json.dumps(meta, indent=1)
    atomic_write(out / "references.json", lambda tmp: tmp.write_text(text))
    # a report from before shows the tables these replaced (``qrbench bench`` builds the
    # new one unless told not to; ``qrbench report`` does on request)
    page = out / "index.html"
    if page.is_file() and written_by_qrbench(page):  # a user's own page stays
        page.unlink()
    return {"frame": frame, "search": searched, "out": out, **counts}


def run_bench(out: Path, cases: list[str] | None = None, solvers: list[str] | None = None,
              quick: bool = False, workers: int | None = None, refresh: bool = False,
              wait: bool = True, targets: tuple[float, ...] | None = None,
              max_run_s: float | None = None, scheduler: str | None = None,
              then: Callable[[BenchPlan, int, int], object] | None = None,
              metrics: tuple[str, ...] = ()) -> dict:  # fmt: skip
    """Plan, execute and persist the selected matrix in ``out``, holding the folder's lock
    throughout; returns ``persist``'s results. ``scheduler`` (or DASK_SCHEDULER_ADDRESS):
    the tasks run on that Dask cluster's workers instead of this machine's processes.
    ``then(plan, workers, lock_fd)``, when given, runs last under the same lock (the API
    adds the studies of a full bench so)."""
    conditions()  # a malformed QRBENCH_RUN_LIMIT_S or QRBENCH_SLOWDOWN: one line, before any work
    chosen, names = select(cases, solvers)
    fresh_after = time.time() if refresh else 0.0
    out = bench_folder(out)
    bench = plan(out, chosen, names, quick, targets, max_run_s, fresh_after,
                 metrics)  # before any file
    with store.exclusive(out, wait) as lock_fd:
        # what the bench will read and extend at its end is read now: a damaged file is
        # named before any work, not after (DamagedFile)
        store.load_results(out)
        store.load_search(out)
        store.read_results(out / "history.parquet")
        store.read_references(out)
        workers = workers or len(usable_cores())
        rows, found = execute(bench, lock_fd, workers, scheduler_address(scheduler))
        done = persist(bench, rows, found)
        if then is not None:
            then(bench, workers, lock_fd)
    return done


def _on_cluster(scheduler: str, bench: BenchPlan, done, begin) -> None:
    """The references, then (``begin()`` called) the tasks on a Dask cluster; a task the
    cluster lost (its workers kept dying) is a search outcome saying so, like a crash in
    the local pool."""
    from qrbench.execution.bench_cluster import cluster_pool, in_cluster

    def failed(fn, args, reason: str) -> None:
        done(fn, args, *_lost(fn, args, f"the cluster lost the task ({reason})"))

    solvers = tuple(sorted({args[1] if fn is search_task else args[1].solver
                            for fn, args in bench.tasks}))  # fmt: skip
    with cluster_pool(scheduler, solvers) as pool:
        for case in bench.cases:
            reference(case, bench.out, bench.fresh_after, pool)
        begin()
        in_cluster(pool, bench.tasks, done, failed)


def _ran(chosen, names) -> set[tuple[str, str]]:
    return {(c.label, n) for c in chosen for n in names}


def _others(frame: pd.DataFrame, ran) -> pd.Series:
    return pd.Series([(c, s) not in ran for c, s in zip(frame["case"], frame["solver"],
                                                          strict=True)], index=frame.index)


def _searched_with_previous(out: Path, found: pd.DataFrame, frame: pd.DataFrame, chosen,
                            names) -> pd.DataFrame:  # fmt: skip
    """This bench's search outcomes, plus earlier ones of pairs whose rows were kept."""
    old = store.load_search(out)
    if old.empty:
        return found
    kept = set(zip(frame["case"], frame["solver"], strict=True))
    old = old[_others(old, _ran(chosen, names))]
    old = old[[(c, s) in kept for c, s in zip(old["case"], old["solver"], strict=True)]]
    return pd.concat([old, found], ignore_index=True) if not old.empty else found


def _with_previous(out: Path, frame: pd.DataFrame, chosen, names) -> pd.DataFrame:
    """This bench's rows, plus the folder's earlier rows of the (case, solver) pairs this
    bench did not run, where they are still valid."""
    old = store.load_results(out)
    if old.empty or "case_source" not in old:
        return frame
    keep = old[_others(old, _ran(chosen, names))]
    if keep.empty:
        return frame
    keep = keep[still_valid(keep)]
    return _ordered(pd.concat([keep, frame], ignore_index=True)) if not keep.empty else frame
