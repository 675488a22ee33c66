"""Floquet analysis of the semi-discrete equations of ``galerkin`` and ``fem``.

Both are linear with coefficients periodic in the crank period T = 2 pi / theta_dot, and
both advance by Newmark steps whose one-period map is affine, z(T) = Phi z(0) + z_p. Phi (the
monodromy matrix of the discrete system) has as its columns the responses to unit initial
states less the forced response z_p from rest; its eigenvalues are the Floquet multipliers
(spectral radius above 1: parametric instability) and (I - Phi) z0 = z_p gives by shooting the
periodic forced response without any start-up transient. The period is an exact whole number
of steps, so the map is the time-domain solver's own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qrbench.solvers.base import PeriodicStepper, Solver, SolverError
from qrbench.solvers.mechanism import Mechanism


@dataclass
class PeriodMap:
    Phi: np.ndarray  # monodromy of the discrete system over one crank period
    z_p: np.ndarray  # the state after one period from rest (the forced part)
    dt: float  # the step [s], T / steps
    steps: int
    scale: float  # the size of the unit states (small enough to stay within the bound)

    @property
    def multipliers(self) -> np.ndarray:
        return np.linalg.eigvals(self.Phi)

    @property
    def spectral_radius(self) -> float:
        return float(np.max(np.abs(self.multipliers)))

    def periodic_state(self) -> np.ndarray:
        """z0 with z(T) = z0: the steady periodic response, by shooting."""
        return np.linalg.solve(np.eye(self.Phi.shape[0]) - self.Phi, self.z_p)


def period_map(solver: Solver, mech: Mechanism, grid, steps: int, scale: float = 1e-6,
               **advance_options) -> PeriodMap:  # fmt: skip
    """Phi and z_p of ``solver`` (a ``PeriodicStepper``) with
    ``steps`` Newmark steps per crank period. Unit states are scaled by ``scale`` so that no
    column trips the divergence bound; the map is affine, so the scale cancels."""
    if not isinstance(solver, PeriodicStepper):
        raise SolverError(f"floquet: {solver.name} has no period map (use galerkin or fem)")
    if mech.theta_dot <= 0.0:
        raise SolverError("floquet: theta_dot must be > 0 (the coefficients' period)")
    solver.check_model(mech)
    dt = mech.period / steps
    size = solver.state_size(grid)
    z_p, _, diverged = solver.advance(mech, grid, dt, steps, np.zeros(size), **advance_options)
    if diverged:
        raise SolverError("floquet: the forced response left the bound within one period")
    Phi = np.empty((size, size))
    for k in range(size):
        e = np.zeros(size)
        e[k] = scale
        z, _, _ = solver.advance(mech, grid, dt, steps, e, **advance_options)
        Phi[:, k] = (z - z_p) / scale
    return PeriodMap(Phi, z_p, dt, steps, scale)


def periodic_tip(solver: PeriodicStepper, mech: Mechanism, grid, pm: PeriodMap,
                 revolutions: int = 1):
    """(t, v_tip) of the periodic response over ``revolutions`` periods from the shooting
    state, sampled every step. Near a resonance the response of the linear model can exceed
    the solvers' divergence bound (|v| > L): so it is the forced response from rest plus the
    free response from the shooting state, each run small and scaled back (the map is
    affine), and the caller judges the amplitude. NaN only where a run itself diverged."""
    steps = revolutions * pm.steps
    samples = np.arange(0, steps + 1, dtype=np.int64)
    z0 = pm.periodic_state()
    scale = 1.0 / max(1.0, float(np.abs(z0).max(initial=0.0)) / pm.scale)
    _, forced, _ = solver.advance(mech, grid, pm.dt, steps, np.zeros_like(z0), samples)
    _, mixed, _ = solver.advance(mech, grid, pm.dt, steps, scale * z0, samples)
    return samples * pm.dt, forced + (mixed - forced) / scale
