"""An a-posteriori estimate of one run's error from the method's own refinement
(Richardson): the relative maximum error of v(L, t) over the run, the metric the harness
measures against a converged reference (``signal.relative_errors``), split into its
temporal and spatial parts.

Each part is read off three runs of one family, h_c = 2 h (coarse), h (the run) and
h_f = h / 2 (fine), with h the step (temporal part) or 1 / grid (spatial part). Where the
error is e(h) = E (h / h_run)^p, the differences d_f = |v - v_f| and d_c = |v_c - v| are
E (1 - 2^-p) and E (2^p - 1), so

    E = d_f / (1 - 2^-p),    and    d_c / d_f = 2^p    (the check of the asymptotic range).

With the method's known order p (``Solver.error_orders``) the run is in its asymptotic
range when the observed order log2(d_c / d_f) lies within ORDER_SLACK of p; otherwise the
estimate says "unreliable" rather than give a number. Without a known order the observed
one is used, and must be at least MIN_ORDER. Where 2 h is no admissible level (below the
smallest grid, or a step the scheme is not predicted stable at) the family is h, h / 2,
h / 4 instead, with the same rule.

The explicit grids bound dt by h (dt_max ~ h^2), so their spatial family refines along the
diagonal: each grid at the same fraction of its own largest stable step. Its differences
then hold both parts and give the total; the temporal part is the step family's, and the
spatial the rest. The implicit methods' parts are independent and add.

The refinement runs cost a known multiple of the run's (``ErrorEstimate.cost_ratio``):
about 2.5 for the step family (2 dt and dt / 2), plus the grid family's (a grid twice as
fine costs about twice as much per step, eight times on the explicit grids' diagonal).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from scipy.optimize import brentq

from .results import SolverError

ORDER_SLACK = 1.0  # observed order within p -+ this: in the asymptotic range
MIN_ORDER = 1.0  # an unknown order must be observed at least this large
AT_ROUNDING = 1e-11  # differences below this (relative) are rounding: the error is below it
NEGLIGIBLE = 0.05  # a part whose differences are below this of the other part's error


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


def richardson(r, d, known: float | None) -> Family:
    """E of the run from three levels of scales r = (r0, r1, r2) (h / h_run, one of them 1,
    coarsest first) and their differences d = (|v0 - v1|, |v1 - v2|): with
    v_i = v* + E r_i^p w, d = E (r0^p - r1^p, r1^p - r2^p). The observed order solves
    d0 / d1 = (r0^p - r1^p) / (r1^p - r2^p); ``known`` is the method's order, or None."""
    top = max(d)
    if top < AT_ROUNDING:
        return Family(top, math.nan, "", top)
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
    return Family(d[i] / (1.0 - r[i + 1] ** p), observed, "", d[i])


def negligible(part: Family, other: Family) -> Family:
    """``part`` where its order check failed but its levels differ by under NEGLIGIBLE of
    the other part's error: its order does not matter then, and twice its run's difference
    (the order-1 bound of E) stands for its error."""
    if not part.why or other.why or not part.bound < NEGLIGIBLE * other.error:
        return part
    return Family(2.0 * part.bound, part.order, "", part.bound)


def estimate_error(solver, mech, grid, dt: float, run) -> ErrorEstimate:
    """The estimate for ``run``, the Solution of ``solver`` on (mech, grid, dt) (module
    docstring); every refinement run samples the run's own times that all levels step on."""
    if not run.completed:
        return ErrorEstimate("unreliable", f"the run is {run.status}: nothing to refine")
    p_time, p_space = solver.error_orders()
    coarse, fine, finer = (solver.refined_grid(grid, f) for f in (0.5, 2.0, 4.0))
    if fine is None:
        why = f"{solver.name} gives no grid finer than {solver.grid_str(grid)}: no estimate"
        return ErrorEstimate("none", why)

    def admissible(g, k) -> bool:
        return g is not None and solver.stability(mech, g, k).stable

    explicit = math.isfinite(solver.stability(mech, grid, dt).dt_max)
    time_up = admissible(grid, 2.0 * dt)
    steps = [(grid, 2.0 * dt), (grid, dt), (grid, dt / 2)] if time_up else \
        [(grid, dt), (grid, dt / 2), (grid, dt / 4)]  # fmt: skip
    if explicit:  # each grid at the run's fraction of its largest step (dt_max ~ h^2)
        space = [(coarse, 4.0 * dt), (grid, dt), (fine, dt / 4)]
    elif admissible(coarse, dt):
        space = [(coarse, dt), (grid, dt), (fine, dt)]
    else:
        space = [(grid, dt), (fine, dt), (finer, dt)]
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

    def family(levels, known) -> Family:
        vs = [history(g, k) for g, k in levels]
        if any(v is None for v in vs):
            bad = next(f"{solver.grid_str(g) if g else '-'} at dt = {k:.4g} s"
                       for (g, k), v in zip(levels, vs, strict=True) if v is None)  # fmt: skip
            return Family(math.nan, math.nan, f"the refinement run {bad} is not admissible "
                          "or did not complete")  # fmt: skip
        d = tuple(float(abs(vs[i] - vs[i + 1]).max()) / scale for i in (0, 1))
        return richardson(tuple(spacing(g, k) for g, k in levels), d, known)

    def spacing(g, k) -> float:  # h / h_run of a level: its step's, or its grid's
        if g == grid:
            return k / dt
        return math.prod(a / b for a, b in zip(grid, g, strict=True)) ** (1.0 / len(grid))

    t_raw, s_raw = family(steps, p_time), family(space, p_space)
    t_fam, s_fam = negligible(t_raw, s_raw), negligible(s_raw, t_raw)
    orders = {"temporal": t_fam.order, "spatial": s_fam.order}
    ratio = cost[0] / run.cpu_s if run.cpu_s > 0 else math.inf
    why = "; ".join(f"{part}: {f.why}" for part, f in (("temporal", t_fam), ("spatial", s_fam))
                    if f.why)  # fmt: skip
    if why:
        return ErrorEstimate("unreliable", why, orders=orders, cost_s=cost[0], cost_ratio=ratio)
    if explicit:  # the diagonal holds both parts
        total = max(s_fam.error, t_fam.error)
        spatial = total - t_fam.error
    else:
        total, spatial = t_fam.error + s_fam.error, s_fam.error
    how = ("Richardson on dt and on the grid along the stable diagonal" if explicit else
           "Richardson on dt and on the grid")  # fmt: skip
    return ErrorEstimate("ok", f"{how}: extra runs x{ratio:.1f} the run's CPU time", total,
                         t_fam.error, spatial, orders, cost[0], ratio)  # fmt: skip
