"""The error-estimate study of ``make bench`` (docs/tutorials/accuracy.md): every
case x solver x setting of ``matrix.toml`` [estimates], each run as the bench runs it (its
whole revolutions, the case's samples) with its a-posteriori estimate
(``solvers.estimate``) and its true error against the case's converged reference.

A setting is "GRID" for an explicit grid (run at the largest step its verdict admits on
the case's step ladder, as the search's first candidate) or "GRID D [OPTION=VALUE ...]"
(dt = sample_dt / D); one of more than MAX_WORK unknowns x steps is left out (its estimate
would take minutes). Rows are stored one file each under ``out/estimates/``, keyed by
``identity.estimate_key`` (the run, the estimate's code, the reference), so a bench that
is run again, or resumed after an interrupt, measures only what changed; the table is
``out/estimates.csv``.
"""

from __future__ import annotations

import math
import time
from concurrent.futures import as_completed
from importlib.resources import files
from pathlib import Path

import numpy as np
import pandas as pd

from qrbench.execution.workers import pool_of, stopped_on_interrupt
from qrbench.harness.frontier import first_index
from qrbench.harness.matrix import DIVISORS, BenchCase, Run, bench_case, document
from qrbench.harness.references import reference
from qrbench.records import store
from qrbench.records.identity import estimate_key
from qrbench.registry import normal_options, solver_for
from qrbench.solvers.base import SolverError
from qrbench.solvers.estimate import estimate_error
from qrbench.solvers.progress import Progress
from qrbench.solvers.signal import relative_errors

MAX_WORK = 5e8  # a setting of more unknowns x steps than this is left out (about 1 s)


def study_case(name: str) -> BenchCase:
    """A built-in case, or "study/NAME": a case file of the study (benchmarks/cases/study)."""
    if name.startswith("study/"):
        return bench_case(str(files("qrbench") / "cases" / f"{name}.toml"))
    return bench_case(name)


def study_runs(case: BenchCase, quick: bool) -> list[Run]:
    """The study's runs of ``case``: every solver's settings (the first ``quick_settings``
    of each in a quick bench)."""
    doc = document()["estimates"]
    runs = []
    for solver_name, settings in doc["settings"].items():
        for text in settings[: doc["quick_settings"]] if quick else settings:
            grid, *rest = text.split()
            options = normal_options(dict(p.split("=", 1) for p in rest if "=" in p))
            divisor = next((int(p) for p in rest if "=" not in p), None)
            solver = solver_for(solver_name, options)
            if divisor is None:  # an explicit grid: its largest admitted step on the ladder
                index = first_index(solver, case)(solver.parse_grid(grid))
                if index is None or index >= DIVISORS.size:
                    continue
                divisor = int(DIVISORS[index])
            dt = case.sample_dt / divisor
            if solver.size(solver.parse_grid(grid)) * case.t_end / dt > MAX_WORK:
                continue  # a damped explicit grid's tiny step: minutes for one run
            runs.append(Run(case.label, solver_name, grid, dt, options, ("estimate",)))
    return runs


def study_cases(quick: bool) -> list[str]:
    doc = document()["estimates"]
    return list(doc["quick_cases"] if quick else doc["cases"])


def estimate_row(case: BenchCase, run: Run, out: Path, fresh_after: float = 0.0) -> dict:
    """The run's row: stored when its identity matches, else made (and stored)."""
    key = estimate_key(case, run)
    row = store.load_row(out, key, "estimates")
    if row is not None and row.get("made", 0.0) >= fresh_after:
        return row
    ref = reference(case, out)
    solver = solver_for(run.solver, run.options)
    grid = solver.parse_grid(run.grid)
    row = {"key": key, "case": case.label, "solver": run.solver, "grid": run.grid,
           "dt": run.dt, "options": run.options_text, "ref_err": ref["err"],
           "predicted_stable": solver.stability(case.mech, grid, run.dt).stable,
           "made": time.time()}  # fmt: skip
    try:
        sol = solver.solve(case.mech, grid, run.dt, case.t_end, sample_dt=case.sample_dt)
    except SolverError as exc:  # a setting the case refuses: a row that says why
        row.update(status="failed", reason=str(exc), cpu_s=math.nan, err_true=math.nan,
                   estimate_status="none", estimate_why="the run failed")  # fmt: skip
    else:
        row.update(status=sol.status, cpu_s=sol.cpu_s, err_true=math.nan)
        if sol.completed:
            row["err_true"] = relative_errors(sol.t, sol.v_tip, ref["t"], ref["v"])[0]
        est = estimate_error(solver, case.mech, grid, run.dt, sol)
        row.update(est.as_dict())
        row["estimate_cost_s"] = est.cost_s
    store.save_row(out, row, "estimates")
    return row


def _case_rows(name: str, quick: bool, out: Path, fresh_after: float) -> list[dict]:
    case = study_case(name)
    return [estimate_row(case, run, out, fresh_after) for run in study_runs(case, quick)]


def _reference_of(name: str, out: Path, fresh_after: float) -> None:
    reference(study_case(name), out, fresh_after)


def estimate_study(out: Path, quick: bool, fresh_after: float = 0.0, workers: int = 1,
                   lock_fd: int | None = None) -> pd.DataFrame:  # fmt: skip
    """Every study case's rows, in a pool of ``workers`` (one task per case, after the
    cases' references); the table ``out/estimates.csv``."""
    names = study_cases(quick)
    progress = Progress(2 * len(names), f"estimates {out}", unit="task")
    with stopped_on_interrupt(pool_of(workers, lock_fd)) as pool:
        for done in as_completed([pool.submit(_reference_of, n, out, fresh_after)
                                  for n in names]):  # fmt: skip
            done.result()
            progress.update("a reference")
        futures = {pool.submit(_case_rows, n, quick, out, fresh_after): n for n in names}
        parts = []
        for done in as_completed(futures):
            parts.append(done.result())
            progress.update(f"{futures[done]} ({len(parts[-1])} runs)")
    progress.close()
    frame = pd.DataFrame([row for rows in parts for row in rows])
    frame = frame.replace({None: np.nan}).sort_values(["case", "solver", "grid", "dt"])
    store.write_table(frame, out, "estimates")
    return frame
