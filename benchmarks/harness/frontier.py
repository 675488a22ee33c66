"""The cost-frontier search of real runs for one case, solver and option combination
(``search.FrontierSearch`` walking the solver's grid ladder and the matrix's step divisors,
each point a row from ``runs.evaluate``), and what it found per target error."""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import cast

import numpy as np

from qrbench import registry
from qrbench.harness.matrix import DIVISORS, BenchCase, Run
from qrbench.harness.references import METRICS
from qrbench.harness.runs import evaluate, failure_reason
from qrbench.harness.search import FrontierSearch, Point
from qrbench.registry import normal_options, solver_for
from qrbench.solvers import base
from qrbench.solvers.base import Grid
from qrbench.solvers.hints import search_grids, step_cost_model, step_cost_s
from qrbench.solvers.loads import NOT_REPORTED


# ---- the search -------------------------------------------------------------------------
def first_index(solver: base.Solver, case: BenchCase):
    """A function of a grid: the first ladder position (index into DIVISORS) whose step
    the scheme admits on it (0 where the verdict fails: the run at the largest step records
    why), None where no step does."""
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


class NoLoads(Exception):
    """A search for a load's error reached a run that reports no loads."""


def make_search(case: BenchCase, solver_name: str, options, out: Path, max_run_s: float,
                fresh_after: float = 0.0, rows: list | None = None,
                after_point=None, cost: str = "cost_s",
                metric: str = "tip") -> FrontierSearch[Grid]:  # fmt: skip
    """A frontier search of real runs; each evaluated row is appended to ``rows`` and
    passed to ``after_point`` (which may lower the search's ``max_run_s``, or raise to end
    it). ``cost`` is the row's column the search weighs: the calibrated cost
    (``timing.NOMINAL_CAL_S``), so that rows timed on a slow worker or reused from another
    machine's bench are weighed like the rest, whose budget ``max_run_s`` the solver's cost
    model predicts (``hints.step_cost_s``) when it has one; or the raw ``cpu_s_min`` where
    a budget is this process's own CPU time (advise), predicted from the times measured.
    ``metric`` is the quantity whose error the search meets (``references.METRICS``); one
    of the loads ends the search at a run that reports none (``NoLoads``)."""
    solver = solver_for(solver_name, options)
    grids = search_grids(solver, case.mech)

    def evaluate_point(grid, d: int) -> Point:
        run = Run(case.label, solver_name, solver.grid_str(grid), case.sample_dt / d, options,
                  ("search",))  # fmt: skip
        row = evaluate(case, run, out, fresh_after)
        if rows is not None:
            rows.append(row)
        if after_point is not None:
            after_point(row)
        if metric != "tip" and row.get("loads") == NOT_REPORTED:
            raise NoLoads(f"{solver_name} reports no loads at {run.setting}")
        err = row[METRICS[metric]] if row["status"] == "completed" else math.nan
        err = err if math.isfinite(err) else math.inf
        return Point(err=err, cost=row.get(cost, math.nan), steps=int(row["steps"]))

    def steps(d: int) -> int:
        return max(1, round(case.t_end * d / case.sample_dt))

    model = None  # the solver's cost model predicts calibrated cost, not this process's CPU
    if cost == "cost_s" and step_cost_model(solver) is not None:
        def model(grid, d: int) -> float:
            return cast(float, step_cost_s(solver, grid)) * steps(d)

    return FrontierSearch(grids, DIVISORS, first_index(solver, case), evaluate_point, steps,
                          max_run_s, model)  # fmt: skip


def option_axes(solver_name: str) -> list[tuple[tuple[str, str], ...]]:
    """Every combination of the solver's searched options (one: the defaults)."""
    cls = registry.get(solver_name)
    names = sorted(cls.hints.search_options)
    out = []
    for combo in itertools.product(*(cls.hints.search_options[n] for n in names)):
        # values equal to the default are left out, so the run is named as without the axis
        chosen = {n: v for n, v in zip(names, combo, strict=True) if v != cls.options.get(n)}
        out.append(normal_options(chosen))
    return out


def search_task(case: BenchCase, solver_name: str, options, targets, max_run_s: float,
                out: Path, fresh_after: float,
                metric: str = "tip") -> tuple[list[dict], list[dict]]:  # fmt: skip
    """One search chain for the error of ``metric``: every evaluated row, and per target
    what was found."""
    rows: list[dict] = []
    found = []
    try:
        fs = make_search(case, solver_name, options, out, max_run_s, fresh_after, rows,
                         metric=metric)  # fmt: skip
        bests = [fs.cheapest(target) for target in targets]
    except NoLoads as exc:
        return rows, not_searched(case, solver_name, options, targets, str(exc), metric)
    except Exception as exc:  # noqa: BLE001 - a plug-in's search hooks may fail: recorded
        return rows, not_searched(case, solver_name, options, targets, failure_reason(exc),
                                  metric)  # fmt: skip
    for target, best in zip(targets, bests, strict=True):
        found.append({
            "case": case.label, "solver": solver_name, "options": ",".join(
                f"{k}={v}" for k, v in options), "target": target, "metric": metric,
            "found": best is not None,
            "grid": base.Solver.grid_str(best.grid) if best else "",
            "dt": case.sample_dt / DIVISORS[best.index] if best else math.nan,
            "cost_s": best.point.cost if best else math.nan,
            "err_claim": best.point.err if best else math.nan,
            "ladder": " ".join(base.Solver.grid_str(g) for g in fs.grids),
            **searched_space(fs, case.sample_dt), "sample_dt": case.sample_dt,
            "max_run_s": max_run_s})  # fmt: skip
    return rows, found


def searched_space(fs: FrontierSearch[Grid], sample_dt: float) -> dict:
    """What a search evaluated: its run count, the grids and the steps [s] it reached."""
    grids = sorted({g for g, _ in fs.memo}, key=fs.grids.index)
    divs = [int(DIVISORS[i]) for _, i in fs.memo]
    return {"points": len(fs.memo),
            "grids_evaluated": f"{base.Solver.grid_str(grids[0])} .. "
                               f"{base.Solver.grid_str(grids[-1])}" if grids else "",
            "dt_range": f"{sample_dt / max(divs):.3g} .. {sample_dt / min(divs):.3g}"
                        if divs else ""}  # fmt: skip


def not_searched(case: BenchCase, solver_name: str, options, targets, reason: str,
                 metric: str = "tip") -> list[dict]:  # fmt: skip
    """The search outcomes of a chain that could not search, with the reason."""
    return [{"case": case.label, "solver": solver_name, "target": target, "metric": metric,
             "options": ",".join(f"{k}={v}" for k, v in options), "found": False,
             "reason": reason} for target in targets]  # fmt: skip
