"""The grid planner: every grid up to a bound with its criterion numbers and verdict, the
largest stable time step for one grid, the admissible grids nearest a refused one, and the
step that accuracy asks for (the lowest modes followed to about 2 % in period)."""

from __future__ import annotations

import numpy as np

from qrbench.solvers.base import Grid, Solver, SolverError
from qrbench.solvers.mechanism import Mechanism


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
    top = max(max(grid) * 2, solver.plan_bound)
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


# omega dt at which a second-order step's period error, about (omega dt)^2 / 12, is 2 %
RESOLVED_OMEGA_DT = 0.5


def lowest_modes(mech: Mechanism, count: int = 3) -> np.ndarray:
    """The rod's ``count`` lowest natural frequencies omega [rad/s] at its shortest overhang
    (the joint at x1 = H + r, theta = 0), where they are highest over the cycle, with the
    link and slider as a tip mass: the modes a step must follow to be accurate."""
    from qrbench.solvers.overhang import frequencies
    from qrbench.solvers.tip import reference_mass

    return frequencies(mech, mech.H + mech.r, count, tip_mass=reference_mass(mech))


def accuracy_step(mech: Mechanism, count: int = 3) -> float:
    """The step [s] at which the ``count``-th lowest mode has omega dt = RESOLVED_OMEGA_DT."""
    return RESOLVED_OMEGA_DT / float(lowest_modes(mech, count)[-1])


def default_step(solver: Solver, mech: Mechanism, grid: Grid) -> tuple[float, str]:
    """A step [s] for ``grid`` when none is given, and why: the one that follows the three
    lowest modes to about 2 % (``accuracy_step``), or just below the largest stable step
    where that is smaller (dt_max bounds the stable steps from above, as mu < 0.5 does), or,
    where the accurate step is unstable although below dt_max, the largest stable step
    below it."""
    dt_max, dt = largest_dt(solver, mech, grid), accuracy_step(mech)
    if 0 < dt_max <= dt:
        return dt_max * (1 - 1e-9), "just below the largest stable step"
    if not solver.stability(mech, grid, dt).stable:
        # a stable set that is no single interval (the damped fourth-order composition's:
        # small steps and large ones): the largest stable step below the accurate one
        lo, hi = 0.0, dt
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if solver.stability(mech, grid, mid).stable else (lo, mid)
        if lo > 0.0:
            return lo * (1 - 1e-6), (f"the largest stable step below {dt:.4g} s, the step that "
                                      "follows the three lowest modes to 2 %, which is not "
                                      "stable")  # fmt: skip
    return dt, "the step that follows the three lowest modes to 2 %"
