"""The benchmark harness: every run of the matrix timed after compilation, its error measured
against a converged reference, its predicted and observed stability recorded, one row per
run in a pandas DataFrame that is rewritten atomically after every finished run.

Timing is process CPU time of the solve alone, repeated until the minimum is stable (at least
3 repeats and 0.5 s in all, at most 15); work-precision figures use the minimum. Runs go to
worker processes, one per core by default, each pinned to its own core so that no two timing
runs share one. An interrupted job resumes: rows already written for this project version
are kept and not rerun.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing as mp
import os
import platform
import resource
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from importlib.metadata import version
from pathlib import Path

import numba
import numpy as np
import pandas as pd

from solvers import base
from solvers.signal import relative_errors

from .cases import case_path, load_case
from .io import atomic_write
from .matrix import REVOLUTIONS, SAMPLE_DT, Run, runs
from .sweep import studies

# two FEM levels per case: the finer is the reference, their difference its error estimate
REFERENCE = {
    "S0": (Run("S0", "fem", "12,9", 2e-6), Run("S0", "fem", "16,12", 1e-6)),
    "S1": (Run("S1", "fem", "12,9", 2e-6), Run("S1", "fem", "16,12", 1e-6)),
    "L0": (Run("L0", "fem", "9,12", 4e-7), Run("L0", "fem", "12,16", 2e-7)),
}
MIN_REPEATS, MAX_REPEATS, MIN_TOTAL_S = 3, 15, 0.5
# observed stable: ran to the end without growing past this multiple of the reference's peak
GROWTH = 1.5


def project_version() -> str:
    return version("qrbench")


def versions() -> dict:
    return {"version": project_version(), "numpy": np.__version__, "numba": numba.__version__,
            "python": platform.python_version()}  # fmt: skip


def _digest(*parts: str) -> str:
    return hashlib.sha256("|".join(parts).encode()).hexdigest()[:16]


def history_path(out: Path, run: Run) -> Path:
    return out / "histories" / f"{_digest(run.key)}.npz"


def save_npz(path: Path, **arrays) -> None:
    def write(tmp: Path) -> None:
        with tmp.open("wb") as fh:
            np.savez(fh, **arrays)

    atomic_write(path, write)


_SOLVERS: dict[tuple, base.Solver] = {}  # one instance per worker: tables and warm-up reused


def _solve(run: Run):
    mech = load_case(run.case)
    key = (run.solver, run.options)
    if key not in _SOLVERS:
        _SOLVERS[key] = base.get(run.solver)(**dict(run.options))
    solver = _SOLVERS[key]
    grid = solver.parse_grid(run.grid)
    sol = solver.solve(mech, grid, run.dt, REVOLUTIONS * mech.period,
                       sample_dt=SAMPLE_DT[run.case])  # fmt: skip
    return mech, solver, grid, sol


def reference(case: str, out: Path, refresh: bool = False) -> dict:
    """The case's reference history and its estimated error, cached under ``out/cache``
    keyed by the case file, the reference settings and the project version."""
    coarse, fine = REFERENCE[case]
    key = _digest(case_path(case).read_text(), coarse.key, fine.key, project_version())
    path = out / "cache" / f"reference_{case}_{key}.npz"
    if path.exists() and not refresh:
        data = np.load(path)
        return {"t": data["t"], "v": data["v"], "err": float(data["err"]), "key": key}
    _, _, _, a = _solve(coarse)
    _, _, _, b = _solve(fine)
    err = relative_errors(a.t, a.v_tip, b.t, b.v_tip)[0]
    save_npz(path, t=b.t, v=b.v_tip, err=err)
    return {"t": b.t, "v": b.v_tip, "err": err, "key": key}


def measure(run: Run, out: Path) -> dict:
    """One row: predicted and observed stability, CPU times over repeats, errors."""
    ref = reference(run.case, out)
    mech, solver, grid, sol = _solve(run)  # compiles (or loads the cache) once per worker
    compile_s = sol.compile_s
    cpu = [sol.cpu_s]
    slow = int(os.environ.get("QRBENCH_SLOWDOWN", "1"))
    while len(cpu) < MIN_REPEATS or (sum(cpu) < MIN_TOTAL_S and len(cpu) < MAX_REPEATS):
        sol = _solve(run)[3]
        for _ in range(slow - 1):  # injected slowdown, for testing the regression check
            sol = _solve(run)[3]
        cpu.append(sol.cpu_s)
    verdict = solver.stability(mech, grid, run.dt)
    err_max = err_rms = np.nan
    if sol.completed:
        err_max, err_rms = relative_errors(sol.t, sol.v_tip, ref["t"], ref["v"])
    peak = float(np.max(np.abs(sol.v_tip))) if sol.v_tip.size else 0.0
    hist = history_path(out, run)
    save_npz(hist, t=sol.t, v=sol.v_tip)
    row = {
        "key": run.key, "case": run.case, "solver": run.solver, "grid": run.grid, "dt": run.dt,
        "options": ",".join(f"{k}={v}" for k, v in run.options), "tag": run.tag,
        "units": mech.length_unit, "steps": sol.steps, "status": sol.status,
        "t_diverged": sol.t_diverged, "predicted_stable": verdict.stable,
        "observed_stable": bool(sol.completed and peak <= GROWTH * np.max(np.abs(ref["v"]))),
        "cpu_s_min": min(cpu),
        "cpu_s_median": float(np.median(cpu)), "cpu_s_max": max(cpu), "repeats": len(cpu),
        "compile_s": compile_s, "setup_s": sol.setup_s, "err_max_rel": err_max,
        "err_rms_rel": err_rms, "ref_err": ref["err"],
        "max_abs_v_tip": peak,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "history": str(hist.relative_to(out)),
        **{f"crit_{k}": v for k, v in verdict.criteria.items()},
        **{f"check_{k}": v for k, v in verdict.checks.items()},
        **versions(),
    }  # fmt: skip
    return row


def _measure_in_worker(run: Run, out: Path) -> dict:
    """What the pool runs: ``measure`` looked up when the worker calls it."""
    return measure(run, out)


def _pin(cores) -> None:
    """Worker initializer: take one core of the queue for this process alone."""
    core = cores.get()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {core})


def write_results(frame: pd.DataFrame, out: Path) -> None:
    atomic_write(out / "results.csv", lambda tmp: frame.to_csv(tmp, index=False))
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return
    atomic_write(out / "results.parquet", lambda tmp: frame.to_parquet(tmp, index=False))


TEXT_COLUMNS = ("key", "case", "solver", "grid", "options", "tag", "units", "status", "history",
                "version")  # fmt: skip


def load_results(out: Path) -> pd.DataFrame:
    """``out/results.csv`` with its text columns as text (a grid like 36 stays '36')."""
    path = out / "results.csv"
    if not path.exists():
        return pd.DataFrame()
    frame = pd.read_csv(path, dtype={c: str for c in TEXT_COLUMNS})
    for c in ("options", "tag"):
        frame[c] = frame[c].fillna("")
    return frame


class Progress:
    """A one-line progress bar on stderr with the run in hand."""

    def __init__(self, total: int):
        self.total, self.done, self.t0 = total, 0, time.time()

    def update(self, label: str) -> None:
        self.done += 1
        width = 30
        fill = int(width * self.done / max(1, self.total))
        sys.stderr.write(f"\r[{'#' * fill}{'.' * (width - fill)}] {self.done}/{self.total} "
                         f"{time.time() - self.t0:5.0f} s  {label[:60]:60}")  # fmt: skip
        sys.stderr.flush()
        if self.done == self.total:
            sys.stderr.write("\n")


def run_matrix(out: Path, quick: bool = False, workers: int | None = None,
               refresh: bool = False, matrix: list[Run] | None = None) -> pd.DataFrame:  # fmt: skip
    """Run what is not yet in ``out/results.csv`` and return the whole table."""
    out.mkdir(parents=True, exist_ok=True)
    todo = matrix if matrix is not None else runs(quick)
    for case in sorted({r.case for r in todo}):
        reference(case, out, refresh)
    frame = load_results(out)
    if not frame.empty:
        frame = frame[frame["version"] == project_version()]
        done = set(frame["key"])
        todo = [r for r in todo if r.key not in done]
    rows = frame.to_dict("records") if not frame.empty else []
    available = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else [0]
    workers = workers or len(available)
    progress = Progress(len(todo))
    # the longest runs first, so the pool ends together
    todo.sort(key=lambda r: -REVOLUTIONS * load_case(r.case).period / r.dt)
    ctx = mp.get_context("fork")
    cores = ctx.Queue()
    for i in range(workers):
        cores.put(available[i % len(available)])
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_pin, initargs=(cores,)) as pool:
        futures = {pool.submit(_measure_in_worker, r, out): r for r in todo}
        for fut in as_completed(futures):
            r = futures[fut]
            rows.append(fut.result())
            write_results(pd.DataFrame(rows), out)
            progress.update(f"{r.case} {r.solver} {r.grid} dt={r.dt:g} {rows[-1]['status']}")
    frame = pd.DataFrame(rows)
    write_results(frame, out)
    meta = {case: {"err": reference(case, out)["err"], "settings": [x.key for x in REFERENCE[case]]}
            for case in sorted(set(frame["case"]))}  # fmt: skip
    atomic_write(out / "references.json", lambda tmp: tmp.write_text(json.dumps(meta, indent=1)))
    if matrix is None:  # the report's crank-speed studies come with the whole matrix
        studies(out, quick, project_version())
    return frame

