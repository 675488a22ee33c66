"""An a-posteriori estimate of one run's error from the method's own refinement
(Richardson): the relative maximum error of v(L, t) over the run, the metric the harness
measures against a converged reference (``signal.relative_errors``), split into its
temporal and spatial parts.

Each part is read off three runs of one family, h_c = 2 h (coarse), h (the run) and
h_f = h / 2 (fine), with h the step (temporal part) or 1 / grid (spatial part). Where the
error is e(h) = E (h / h_run)^p, the differences d_f = |v - v_f| and d_c = |v_c - v| are
E (1 - 2^-p) and E (2^p - 1), so

    E = d_f / (1 - 2^-p),    and    d_c / d_f = 2^p    (the check of the asymptotic range).

With the method's known order p (``Hints.error_orders``) the run is in its asymptotic
range when the observed order log2(d_c / d_f) lies within ORDER_SLACK of p; otherwise the
estimate says "unreliable" rather than give a number. Without a known order the observed
one is used, and must be at least MIN_ORDER. Where 2 h is no admissible level (below the
smallest grid, or a step the scheme is not predicted stable at), or is itself outside the
asymptotic range, the family h, h / 2, h / 4 is checked instead (at about four times the
cost). Where both families show the same order (within ORDER_SLACK, at least MIN_ORDER)
but not the method's, the error follows that power law at two resolutions (the fourth-order
composition before it resolves every excited mode): the estimate uses it and says so. A
run predicted unstable gets no estimate.

The explicit grids bound dt by h (dt_max ~ h^2, ~ h^4 with Kelvin-Voigt damping), so their
spatial family refines along the diagonal: the coarser grid at 4 dt, the finer at dt / 4 or
the next smaller power of 2 it admits. Its differences then hold both parts and give the
total; the temporal part is the step family's, and the spatial the rest (where the step
family fails its check, its bound, twice the run's difference, splits the total). Their
finer family would cost 64 times the run, so it is not tried. The implicit methods' parts
are independent and add, as signed histories, (v - v_f) / (1 - 2^-p) for each family: the
estimate is the maximum of the sum, so that where the two parts cancel in the run's own
error (the valleys the frontier search finds) they cancel in the estimate too.

The refinement runs cost a known multiple of the run's (``ErrorEstimate.cost_ratio``):
about 2.5 for the step family (2 dt and dt / 2), plus the grid family's (a grid twice as
fine costs about twice as much per step, eight times on the explicit grids' diagonal). No
level may take more than MAX_WORK times the run's steps x unknowns (a damped explicit
grid's finer level at dt / 16 takes 32): beyond, the estimate says why it has no number.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cache

import numpy as np
from scipy.optimize import brentq

from qrbench.solvers.hints import error_orders, refined_grid
from qrbench.solvers.results import SolverError

ORDER_SLACK = 1.0  # observed order within p -+ this: in the asymptotic range
MIN_ORDER = 1.0  # an unknown order must be observed at least this large
AT_ROUNDING = 1e-11  # differences below this (relative) are rounding: the error is below it
NEGLIGIBLE = 0.05  # a part whose differences are below this of the other part's error
MAX_WORK = 40.0  # no refinement run of more than this many times the run's steps x unknowns


@dataclass(frozen=True)
class ErrorEstimate:
    """The estimate of a run's relative maximum error of v(L, t).

    ``status``: ``ok`` (``total``, ``temporal`` and ``spatial`` are numbers), ``unreliable``
    (the run is not in its asymptotic range, or a refinement run failed: ``why`` says which)
    or ``none`` (the method has no refinement rule). ``orders`` holds the observed order of
    each family; ``cost_s`` is the refinement runs' CPU time [s], ``cost_ratio`` that over
    the run's own."""

    status: str
    why: str
    total: float | None = None
    temporal: float | None = None
    spatial: float | None = None
    orders: dict = field(default_factory=dict)
    cost_s: float = 0.0
    cost_ratio: float = 0.0

    def as_dict(self) -> dict:
        """The estimate as flat fields (a JSON summary's or a row's), None for no number."""
        out = {"error_estimate": self.total, "error_temporal": self.temporal,
               "error_spatial": self.spatial, "estimate_status": self.status,
               "estimate_why": self.why, "estimate_cost_ratio": self.cost_ratio,
               **{f"order_{k}": v for k, v in self.orders.items()}}  # fmt: skip
        return {k: None if isinstance(v, float) and not math.isfinite(v) else v
                for k, v in out.items()}  # fmt: skip


@dataclass(frozen=True)
class Family:
    """One refinement family's verdict: the error E of the run, the observed order, and
    why it is unreliable ("" when it is not)."""

    error: float
    order: float
    why: str
    bound: float = math.inf  # the run's difference to its next finer level
    factor: float = math.nan  # error / bound: 1 / (1 - r^p) for the run's next finer level
    history: np.ndarray | None = None  # the signed error history, factor (v - v_next) / peak
    note: str = ""  # how a number was obtained, where not the plain rule


