"""One run's row: measured (predicted and observed stability, CPU times over the timing
protocol's repeats, errors against the reference) or, when its identity digest
(``identity.run_key``) matches a stored row, read from the store with its errors rejudged
against the current reference. A per-run lock makes two workers needing one run measure it
once."""

from __future__ import annotations

import fcntl
import math
import os
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from qrbench.execution.workers import worker_name
from qrbench.harness.matrix import REVOLUTIONS, BenchCase, Run
from qrbench.harness.references import judge, judged_loads, reference
from qrbench.records import store
from qrbench.records.identity import code_digest, provenance, run_key
from qrbench.registry import solver_for
from qrbench.solvers.base import SolverError
from qrbench.timing.protocol import (
    OutOfBudget,
    conditions,
    peak_rss_mb,
    reset_peak_rss,
    timed_solves,
    within_limit,
)


def failure_reason(exc: Exception) -> str:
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
           "worker": worker_name(), **provenance()}  # fmt: skip
    reset_peak_rss()
    try:
        verdict = within_limit(solver.stability, mech, grid, run.dt)
        row.update({"predicted_stable": verdict.stable,
                    **{f"crit_{k}": v for k, v in verdict.criteria.items()},
                    **{f"check_{k}": v for k, v in verdict.checks.items()}})  # fmt: skip
        sol, timing = within_limit(timed_solves, solver, mech, grid, run.dt, case.t_end,
                                   case.sample_dt, loads=case.load_times
                                   if case.judges_loads else False)  # fmt: skip
    except OutOfBudget:
        raise  # the budget's end, no result of the run's: nothing to store
    except Exception as exc:  # noqa: BLE001 - the solver cannot run this case: a result too
        row.update(status="failed", reason=failure_reason(exc), steps=0, cpu_s_min=math.nan,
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
    loads = judged_loads(sol.loads) if case.judges_loads else None
    store.save_npz(hist, t=t, v=v, completed=np.bool_(sol.completed), **(loads or {}))
    row.update({
        "steps": sol.steps, "status": sol.status, "reason": "" if sol.completed else
        f"diverged at t = {sol.t_diverged:.6g} s", "t_diverged": sol.t_diverged,
        **timing.columns(), "setup_s": sol.setup_s,
        "peak_rss_mb": peak_rss_mb(),
        "history": str(hist.relative_to(out)), "beyond_model_range": sol.beyond_model_range,
        **judge(sol.t, sol.v_tip, sol.completed, ref, loads)})  # fmt: skip
    return row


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
    key = run_key(case, run, conditions().key(run.solver))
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
                row.update(judge(hist["t"], hist["v"], bool(hist["completed"]), ref,
                                 hist if case.judges_loads else None))  # fmt: skip
                store.save_row(out, row)
        measured = row is None
        if row is None:
            row = measure(case, run, key, out, ref)
            store.save_row(out, row)
    row["tags"] = " ".join(run.tags)
    row["measured"] = measured
    return row


def fixed_task(case: BenchCase, run: Run, out: Path, fresh_after: float):
    return [evaluate(case, run, out, fresh_after)], []
