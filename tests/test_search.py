"""The cost-frontier search on synthetic error and cost surfaces, where the true cheapest
point is known by brute force: implicit-like (error = spatial + temporal, any step) and
explicit-like (a stability bound on the step), with grids whose spatial error floor lies
above the target. The real-run version of this check is ``qrbench scan`` (docs/harness/index.md)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from qrbench.harness.matrix import DIVISORS
from qrbench.harness.search import PLATEAU, SAME, UNMOVED_GRIDS, FrontierSearch, Point

GRIDS = list(range(1, 25))
SEARCH_GAP = 1.3  # the search's cost over brute force's, at most


def implicit(g, d):
    """Second order in space and time, cost per step ~ g."""
    return 0.3 / g**2 + 0.2 / d**2, 1e-4 * g * d


def explicit(g, d):
    """Error of the grid alone (the stable step resolves time), cost per step ~ g."""
    return 0.5 / g**2 * (1 + 1 / d), 1e-5 * g * d


def cancel(g, d):
    """Spatial and temporal errors of opposite signs, cancelling at d = 6.3 g."""
    return abs(0.05 / g**2 - 2.0 / d**2) + 1e-5, 1e-4 * g * d


def plateau(g, d):
    """A temporal error that stalls on every grid until d reaches 40."""
    temporal = 5e-4 if d < 40 else 5e-4 * (40 / d) ** 2
    return 1e-3 / g**2 + temporal, 1e-4 * g * d


def stable_first(g):  # explicit: d must exceed 0.5 g^2
    return int(np.searchsorted(DIVISORS, 0.5 * g * g, side="right"))


def make(surface, first, budget=math.inf, modelled=False):
    """A search of the surface; ``modelled``: with its cost as the solver's cost model."""
    calls = []

    def evaluate(g, d):
        calls.append((g, d))
        err, cost = surface(g, d)
        return Point(err, cost, d)

    model = (lambda g, d: surface(g, d)[1]) if modelled else None
    fs = FrontierSearch(GRIDS, DIVISORS, first, evaluate, steps=lambda d: d, max_run_s=budget,
                        cost_model=model)  # fmt: skip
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
@pytest.mark.parametrize("modelled", [False, True])
def test_search_finds_the_brute_force_optimum(surface, first, target, modelled):
    fs, calls = make(surface, first, modelled=modelled)
    found = fs.cheapest(target)
    truth = brute(surface, first, target)
    assert found is not None
    assert found.point.err <= target
    # the same candidate set: the search's answer is within SEARCH_GAP of the optimum (the
    # explicit surface: the optimum itself; the implicit one at the two tightest targets
    # stops on a grid or step one rung off, docs/harness/index.md, "Is the search right?")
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

    fs, _ = make(cancel, lambda g: 0)
    found = fs.cheapest(1e-3)
    truth = brute(cancel, lambda g: 0, 1e-3)
    assert found.point.err <= 1e-3
    assert found.point.cost <= 1.5 * truth


@pytest.mark.parametrize("modelled", [False, True])
def test_an_error_no_grid_or_step_moves_ends_the_walk_after_two_grids(modelled):
    """A model error (the quasi-static plug-in's): the same on every grid at every step. The
    walk ends once UNMOVED_GRIDS grids had it at every step (a plug-in without a search
    bound once made 129 runs on 37 grids with one error)."""
    fs, calls = make(lambda g, d: (0.3, 1e-6 * g * d), lambda g: 0, modelled=modelled)
    assert fs.cheapest(1e-2) is None
    walked = set(range(1, UNMOVED_GRIDS + 2))  # the last: the finer grid of a temporal check
    assert {g for g, _ in calls} <= walked
    assert len(calls) <= len(walked) * (PLATEAU + 3)  # a walk on each, not on every grid


def test_coarse_grids_that_stall_a_few_per_cent_apart_do_not_end_the_walk():
    """fdm-variable's coarse grids on S0 stall near 0.19 (3,2: 0.196, 4,3: 0.186, 5,3:
    0.188) and a finer grid gets below 0.04: errors that close are not one error."""

    def stalling(g, d):
        floor = 0.19 * (1 + 0.01 * (g % 2)) if g <= 6 else 0.3 / g**2
        return floor + 1e-6 / d, 1e-4 * g * d

    fs, _ = make(stalling, lambda g: 0)
    found = fs.cheapest(1e-2)
    assert found is not None and found.grid > 6