def richardson(r, d, known: float | None) -> Family:
    """E of the run from three levels of scales r = (r0, r1, r2) (h / h_run, one of them 1,
    coarsest first) and their differences d = (|v0 - v1|, |v1 - v2|): with
    v_i = v* + E r_i^p w, d = E (r0^p - r1^p, r1^p - r2^p). The observed order solves
    d0 / d1 = (r0^p - r1^p) / (r1^p - r2^p); ``known`` is the method's order, or None."""
    top = max(d)
    if top < AT_ROUNDING:
        return Family(top, math.nan, "", top, 1.0)
    if min(d) <= 0.0:
        return Family(math.nan, math.nan, "two levels agree exactly: no order to check")

    def ratio(p):
        return (r[0] ** p - r[1] ** p) / (r[1] ** p - r[2] ** p)

    target = d[0] / d[1]
    lo, hi = 0.05, 30.0
    if not ratio(lo) < target < ratio(hi):
        return Family(math.nan, math.nan, f"the differences' ratio {target:.3g} fits no "
                      "order: outside the asymptotic range", d[r.index(1.0)])  # fmt: skip
    i = r.index(1.0)  # the run, and the next finer level after it
    observed = brentq(lambda p: ratio(p) - target, lo, hi)
    if known is not None and abs(observed - known) > ORDER_SLACK:
        return Family(math.nan, observed, f"observed order {observed:.2f}, not the method's "
                      f"{known:g}: outside the asymptotic range", d[i])  # fmt: skip
    if known is None and observed < MIN_ORDER:
        return Family(math.nan, observed, f"observed order {observed:.2f} < {MIN_ORDER:g}: "
                      "not converging at this resolution", d[i])  # fmt: skip
    p = known if known is not None else observed
    factor = 1.0 / (1.0 - r[i + 1] ** p)
    return Family(d[i] * factor, observed, "", d[i], factor)


def negligible(part: Family, other: Family) -> Family:
    """``part`` where its order check failed but its levels differ by under NEGLIGIBLE of
    the other part's error: its order does not matter then (``bounded``)."""
    if not part.why or other.why or not part.bound < NEGLIGIBLE * other.error:
        return part
    return bounded(part)


def bounded(part: Family) -> Family:
    """A family whose order is not trusted: twice its run's difference (the order-1 bound
    of E) stands for its error."""
    history = None if part.history is None else 2.0 * part.history / part.factor
    return Family(2.0 * part.bound, part.order, "", part.bound, 2.0, history)


