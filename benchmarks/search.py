"""The cost-frontier search: for one solver on one case, the cheapest run whose error meets a
target, found by walking the solver's grid ladder and bisecting the step on each grid.

Steps are ``sample_dt / d`` for d on ``DIVISORS`` (whole numbers about 2^(1/6) apart), so a
run's samples fall on the case's sample interval. For each grid, coarsest first:

1. the first candidate is the largest step the scheme admits (``first_index``: for an
   explicit scheme the predicted stable step, for an implicit one the sample interval);
2. the step is halved (d doubled) until the error meets the target, or stops falling
   because the grid's spatial error dominates, or the next run is predicted to cost more
   than the budget or than the best run found so far. A halving that gains less than 20 %
   is read as the grid's spatial floor unless the scheme admits steps up to the sample
   interval (an implicit one: steps that leave modes of the grid unresolved) and the next
   finer grid at the same step has the same error (within 5 %): then the error is temporal
   (a mode the step does not yet resolve, a plateau shared by every grid) and the halving
   goes on, for at most ``PLATEAU`` halvings without gain. A scheme whose stable step is
   shorter resolves every mode it carries at that step, so its stalls are spatial;
   When a halving makes the error grow after the one before made it fall, the spatial and
   temporal errors have opposite signs and cancel in between: the valley between those
   steps is searched for its lowest point (ternary search on the ladder), which counts if
   it meets the target;
3. between the last failing and the first passing step, bisection finds the largest passing
   step; its failing neighbour on the divisor ladder has then been evaluated too.

The walk stops at the first grid whose cheapest admissible run is predicted to cost more
than the best so far (finer grids cost more per step and need no larger step) or than the
budget, and at a run that failed (the solver refused the case or grid). Predicted cost
is the CPU time per step measured on the grid (before its first run, that of the next
coarser grid, a lower bound) times the step count.

``scan`` is the check of this search: every grid of the ladder and every candidate step
predicted to cost less than a given bound, evaluated, and the cheapest that meets the
target. Error, cost and evaluation come from the caller, so the same code searches real
runs and, in the tests, synthetic error and cost surfaces.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass

import numpy as np

SATURATED = 0.8  # a halving that keeps more than this fraction of the error gains nothing
SAME = 0.05  # errors of two grids this close (relative) are one temporal error
PLATEAU = 8  # halvings a temporal plateau may last (the large crank's lasts about five)


@dataclass(frozen=True)
class Point:
    """One evaluated run: the error it may claim (inf when it diverged or failed) and its
    cost [CPU s] over ``steps`` steps."""

    err: float
    cost: float
    steps: int


@dataclass(frozen=True)
class Found:
    grid: Hashable
    index: int  # position on the divisor ladder
    point: Point


class FrontierSearch:
    """The search over one solver's grids on one case; evaluations are memoised and shared
    between targets and with ``scan``."""

    def __init__(self, grids: Sequence[Hashable], divisors: np.ndarray,
                 first_index: Callable[[Hashable], int | None],
                 evaluate: Callable[[Hashable, int], Point], steps: Callable[[int], int],
                 max_run_s: float):  # fmt: skip
        self.grids = list(grids)
        self.divisors = divisors
        self.first_index = first_index
        self._evaluate = evaluate
        self.steps = steps
        self.max_run_s = max_run_s
        self.memo: dict[tuple[Hashable, int], Point] = {}
        self._per_step: dict[Hashable, float] = {}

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
        """Predicted cost [s] of the run (grid, index) from the per-step costs measured."""
        if grid in self._per_step:
            per = self._per_step[grid]
        else:  # a lower bound: the nearest coarser grid measured
            pos = self.grids.index(grid)
            per = max([self._per_step[g] for g in self.grids[:pos] if g in self._per_step],
                      default=0.0)  # fmt: skip
        return per * self.steps(int(self.divisors[index]))

    def _too_dear(self, grid, index: int, best: Found | None) -> bool:
        cost = self.predicted(grid, index)
        return cost > self.max_run_s or (best is not None and cost >= best.point.cost)

    def _spatial(self, grid, index: int, p: Point, best: Found | None) -> bool:
        """Is p's error the grid's own? Yes unless the scheme's step is free and the next
        finer grid at the same step (when affordable) has the same error."""
        pos = self.grids.index(grid)
        if pos + 1 == len(self.grids) or self.first_index(grid) > 0:
            return True
        finer = self.grids[pos + 1]
        first = self.first_index(finer)
        if first is None or index < first or self._too_dear(finer, index, best):
            return True
        return not abs(self.point(finer, index).err - p.err) <= SAME * p.err

    def _valley(self, grid, lo: int, hi: int, best: Found | None) -> int:
        """The ladder position of the smallest error strictly between lo and hi (ternary
        search: |error| falls, then rises), among the runs within the cost bounds."""
        a, b = lo, hi
        while b - a > 2:
            m1, m2 = a + (b - a) // 3, b - (b - a) // 3
            if self._too_dear(grid, m2, best) or (
                self.point(grid, m1).err <= self.point(grid, m2).err
            ):
                b = m2
            else:
                a = m1
        inside = [k for k in range(a, b + 1) if lo < k < hi and not self._too_dear(grid, k, best)]
        return min(inside or [lo + 1], key=lambda k: self.point(grid, k).err)

    def cheapest(self, target: float) -> Found | None:
        """The cheapest run found with error <= target, or None within the budget."""
        best: Found | None = None
        top = len(self.divisors) - 1
        for grid in self.grids:
            first = self.first_index(grid)
            if first is None or first > top:
                continue
            if self._too_dear(grid, first, best):
                break
            i, p = first, self.point(grid, first)
            if not math.isfinite(p.cost):
                break  # the solver cannot run this: no finer grid will do better
            failed = before = None
            plateau = 0
            while not p.err <= target:
                failed, j = i, self.halved(i)
                if j > top or self._too_dear(grid, j, best):
                    p = None
                    break
                q = self.point(grid, j)
                if not math.isfinite(q.cost):  # refused (e.g. too many steps): grid done
                    p = None
                    break
                stalled = math.isfinite(p.err) and q.err > SATURATED * p.err
                plateau = plateau + 1 if stalled else 0
                if not q.err <= target and plateau > PLATEAU:
                    p = None  # no step helps: an error neither grid nor step moves
                    break
                if not q.err <= target and stalled:
                    if before is not None and q.err > p.err < self.memo[(grid, before)].err:
                        low = self._valley(grid, before, j, best)
                        if self.point(grid, low).err <= target:
                            failed, i, p = before, low, self.memo[(grid, low)]
                            break
                    if self._spatial(grid, j, q, best):
                        p = None  # the step no longer matters: this grid cannot get there
                        break
                before, i, p = i, j, q
            if p is None:
                continue
            lo, hi = failed, i
            if lo is not None and not self._too_dear(grid, lo + 1, best):
                while hi - lo > 1:
                    mid = (lo + hi) // 2
                    if self.point(grid, mid).err <= target:
                        hi = mid
                    else:
                        lo = mid
            found = Found(grid, hi, self.memo[(grid, hi)])
            if best is None or found.point.cost < best.point.cost:
                best = found
        return best

    def scan(self, target: float, bound: float) -> Found | None:
        """Every (grid, step) of the ladder predicted to cost less than ``bound`` [s],
        evaluated: the cheapest with error <= target (the dense check of ``cheapest``)."""
        best: Found | None = None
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
