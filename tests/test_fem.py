"""The moving-node FEM: closed-form frequencies at the order of cubic Hermite elements, the
quasi-static limit, agreement with the variable grid, energy conservation, long runs."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sl
from orders import FrozenJointOrder

from qrbench.registry import get
from qrbench.solvers import overhang
from qrbench.solvers.fem import frozen as fem_frozen
from qrbench.solvers.fem import matrices as fem_matrices
from qrbench.solvers.fem import moving_node as fem
from qrbench.solvers.kinematics import kinematics
from qrbench.solvers.signal import relative_errors


def frozen_frequencies(mech, grid, x1, count, tip_mass=0.0):
    M, K = fem_frozen.frozen_matrices(mech, grid, x1, tip_mass)
    return np.sqrt(np.sort(sl.eigh(K, M, eigvals_only=True))[:count])


class TestFemFrozen(FrozenJointOrder):
    """Cubic Hermite elements: eigenvalue errors O(h^4), so frequencies too."""

    expected_order = 4.0
    tolerance = 0.3
    ladder = (2, 4, 8, 16)

    def rung(self, mech, n):
        return 1.0 / n, mech.H, frozen_frequencies(mech, (n, n), mech.H, self.modes)


def test_frozen_with_tip_mass(S1):
    M = S1.m_BC + S1.m_C
    w = overhang.frequencies(S1, S1.H, 3, tip_mass=M)
    np.testing.assert_allclose(frozen_frequencies(S1, (8, 8), S1.H, 3, M), w, rtol=2e-4)


def test_slow_crank_tends_to_quasi_static(S0):
    w1 = overhang.frequencies(S0, S0.H, 1)[0]
    slow = S0.with_(theta_dot=w1 / 400.0)
    sol = get("fem")().solve(slow, "4,4", 2e-4, 0.5 * slow.period, samples=201)
    k = kinematics(slow, sol.t)
    qs = np.array([overhang.quasi_static(slow, x1, a, [slow.L])[0]
                   for x1, a in zip(k.x1, k.phi_tt, strict=True)])  # fmt: skip
    assert np.abs(sol.v_tip - qs).max() / np.abs(qs).max() < 0.01


@pytest.mark.parametrize(
    "case, fem_grid, fem_dt, var_grid, var_dt",
    [("S0", "8,6", 5e-6, "70,46", 5e-7), ("S1", "8,6", 5e-6, "70,46", 5e-7),
     ("L0", "6,8", 1e-6, "24,38", 5e-8)],
)  # fmt: skip
def test_agrees_with_the_variable_grid(request, case, fem_grid, fem_dt, var_grid, var_dt):
    """Two independent discretizations (Galerkin in space with implicit time stepping, and
    explicit finite differences) of the same moving-boundary problem, over 5 revolutions."""
    mech = request.getfixturevalue(case)
    T = 5 * mech.period
    a = get("fem")().solve(mech, fem_grid, fem_dt, T, samples=4001)
    b = get("fdm-variable")().solve(mech, var_grid, var_dt, T, samples=4001)
    err = relative_errors(a.t, a.v_tip, b.t, b.v_tip)[0]
    print(f"{case}: fem {fem_grid} vs fdm-variable {var_grid}: {err:.4f}")
    assert a.completed and b.completed and err < 0.01


def test_the_papers_fem_setting(S0):
    """Six elements and dt = 5e-5 s (section 5.1): its error against a converged FEM run."""
    T = 5 * S0.period
    paper = get("fem")().solve(S0, "3,3", 5e-5, T, samples=2001)
    fine = get("fem")().solve(S0, "12,8", 2e-6, T, samples=2001)
    err = relative_errors(paper.t, paper.v_tip, fine.t, fine.v_tip)[0]
    print(f"paper's FEM setting (3,3 elements, 5e-5 s): max error {err:.4f}")
    assert paper.completed and err < 0.02


def test_long_run_shows_no_numerical_growth(S0):
    """The time-varying coefficients void the textbook proof; 50 revolutions at a coarse step
    show the periodic response neither growing nor decaying."""
    sol = get("fem")().solve(S0, "3,3", 1e-4, 50 * S0.period, samples=5001)
    v = np.abs(sol.v_tip)
    first, last = v[: v.size // 10].max(), v[-v.size // 10 :].max()
    assert sol.completed and 0.7 < last / first < 1.3


def test_predicted_stability_is_unconditional(S0):
    """The verdict "stable at any step" holds where an explicit scheme would not: a step
    that leaves the top element mode at omega dt far beyond 2 stays bounded over 20
    revolutions, with the response of a fine step."""
    fem, grid = get("fem")(), (8, 6)
    verdict = fem.stability(S0, grid, 5e-4)
    assert verdict.stable and math.isinf(verdict.dt_max)
    assert verdict.criteria["omega_max_dt"] > 100.0
    coarse = fem.solve(S0, grid, 5e-4, 20 * S0.period, samples=2001)
    fine = fem.solve(S0, grid, 2.5e-5, 20 * S0.period, samples=2001)
    assert coarse.completed and coarse.max_abs_v_tip < 1.2 * fine.max_abs_v_tip


def test_the_constant_integrals_take_memory_in_proportion_to_the_elements():
    """Assembled straight into band storage: 100 000 elements take a few MB (dense
    assembly took 1.6 TB there, and fem at 3000,3000 spent minutes in setup)."""

    A0, *_, e2 = fem_matrices.region_integrals(100_000, 0.0)
    assert A0.shape == (200_002, 2 * fem_matrices.BW + 1) and e2.shape == (200_002,)
    offset = np.arange(2 * fem_matrices.BW + 1) - fem_matrices.BW  # band column -> j - i
    values = (np.arange(A0.shape[0])[:, None] % 2 == 0) & (offset % 2 == 0)
    # the nodal-value shape functions sum to 1 on every element: int 1 * 1 over the region
    assert abs(A0[values].sum() - 1.0) < 1e-9


def test_the_top_frequency_of_a_large_grid_is_the_dense_one_from_lanczos(S1):
    """Above DENSE_EIGEN_DOFS the highest frequency comes from ARPACK on sparse matrices,
    equal to the dense eigensolve; so a verdict at 2000,2000 is immediate (the dense one
    took 100 s and 1.5 GB, and `plan --grid 2000,2000` more than 10 minutes)."""

    grid = (150, 90)
    assert 2 * sum(grid) > fem_frozen.DENSE_EIGEN_DOFS
    M, K = fem_frozen.frozen_matrices(S1, grid, S1.H)
    dense = np.sqrt(max(np.linalg.eigvals(np.linalg.solve(M, K)).real))
    assert abs(fem_frozen.omega_max(S1, grid) / dense - 1.0) < 1e-9
    verdict = fem.MovingNodeFEM().stability(S1, (2000, 2000), 5e-5)
    assert verdict.stable and verdict.criteria["omega_max_dt"] > 1e6
