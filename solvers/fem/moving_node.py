"""fem: moving-node cubic Hermite beam elements, the paper's FEM comparator done properly.

Region r (1: 0 <= x <= x1, 2: x1 <= x <= L) of length s_r(t) (x1, L - x1) is mapped onto
xi in [0, 1] exactly as the variable grid maps it (eqs. 18-19), and cut into n_r equal
elements, so the nodes ride with the regions and one node always sits on the joint. On each
region v = w(xi, t) = N(xi) q with Hermite cubics N in xi and nodal values and xi-slopes q;
the generalized coordinates are the nodal values and *physical* slopes z, q = S(t) z with
S = diag(1, s_r, 1, s_r, ...), so one rotation is shared at the joint (slope continuity
built in, curvature continuity natural) and v = 0 there and at O.

The material velocity v_t|x = w_t + g (xi - xi0) w_xi (g = -x1_t/x1, xi0 = 0 in region 1;
g = x1_t/(L - x1), xi0 = 1 in region 2) carries the convective terms of the moving nodes into
the kinetic energy of eq. (4); with U of eq. (9) and the tip's T_BC, T_C and delta W (the
coefficients of ``solvers.tip``), Lagrange's equations give

    A z_tt + (A_t + B - B^T) z_t + (B_t - C + K) z = b - a_t

for T = z_t^T A z_t / 2 + z_t^T B z + z^T C z / 2 + z_t^T a + z^T b (+ terms free of z).
Each of A, B, C, K is a fixed combination of four constant banded matrices of xi-integrals
(N^T N, (xi - xi0) N^T N', (xi - xi0)^2 N'^T N', N''^T N'') with scalars of the kinematics,
so a step assembles O(n) band entries and solves one banded system; nothing is re-integrated.
Time integration: Newmark average acceleration (``solvers.newmark``), unconditionally
stable and energy-conserving for frozen coefficients, so dt is chosen by accuracy alone.
"""

from __future__ import annotations

import numba
import numpy as np

from qrbench.solvers.base import PeriodicStepper, Raw, Solver, Verdict
from qrbench.solvers.fem.frozen import omega_max
from qrbench.solvers.fem.loads import element_loads
from qrbench.solvers.fem.matrices import (
    BW,
    acceleration,
    assemble,
    band_solve,
    constants,
    constrain,
    free_dofs,
)
from qrbench.solvers.hints import Hints, region_lengths
from qrbench.solvers.jit import JIT
from qrbench.solvers.kinematics import frame, frozen_frame, kin_params, kinematics
from qrbench.solvers.loop import (
    any_beyond,
    node_check_due,
    record,
    snapshot_due,
    stop_asked,
    stop_flag,
    tip_diverged,
)
from qrbench.solvers.mechanism import Mechanism
from qrbench.solvers.newmark import correct, predict, substeps, verdict


@numba.njit(**JIT)
def newmark(c1, c2, n1, n2, kin, dt, ends, n_steps, d, v, sample_steps, out_tip, snap_steps,
            out_state, frozen_x1, v_bound, peak, stop):  # fmt: skip
    """Average-acceleration Newmark steps (``ends``: the substeps of ``solvers.newmark``)
    from the state (d, v) at t = 0, updated in place; tip samples at ``sample_steps``,
    the state (d, v) at ``snap_steps`` into the rows of ``out_state``. Every work array is
    made once.
    ``frozen_x1`` > 0 freezes the joint there with every rate zero (for the energy and
    frequency checks). The run diverges when |v(L)| exceeds ``v_bound`` or turns non-finite
    at a step, or any nodal deflection does at a node check (``solvers.loop``, whose
    contract the loop keeps); ``peak[0]`` is raised to the largest |v(L)| of every step.
    Returns (steps done, diverged)."""
    nd = d.size
    S = np.zeros((nd, 2 * BW + 1))
    rhs = np.zeros(nd)
    # the predicted state, padded by BW zeros at each end for the assembly's residual
    dpp, vpp = np.zeros(nd + 2 * BW), np.zeros(nd + 2 * BW)
    dp, vp = dpp[BW : BW + nd], vpp[BW : BW + nd]
    acc = np.zeros(nd)
    w = np.zeros((9, 4))
    fixed = (0, 2 * n1)
    tip = 2 * (n1 + n2)

    def frame_at(t):
        if frozen_x1 > 0.0:
            return frozen_frame(frozen_x1)
        return frame(t, kin)

    # a_0 from M a_0 = f - D v - K d at t = 0
    dp[:] = d
    vp[:] = v
    acceleration(c1, c2, n1, n2, kin, frame_at(0.0), dpp, vpp, S, rhs, w)
    acc[:] = rhs
    s_i, p_i = record(0, sample_steps, 0, d[tip], out_tip), 0
    if snapshot_due(0, snap_steps, 0):
        out_state[0, :nd], out_state[0, nd:] = d, v
        p_i = 1
    for j in range(n_steps):
        if stop_asked(j, stop):
            return j, False
        prev = 0.0
        for end in ends:
            h = (end - prev) * dt
            prev = end
            predict(d, v, acc, h, dp, vp)
            assemble(c1, c2, n1, n2, kin, frame_at((j + end) * dt), 1.0, 0.5 * h, 0.25 * h * h,
                     dpp, vpp, S, rhs, w)  # fmt: skip
            for c in fixed:
                constrain(S, rhs, c)
            band_solve(S, rhs)
            acc[:] = rhs
            correct(dp, vp, acc, h, d, v)
        if tip_diverged(d[tip], v_bound, peak):
            return j + 1, True
        if node_check_due(j + 1, n_steps) and any_beyond(d, 0, 2, v_bound):  # deflections
            return j + 1, True
        s_i = record(s_i, sample_steps, j + 1, d[tip], out_tip)
        if snapshot_due(p_i, snap_steps, j + 1):
            out_state[p_i, :nd], out_state[p_i, nd:] = d, v
            p_i += 1
    return n_steps, False


