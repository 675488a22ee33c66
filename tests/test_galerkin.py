"""Galerkin with time-dependent overhanging-beam modes: the basis against the closed form
and an independent FEM eigen solve, the tables against direct evaluation, convergence with
the number of modes, and agreement with the other methods."""

from __future__ import annotations

import os

import numpy as np
import pytest
import scipy.linalg as sl
from orders import observed_order

from qrbench.registry import get
from qrbench.solvers import overhang
from qrbench.solvers.fem import frozen as fem_frozen
from qrbench.solvers.galerkin import table as galerkin_table
from qrbench.solvers.signal import relative_errors


def test_closed_form_basis_against_an_independent_fem_eigen_solve(S0):
    w = overhang.frequencies(S0, S0.H, 4)
    M, K = fem_frozen.frozen_matrices(S0, (32, 32), S0.H)
    found = np.sqrt(np.sort(sl.eigh(K, M, eigvals_only=True))[:4])
    np.testing.assert_allclose(found, w, rtol=1e-5)


def test_frozen_modal_frequencies_are_the_closed_form_ones(S0):
    q = galerkin_table.modal_quantities(S0, S0.H, 4)
    np.testing.assert_allclose(np.sqrt(q["Omega2"]), overhang.frequencies(S0, S0.H, 4),
                               rtol=1e-12)  # fmt: skip
    # the modes are orthonormal in rhoA and their stiffness is diagonal: check by quadrature
    x, w = galerkin_table.quadrature(S0, S0.H)
    _, Y = overhang.modes(S0, S0.H, 4, x, w)
    np.testing.assert_allclose((Y * S0.rhoA * w) @ Y.T, np.eye(4), atol=1e-10)


def test_mode_rate_is_antisymmetric_and_converged(S0):
    q = galerkin_table.modal_quantities(S0, S0.H, 5)
    assert np.abs(q["G"] + q["G"].T).max() < 1e-7 * np.abs(q["G"]).max()
    coarse = galerkin_table.DX1
    try:
        galerkin_table.DX1 = coarse * 10
        q10 = galerkin_table.modal_quantities(S0, S0.H, 5)
    finally:
        galerkin_table.DX1 = coarse
    assert np.abs(q10["G"] - q["G"]).max() < 1e-6 * np.abs(q["G"]).max()


