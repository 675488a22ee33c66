"""The two finite-difference grids against closed forms, against each other, and against the
paper's stability tables."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from orders import FrozenJointOrder, observed_order

from qrbench.cli.main import main
from qrbench.registry import get
from qrbench.solvers import overhang
from qrbench.solvers.fd import common as fd
from qrbench.solvers.fd import fixed as ff
from qrbench.solvers.fd import variable as fv
from qrbench.solvers.kinematics import kinematics
from qrbench.solvers.signal import relative_errors


def variable_operator(mech, n, m, x1, tip_mass=0.0):
    size, _, unknowns = fv.layout(n, m)
    ipar = np.array([n, m], np.int64)
    return fd.frozen_operator(fv.step, size, unknowns, ipar, mech, x1, tip_mass=tip_mass)


def fixed_operator(mech, N, x1, cubic=True):
    s = math.floor(x1 * N / mech.L)
    p = x1 * N / mech.L - s
    unknowns = np.array([i + 1 for i in range(1, N + 1) if i not in (s, s + 1)])
    ipar = np.array([N, s, 0 if cubic else 1, s, s], np.int64)
    return fd.frozen_operator(ff.step, ff.state_size(N), unknowns, ipar, mech, x1,
                              prepare=lambda v: ff.set_slaves(v, s, p, cubic))  # fmt: skip


class TestVariableFrozen(FrozenJointOrder):
    expected_order = 2.0
    ladder = (8, 16, 32, 64)

    def rung(self, mech, n):
        return 1.0 / n, mech.H, fd.operator_frequencies(variable_operator(mech, n, n, mech.H),
                                                        self.modes)  # fmt: skip


class TestFixedFrozen(FrozenJointOrder):
    """The default fixed grid (four-point curvature at the joint), measured with the joint at
    the same fraction p of a cell; the paper's three-point (A.4) alone gives order 1."""

    expected_order = 2.0
    cubic = True
    ladder = (24, 48, 96, 192)

    def rung(self, mech, N):
        x1 = (math.floor(0.6 * N) + 0.5) * mech.L / N
        return mech.L / N, x1, fd.operator_frequencies(fixed_operator(mech, N, x1, self.cubic),
                                                       self.modes)  # fmt: skip


class TestFixedFrozenAsPrinted(TestFixedFrozen):
    """The paper's (A.3)-(A.4) (strict scheme): the three-point curvature is O(h)."""

    expected_order = 1.0
    cubic = False


def test_closed_form_with_tip_mass_matches_the_variable_grid(S1):
    M = S1.m_BC + S1.m_C  # the tip mass of (13h) with the rod at phi = 0
    w = overhang.frequencies(S1, S1.H, 3, tip_mass=M)
    found = fd.operator_frequencies(variable_operator(S1, 64, 64, S1.H, tip_mass=M), 3)
    np.testing.assert_allclose(found, w, rtol=2e-3)
    assert w[0] < overhang.frequencies(S1, S1.H, 1)[0]  # the mass lowers the fundamental


def fixed_grid_spectrum(mech, N, s, p) -> np.ndarray:
    """The eigenvalues of -v_tt = A v on grid N_f with the slave pair s and the joint frozen
    at (s + p) h, in units of a^2/h^4 (the interior stencil's supremum is 16)."""
    h = mech.L / N
    unknowns = np.array([i + 1 for i in range(1, N + 1) if i not in (s, s + 1)])
    A = fd.frozen_operator(
        ff.step, ff.state_size(N), unknowns, np.array([N, s, 0, s, s], np.int64), mech, (s + p) * h,
        prepare=lambda v: ff.set_slaves(v, s, p, True),
    )  # fmt: skip
    return -np.linalg.eigvals(A) * h**4 / mech.a**2


def test_fixed_grid_stencils_stay_within_the_mu_f_bound(S0):
    """Over the slave pair's hysteresis band the joint stencils keep the spectrum real and
    below the interior's 16 a^2/h^4, so mu_f < 0.5 remains the criterion. The joint's own
    mode decays over about 27 cells, so the grid must be fine enough to hold it (at N_f = 40
    a band of 0.05 passed; at 240 it gives 16.0105). The edge itself is approached, not met:
    at p = -BAND the step moves the pair, which is not the frozen operator."""
    N = 240
    edge = 0.999 * ff.BAND
    for s in range(40, 220, 9):
        for p in (-edge, -edge / 2, 0.0, 0.5, 1.0, 1.0 + edge / 2, 1.0 + edge):
            lam = fixed_grid_spectrum(S0, N, s, p)
            assert np.abs(lam.imag).max() <= 1e-9 * 16.0, (s, p)
            assert lam.real.max() < 16.0, (s, p)


