"""The benchmark harness: fixed runs and cost-frontier searches, each run timed after
compilation, its error measured against a converged reference, its predicted and observed
stability recorded, one row per run in a pandas DataFrame.

A run's row is stored under its identity digest (``run_key``: the case's values, the
solver's code, grid, step, resolved options, revolutions, sampling, the measuring
environment and this timing protocol), so an interrupted bench resumes and an unchanged
run is not measured again, while any change to what determines it measures it anew. Errors
are taken against the case's reference, itself keyed by the case's values and the FEM's
code; a row measured against another reference has its errors recomputed from its stored
history. One bench writes a folder at a time (``store.exclusive``).

Timing is process CPU time of the solve alone, repeated until the minimum is stable (at least
3 repeats and 0.5 s in all, at most 15); work-precision figures use the minimum. Runs go to
worker processes, one per core by default, each pinned to its own core.
"""

from __future__ import annotations

import fcntl
import inspect
import itertools
import json
import math
import multiprocessing as mp
import os
import resource
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pandas as pd

from . import store
from .core import base
from .core.base import SolverError
from .core.progress import Progress
from .core.signal import relative_errors
from .identity import code_digest, commit, digest, env_digest, provenance
from .io import atomic_write
from .matrix import (
    DIVISORS,
    REVOLUTIONS,
    BenchCase,
    Run,
    SearchSpec,
    bench_case,
    default_solvers,
    fixed_runs,
    normal_options,
    options_from_text,
    search_spec,
)
from .search import FrontierSearch, Point

MIN_REPEATS, MAX_REPEATS, MIN_TOTAL_S = 3, 15, 0.5
# observed stable: ran to the end without growing past this multiple of the reference's peak
GROWTH = 1.5
# no error below this multiple of the reference's estimated error is claimed
FLOOR = 10.0


def _timed_solves(solver, mech, grid, dt, t_end, sample_dt):
    """The solution and the CPU times of repeated solves (the timing protocol)."""
    sol = solver.solve(mech, grid, dt, t_end, sample_dt=sample_dt)
    compile_s = sol.compile_s
    cpu = [sol.cpu_s]
    slow = int(os.environ.get("QRBENCH_SLOWDOWN", "1"))
    while len(cpu) < MIN_REPEATS or (sum(cpu) < MIN_TOTAL_S and len(cpu) < MAX_REPEATS):
        sol = solver.solve(mech, grid, dt, t_end, sample_dt=sample_dt)
        spent = sol.cpu_s
        for _ in range(slow - 1):  # an injected slowdown counts in the timing it slows
            spent += solver.solve(mech, grid, dt, t_end, sample_dt=sample_dt).cpu_s
        cpu.append(spent)
    return sol, cpu, compile_s


def _reset_peak_rss() -> None:
    """Start a run's peak resident memory afresh (Linux: VmHWM; elsewhere a no-op)."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        pass


def _peak_rss_mb() -> float:
    """Peak resident memory since the last reset [MB] (the process's lifetime peak where
    the kernel cannot reset it)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


METRIC = digest(inspect.getsource(relative_errors), GROWTH, FLOOR)

_SOLVERS: dict[tuple, base.Solver] = {}  # one instance per process: tables and warm-up reused


def solver_for(name: str, options: tuple[tuple[str, str], ...],
               builtin: bool = False) -> base.Solver:
    key = (name, options, builtin)
    if key not in _SOLVERS:
        _SOLVERS[key] = base.get(name, builtin)(**dict(options))
    return _SOLVERS[key]


def run_key(case: BenchCase, run: Run) -> str:
    """The identity digest of a run's row: everything that determines it."""
    solver = solver_for(run.solver, run.options)
    return digest({"case": case.digest, "solver": run.solver, "code": code_digest(run.solver),
                   "grid": solver.grid_str(solver.parse_grid(run.grid)), "dt": f"{run.dt:.12g}",
                   "options": normal_options(solver.opts), "revolutions": REVOLUTIONS,
                   "sample_dt": case.sample_dt, "env": env_digest(), "protocol": PROTOCOL})


# ---- references -------------------------------------------------------------------------
def reference_key(case: BenchCase) -> str:
    return digest(case.digest, code_digest("fem", builtin=True),
                  [r.setting for r in case.reference], case.sample_dt, REVOLUTIONS,
                  env_digest())  # fmt: skip


