"""scipy-mol: the method of lines a Python user writes first, on scipy's adaptive integrators.

The semi-discretization is fem's (moving-node cubic Hermite elements, ``solvers.fem``): the
state y = (z, z_t) over the free DOFs, and y' = (z_t, M^-1 (f - D z_t - K z)) from the same
assembly and banded solve as fem's own time loop (``fem.derivative``). The integration is
``scipy.integrate.solve_ivp`` with the option ``method`` (Radau, BDF: implicit, with the
Jacobian [[0, I], [-M^-1 K, -M^-1 D]] from ``fem.matrices``; DOP853: explicit) to the
relative tolerance ``rtol`` (the absolute tolerance is rtol times the rod length L: a
deflection's scale); the step never exceeds ``--dt`` (max_step), and samples come from the
integrator's own steps or its dense output between them. The grid spec is fem's, ``n1,n2``.
A run whose integrator gives up (its step underflows) or whose tip leaves |v| <= L is
recorded as diverged at the time it reached.
"""

from __future__ import annotations

import math

import numpy as np

from ..core import fem
from ..core.base import STOP, Raw, Solver, SolverError, Verdict
from ..core.fd import frame, kin_params
from ..core.mechanism import Mechanism

METHODS = ("Radau", "BDF", "DOP853")


class _Stopped(Exception):
    """Raised in the right-hand side when the run is asked to end (base.STOP)."""


class ScipyMOL(Solver):
    """fem's semi-discretization integrated by scipy's solve_ivp; grid spec ``n1,n2``."""

    FEM = fem.MovingNodeFEM
    name = "scipy-mol"
    grid_fields, grid_help, min_grid = FEM.grid_fields, FEM.grid_help, FEM.min_grid
    models_damping = FEM.models_damping
    max_grid_default = 12
    search_max = 32
    depends_on = ("scipy",)
    options = {"method": "Radau", "rtol": 1e-6}
    search_options = {"method": METHODS, "rtol": (1e-4, 1e-6, 1e-8)}

    def __init__(self, **options):
        super().__init__(**options)
        self.fem = self.FEM()
        if self.opts["method"] not in METHODS:
            raise SolverError(f"method: must be one of {', '.join(METHODS)} for {self.name}, "
                              f"got {self.opts['method']!r}")  # fmt: skip
        rtol = self.opts["rtol"]
        if not 0.0 < rtol < 1.0:
            raise SolverError(f"rtol: must lie in (0, 1) for {self.name}, got {rtol!r}")

    def stability(self, mech: Mechanism, grid, dt: float) -> Verdict:
        """An adaptive integrator keeps its own steps stable (the explicit DOP853 by
        shortening them to the grid's fastest mode: ``omega_max_dt`` says how far the
        largest step asked for is beyond it)."""
        return Verdict(True, self.fem.stability(mech, grid, dt).criteria)

    def grid_weights(self, mech: Mechanism) -> tuple[float, ...]:
        return self.fem.grid_weights(mech)

    def size(self, grid) -> int:
        return self.fem.size(grid)

    def setup(self, mech: Mechanism, grid) -> None:
        self.fem.setup(mech, grid)

    def integrate(self, mech, grid, dt, n_steps, sample_steps, snap_steps, v_bound) -> Raw:
        from scipy.integrate import solve_ivp

        n1, n2 = grid
        c1, c2 = fem.constants(n1, n2)
        kin = kin_params(mech)
        free = self.fem.free_dofs(grid)
        nf, nd = free.size, 2 * (n1 + n2 + 1)
        tip = int(np.searchsorted(free, 2 * (n1 + n2)))
        work = (np.zeros(nd + 2 * fem.BW), np.zeros(nd + 2 * fem.BW),
                np.zeros((nd, 2 * fem.BW + 1)), np.zeros(nd), np.zeros((9, 4)))  # fmt: skip
        out = np.zeros(2 * nf)

        def rhs(t, y):
            if STOP[0]:
                raise _Stopped
            STOP[1] = int(t / dt)
            fem.derivative(t, y, free, c1, c2, n1, n2, kin, *work, out)
            return out.copy()

        def jac(t, y):
            M, D, K = fem.matrices(grid, kin, frame(t, kin))
            J = np.zeros((2 * nf, 2 * nf))
            J[:nf, nf:] = np.eye(nf)
            J[nf:] = -np.linalg.solve(M, np.hstack((K, D)))
            return J

        def escaped(t, y):
            return v_bound - abs(y[tip])

        escaped.terminal = True
        t_out = np.union1d(sample_steps, snap_steps) * dt
        rtol = self.opts["rtol"]
        implicit = {"jac": jac} if self.opts["method"] != "DOP853" else {}
        try:
            sol = solve_ivp(rhs, (0.0, n_steps * dt), np.zeros(2 * nf), self.opts["method"],
                            t_eval=t_out, events=escaped, rtol=rtol, atol=rtol * mech.L,
                            max_step=dt, **implicit)  # fmt: skip
            t_got, y_got, ok = sol.t, sol.y, sol.status == 0
            reached = sol.t_events[0][0] if sol.status == 1 else sol.t[-1] if sol.t.size else 0.0
            if sol.status == -1:  # the step underflowed: reached where it gave up
                reached = t_got[-1] if t_got.size else 0.0
        except _Stopped:
            return Raw(np.full(sample_steps.size, np.nan), None, None, int(STOP[1]), False)
        done = n_steps if ok else int(math.floor(reached / dt + 1e-9))
        values = dict(zip(np.round(t_got / dt).astype(np.int64), y_got.T, strict=True))
        out_tip = np.array([values[s][tip] if s in values and s <= done else np.nan
                            for s in sample_steps])  # fmt: skip
        out_x = np.full((snap_steps.size, n1 + n2 + 1), np.nan)
        out_v = np.full_like(out_x, np.nan)
        for p, s in enumerate(snap_steps):
            if s in values and s <= done:
                z = np.zeros(nd)
                z[free] = values[s][:nf]
                fem.snapshot(z, n1, n2, frame(s * dt, kin)[0], mech.L, out_x[p], out_v[p])
        return Raw(out_tip, out_x, out_v, done, not ok)