T5 = 5 * 2 * math.pi / 100.0  # five revolutions of S0/S1


@pytest.mark.parametrize("case", ["S0", "S1"])
@pytest.mark.parametrize(
    "solver, grid, dt, stable",
    [("fdm-fixed", "12", 5e-6, True), ("fdm-fixed", "24", 5e-6, True),
     ("fdm-fixed", "36", 5e-6, True), ("fdm-fixed", "38", 5e-6, False),
     ("fdm-fixed", "59", 2e-6, True), ("fdm-fixed", "60", 2e-6, False),
     ("fdm-variable", "3,3", 5e-6, True), ("fdm-variable", "6,6", 5e-6, True),
     ("fdm-variable", "14,14", 5e-6, True), ("fdm-variable", "22,14", 5e-6, True),
     ("fdm-variable", "23,3", 5e-6, False), ("fdm-variable", "3,15", 5e-6, False),
     ("fdm-variable", "23,15", 5e-6, False), ("fdm-variable", "35,23", 2e-6, True),
     ("fdm-variable", "36,3", 2e-6, False), ("fdm-variable", "3,24", 2e-6, False)],
)  # fmt: skip
def test_tables_1_and_2_runs(request, case, solver, grid, dt, stable):
    mech = request.getfixturevalue(case)
    s = get(solver)()
    assert s.stability(mech, s.parse_grid(grid), dt).stable is stable
    sol = s.solve(mech, grid, dt, T5, samples=501)
    assert np.isfinite(sol.v_tip).all()
    if stable:
        assert sol.completed and np.abs(sol.v_tip).max() < 0.01 * mech.L
    else:
        assert not sol.completed and sol.t_diverged < T5


def test_geometry_violations_default_survives_strict_grows(S0):
    """N_f = 10 and 37 violate (29). The default scheme runs them to the end with bounded
    amplitude; the paper's strict scheme (lagged slaves, printed 1/p weights) grows and ends
    diverged within 40 revolutions."""
    ref = get("fdm-variable")().solve(S0, "35,23", 2e-6, T5, samples=2001)
    peak = np.abs(ref.v_tip).max()
    for N in (10, 37):
        default = get("fdm-fixed")().solve(S0, str(N), 5e-6, T5, samples=2001)
        assert default.completed and np.abs(default.v_tip).max() < 2.0 * peak
        strict = get("fdm-fixed")(strict_geometry=True).solve(S0, str(N), 5e-6, 40 * T5 / 5,
                                                              samples=2001)  # fmt: skip
        assert not strict.completed
        early = np.abs(strict.v_tip[strict.t < T5]).max()
        assert early > 1.1 * np.abs(default.v_tip).max()


@pytest.mark.parametrize("solver, grid", [("fdm-variable", "12,12"), ("fdm-fixed", "59")])
def test_slow_crank_tends_to_quasi_static(S0, solver, grid):
    w1 = overhang.frequencies(S0, S0.H, 1)[0]
    slow = S0.with_(theta_dot=w1 / 400.0)
    s = get(solver)()
    dt = 0.4 * s.stability(slow, s.parse_grid(grid), 1e-6).dt_max
    sol = s.solve(slow, grid, dt, 0.5 * slow.period, samples=201)
    k = kinematics(slow, sol.t)
    qs = np.array([overhang.quasi_static(slow, x1, a, [slow.L])[0]
                   for x1, a in zip(k.x1, k.phi_tt, strict=True)])  # fmt: skip
    err = np.abs(sol.v_tip - qs).max() / np.abs(qs).max()
    assert err < 0.03, err