def error_key(case: BenchCase) -> str:
    """What a row's errors depend on: the reference and the error metric."""
    return digest(reference_key(case), METRIC)


def _reference_path(case: BenchCase, out: Path) -> Path:
    return out / "cache" / f"reference_{case.label}_{reference_key(case)}.npz"


def _reference_level(case: BenchCase, run: Run) -> tuple[np.ndarray, np.ndarray]:
    solver = solver_for(run.solver, run.options, builtin=True)  # never a plug-in's namesake
    sol = solver.solve(case.mech, run.grid, run.dt, case.t_end, sample_dt=case.sample_dt)
    return sol.t, sol.v_tip


_REFERENCES: dict[str, dict] = {}


def reference(case: BenchCase, out: Path, fresh_after: float = 0.0, pool=None) -> dict:
    """The case's reference history and its estimated error, cached under ``out/cache``."""
    path = _reference_path(case, out)
    cached = _REFERENCES.get(str(path))
    if cached is not None and cached["made"] >= fresh_after:
        return cached
    data = store.load_npz(path)
    if data is None or float(data["made"]) < fresh_after:
        if pool is None:
            levels = [_reference_level(case, r) for r in case.reference]
        else:
            levels = list(pool.map(_reference_level, [case] * 2, case.reference))
        (tc, vc), (t, v) = levels
        err = relative_errors(tc, vc, t, v)[0]
        data = {"t": t, "v": v, "err": np.float64(err), "made": np.float64(time.time())}
        store.save_npz(path, **data)
    ref = {"t": data["t"], "v": data["v"], "err": float(data["err"]), "made": float(data["made"]),
           "error_key": error_key(case), "peak": float(np.max(np.abs(data["v"])))}  # fmt: skip
    _REFERENCES[str(path)] = ref
    return ref


# ---- one run ----------------------------------------------------------------------------
def judge(t: np.ndarray, v: np.ndarray, completed: bool, ref: dict) -> dict:
    """Errors and observed stability of a history against the reference."""
    err_max = err_rms = math.nan
    if completed and t.size:
        err_max, err_rms = relative_errors(t, v, ref["t"], ref["v"])
    peak = float(np.max(np.abs(v))) if v.size else 0.0
    return {"err_max_rel": err_max, "err_rms_rel": err_rms, "ref_err": ref["err"],
            "err_claim": max(err_max, FLOOR * ref["err"]) if completed else math.nan,
            "observed_stable": bool(completed and peak <= GROWTH * ref["peak"]),
            "max_abs_v_tip": peak, "error_key": ref["error_key"]}  # fmt: skip


# wall-clock seconds a run (a stability verdict; a row's solves and repeats; a sweep point) may
# take before it fails (``within_limit``); QRBENCH_RUN_LIMIT_S sets another
RUN_LIMIT_S = 600.0


def within_limit(fn, *args, **kwargs):
    """``fn(*args, **kwargs)`` in a thread of its own, TimeoutError after RUN_LIMIT_S
    (QRBENCH_RUN_LIMIT_S) of wall time: a run that never returns (a plug-in's solve that
    sleeps or waits forever) fails instead of holding the bench or the sweep. A thread,
    not a signal: Dask runs sweep points in worker threads, where no signal reaches; the
    stuck thread is left behind and ends with its process."""
    import threading

    limit = float(os.environ.get("QRBENCH_RUN_LIMIT_S", RUN_LIMIT_S))
    box: dict = {}

    def target() -> None:
        try:
            box["value"] = fn(*args, **kwargs)
        except BaseException as exc:  # noqa: BLE001 - handed to the caller's thread
            box["error"] = exc

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(limit)
    if thread.is_alive():
        raise TimeoutError(f"the run took more than {limit:g} s of wall time (the per-run "
                           "limit, QRBENCH_RUN_LIMIT_S)")  # fmt: skip
    if "error" in box:
        raise box["error"]
    return box["value"]


def _failure(exc: Exception) -> str:
    """A run's failure as its row's reason: a solver's refusal as it said it; anything else
    (a plug-in's bug, a broken promise of the interface) with its type, as the sweep does."""
    return str(exc) if isinstance(exc, SolverError) else f"{type(exc).__name__}: {exc}"