def estimate_error(solver, mech, grid, dt: float, run) -> ErrorEstimate:
    """The estimate for ``run``, the Solution of ``solver`` on (mech, grid, dt) (module
    docstring); every refinement run samples the run's own times that all levels step on."""
    if not run.completed:
        return ErrorEstimate("unreliable", f"the run is {run.status}: nothing to refine")
    verdict = solver.stability(mech, grid, dt)
    if not verdict.stable:
        return ErrorEstimate("unreliable", "the run is predicted unstable ("
                             f"{'; '.join(verdict.violated)}): no refinement of it is")  # fmt: skip
    p_time, p_space = error_orders(solver)
    coarse, fine, finer = (refined_grid(solver, grid, f) for f in (0.5, 2.0, 4.0))
    if fine is None:
        why = f"{solver.name} gives no grid finer than {solver.grid_str(grid)}: no estimate"
        return ErrorEstimate("none", why)

    work = solver.size(grid) / dt  # unknowns x steps, per unit of time

    @cache  # asked of a level both where the families are chosen and where it is run
    def admissible(g, k) -> bool:  # a level the scheme runs, at a bounded multiple of the cost
        return (g is not None and solver.size(g) / k <= MAX_WORK * work
                and solver.stability(mech, g, k).stable)  # fmt: skip

    explicit = math.isfinite(verdict.dt_max)
    time_up = admissible(grid, 2.0 * dt)
    finer_steps = [(grid, dt), (grid, dt / 2), (grid, dt / 4)]
    steps = [[(grid, 2.0 * dt), (grid, dt), (grid, dt / 2)], finer_steps] if time_up else \
        [finer_steps]  # fmt: skip
    finer_grids = [(grid, dt), (fine, dt), (finer, dt)]
    if explicit:  # the finer grid at a step it admits: dt / 4 (dt_max ~ h^2), less if damped
        shrink = next((2.0**m for m in range(2, 9) if admissible(fine, dt / 2.0**m)), 4.0)
        # the coarser grid at 4 dt; where halving rounds a region's count up (19 / 2 to 10)
        # its limit can fall just short of 4 dt, and the count rounded down is the level
        # (``spacing`` takes its true ratio)
        down = refined_grid(solver, grid, 0.5 - 1e-9)
        coarse = next((g for g in (coarse, down) if admissible(g, 4.0 * dt)), coarse)
        space = [[(coarse, 4.0 * dt), (grid, dt), (fine, dt / shrink)]]
    elif admissible(coarse, dt):
        space = [[(coarse, dt), (grid, dt), (fine, dt)], finer_grids]
    else:
        space = [finer_grids]
    every = (2 if time_up else 1) * (4 if explicit else 1)  # the coarsest step, in steps of dt
    n = [round(t / dt) for t in run.t]
    keep = [i for i, s in enumerate(n) if s % every == 0]
    t_common = run.t[keep]
    scale = max(float(abs(run.v_tip).max()), 1e-300)
    histories = {(grid, dt): run.v_tip[keep]}
    cost = [0.0]

    def history(g, k):
        if (g, k) not in histories:
            histories[g, k] = None
            if admissible(g, k):
                try:
                    sol = solver.solve(mech, g, k, run.t[-1], t_eval=t_common)
                except SolverError:
                    sol = None
                if sol is not None:
                    cost[0] += sol.cpu_s
                    histories[g, k] = sol.v_tip if sol.completed else None
        return histories[g, k]

    def unusable(g, k) -> str:  # why a level gave no history: one reason, the first that holds
        if g is None:
            return "no such grid (below the smallest, or beyond the largest)"
        if solver.size(g) / k > MAX_WORK * work:
            return f"over {MAX_WORK:g} times the run's work"
        if not solver.stability(mech, g, k).stable:
            return "predicted unstable"
        return "did not complete (it diverged, or the solver refused it)"

    def family(levels, known) -> Family:
        vs = [history(g, k) for g, k in levels]
        if any(v is None for v in vs):
            (g, k) = next(level for level, v in zip(levels, vs, strict=True) if v is None)
            shown = solver.grid_str(g) if g else "-"
            return Family(math.nan, math.nan, f"the refinement run {shown} at dt = {k:.4g} s: "
                          f"{unusable(g, k)}")  # fmt: skip
        d = tuple(float(abs(vs[i] - vs[i + 1]).max()) / scale for i in (0, 1))
        found = richardson(tuple(spacing(g, k) for g, k in levels), d, known)
        i = levels.index((grid, dt))
        # the failed check's order-1 factor, kept for ``negligible``
        factor = found.factor if math.isfinite(found.factor) else 1.0
        return replace(found, factor=factor, history=factor * (vs[i] - vs[i + 1]) / scale)

    def spacing(g, k) -> float:  # h / h_run of a level: its step's, or its grid's
        if g == grid:
            return k / dt
        return math.prod(a / b for a, b in zip(grid, g, strict=True)) ** (1.0 / len(grid))

    def checked(candidates, known) -> Family:
        """The first family of levels in its asymptotic range: where the coarse level is
        outside it, the run, its finer and its finest level may still be inside. Where
        both show the same order, not the method's, the error follows that power law at
        two resolutions: the estimate takes it, and says so."""
        tried = []
        for levels in candidates:
            found = family(levels, known)
            if not found.why:
                return found
            tried.append(found)
        orders = [f.order for f in tried]
        if (len(tried) == 2 and known is not None and min(orders) >= MIN_ORDER
                and abs(orders[0] - orders[1]) <= ORDER_SLACK):  # fmt: skip
            own = family(candidates[-1], None)
            note = (f"observed order {own.order:.2f} at two resolutions, not the method's "
                    f"{known:g}: estimated with it")  # fmt: skip
            return replace(own, note=note)
        return found

    t_raw, s_raw = checked(steps, p_time), checked(space, p_space)
    t_fam, s_fam = negligible(t_raw, s_raw), negligible(s_raw, t_raw)
    if explicit and t_fam.why and not s_fam.why and t_fam.history is not None:
        # the diagonal holds both parts: the total stands, the step family only splits it
        t_fam = replace(bounded(t_fam), note=f"temporal part bounded ({t_fam.why})")
    orders = {"temporal": t_fam.order, "spatial": s_fam.order}
    ratio = cost[0] / run.cpu_s if run.cpu_s > 0 else math.inf
    why = "; ".join(f"{part}: {f.why}" for part, f in (("temporal", t_fam), ("spatial", s_fam))
                    if f.why)  # fmt: skip
    if why:
        return ErrorEstimate("unreliable", why, orders=orders, cost_s=cost[0], cost_ratio=ratio)
    # signed histories, so that parts of opposite sign cancel as in the run's own error
    assert t_fam.history is not None and s_fam.history is not None  # no why: a history
    if explicit:  # the diagonal holds both parts
        total_h, spatial_h = s_fam.history, s_fam.history - t_fam.history
    else:
        total_h, spatial_h = t_fam.history + s_fam.history, s_fam.history
    total, spatial = float(abs(total_h).max()), float(abs(spatial_h).max())
    temporal = float(abs(t_fam.history).max())
    how = ("Richardson on dt and on the grid along the stable diagonal" if explicit else
           "Richardson on dt and on the grid")  # fmt: skip
    notes = [f"{part}: {f.note}" for part, f in (("temporal", t_fam), ("spatial", s_fam))
             if f.note]  # fmt: skip
    if total < 0.5 * max(temporal, spatial):
        notes.append(f"the parts ({temporal:.2g}, {spatial:.2g}) cancel: the error may be "
                     "smaller still")  # fmt: skip
    why = "; ".join([f"{how}: extra runs x{ratio:.1f} the run's CPU time", *notes])
    return ErrorEstimate("ok", why, total, temporal, spatial, orders, cost[0], ratio)
