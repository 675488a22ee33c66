"""``qrbench advise``: for one case and a tolerance, each method's cheapest run that meets
it, found by the frontier search (``frontier.make_search``: the solver's grid ladder, steps
sample_dt / d on the divisor ladder, every searched option) within a CPU budget, ranked,
with each run's error against the case's reference and its own error estimate
(``solvers.estimate``), and one line of advice.

The budget bounds the CPU time [s] of the searches (their runs with the timing repeats,
and whatever else they do, measured as this process's CPU time; the case's reference and
the estimates are not in it): the chains share it, each taking an even part of what is
left, and a search starts no run whose timing is predicted to cost more than what its part
has left (``run_cap``). A run still going when its chain's part is spent (a chain's first
run, whose cost is not predicted; a plug-in's run that never returns and spins) is
stopped there (``timing.cpu_budget``) and stores no row; the chain's answer is then the
cheapest of the runs it finished. A run that waits without using CPU is bounded by the
per-run wall-time limit (``timing.within_limit``) alone. Rows are the bench's
(``runs.evaluate``): an output folder of an earlier advise, bench or scan is reused.
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from qrbench import registry
from qrbench.harness.frontier import make_search, option_axes, searched_space
from qrbench.harness.matrix import DIVISORS, bench_case, options_from_text
from qrbench.harness.references import FLOOR, reference
from qrbench.harness.search import FrontierSearch
from qrbench.records import store
from qrbench.registry import solver_for
from qrbench.solvers import base
from qrbench.solvers.estimate import estimate_error
from qrbench.timing import calibration
from qrbench.timing.protocol import OutOfBudget, cpu_budget, protocol_cost

MAX_RUN_S = 2.0  # no single run dearer than this [CPU s], as in the bench's search


@dataclass
class Advice:
    """The ranked table (one row per solver and option combination that met the
    tolerance, cheapest first, with each run's error estimate), what was searched per
    chain, the advice line, and the budget [CPU s] given (None: unbounded) and spent."""

    table: pd.DataFrame
    searched: list[str] = field(default_factory=list)
    advice: str = ""
    budget_s: float | None = None
    spent_s: float = 0.0
    estimate_s: float = 0.0  # the estimates' CPU time [s], after the searches
    unreached: list[str] = field(default_factory=list)  # chains searched that met no run


def advise(case_spec: str, tol: float, out: Path, solvers: list[str] | None = None,
           budget_s: float | None = None) -> Advice:  # fmt: skip
    """The frontier search of every built-in method (or ``solvers``) on the case at
    ``tol``, within ``budget_s`` CPU seconds; the rows go to (and are reused from) ``out``."""
    if not tol > 0.0:
        raise base.SolverError(f"--tol: must be > 0, got {tol!r}")
    case = bench_case(case_spec)
    names = solvers or registry.method_names()
    for name in names:
        registry.get(name)
    chains = [(name, opts) for name in names for opts in option_axes(name)]
    found: list[dict] = []
    searched: list[str] = []
    with store.exclusive(out):
        least = FLOOR * reference(case, out)["err"]
        if tol < least:  # no run can claim it: say so now, not after the budget is spent
            raise base.SolverError(f"--tol {tol:g} is below what {case.label}'s reference can "
                                   f"judge: no error under {FLOOR:g} times its own "
                                   f"({least:.2g}) is claimed; give --tol >= {least:.2g}")
        start = time.process_time()
        calibration.warm()  # its first compile in a fresh checkout: about a second, budgeted
        spent = time.process_time() - start
        unreached = []
        for i, (name, opts) in enumerate(chains):
            share = math.inf if budget_s is None else (budget_s - spent) / (len(chains) - i)
            before = len(found)
            used = _search_chain(case, name, opts, out, tol, share, found, searched)
            spent += used
            if len(found) == before:
                unreached.append(name + "".join(f" {k}={v}" for k, v in opts))
    table = pd.DataFrame(found)
    start = time.process_time()
    if not table.empty:
        table = table.sort_values("cpu_s").reset_index(drop=True)
        table["dearer"] = table["cpu_s"] / table["cpu_s"].iloc[0]
        estimates = [_estimate(case, row) for _, row in table.iterrows()]
        table["estimate"] = [e.total for e in estimates]
        table["estimate_status"] = [e.status for e in estimates]
    return Advice(table, searched, advice_line(table, case.label, tol), budget_s, spent,
                  time.process_time() - start, unreached)  # fmt: skip


def _search_chain(case, name, opts, out, tol, share, found, searched) -> float:
    """One solver and option combination's search at ``tol`` within ``share`` CPU s;
    appends its cheapest run to ``found`` and what it searched to ``searched``; returns
    the CPU time it took."""
    start = time.process_time()
    holder: dict[str, FrontierSearch] = {}

    def after_point(row) -> None:  # no run predicted to cost more than what is left
        holder["fs"].max_run_s = run_cap(share - (time.process_time() - start))

    label = name + "".join(f" {k}={v}" for k, v in opts)
    first = run_cap(share)
    if first <= 0.0:
        searched.append(f"{label}: not searched (the budget was spent)")
        return 0.0
    rows: list[dict] = []
    fs = make_search(case, name, opts, out, first, rows=rows, after_point=after_point,
                     cost="cpu_s_min")  # the budget is this process's CPU time
    holder["fs"] = fs
    stopped = ""
    try:
        with cpu_budget(share) if math.isfinite(share) else contextlib.nullcontext():
            best = fs.cheapest(tol)
    except OutOfBudget:
        best = fs.cheapest_made(tol)
        stopped = "; a run still going when its part was spent was stopped"
    pick = None if best is None else (best.grid, best.index, best.point)
    used = time.process_time() - start
    s = searched_space(fs, case.sample_dt)
    space = (f"{s['points']} runs over grids {s['grids_evaluated']} and dt {s['dt_range']} s"
             if fs.memo else "no run")  # fmt: skip
    part = "" if math.isinf(share) else f" of its {share:.2f} s"
    searched.append(f"{label}: {space} in {used:.2f} s CPU{part}{stopped}")
    if pick is None:
        return used
    grid, index, point = pick
    dt = case.sample_dt / DIVISORS[index]
    row = next(r for r in reversed(rows) if r["grid"] == base.Solver.grid_str(grid)
               and math.isclose(r["dt"], dt))  # fmt: skip
    found.append({"solver": name, "options": ",".join(f"{k}={v}" for k, v in opts),
                  "grid": base.Solver.grid_str(grid), "dt": dt, "cpu_s": point.cost,
                  "error": row["err_max_rel"]})  # fmt: skip
    return used


def run_cap(left: float) -> float:
    """The dearest run [CPU s] whose timing protocol fits in ``left`` s (at most MAX_RUN_S):
    the search's per-run bound, so that no run is started that would overrun the budget."""
    if left <= 0.0:
        return 0.0
    if protocol_cost(MAX_RUN_S) <= left:
        return MAX_RUN_S
    lo, hi = 0.0, MAX_RUN_S
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if protocol_cost(mid) <= left else (lo, mid)
    return lo


def _estimate(case, row):
    solver = solver_for(row["solver"], options_from_text(row["options"]))
    grid = solver.parse_grid(row["grid"])
    sol = solver.solve(case.mech, grid, row["dt"], case.t_end, sample_dt=case.sample_dt)
    return estimate_error(solver, case.mech, grid, row["dt"], sol)


def advice_line(table: pd.DataFrame, case: str, tol: float) -> str:
    """One line: the cheapest run that meets ``tol``, and how much dearer the next method
    (another solver) and the same method's next option are."""
    if table.empty:
        return (f"no method met {tol:g} on {case} within the budget: give a larger "
                "--budget-s or a looser --tol")  # fmt: skip
    best = table.iloc[0]
    opts = f", {best['options']}" if best["options"] else ""
    line = (f"use {best['solver']} {best['grid']}{opts}, dt {best['dt']:.3g} s: "
            f"{best['cpu_s'] * 1e3:.3g} ms, error {best['error']:.2g}")  # fmt: skip
    same = table[(table["solver"] == best["solver"]) & (table.index > 0)]
    if len(same):
        other = same.iloc[0]
        line += (f"; {other['solver']} with {other['options'] or 'its default options'} is "
                 f"{other['dearer']:.1f}x dearer")  # fmt: skip
    others = table[table["solver"] != best["solver"]]
    if len(others):
        line += f"; {others.iloc[0]['solver']} is {others.iloc[0]['dearer']:.1f}x dearer"
    return line