def measure(case: BenchCase, run: Run, key: str, out: Path, ref: dict) -> dict:
    """One row: predicted and observed stability, CPU times over repeats, errors. A run
    that cannot be made (the solver refuses, or raises anything) is a failed row."""
    solver = solver_for(run.solver, run.options)
    grid = solver.parse_grid(run.grid)
    mech = case.mech
    row = {"key": key, "run": run.setting, "case": case.label, "case_digest": case.digest,
           "case_source": case.source, "solver": run.solver,
           "code_digest": code_digest(run.solver), "grid": solver.grid_str(grid), "dt": run.dt,
           "divisor": round(case.sample_dt / run.dt), "sample_dt": case.sample_dt,
           "revolutions": REVOLUTIONS, "options": run.options_text, "units": mech.units,
           "length_unit": mech.length_unit, "measured_at": time.time(),
           **provenance()}  # fmt: skip
    _reset_peak_rss()
    try:
        verdict = within_limit(solver.stability, mech, grid, run.dt)
        row.update({"predicted_stable": verdict.stable,
                    **{f"crit_{k}": v for k, v in verdict.criteria.items()},
                    **{f"check_{k}": v for k, v in verdict.checks.items()}})  # fmt: skip
        sol, cpu, compile_s = within_limit(_timed_solves, solver, mech, grid, run.dt,
                                           case.t_end, case.sample_dt)  # fmt: skip
    except Exception as exc:  # noqa: BLE001 - the solver cannot run this case: a result too
        row.update(status="failed", reason=_failure(exc), steps=0, cpu_s_min=math.nan,
                   observed_stable=False, err_max_rel=math.nan, err_claim=math.nan,
                   history="")  # fmt: skip
        row.setdefault("predicted_stable", False)
        return row
    hist = store.history_path(out, key)
    t, v = sol.t, sol.v_tip
    if not sol.completed:  # drawn, not compared: a dense history up to the divergence
        dense = solver.solve(mech, grid, run.dt, min(case.t_end, 1.2 * sol.t_diverged),
                             samples=1001)  # fmt: skip
        t, v = dense.t, dense.v_tip
    store.save_npz(hist, t=t, v=v, completed=np.bool_(sol.completed))
    row.update({
        "steps": sol.steps, "status": sol.status, "reason": "" if sol.completed else
        f"diverged at t = {sol.t_diverged:.6g} s", "t_diverged": sol.t_diverged,
        "cpu_s_min": min(cpu), "cpu_s_median": float(np.median(cpu)), "cpu_s_max": max(cpu),
        "repeats": len(cpu), "compile_s": compile_s, "setup_s": sol.setup_s,
        "peak_rss_mb": _peak_rss_mb(),
        "history": str(hist.relative_to(out)), "beyond_model_range": sol.beyond_model_range,
        **judge(sol.t, sol.v_tip, sol.completed, ref)})  # fmt: skip
    return row


# what a row's measurement depends on besides the run: the timing and recording protocol
PROTOCOL = digest(inspect.getsource(_timed_solves), inspect.getsource(measure), MIN_REPEATS,
                  MAX_REPEATS, MIN_TOTAL_S)  # fmt: skip


@contextmanager
def _claim(out: Path, key: str):
    """Hold a per-run lock, so two workers needing one run measure it once."""
    path = out / "rows" / f".{key}.lock"
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def evaluate(case: BenchCase, run: Run, out: Path, fresh_after: float = 0.0) -> dict:
    """The run's row, from the store when its identity matches, else measured (and
    stored); with its errors against the current reference. ``row["measured"]`` says
    whether this call measured it."""
    ref = reference(case, out)
    key = run_key(case, run)
    with _claim(out, key):
        row = store.load_row(out, key)
        if row is not None and row.get("measured_at", 0.0) < fresh_after:
            row = None
        if row is not None and row.get("error_key") != ref["error_key"] and row["history"]:
            path = store.inside(out, row["history"])
            hist = store.load_npz(path) if path is not None else None
            if hist is None:
                row = None  # the history is gone or damaged: measure again
            else:
                row.update(judge(hist["t"], hist["v"], bool(hist["completed"]), ref))
                store.save_row(out, row)
        measured = row is None
        if measured:
            row = measure(case, run, key, out, ref)
            store.save_row(out, row)
    row["tags"] = " ".join(run.tags)
    row["measured"] = measured
    return row


