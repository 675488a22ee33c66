"""What the benchmark harness may know of a method beyond the solver contract: one optional
object, ``Solver.hints``, each field with a default, checked where the class is defined.

A method that declares nothing here still takes part in every bench, scan and estimate:
the search then walks grids of equal integers up to ``plan_bound``, tries the default
options only, and compares the costs it measures; the error estimate observes the orders.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from qrbench.solvers.mechanism import Mechanism

Grid = tuple[int, ...]
Orders = tuple[float | None, float | None]
Cost = tuple[float, float]


@dataclass(frozen=True)
class Hints:
    """The harness's hints of one method.

    Fields:
        search_options: option name -> the values the frontier search tries as a further
            axis [{}: the defaults only]
        search_bound: the largest grid integer the search's ladder reaches [plan_bound]
        grid_weights: mechanism -> the relative sizes of the grid integers along the
            ladder (``region_lengths`` for one integer per region) [equal]
        step_cost: the search's cost model, (overhead, per unknown): nominal CPU seconds of
            one step, calibrated as a row's ``cost_s``. It declares that a run costs more on
            a finer grid or with more steps, so the search chooses runs without timing them
            [None: the search compares the costs it measures]
        step_cost_options: (option, value) -> the step_cost of runs with that value [{}]
        error_orders: options -> (temporal, spatial), the orders of the tip history's error
            in dt and in the grid spacing, for the run's error estimate (``solvers.estimate``);
            None where unknown [the estimate observes both]
        refined_grid: (grid, factor) -> the grid with its spacing divided by factor, or None
            where there is none [every integer times factor, within min_grid and grid_limit]
        depends_on: distributions whose version is part of the solver's identity [()]
    """

    search_options: Mapping[str, tuple] = field(default_factory=dict)
    search_bound: int | None = None
    grid_weights: Callable[[Mechanism], tuple[float, ...]] | None = None
    step_cost: Cost | None = None
    step_cost_options: Mapping[tuple[str, object], Cost] = field(default_factory=dict)
    error_orders: Callable[[Mapping[str, Any]], Orders] | None = None
    refined_grid: Callable[[Grid, float], Grid | None] | None = None
    depends_on: tuple[str, ...] = ()

    def problems(self, options: Mapping[str, object]) -> list[str]:
        """What is wrong with these hints for a method of ``options`` (nothing: [])."""
        out = []
        unknown = sorted(set(self.search_options) - set(options))
        if unknown:
            out.append(f"hints.search_options names {unknown[0]!r}, which is not an option")
        if self.search_bound is not None and not (isinstance(self.search_bound, int)
                                                  and self.search_bound >= 1):  # fmt: skip
            out.append(f"hints.search_bound must be an integer >= 1 or None, got "
                       f"{self.search_bound!r}")
        unknown = sorted({option for option, _ in self.step_cost_options} - set(options))
        if unknown:
            out.append(f"hints.step_cost_options names {unknown[0]!r}, which is not an option")
        for cost in (self.step_cost, *self.step_cost_options.values()):
            if cost is not None and not (isinstance(cost, tuple) and len(cost) == 2 and all(
                    isinstance(c, int | float) and math.isfinite(c) and c >= 0 for c in cost)):
                out.append("hints.step_cost must be None or (overhead, per unknown), two "
                           f"seconds >= 0, got {cost!r}")
        for name in ("grid_weights", "error_orders", "refined_grid"):
            value = getattr(self, name)
            if value is not None and not callable(value):
                out.append(f"hints.{name} must be a function or None, got {value!r}")
        if not (isinstance(self.depends_on, tuple)
                and all(isinstance(d, str) for d in self.depends_on)):  # fmt: skip
            out.append(f"hints.depends_on must be a tuple of distribution names, got "
                       f"{self.depends_on!r}")
        return out


def region_lengths(mech: Mechanism) -> tuple[float, ...]:
    """The grid weights of a method with one grid integer per region: their mean lengths."""
    return mech.mean_regions


def search_grids(solver, mech: Mechanism) -> list[Grid]:
    """The grids the cost-frontier search walks, coarsest first: the total size grows by
    about 1.25 per rung from ``min_grid``, split as the hints' ``grid_weights``, up to
    ``search_bound`` (default ``plan_bound``) in the largest integer."""
    hints = solver.hints
    top = hints.search_bound or solver.plan_bound
    weights = np.asarray(hints.grid_weights(mech) if hints.grid_weights else
                         (1.0,) * len(solver.grid_fields), float)  # fmt: skip
    weights = weights / weights.max()
    low = np.asarray(solver.min_grid)
    out: list[Grid] = []
    scale = float(max(low / weights))
    while True:
        grid = tuple(int(g) for g in np.maximum(low, np.round(scale * weights)))
        if max(grid) > top:
            return out
        if not out or grid != out[-1]:
            out.append(grid)
        scale = max(scale * 1.25, scale + 1.0)


def step_cost_model(solver) -> Cost | None:
    """The cost model of this solver's options: (overhead, per unknown) [s per step], or
    None."""
    cost = solver.hints.step_cost
    for (option, value), option_cost in solver.hints.step_cost_options.items():
        if solver.opts.get(option) == value:
            cost = option_cost
    return cost


def step_cost_s(solver, grid: Grid) -> float | None:
    """Nominal CPU time [s] of one step on the grid by the cost model (None without one): a
    prediction that is the same on every machine, so that the benchmark's search leaves out
    the same runs everywhere (``qrbench.harness.search``)."""
    cost = step_cost_model(solver)
    if cost is None:
        return None
    overhead, per_unknown = cost
    return overhead + per_unknown * solver.size(grid)


def error_orders(solver) -> Orders:
    """(temporal, spatial) orders of the solver's error at its options (None: unknown)."""
    known = solver.hints.error_orders
    return known(solver.opts) if known else (None, None)


def refined_grid(solver, grid: Grid, factor: float) -> Grid | None:
    """The grid with its spacing divided by ``factor`` (2: twice as fine, 0.5: twice as
    coarse), for the error estimate; None where there is none. Default: every integer times
    factor, None below ``min_grid``, beyond ``grid_limit`` or for a grid without integers
    (then no estimate is made)."""
    if solver.hints.refined_grid is not None:
        return solver.hints.refined_grid(grid, factor)
    if not grid:
        return None
    out = tuple(math.floor(g * factor + 0.5) for g in grid)
    if out == tuple(grid) or any(g < low for g, low in zip(out, solver.min_grid, strict=True)):
        return None
    limit = solver.grid_limit
    if limit and any(g > top for g, top in zip(out, limit, strict=True)):
        return None
    return out