class MovingNodeFEM(Solver, PeriodicStepper):
    """Moving-node cubic Hermite elements; grid spec ``n1,n2`` (elements per region)."""

    name = "fem"
    grid_fields = ("n1", "n2")
    grid_help = "'n1,n2' (elements in regions 1 and 2, e.g. '3,3')"
    min_grid = (1, 1)
    plan_bound = 12
    models_damping = ("eta", "c")
    options = {"time_order": 2}
    # the Newmark step's order in time; cubic Hermite elements, whose frequencies converge
    # at order 4 (tests/test_fem.py)
    hints = Hints(search_options={"time_order": (2, 4)}, search_bound=48,
                  grid_weights=region_lengths, step_cost=(3.3e-7, 2.8e-8),
                  step_cost_options={("time_order", 4): (1.5e-6, 1.4e-7)},
                  error_orders=lambda opts: (float(opts["time_order"]), 4.0))

    def __init__(self, **options):
        super().__init__(**options)
        self.ends = substeps(self.opts["time_order"])

    def setup(self, mech: Mechanism, grid) -> None:
        constants(*grid)  # the constant integrals, outside the timed solve

    def size(self, grid) -> int:
        return 2 * sum(grid)  # nodal values and slopes, less the two pinned values

    def stability(self, mech: Mechanism, grid, dt: float) -> Verdict:
        """``newmark.verdict``: the coefficients here vary with the crank, slowly against
        the rod's periods, and a long run checks that no numerical growth appears
        (``tests/test_fem.py``). A parametric resonance of the mechanism itself would be
        physics, not the integrator."""
        return verdict(mech, self.highest_frequency(mech, grid), dt, self.opts["time_order"])

    def highest_frequency(self, mech: Mechanism, grid) -> float:
        return omega_max(mech, grid)

    def free_dofs(self, grid) -> np.ndarray:
        """DOFs not held at zero (``free_dofs`` of the grid spec)."""
        return free_dofs(*self.parse_grid(grid))

    def state_size(self, grid) -> int:
        return 2 * self.free_dofs(grid).size

    def advance(self, mech: Mechanism, grid, dt: float, n_steps: int, state: np.ndarray,
                sample_steps: np.ndarray | None = None, frozen_x1: float = 0.0):  # fmt: skip
        """From (d, v) over the free DOFs at theta = 0, n_steps steps on: (state, tip
        samples, diverged). Affine in the state, which ``solvers.floquet`` relies on;
        ``frozen_x1`` > 0 freezes the joint there (every rate zero)."""
        n1, n2 = self.parse_grid(grid)
        c1, c2 = constants(n1, n2)
        free = self.free_dofs(grid)
        nd = 2 * (n1 + n2 + 1)
        d, v = np.zeros(nd), np.zeros(nd)
        d[free], v[free] = state[: free.size], state[free.size :]
        steps = np.zeros(0, np.int64) if sample_steps is None else sample_steps
        tip = np.full(steps.size, np.nan)
        _, diverged = newmark(c1, c2, n1, n2, kin_params(mech), dt, self.ends, n_steps, d, v,
                              steps, tip, np.zeros(0, np.int64), np.zeros((0, 2 * nd)), frozen_x1,
                              self.divergence_bound(mech), np.zeros(1), stop_flag())  # fmt: skip
        return np.r_[d[free], v[free]], tip, diverged

    def integrate(self, mech, grid, dt, n_steps, sample_steps, snap_steps, v_bound) -> Raw:
        n1, n2 = grid
        c1, c2 = constants(n1, n2)
        nd = 2 * (n1 + n2 + 1)
        out_tip = np.full(sample_steps.size, np.nan)
        out_state = np.full((snap_steps.size, 2 * nd), np.nan)  # unreached rows stay NaN
        peak = np.zeros(1)
        done, diverged = newmark(
            c1, c2, n1, n2, kin_params(mech), dt, self.ends, n_steps, np.zeros(nd), np.zeros(nd),
            sample_steps, out_tip, snap_steps, out_state, 0.0, v_bound, peak, stop_flag(),
        )  # fmt: skip
        return Raw(out_tip, done, diverged, peak=float(peak[0]), snap_state=out_state)

    def profiles(self, mech, grid, dt, snap_steps, raw):
        """The nodal deflections at the nodes' physical positions (``nodal_profiles``)."""
        return nodal_profiles(mech, *grid, snap_steps * dt, raw.snap_state)

    def loads(self, mech, grid, dt, steps, raw):
        """The joint's and the pin's forces as the constraint forces of their pinned
        deflections, the link's from the tip balance, the moments from each element's
        curvature (``fem.loads``)."""
        return element_loads(mech, *grid, steps * dt, raw.snap_state)


def nodal_profiles(mech: Mechanism, n1: int, n2: int, t: np.ndarray,
                   states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(x, v) at the times t [s]: the nodal deflections of the states (d, v), one row a
    time, at the nodes' physical positions (they ride with the regions)."""
    x1 = kinematics(mech, t).x1[:, None]
    i = np.arange(n1 + n2 + 1)[None, :]
    x = np.where(i <= n1, x1 * i / n1, x1 + (mech.L - x1) * (i - n1) / n2)
    return x, states[:, : 2 * (n1 + n2 + 1) : 2]