@pytest.mark.parametrize("case", ["S0", "S1"])
def test_variable_grid_converges_at_second_order(request, case):
    mech = request.getfixturevalue(case)
    s = get("fdm-variable")()
    k = 5e-7  # stable for the finest grid; the same k everywhere isolates the grid's error
    runs = {n: s.solve(mech, f"{n},{n}", k, T5 / 5, samples=1001) for n in (5, 10, 20, 40)}
    ref = runs[40]
    assert ref.completed
    hs, errs = [], []
    for n in (5, 10, 20):
        errs.append(relative_errors(runs[n].t, runs[n].v_tip, ref.t, ref.v_tip)[0])
        hs.append(1.0 / n)
    # against the finest run, e(h) ~ C (h^2 - h_40^2): the fit leans slightly above 2
    order = observed_order(hs, errs)
    print(f"{case} variable grid: observed order {order:.2f}, errors {errs}")
    assert 1.7 < order < 2.5


def test_large_crank_variable_grid_and_spectrum(L0, tmp_path):
    spec = tmp_path / "l0.csv"
    rc = main(["run", "--case", "L0", "--solver", "fdm-variable", "--grid", "12,19",
               "--dt", "2e-7", "--spectrum", str(spec)])  # fmt: skip
    assert rc == 0
    frame = pd.read_csv(spec)
    assert list(frame.columns) == ["f_hz", "amplitude"] and frame.notna().all().all()
    crank_hz = L0.theta_dot / (2 * math.pi)
    top = frame.sort_values("amplitude").f_hz.iloc[-1]
    assert top < 3 * crank_hz  # the dominant peaks sit at periods 1 and 2 of the crank


@pytest.mark.parametrize("case, tol", [("S0", 0.01), ("S1", 0.01)])
def test_fixed_and_variable_agree_at_the_finest_stable_grids(request, case, tol):
    """Table 1's and Table 2's finest stable grids at k = 2e-6 s, over 5 revolutions. Most of
    the difference is the variable grid's own spatial error at n,m = 35,23 (1.6 % on S0
    against n,m = 70,46); the fixed grid at N_f = 59 is within 0.3 % of that finer run."""
    mech = request.getfixturevalue(case)
    a = get("fdm-fixed")().solve(mech, "59", 2e-6, T5, samples=4001)
    b = get("fdm-variable")().solve(mech, "35,23", 2e-6, T5, samples=4001)
    err = relative_errors(a.t, a.v_tip, b.t, b.v_tip)[0]
    print(f"{case}: fixed 59 vs variable 35,23: {err:.4f}")
    assert a.completed and b.completed and err < tol


def test_fixed_grid_crosses_nodes_on_the_large_crank(L0):
    """Beyond the paper: the joint sweeps 3 in of the rod and crosses about ten nodes per
    stroke, yet the default fixed grid agrees with a fine variable grid within 2 %."""
    T = 5 * L0.period
    fixed = get("fdm-fixed")().solve(L0, "30", 2e-7, T, samples=4001)
    ref = get("fdm-variable")().solve(L0, "24,38", 5e-8, T, samples=4001)
    err = relative_errors(fixed.t, fixed.v_tip, ref.t, ref.v_tip)[0]
    print(f"L0: fixed 30 vs variable 24,38: {err:.4f}")
    assert fixed.completed and err < 0.02
    strict = get("fdm-fixed")(strict_geometry=True)
    assert not strict.stability(L0, (30,), 2e-7).stable  # (29) fails: refused as printed


@pytest.mark.parametrize("case", ["S0", "S1"])
def test_fixed_grid_history_converges_at_second_order(request, case):
    """One revolution at k = 5e-7 s against an independent, much finer variable-grid run.
    The joint's fraction p of a cell differs from grid to grid (a node near the joint costs
    accuracy), so single ratios scatter; the fitted order over the ladder is near 2."""
    mech = request.getfixturevalue(case)
    T = mech.period
    ref = get("fdm-variable")().solve(mech, "140,92", 1.25e-7, T, samples=2001)
    fixed = get("fdm-fixed")()
    Ns = (10, 14, 20, 28, 40, 56, 80)
    errs = []
    for N in Ns:
        sol = fixed.solve(mech, str(N), 5e-7, T, samples=2001)
        errs.append(relative_errors(sol.t, sol.v_tip, ref.t, ref.v_tip)[0])
    order = observed_order([mech.L / N for N in Ns], errs)
    print(f"{case} fixed grid: observed order {order:.2f}, errors {np.round(errs, 5)}")
    assert 1.5 < order < 2.6 and errs[-1] < 0.005