# ---- the search -------------------------------------------------------------------------
def _first_index(solver: base.Solver, case: BenchCase):
    def first(grid) -> int | None:
        try:
            verdict = solver.stability(case.mech, grid, case.sample_dt)
        except Exception:  # noqa: BLE001 - the run at the largest step records why
            return 0
        if verdict.dt_max <= 0.0:
            return None
        need = case.sample_dt / verdict.dt_max  # d must exceed this (criteria are strict)
        return int(np.searchsorted(DIVISORS, need, side="right"))

    return first


def make_search(case: BenchCase, solver_name: str, options, out: Path, max_run_s: float,
                fresh_after: float = 0.0, rows: list | None = None) -> FrontierSearch:  # fmt: skip
    """A frontier search of real runs; each evaluated row is appended to ``rows``."""
    solver = solver_for(solver_name, options)
    grids = solver.search_grids(case.mech)

    def evaluate_point(grid, d: int) -> Point:
        run = Run(case.label, solver_name, solver.grid_str(grid), case.sample_dt / d, options,
                  ("search",))  # fmt: skip
        row = evaluate(case, run, out, fresh_after)
        if rows is not None:
            rows.append(row)
        err = row["err_claim"] if row["status"] == "completed" else math.inf
        return Point(err=err, cost=row["cpu_s_min"], steps=int(row["steps"]))

    def steps(d: int) -> int:
        return max(1, round(case.t_end * d / case.sample_dt))

    return FrontierSearch(grids, DIVISORS, _first_index(solver, case), evaluate_point, steps,
                          max_run_s)  # fmt: skip


def option_axes(solver_name: str) -> list[tuple[tuple[str, str], ...]]:
    """Every combination of the solver's searched options (one: the defaults)."""
    cls = base.get(solver_name)
    names = sorted(cls.search_options)
    out = []
    for combo in itertools.product(*(cls.search_options[n] for n in names)):
        # values equal to the default are left out, so the run is named as without the axis
        chosen = {n: v for n, v in zip(names, combo, strict=True) if v != cls.options.get(n)}
        out.append(normal_options(chosen))
    return out


def search_task(case: BenchCase, solver_name: str, options, targets, max_run_s: float,
                out: Path, fresh_after: float) -> tuple[list[dict], list[dict]]:  # fmt: skip
    """One search chain: every evaluated row, and per target what was found."""
    rows: list[dict] = []
    found = []
    try:
        fs = make_search(case, solver_name, options, out, max_run_s, fresh_after, rows)
    except Exception as exc:  # noqa: BLE001 - a plug-in's search hooks may fail: recorded
        return rows, _not_searched(case, solver_name, options, targets, _failure(exc))
    for target in targets:
        best = fs.cheapest(target)
        grids = sorted({g for g, _ in fs.memo}, key=fs.grids.index)
        divs = [int(DIVISORS[i]) for _, i in fs.memo]
        found.append({
            "case": case.label, "solver": solver_name, "options": ",".join(
                f"{k}={v}" for k, v in options), "target": target,
            "found": best is not None,
            "grid": base.Solver.grid_str(best.grid) if best else "",
            "dt": case.sample_dt / DIVISORS[best.index] if best else math.nan,
            "cpu_s_min": best.point.cost if best else math.nan,
            "err_claim": best.point.err if best else math.nan,
            "points": len(fs.memo), "ladder": " ".join(base.Solver.grid_str(g) for g in fs.grids),
            "grids_evaluated": f"{base.Solver.grid_str(grids[0])} .. "
                               f"{base.Solver.grid_str(grids[-1])}" if grids else "",
            "dt_range": f"{case.sample_dt / max(divs):.3g} .. {case.sample_dt / min(divs):.3g}"
                        if divs else "",
            "sample_dt": case.sample_dt, "max_run_s": max_run_s})  # fmt: skip
    return rows, found


def _not_searched(case: BenchCase, solver_name: str, options, targets,
                  reason: str) -> list[dict]:  # fmt: skip
    """The search outcomes of a chain that could not search, with the reason."""
    return [{"case": case.label, "solver": solver_name, "target": target,
             "options": ",".join(f"{k}={v}" for k, v in options), "found": False,
             "reason": reason} for target in targets]  # fmt: skip


