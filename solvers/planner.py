"""The grid planner: every grid up to a bound with its criterion numbers and verdict, the
largest stable time step for one grid, and the admissible grids nearest a refused one."""

from __future__ import annotations

from .base import Grid, Solver, SolverError
from .mechanism import Mechanism


def row(solver: Solver, mech: Mechanism, grid: Grid, dt: float) -> dict:
    """One planner row: grid (as its spec string), stable, criteria, checks, dt_max [s]."""
    verdict = solver.stability(mech, grid, dt)
    return {
        "grid": solver.grid_str(grid),
        "stable": verdict.stable,
        **verdict.criteria,
        **verdict.checks,
        "dt_max": verdict.dt_max,
        "violated": list(verdict.violated),
    }


def plan(solver: Solver, mech: Mechanism, dt: float, max_grid: int | None = None) -> list[dict]:
    """Rows for every grid from the solver's smallest up to ``max_grid`` per integer."""
    return [row(solver, mech, g, dt) for g in solver.candidate_grids(max_grid)]


def nearest_stable(
    solver: Solver, mech: Mechanism, grid: Grid, dt: float, count: int = 3
) -> list[str]:
    """The ``count`` stable grids closest to ``grid`` (L1 distance, then coarser first)."""
    top = max(max(grid) * 2, solver.max_grid_default)
    try:
        candidates = list(solver.candidate_grids(top))
    except SolverError:  # too many to list: no suggestion rather than a search of hours
        return []
    stable = [g for g in candidates if solver.stability(mech, g, dt).stable]
    stable.sort(key=lambda g: (sum(abs(a - b) for a, b in zip(g, grid, strict=True)), sum(g)))
    return [solver.grid_str(g) for g in stable[:count]]


def largest_dt(solver: Solver, mech: Mechanism, grid: Grid) -> float:
    """The largest stable time step [s] for ``grid`` (inf: unconditionally stable)."""
    # every verdict gives its dt_max in closed form, whatever the trial step
    return solver.stability(mech, grid, 1e-6).dt_max
