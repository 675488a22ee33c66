"""The cost-frontier search on synthetic error and cost surfaces, where the true cheapest
point is known by brute force: implicit-like (error = spatial + temporal, any step) and
explicit-like (a stability bound on the step), with grids whose spatial error floor lies
above the target. The real-run version of this check is ``qrbench scan`` (README)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from qrbench.matrix import DIVISORS
from qrbench.search import PLATEAU, FrontierSearch, Point

GRIDS = list(range(1, 25))
SEARCH_GAP = 1.3  # the search's cost over brute force's, at most


def implicit(g, d):
    """Second order in space and time, cost per step ~ g."""
    return 0.3 / g**2 + 0.2 / d**2, 1e-4 * g * d


def explicit(g, d):
    """Error of the grid alone (the stable step resolves time), cost per step ~ g."""
    return 0.5 / g**2 * (1 + 1 / d), 1e-5 * g * d


def stable_first(g):  # explicit: d must exceed 0.5 g^2
    return int(np.searchsorted(DIVISORS, 0.5 * g * g, side="right"))


def make(surface, first, budget=math.inf):
    calls = []

    def evaluate(g, d):
        calls.append((g, d))
        err, cost = surface(g, d)
        return Point(err, cost, d)

    fs = FrontierSearch(GRIDS, DIVISORS, first, evaluate, steps=lambda d: d, max_run_s=budget)
    return fs, calls


def brute(surface, first, target, budget=math.inf):
    best = math.inf
    for g, i in itertools.product(GRIDS, range(len(DIVISORS))):
        if i < first(g):
            continue
        err, cost = surface(g, int(DIVISORS[i]))
        if err <= target and cost <= budget:
            best = min(best, cost)
    return best


@pytest.mark.parametrize("surface,first", [(implicit, lambda g: 0), (explicit, stable_first)])
@pytest.mark.parametrize("target", [3e-2, 1e-2, 3e-3, 1.2e-3])
def test_search_finds_the_brute_force_optimum(surface, first, target):
    fs, calls = make(surface, first)
    found = fs.cheapest(target)
    truth = brute(surface, first, target)
    assert found is not None
    assert found.point.err <= target
    # the same candidate set: the search's answer is within SEARCH_GAP of the optimum (the
    # explicit surface: the optimum itself; the implicit one at the two tightest targets
    # stops on a grid or step one rung off, README "Is the search right?")
    assert found.point.cost <= SEARCH_GAP * truth, (found.point.cost, truth)
    assert found.point.cost >= truth - 1e-15
    assert len(calls) < 0.05 * len(GRIDS) * len(DIVISORS)  # and cheaply
    # the neighbouring larger step on the found grid was evaluated and fails, unless the
    # found step is the largest the grid admits
    g, i = found.grid, found.index
    if i > first(g):
        assert (g, i - 1) in fs.memo and not fs.memo[(g, i - 1)].err <= target


def test_dense_scan_agrees_and_is_the_optimum():
    fs, _ = make(implicit, lambda g: 0)
    target = 1e-3
    found = fs.cheapest(target)
    scanned = fs.scan(target, found.point.cost * 1.0001)
    assert scanned.point.cost <= found.point.cost
    assert found.point.cost / scanned.point.cost <= 1.5
    assert scanned.point.cost == pytest.approx(brute(implicit, lambda g: 0, target), rel=1e-12)


def test_a_grid_above_its_error_floor_is_left_after_a_few_runs():
    def floor(g, d):  # grids below 10 cannot get under 1e-2 / g
        return (1e-1 / g if g < 10 else 0.0) + 1e-3 / d**2, 1e-4 * g * d

    fs, calls = make(floor, lambda g: 0)
    found = fs.cheapest(5e-3)
    assert found.grid >= 10 and found.point.err <= 5e-3  # no grid below 10 can get there
    per_grid = {g: sum(1 for c in calls if c[0] == g) for g in range(1, 10)}
    assert max(per_grid.values()) <= 4, per_grid


def test_the_budget_bounds_every_run_and_an_unreachable_target_is_none():
    fs, calls = make(implicit, lambda g: 0, budget=2e-3)
    assert fs.cheapest(1e-6) is None
    for g, d in calls:
        # only the first run of a grid is unpredicted; none beyond twice the budget
        assert implicit(g, d)[1] <= 2 * 2e-3


def test_a_temporal_plateau_shared_by_every_grid_is_not_taken_for_a_spatial_floor():
    """The large crank's case: until dt resolves the rod's first mode, the error stalls at
    the same level on every grid; only a finer step gets below it."""

    def plateau(g, d):
        temporal = 5e-4 if d < 40 else 5e-4 * (40 / d) ** 2
        return 1e-3 / g**2 + temporal, 1e-4 * g * d

    fs, _ = make(plateau, lambda g: 0)
    found = fs.cheapest(1e-4)
    assert found is not None and found.point.err <= 1e-4
    assert found.point.cost <= 1.13 * brute(plateau, lambda g: 0, 1e-4)


def test_a_refused_run_ends_the_walk():
    calls = []

    def refuse(g, d):
        calls.append(g)
        return Point(math.inf, math.nan, 0)

    fs = FrontierSearch(GRIDS, DIVISORS, lambda g: 0, refuse, steps=lambda d: d, max_run_s=1.0)
    assert fs.cheapest(1e-2) is None and len(calls) == 1


def test_a_valley_where_spatial_and_temporal_errors_cancel_is_found():
    """Errors of opposite sign cancel at one step of a coarse grid (S0's fem 3,2 at 5e-5 s
    is ten times more accurate than at the steps beside it): the dense scan finds that
    step, and so must the search."""

    def cancel(g, d):
        return abs(0.05 / g**2 - 2.0 / d**2) + 1e-5, 1e-4 * g * d

    fs, _ = make(cancel, lambda g: 0)
    found = fs.cheapest(1e-3)
    truth = brute(cancel, lambda g: 0, 1e-3)
    assert found.point.err <= 1e-3
    assert found.point.cost <= 1.5 * truth


def test_an_error_no_grid_or_step_moves_ends_the_walk_soon():
    """A model error (the quasi-static plug-in's): the same on every grid at every step."""
    fs, calls = make(lambda g, d: (0.3, 1e-6 * g * d), lambda g: 0)
    assert fs.cheapest(1e-2) is None
    assert len(calls) <= len(GRIDS) * (PLATEAU + 3)