def _task_name(fn, args) -> str:
    if fn is search_task:
        return f"search {args[0].label} {args[1]}" + "".join(f" {k}={v}" for k, v in args[2])
    return args[1].setting


@contextmanager
def _stopped_on_interrupt(pool: ProcessPoolExecutor):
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


def _in_pool(pool: ProcessPoolExecutor, tasks: list, done, crashed: bool = False) -> list:
    """Run ``tasks`` in ``pool``, handing each outcome to ``done``. A
    worker that dies (a plug-in's segfault) breaks the pool and every task still in it:
    those are returned, to be run again each alone; run alone (``crashed``), the task
    whose worker dies is the one that killed it, and its outcome says so."""
    left = []
    futures = {pool.submit(fn, *args): (fn, args) for fn, args in tasks}
    for fut in as_completed(futures):
        fn, args = futures[fut]
        try:
            r, f = fut.result()
        except BrokenProcessPool as exc:
            if not crashed:
                left.append((fn, args))
                continue
            if fn is not search_task:
                raise SolverError(f"{_task_name(fn, args)}: its worker died ({exc})") from None
            reason = f"its worker process died ({type(exc).__name__}: a crash, e.g. SIGSEGV)"
            r, f = [], _not_searched(*args[:4], reason)
        done(fn, args, r, f)
    return left


def fixed_task(case: BenchCase, run: Run, out: Path, fresh_after: float):
    return [evaluate(case, run, out, fresh_after)], []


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