def evaluated(surface, first, seed, budget):
    """The runs a search with the surface's cost as its cost model makes for three targets
    in turn, each measured cost off the surface's by a random factor of 0.5 to 2 (a loaded
    machine's), and what it found."""
    rng = np.random.default_rng(seed)
    calls = []

    def evaluate(g, d):
        calls.append((g, d))
        err, cost = surface(g, d)
        return Point(err, cost * 2.0 ** rng.uniform(-1, 1), d)

    fs = FrontierSearch(GRIDS, DIVISORS, first, evaluate, steps=lambda d: d, max_run_s=budget,
                        cost_model=lambda g, d: surface(g, d)[1])  # fmt: skip
    found = [fs.cheapest(t) for t in (1e-2, 3e-3, 1e-3)]
    return calls, found


@pytest.mark.parametrize("surface,first", [(implicit, lambda g: 0), (explicit, stable_first),
                                           (cancel, lambda g: 0), (plateau, lambda g: 0)])
@pytest.mark.parametrize("budget", [math.inf, 2e-2])
def test_which_runs_are_evaluated_does_not_depend_on_measured_times(surface, first, budget):
    """With a cost model, two benches of the same code on a quiet and a loaded machine
    evaluate the same runs: timing decides only which of them is cheapest (the budget is
    the model's prediction)."""
    runs, found = evaluated(surface, first, 0, budget)
    assert any(f is not None for f in found)
    for seed in range(1, 6):
        again, found_again = evaluated(surface, first, seed, budget)
        assert again == runs
        # the answers differ only where the noise reorders runs that meet the target
        for f, g in zip(found, found_again, strict=True):
            assert (f is None) == (g is None)
    if budget < math.inf:
        assert all(surface(g, d)[1] <= budget for g, d in runs)


@pytest.mark.parametrize("surface", [implicit, plateau])
def test_no_finer_grid_runs_a_step_where_two_coarser_grids_failed_alike(surface):
    """The temporal rule, replayed over the runs in the order made: once two neighbouring
    grids failed at a step with the same error (within SAME), no finer grid is run at that
    step or a larger one, and the search still finds the optimum within SEARCH_GAP."""
    fs, calls = make(surface, lambda g: 0, modelled=True)
    target = 1e-3 if surface is implicit else 1e-4
    found = fs.cheapest(target)
    assert found.point.cost <= SEARCH_GAP * brute(surface, lambda g: 0, target)
    made: dict[tuple[int, int], float] = {}
    barred = 0  # (grid, divisor) pairs whose error is the step's: (coarsest finer grid, d)
    bars: list[tuple[int, int]] = []
    for g, d in calls:
        assert not any(g > g0 and d <= d0 for g0, d0 in bars), (g, d, bars)
        err = surface(g, d)[0]
        made[(g, d)] = err
        coarser = made.get((g - 1, d))
        if err > target and coarser is not None and abs(coarser - err) <= SAME * err:
            bars.append((g, d))
            barred += 1
    assert barred > 0  # the rule had something to bar


@pytest.mark.parametrize("surface,first", [(implicit, lambda g: 0), (explicit, stable_first),
                                           (cancel, lambda g: 0), (plateau, lambda g: 0)])
def test_no_run_is_made_that_a_run_already_made_dominates(surface, first):
    """Replayed over the runs in the order made, per target in turn: no run on a grid no
    coarser with no fewer steps than one already made that meets the target (it would cost
    more, whatever a clock says)."""
    fs, calls = make(surface, first, modelled=True)
    dominated = 0
    for target in (1e-2, 3e-3, 1e-3):
        before = len(calls)
        fs.cheapest(target)
        passed = [(g, d) for g, d in calls[:before] if surface(g, d)[0] <= target]
        for g, d in calls[before:]:
            assert not any(g0 <= g and d0 <= d for g0, d0 in passed), (target, g, d)
            if surface(g, d)[0] <= target:
                passed.append((g, d))
        dominated += sum(1 for g, i in itertools.product(GRIDS, range(len(DIVISORS)))
                         if any(g0 <= g and d0 <= DIVISORS[i] for g0, d0 in passed))
    assert dominated > 0
