"""scipy-mol: the method of lines a Python user writes first, on scipy's adaptive integrators.

The semi-discretization is fem's (moving-node cubic Hermite elements,
``solvers.fem.moving_node``): the state y = (z, z_t) over the free DOFs, and
y' = (z_t, M^-1 (f - D z_t - K z)) from the same assembly and banded solve as fem's own time
loop (``fem.matrices.derivative``). The integration is scipy's adaptive integrators, the
classes ``scipy.integrate.solve_ivp`` runs, with the
option ``method`` (Radau, BDF: implicit, with the Jacobian [[0, I], [-M^-1 K, -M^-1 D]]
from ``fem.frozen.matrices``; DOP853: explicit) to the relative tolerance ``rtol`` (the absolute
tolerance is rtol times the rod length L: a deflection's scale); the step never exceeds
``--dt`` (max_step). They are stepped as solve_ivp steps them, samples taken from each
step's dense output as its ``t_eval`` does; stepping here rather than calling solve_ivp
is what lets a run apply the project's rules at every step: the divergence test on v(L)
(and on the nodal deflections at samples), the largest |v(L)|, and an interrupt (loop.stop_flag)
that keeps the samples so far. A run whose integrator gives up (its step underflows) is
recorded as diverged at the time it reached. The grid spec is fem's, ``n1,n2``.
"""

from __future__ import annotations

import math

import numpy as np

from qrbench.solvers.base import Raw, Solver, SolverError, Verdict
from qrbench.solvers.fem import frozen as fem_frozen
from qrbench.solvers.fem import matrices as fem_matrices
from qrbench.solvers.fem import moving_node as fem
from qrbench.solvers.fem.loads import element_loads
from qrbench.solvers.hints import Hints, region_lengths
from qrbench.solvers.kinematics import frame, kin_params
from qrbench.solvers.loop import stop_flag
from qrbench.solvers.mechanism import Mechanism

METHODS = ("Radau", "BDF", "DOP853")


class ScipyMOL(Solver):
    """fem's semi-discretization integrated by scipy's solve_ivp; grid spec ``n1,n2``."""

    FEM = fem.MovingNodeFEM
    name = "scipy-mol"
    grid_fields, grid_help, min_grid = FEM.grid_fields, FEM.grid_help, FEM.min_grid
    models_damping = FEM.models_damping
    plan_bound = 12
    options = {"method": "Radau", "rtol": 1e-6}
    hints = Hints(search_options={"method": METHODS, "rtol": (1e-4, 1e-6, 1e-8)},
                  search_bound=32, grid_weights=region_lengths, depends_on=("scipy",))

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

    def size(self, grid) -> int:
        return self.fem.size(grid)

    def setup(self, mech: Mechanism, grid) -> None:
        self.fem.setup(mech, grid)

    def integrate(self, mech, grid, dt, n_steps, sample_steps, snap_steps, v_bound) -> Raw:
        import scipy.integrate

        n1, n2 = grid
        c1, c2 = fem_matrices.constants(n1, n2)
        kin = kin_params(mech)
        free = self.fem.free_dofs(grid)
        nf, nd = free.size, 2 * (n1 + n2 + 1)
        tip = int(np.searchsorted(free, 2 * (n1 + n2)))
        bw = fem_matrices.BW
        work = (np.zeros(nd + 2 * bw), np.zeros(nd + 2 * bw), np.zeros((nd, 2 * bw + 1)),
                np.zeros(nd), np.zeros((9, 4)))  # fmt: skip
        out = np.zeros(2 * nf)

        def rhs(t, y):
            fem_matrices.derivative(t, y, free, c1, c2, n1, n2, kin, *work, out)
            return out.copy()

        def jac(t, y):
            M, D, K = fem_frozen.matrices(grid, kin, frame(t, kin))
            J = np.zeros((2 * nf, 2 * nf))
            J[:nf, nf:] = np.eye(nf)
            J[nf:] = -np.linalg.solve(M, np.hstack((K, D)))
            return J

        rtol, method = self.opts["rtol"], self.opts["method"]
        implicit = {"jac": jac} if method != "DOP853" else {}
        ode = getattr(scipy.integrate, method)(rhs, 0.0, np.zeros(2 * nf), n_steps * dt,
                                               rtol=rtol, atol=rtol * mech.L, max_step=dt,
                                               **implicit)  # fmt: skip
        wanted = np.union1d(sample_steps, snap_steps)  # step indices of the outputs
        got = np.full((wanted.size, 2 * nf), np.nan)
        values = free % 2 == 0  # the deflection DOFs among the free ones
        k = 1 if wanted.size and wanted[0] == 0 else 0
        got[:k] = 0.0
        peak, diverged, reached = 0.0, False, 0.0
        stop = stop_flag()
        while ode.status == "running" and not stop[0]:
            ode.step()
            if ode.status == "failed" or not abs(ode.y[tip]) <= v_bound:
                diverged = True
                break
            peak = max(peak, abs(ode.y[tip]))
            stop[1] = int(ode.t / dt)
            j = int(np.searchsorted(wanted, ode.t / dt + 1e-9, side="right"))
            if j > k:
                got[k:j] = ode.dense_output()(wanted[k:j] * dt).T
                if not np.all(np.abs(got[k:j, :nf][:, values]) <= v_bound):
                    diverged = True
                    break
                k = j
            reached = ode.t
        done = n_steps if ode.status == "finished" else int(math.floor(reached / dt + 1e-9))
        rows = dict(zip(wanted[:k], got[:k], strict=True))
        out_tip = np.array([rows[s][tip] if s in rows else np.nan for s in sample_steps])
        states = np.full((snap_steps.size, 2 * nd), np.nan)  # (d, v) as fem keeps them
        for p, s in enumerate(snap_steps):
            if s in rows:
                states[p] = 0.0
                states[p, free], states[p, nd + free] = rows[s][:nf], rows[s][nf:]
        return Raw(out_tip, done, diverged, peak=peak, snap_state=states)

    def profiles(self, mech, grid, dt, snap_steps, raw):
        """fem's: the nodal deflections at the nodes' places."""
        return fem.nodal_profiles(mech, *grid, snap_steps * dt, raw.snap_state)

    def loads(self, mech, grid, dt, steps, raw):
        """fem's, from this semi-discretization's states (``solvers.fem.loads``)."""
        return element_loads(mech, *grid, steps * dt, raw.snap_state)
