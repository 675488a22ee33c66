"""The cost-frontier search: for one solver on one case, the cheapest run whose error meets a
target, found by walking the solver's grid ladder and bisecting the step on each grid.

With a ``cost_model`` (the solver's nominal cost per step, ``Hints.step_cost``: a cost that
grows with the grid and the step count), which runs it evaluates depends on their errors and
step counts only, never on a measured time, so two searches of the same code on any machines
evaluate the same runs and differ only in the times they measure (which decide the cheapest
among them). Three rules leave a run out:

* dominated: a run already evaluated that meets the target has a grid no finer and no more
  steps, so this one costs more;
* temporal: at this step or a larger one, two neighbouring coarser grids had the same failing
  error (within ``SAME``): the error there is the step's, which a finer grid does not lower;
* over the budget: the model predicts it to cost more than ``max_run_s``.

Without a cost model (a peer's adaptive integrator may cost less on a finer grid), a run is
left out when its predicted cost, the CPU time per step measured on the grid (before its
first run, that of the next coarser grid, a lower bound) times the step count, exceeds the
budget or is no less than the best run's found so far: close calls then go either way
between two searches.

Steps are ``sample_dt / d`` for d on ``DIVISORS`` (whole numbers about 2^(1/6) apart), so a
run's samples fall on the case's sample interval. For each grid, coarsest first:

1. the first candidate is the largest step the scheme admits (``first_index``: for an
   explicit scheme the predicted stable step, for an implicit one the sample interval), or
   the temporal rule moves it to the first step not known to fail;
2. the step is halved (d doubled) until the error meets the target, or stops falling
   because the grid's spatial error dominates, or the next run is left out (above). A
   halving that gains less than 20 % is read as the grid's spatial floor unless the scheme
   admits steps up to the sample interval (an implicit one: steps that leave modes of the
   grid unresolved) and the next finer grid at the same step has the same error (within
   5 %): then the error is temporal (a mode the step does not yet resolve, a plateau shared
   by every grid) and the halving goes on, for at most ``PLATEAU`` halvings without gain. A
   scheme whose stable step is shorter resolves every mode it carries at that step, so its
   stalls are spatial.
   When a halving makes the error grow after the one before made it fall, the spatial and
   temporal errors have opposite signs and cancel in between: the valley between those
   steps is searched for its lowest point (ternary search on the ladder), which counts if
   it meets the target;
3. between the last failing and the first passing step, bisection finds the largest passing
   step; its failing neighbour on the divisor ladder has then been evaluated too (or is
   known to fail by the temporal rule).

The walk stops at the first grid whose first candidate is left out (a finer grid's comes no
earlier and costs more), at a run that failed (the solver refused the case or grid), and
where refinement stops changing the error: UNMOVED_GRIDS neighbouring grids on which every
run had one error (within ``UNMOVED``), failing the target (neither the step nor the grid
moves it; a plug-in's error fixed by something else made 129 runs on 37 grids; the coarse
grids of a real scheme stall within a few per cent, as fdm-variable's 4,3 and 5,3 on S0
at 0.186 and 0.188, and a finer one gets below). Of
the runs found, one per grid, the cheapest by measured cost is the answer.

``scan`` is the check of this search: every grid of the ladder and every candidate step
predicted to cost less than a given bound, evaluated, and the cheapest that meets the
target. Error, cost and evaluation come from the caller, so the same code searches real
runs and, in the tests, synthetic error and cost surfaces.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np

SATURATED = 0.8  # a halving that keeps more than this fraction of the error gains nothing
SAME = 0.05  # errors of two grids this close (relative) are one temporal error
PLATEAU = 8  # halvings a temporal plateau may last (the large crank's lasts about five)
UNMOVED = 1e-3  # errors this close (relative) are one error that no refinement moved
UNMOVED_GRIDS = 3  # neighbouring grids that must all have it to end the walk

G = TypeVar("G", bound=Hashable)  # a grid: whatever the caller's evaluate takes


@dataclass(frozen=True)
class Point:
    """One evaluated run: the error it may claim (inf when it diverged or failed) and its
    cost [CPU s] over ``steps`` steps."""

    err: float
    cost: float
    steps: int


@dataclass(frozen=True)
class Found(Generic[G]):
    grid: G
    index: int  # position on the divisor ladder
    point: Point


class FrontierSearch(Generic[G]):
    """The search over one solver's grids on one case; evaluations are memoised and shared
    between targets and with ``scan``."""

    def __init__(self, grids: Sequence[G], divisors: np.ndarray,
                 first_index: Callable[[G], int | None],
                 evaluate: Callable[[G, int], Point], steps: Callable[[int], int],
                 max_run_s: float,
                 cost_model: Callable[[G, int], float] | None = None):  # fmt: skip
        self.grids = list(grids)
        self._pos = {g: k for k, g in enumerate(self.grids)}  # a grid's rung on the ladder
        self.divisors = divisors
        self._first_index = first_index
        self._firsts: dict[G, int | None] = {}
        self._evaluate = evaluate
        self.steps = steps
        self.max_run_s = max_run_s
        self.cost_model = cost_model  # (grid, divisor) -> predicted cost [s], or None
        self.memo: dict[tuple[G, int], Point] = {}
        self._per_step: dict[G, float] = {}
        self._best: Found[G] | None = None  # the cheapest run found so far by ``cheapest``

    def first_index(self, grid) -> int | None:
        """The grid's first admissible ladder position (memoised: a stability verdict may
        build tables)."""
        if grid not in self._firsts:
            self._firsts[grid] = self._first_index(grid)
        return self._firsts[grid]

    def point(self, grid, index: int) -> Point:
        key = (grid, index)
        if key not in self.memo:
            p = self._evaluate(grid, int(self.divisors[index]))
            self.memo[key] = p
            if p.steps > 0 and math.isfinite(p.cost):
                per = p.cost / p.steps
                self._per_step[grid] = min(self._per_step.get(grid, math.inf), per)
        return self.memo[key]

    def halved(self, index: int) -> int:
        """The ladder position of half the step (twice the divisor)."""
        return int(np.searchsorted(self.divisors, 2 * self.divisors[index], side="left"))

    def predicted(self, grid, index: int) -> float:
        """Predicted cost [s] of the run (grid, index): the cost model's, or from the per-step
        costs measured."""
        if self.cost_model is not None:
            return self.cost_model(grid, int(self.divisors[index]))
        if grid in self._per_step:
            per = self._per_step[grid]
        else:  # a lower bound: the nearest coarser grid measured
            pos = self._pos[grid]
            per = max([self._per_step[g] for g in self.grids[:pos] if g in self._per_step],
                      default=0.0)  # fmt: skip
        return per * self.steps(int(self.divisors[index]))

    def _left_out(self, grid, index: int, target: float) -> bool:
        """Is the run (grid, index) predicted over the budget, or, with a cost model,
        dominated by one made that meets the target (the temporal rule moves a grid's first
        candidate: ``_start``)? Without a cost model nothing says a finer grid costs more
        (an adaptive integrator's does not), so the run is left out when predicted to cost
        no less than the best found so far: a comparison with measured costs."""
        cost = self.predicted(grid, index)
        if cost > self.max_run_s:
            return True
        if self.cost_model is None:
            return self._best is not None and cost >= self._best.point.cost
        pos = self._pos[grid]
        return any(p.err <= target and i <= index and self._pos[g] <= pos
                   and (g, i) != (grid, index) for (g, i), p in self.memo.items())

    def _start(self, grid, first: int, target: float) -> int:
        """The grid's first candidate: past every step at which two neighbouring coarser
        grids failed with the same error (the step's own: no finer grid lowers it, nor at a
        larger step, where it is larger); with a cost model only, as a rule that leaves out
        runs by their errors."""
        if self.cost_model is None:
            return first
        pos = self._pos[grid]
        start = first
        for (g, i), p in self.memo.items():
            k = self._pos[g]
            if i < start or not 0 < k < pos or p.err <= target:
                continue
            coarser = self.memo.get((self.grids[k - 1], i))
            if coarser is not None and abs(coarser.err - p.err) <= SAME * p.err:
                start = i + 1
        return start

    def _spatial(self, grid, index: int, p: Point, target: float) -> bool:
        """Is p's error the grid's own? Yes unless the scheme's step is free and the next
        finer grid at the same step (when affordable) has the same error."""
        pos = self._pos[grid]
        if pos + 1 == len(self.grids) or (self.first_index(grid) or 0) > 0:
            return True
        finer = self.grids[pos + 1]
        first = self.first_index(finer)
        if first is None or index < first or self._left_out(finer, index, target):
            return True
        if index < self._start(finer, first, target):
            return False  # two coarser grids already failed alike here: the step's error
        return not abs(self.point(finer, index).err - p.err) <= SAME * p.err

    def _valley(self, grid, lo: int, hi: int, target: float) -> int:
        """A ladder position strictly between lo and hi that meets the target, else the one
        of smallest error (ternary search: |error| falls, then rises), among the runs not
        left out; none is made past one that meets the target (it would dominate it)."""
        a, b = lo, hi
        while b - a > 2:
            m1, m2 = a + (b - a) // 3, b - (b - a) // 3
            if self._left_out(grid, m1, target):
                b = m1  # so is every later run
                continue
            if self.point(grid, m1).err <= target:
                return m1
            if self._left_out(grid, m2, target):
                b = m2
                continue
            if self.point(grid, m2).err <= target:
                return m2
            if self.memo[(grid, m1)].err <= self.memo[(grid, m2)].err:
                b = m2
            else:
                a = m1
        low = None
        for k in range(max(a, lo + 1), min(b, hi - 1) + 1):
            if self._left_out(grid, k, target):
                break  # so is every later run
            if low is None or self.point(grid, k).err < self.memo[(grid, low)].err:
                low = k
            if self.memo[(grid, k)].err <= target:
                break
        return lo + 1 if low is None else low

    def _unmoved(self, grids, target: float) -> bool:
        """Did every run on each of ``grids`` have one error, failing the target, within
        UNMOVED of each other (neither the step nor the grid moved it)?"""
        errs = [p.err for (g, _), p in self.memo.items() if g in grids]
        if {g for (g, _) in self.memo if g in grids} != set(grids):
            return False
        if not all(math.isfinite(e) and e > target for e in errs):
            return False
        return max(errs) - min(errs) <= UNMOVED * min(errs)

    def cheapest(self, target: float) -> Found[G] | None:
        """The cheapest run found with error <= target, or None within the budget."""
        self._best = None
        top = len(self.divisors) - 1
        for pos, grid in enumerate(self.grids):
            if pos >= UNMOVED_GRIDS and self._unmoved(self.grids[pos - UNMOVED_GRIDS:pos],
                                                      target):  # fmt: skip
                break  # refinement stopped changing the error: no finer grid will
            first = self.first_index(grid)
            if first is None:
                continue
            start = self._start(grid, first, target)
            if start > top or self._left_out(grid, start, target):
                break  # so is every finer grid's start: no later start, no cheaper run
            i, p = start, self.point(grid, start)
            if not math.isfinite(p.cost):
                break  # the solver cannot run this: no finer grid will do better
            # the step before start is known to fail (temporal rule): bisection starts there
            failed = start - 1 if start > first else None
            before = None
            plateau = 0
            reached = True  # False: this grid cannot meet the target
            while not p.err <= target:
                failed, j = i, self.halved(i)
                if j > top or self._left_out(grid, j, target):
                    reached = False
                    break
                q = self.point(grid, j)
                if not math.isfinite(q.cost):  # refused (e.g. too many steps): grid done
                    reached = False
                    break
                stalled = math.isfinite(p.err) and q.err > SATURATED * p.err
                plateau = plateau + 1 if stalled else 0
                if not q.err <= target and plateau > PLATEAU:
                    reached = False  # no step helps: an error neither grid nor step moves
                    break
                if not q.err <= target and stalled:
                    if before is not None and q.err > p.err < self.memo[(grid, before)].err:
                        low = self._valley(grid, before, j, target)
                        if self.point(grid, low).err <= target:
                            failed, i, p = before, low, self.memo[(grid, low)]
                            break
                    if self._spatial(grid, j, q, target):
                        reached = False  # the step no longer matters: this grid cannot get there
                        break
                before, i, p = i, j, q
            if not reached:
                continue
            lo, hi = failed, i
            if lo is not None and not self._left_out(grid, lo + 1, target):
                while hi - lo > 1:
                    mid = (lo + hi) // 2
                    if self.point(grid, mid).err <= target:
                        hi = mid
                    else:
                        lo = mid
            found = Found(grid, hi, self.memo[(grid, hi)])
            if self._best is None or found.point.cost < self._best.point.cost:
                self._best = found
        return self._best

    def cheapest_made(self, target: float) -> Found[G] | None:
        """Of the runs evaluated so far, the cheapest with error <= target (the answer of a
        search stopped part-way)."""
        met = [(p.cost, key) for key, p in self.memo.items() if p.err <= target]
        if not met:
            return None
        grid, index = min(met, key=lambda m: m[0])[1]
        return Found(grid, index, self.memo[(grid, index)])

    def scan(self, target: float, bound: float) -> Found[G] | None:
        """Every (grid, step) of the ladder predicted to cost less than ``bound`` [s],
        evaluated: the cheapest with error <= target (the dense check of ``cheapest``)."""
        best: Found[G] | None = None
        for grid in self.grids:
            first = self.first_index(grid)
            if first is None:
                continue
            if self.predicted(grid, first) >= bound:
                break
            i = first
            while i < len(self.divisors) and self.predicted(grid, i) < bound:
                p = self.point(grid, i)
                if p.err <= target and (best is None or p.cost < best.point.cost):
                    best = Found(grid, i, p)
                i += 1
        return best