@pytest.mark.parametrize("case", ["S0", "L0"])
def test_tables_interpolate_to_tolerance(request, case):
    mech = request.getfixturevalue(case)
    tab = galerkin_table.ModalTable(mech, 4)
    mids = 0.5 * (tab.knots[:-1] + tab.knots[1:])
    # H, y1 and Gamma are built from the x1-rates of the modes and vary fastest; they only enter
    # multiplied by x1_t, so they get a looser bound
    tol = {"Omega2": 1e-5, "G": 1e-5, "a": 1e-5, "y": 1e-5, "H": 2e-4, "y1": 2e-4,
           "Gamma": 2e-4}
    for x1 in mids[:: max(1, mids.size // 6)]:
        direct, interp = galerkin_table.modal_quantities(mech, x1, 4), tab.at(x1)
        for k in galerkin_table.NAMES:
            scale = np.abs(direct[k]).max()
            assert np.abs(interp[k] - direct[k]).max() < tol[k] * scale, (case, x1, k)


class ModeConvergence:
    """Error of the tip history against a fine fem run, in the number of modes N up to 30
    (the pattern of ``tests/orders.py``): it falls at least as N^-min_rate while it is above
    the reference's own error (``floor``: the fine fem run against a coarser one), falls
    monotonically down to that floor, and stays below it for every larger N (the modes,
    their x1-tables and the fast modes' time integration stay resolved)."""

    case: str
    overrides: dict = {}
    reference = (("16,12", 5e-6), ("24,18", 2.5e-6))  # fem grid and dt, time_order 4
    dt = 5e-6
    counts = (2, 4, 8, 16, 30)
    min_rate: float

    def test_rate(self, request):
        mech = request.getfixturevalue(self.case).with_(**self.overrides)
        T = 5 * mech.period
        fem = get("fem")(time_order=4)
        coarse, ref = (fem.solve(mech, grid, fdt, T, samples=4001) for grid, fdt in self.reference)
        floor = relative_errors(coarse.t, coarse.v_tip, ref.t, ref.v_tip)[0]
        g = get("galerkin")(time_order=4)
        errs = []
        for n in self.counts:
            sol = g.solve(mech, str(n), self.dt, T, samples=4001)
            assert sol.completed, n
            errs.append(relative_errors(sol.t, sol.v_tip, ref.t, ref.v_tip)[0])
        print(f"{type(self).__name__}: errors {errs}, reference floor {floor:.2e}")
        above = [i for i, e in enumerate(errs) if e > floor]
        assert len(above) >= 3 and above == list(range(len(above)))
        rate = -observed_order([self.counts[i] for i in above], [errs[i] for i in above])
        print(f"  error ~ N^-{rate:.2f} above the floor")
        assert rate > self.min_rate
        assert all(b < a for a, b in zip(errs[: len(above) + 1], errs[1 : len(above) + 1],
                                         strict=False))  # fmt: skip
        assert max(errs[len(above) :]) < floor


class TestS0Modes(ModeConvergence):
    case, min_rate = "S0", 2.5


class TestS1Modes(ModeConvergence):
    """The modes carry the tip mass, so the tip shear the link and slider need (free-tip
    modes converged here as N^-2.3, 0.35 % at 8 modes)."""

    case, min_rate = "S1", 3.0
    counts = (1, 2, 4, 8, 16, 30)  # 8 modes already reach the reference's floor


class TestS1LoadedModes(TestS1Modes):
    """A load on the slider (free-tip modes: 0.34 % at 8 modes)."""

    overrides = {"F": 100.0}
    counts = (1, 2, 4, 8)


class TestL0Modes(ModeConvergence):
    """Up to 16 modes by default: L0's long stroke takes 833 table knots at 16 modes and
    1665 at 30, whose table building takes a while (docs/methods/galerkin.md);
    ``QRBENCH_L0_MODES=30`` adds 30."""

    case, min_rate = "L0", 2.5
    reference = (("8,10", 2e-6), ("12,16", 1e-6))
    dt = 2e-6
    counts = (2, 4, 8, 16) + tuple(int(n) for n in os.environ.get("QRBENCH_L0_MODES", "").split(",")
                                   if n)  # fmt: skip


@pytest.mark.parametrize("case, modes", [("S0", 6), ("S1", 10), ("L0", 6)])
def test_agrees_with_fdm_variable_and_fem(request, case, modes):
    mech = request.getfixturevalue(case)
    T = 5 * mech.period
    gal = get("galerkin")().solve(mech, str(modes), 5e-6 if case != "L0" else 2e-6, T,
                                  samples=4001)  # fmt: skip
    var_grid, var_dt = ("70,46", 5e-7) if case != "L0" else ("24,38", 5e-8)
    var = get("fdm-variable")().solve(mech, var_grid, var_dt, T, samples=4001)
    fe = get("fem")().solve(mech, "8,6" if case != "L0" else "6,8",
                            5e-6 if case != "L0" else 1e-6, T, samples=4001)  # fmt: skip
    e_var = relative_errors(gal.t, gal.v_tip, var.t, var.v_tip)[0]
    e_fem = relative_errors(gal.t, gal.v_tip, fe.t, fe.v_tip)[0]
    print(f"{case}: galerkin {modes} vs fdm-variable {e_var:.4f}, vs fem {e_fem:.4f}")
    assert e_var < 0.01 and e_fem < 0.01


def test_predicted_stability_is_unconditional(S0):
    verdict = get("galerkin")().stability(S0, (4,), 1e-3)
    assert verdict.stable and verdict.criteria["omega_max_dt"] > 1.0  # coarse, yet stable
    sol = get("galerkin")().solve(S0, "4", 1e-3, 20 * S0.period, samples=501)
    assert sol.completed and np.abs(sol.v_tip).max() < 2e-3