def _pin(cores, lock_fd, parent: int) -> None:
    """Worker initializer: die with the bench; take one core for this process alone, and
    one BLAS thread (the pool the fork inherits has a thread per core of the machine;
    pinned to one core, they spin against each other: a scipy-mol run whose Radau
    factorizes 110 x 110 matrices took 73 s of CPU instead of 0.6 s); drop the folder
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
    ok = []
    for row in frame.itertuples():
        try:
            case = bench_case(row.case_source)
            run = Run(case.label, row.solver, row.grid, float(row.dt),
                      options_from_text(row.options))
            ok.append(run_key(case, run) == row.key and row.error_key == error_key(case))
        except (SolverError, ValueError, OSError):
            ok.append(False)
    return pd.Series(ok, index=frame.index, dtype=bool)


def select(cases: list[str] | None, solvers: list[str] | None):
    """The cases and solver names taking part (default: the built-in matrix)."""
    from .cases import BUILTIN

    chosen = [bench_case(c) for c in (cases or BUILTIN)]
    names = list(dict.fromkeys(solvers or default_solvers()))
    for name in names:
        base.get(name)  # an unknown name is a one-line error here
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


def run_bench(out: Path, cases: list[str] | None = None, solvers: list[str] | None = None,
              quick: bool = False, workers: int | None = None, refresh: bool = False,
              wait: bool = True, studies: bool | None = None,
              targets: tuple[float, ...] | None = None,
              max_run_s: float | None = None) -> dict:  # fmt: skip
    """Run the selected matrix into ``out``; returns the results frame and counts.
    ``targets`` and ``max_run_s`` override the search settings of ``matrix.toml``."""
    chosen, names = select(cases, solvers)
    labels = {c.label: c for c in chosen}
    fresh_after = time.time() if refresh else 0.0
    out = bench_folder(out)
    with store.exclusive(out, wait) as lock_fd:
        # what the bench will read and extend at its end is read now: a damaged file is
        # named before any work, not after (DamagedFile)
        store.load_results(out)
        store.load_search(out)
        store.read_results(out / "history.parquet")
        available = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else [0]
        workers = workers or len(available)
        ctx = mp.get_context("fork")

        def pool_of(count: int) -> ProcessPoolExecutor:
            cores = ctx.Queue()
            for i in range(count):
                cores.put(available[i % len(available)])
            return ProcessPoolExecutor(count, mp_context=ctx, initializer=_pin,
                                       initargs=(cores, lock_fd, os.getpid()))  # fmt: skip

        tasks = []
        for case in chosen:
            for name in names:
                spec = search_spec(name, quick)
                spec = SearchSpec(targets if targets is not None else spec.targets,
                                  max_run_s or spec.max_run_s)  # fmt: skip
                if spec.targets:
                    for opts in option_axes(name):
                        tasks.append((search_task, (case, name, opts, spec.targets,
                                                    spec.max_run_s, out, fresh_after)))  # fmt: skip
        for run in fixed_runs(quick):
            if run.case in labels and run.solver in names:
                tasks.append((fixed_task, (labels[run.case], run, out, fresh_after)))
        rows: list[dict] = []
        found: list[dict] = []
        progress = Progress(len(tasks), f"bench {out}", unit="task")

        def done(fn, args, r, f) -> None:
            rows.extend(r)
            found.extend(f)
            progress.update(f"{_task_name(fn, args)} ({len(rows)} rows)")

        with _stopped_on_interrupt(pool_of(workers)) as pool:
            for case in chosen:
                reference(case, out, fresh_after, pool)
            left = _in_pool(pool, tasks, done)
        for task in left:  # a worker died and broke the pool: each of its tasks alone
            with _stopped_on_interrupt(pool_of(1)) as alone:
                _in_pool(alone, [task], done, crashed=True)
        progress.close()
        frame = _merge(rows)
        counts = {"measured": int(frame["measured"].sum()), "runs": len(frame)}
        frame = _with_previous(out, frame.drop(columns="measured"), chosen, names)
        store.write_table(frame, out, "results")
        searched = _searched_with_previous(out, pd.DataFrame(found), frame, chosen, names)
        store.write_table(searched, out, "search")
        store.write_manifest(out, frame, searched)
        store.append_history(out, frame, commit()["label"])
        meta = {c.label: {"err": reference(c, out)["err"], "sample_dt": c.sample_dt,
                          "settings": [r.setting for r in c.reference],
                          "file": _reference_path(c, out).name} for c in chosen}
        text = json.dumps(meta, indent=1)
        atomic_write(out / "references.json", lambda tmp: tmp.write_text(text))
        if studies if studies is not None else (cases is None and solvers is None):
            from .sweep import studies as floquet_studies

            floquet_studies(out, quick, fresh_after)
    return {"frame": frame, "search": searched, "out": out, **counts}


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


SCAN_MARGIN = 1.25  # the scan also covers runs predicted a little dearer (timing noise)


def dense_scan(out: Path, case_name: str, solver_name: str, target: float,
               max_run_s: float) -> dict:  # fmt: skip
    """The frontier search's cheapest run at ``target`` against a dense scan of the same
    region: every grid of the ladder x every candidate step predicted to cost less than
    ``SCAN_MARGIN`` times the search's answer (rows are shared with ``bench`` through the
    folder's store)."""
    case = bench_case(case_name)
    base.get(solver_name)
    lines, ratios = [], []
    with store.exclusive(out):
        reference(case, out)
        for opts in option_axes(solver_name):
            fs = make_search(case, solver_name, opts, out, max_run_s)
            found = fs.cheapest(target)
            name = f"{case.label} {solver_name}" + "".join(f" {k}={v}" for k, v in opts)
            if found is None:
                lines.append(f"{name}: target {target:g} not reached within {max_run_s:g} s "
                             "per run; nothing to scan")  # fmt: skip
                continue
            searched = len(fs.memo)
            bound = SCAN_MARGIN * found.point.cost
            best = fs.scan(target, bound) or found  # the answer itself may fall outside
            ratio = found.point.cost / best.point.cost
            ratios.append(ratio)
            grids = sorted({g for g, _ in fs.memo}, key=fs.grids.index)
            dts = sorted(case.sample_dt / DIVISORS[i] for _, i in fs.memo)

            def what(f) -> str:
                return (f"{base.Solver.grid_str(f.grid)} @ {case.sample_dt / DIVISORS[f.index]:.4g}"
                        f" s, {f.point.cost * 1e3:.3g} ms, error {f.point.err:.2e}")

            lines.append(
                f"{name}, target {target:g}: search {what(found)} ({searched} runs); dense scan "
                f"of {len(fs.memo)} runs (grids {base.Solver.grid_str(grids[0])} .. "
                f"{base.Solver.grid_str(grids[-1])}, dt {dts[0]:.3g} .. {dts[-1]:.3g} s, every "
                f"run predicted under {bound * 1e3:.3g} ms): {what(best)}; "
                f"search / scan = {ratio:.2f}")  # fmt: skip
    return {"text": "\n".join(lines), "ratios": ratios}
