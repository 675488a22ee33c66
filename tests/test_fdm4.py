"""fdm-variable-4, the fourth-order variable grid: its stencils, its frozen-joint spectrum
against the closed form, its order with the joint moving against a fine fem run, and its
computed step limit against what the runs do."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from orders import FrozenJointOrder, observed_order

from qrbench.harness.matrix import bench_case
from qrbench.registry import get
from qrbench.solvers import overhang
from qrbench.solvers.fd import common as fd
from qrbench.solvers.fd import stencils4 as stencils
from qrbench.solvers.fd import variable4 as f4
from qrbench.solvers.kinematics import frame, frozen_frame, kin_params
from qrbench.solvers.planner import plan


def frozen_operator(mech, grid, x1, tip_mass=0.0):
    """A of v_tt = A v over the moving nodes, the joint frozen at x1 and the crank at rest."""
    J = f4.operator(kin_params(mech), grid, frozen_frame(x1, tip_mass))
    half = J.shape[0] // 2
    return J[half:, :half]


def test_stencils_are_the_textbook_ones():
    np.testing.assert_allclose(6 * stencils.D4C, [-1, 12, -39, 56, -39, 12, -1])
    np.testing.assert_allclose(12 * stencils.D2C, [-1, 16, -30, 16, -1])
    np.testing.assert_allclose(12 * stencils.D1C, [1, -8, 0, 8, -1])
    # the joint's and the tip's one-sided stencils: exact on every polynomial their points
    # determine (the d-th derivative of x^p at 0 is d! for p = d, else 0)
    for rows, offsets, orders in ((stencils.JOINT, range(-5, 3), range(1, 6)),
                                  (stencils.TIP, range(-5, 4), (2, 3, 6))):  # fmt: skip
        x = np.array(offsets, dtype=float)
        for w, d in zip(rows, orders, strict=True):
            for p in range(x.size):
                exact = math.factorial(d) if p == d else 0.0
                assert w @ x**p == pytest.approx(exact, abs=1e-8), (d, p)


@pytest.mark.parametrize("case", ["S0", "S1", "L0"])
def test_the_semi_discrete_spectrum_is_neutral(request, case):
    """Where a region is shortest (theta = 0, pi) every eigenvalue of the operator lies on
    the imaginary axis to rounding, so RK4's reach along that axis is the stability
    condition; in between, real parts stay of the size of the mapping's rates x1_t / s
    (the moving frame's parametric terms), some 1e-5 of rho. (One-sided fourth-order
    stencils for v_zzzz beside the joint and the tip, in place of the compatibility
    ghosts, grew at up to 2 % of rho.)"""
    mech = request.getfixturevalue(case)
    kin = kin_params(mech)
    rate = mech.r * mech.theta_dot / min(mech.H - mech.r, mech.L - mech.H - mech.r)
    for grid in ((6, 6), (12, 16), (16, 12), (32, 32)):
        assert get("fdm-variable-4")().stability(mech, grid, 1e-9).checks["closure_ok"]
        for theta in (0.0, 1.0, 2.0, np.pi):
            mu = np.linalg.eigvals(f4.operator(kin, grid, frame(theta / mech.theta_dot, kin)))
            bound = 1e-12 * np.abs(mu).max() if theta in (0.0, np.pi) else 10.0 * rate
            assert mu.real.max() < bound, (grid, theta, mu.real.max())


def test_a_grid_whose_joint_closure_grows_is_refused_and_diverges(S0, capsys):
    """n = 3, m = 10 on S0 (spacings H1/H2 = 5): the planner computes modes growing at
    80 % of rho (1.9e5 1/s) and admits no step; forced, the run diverges within 0.5 ms
    (seen: 0.24 ms, as e^(1.9e5 t) from rounding predicts)."""
    from qrbench.cli.main import main

    solver = get("fdm-variable-4")()
    verdict = solver.stability(S0, (3, 10), 1e-7)
    assert not verdict.stable and verdict.dt_max == 0.0 and not verdict.checks["closure_ok"]
    assert main(["run", "--case", "S0", "--solver", "fdm-variable-4", "--grid", "3,10",
                 "--dt", "1e-7"]) == 2  # fmt: skip
    assert "closure_ok = false" in capsys.readouterr().err
    forced = solver.solve(S0, (3, 10), 1e-7, 0.1 * S0.period, samples=11)
    assert forced.status == "diverged" and forced.t_diverged < 5e-4


class TestVariable4Frozen(FrozenJointOrder):
    """The three lowest frequencies with the joint frozen at H against the closed form
    (seen: 2.1e-3, 1.6e-4, 1.0e-5, 6.3e-7 on S0, fitted order 3.9)."""

    expected_order = 4.0
    tolerance = 0.3
    ladder = (8, 16, 32, 64)

    def rung(self, mech, n):
        A = frozen_operator(mech, (n, n), mech.H)
        assert np.abs(np.linalg.eigvals(A).imag).max() == 0.0
        return 1.0 / n, mech.H, fd.operator_frequencies(A, self.modes)


def test_frozen_frequencies_with_the_tip_mass(S1):
    """The tip balance (13h) through the tip row: S1's link and slider as the tip mass."""
    M = S1.m_BC + S1.m_C
    w = overhang.frequencies(S1, S1.H, 3, tip_mass=M)
    found = fd.operator_frequencies(frozen_operator(S1, (32, 32), S1.H, M), 3)
    np.testing.assert_allclose(found, w, rtol=1e-5)
    assert w[0] < overhang.frequencies(S1, S1.H, 1)[0]


class MovingJointOrder:
    """One revolution with the joint moving, at 0.9 of each grid's step limit, against fem
    32,24 (fourth order in time at a hundredth of the sample interval; 24,16 differs from
    it by 2e-7 on S0): the fitted order of the largest tip error over n = m."""

    expected_order = 4.0
    minimum = 3.7
    grids = (8, 12, 16, 24)
    case: str

    def test_order(self):
        c = bench_case(self.case)
        mech, sd = c.mech, c.sample_dt
        ref = get("fem")(time_order=4).solve(mech, "32,24", sd / 100, mech.period, sample_dt=sd)
        solver = get("fdm-variable-4")()
        errs = []
        for n in self.grids:
            d = int(np.ceil(sd / (0.9 * solver.stability(mech, (n, n), sd).dt_max)))
            sol = solver.solve(mech, (n, n), sd / d, mech.period, sample_dt=sd)
            assert sol.completed
            errs.append(np.max(np.abs(sol.v_tip - ref.v_tip)) / np.max(np.abs(ref.v_tip)))
        order = -observed_order(self.grids, errs)
        print(f"{self.case}: fdm-variable-4 errors {errs}, fitted order {order:.2f}")
        assert order >= self.minimum


class TestMovingJointOrderS0(MovingJointOrder):
    case = "S0"  # seen: 2.2e-4, 5.1e-5, 1.6e-5, 3.3e-6; order 3.82


class TestMovingJointOrderS1(MovingJointOrder):
    case = "S1"  # seen: 1.2e-6, 2.3e-7, 7.1e-8, 1.5e-8; order 4.02


@pytest.mark.parametrize("case", ["S0", "S1"])
def test_the_computed_limit_is_where_runs_diverge(request, case):
    """At 0.99 of the planner's largest step the run stays bounded for 5 revolutions; at
    1.01 it diverges (forced: solve does not ask the planner)."""
    mech = request.getfixturevalue(case)
    solver = get("fdm-variable-4")()
    for grid in ((8, 8), (14, 10)):
        dt_max = solver.stability(mech, grid, 1e-6).dt_max
        below = solver.solve(mech, grid, 0.99 * dt_max, 5 * mech.period, samples=11)
        above = solver.solve(mech, grid, 1.01 * dt_max, 5 * mech.period, samples=11)
        assert below.completed and below.max_abs_v_tip < 0.01 * mech.L
        assert above.status == "diverged", (grid, above.max_abs_v_tip)


@pytest.mark.parametrize("case", ["S0", "S1"])
def test_the_planners_stable_grids_stay_bounded_and_the_first_unstable_diverge(request, case):
    """At the paper's k = 5e-6 s: along each row n and column m of the planner's table, the
    last grid it calls stable runs 5 revolutions bounded, and the next one diverges."""
    mech = request.getfixturevalue(case)
    solver = get("fdm-variable-4")()
    rows = {tuple(int(g) for g in r["grid"].split(",")): r["stable"]
            for r in plan(solver, mech, 5e-6, 24)}  # fmt: skip
    pairs = []
    for fixed in (6, 10):
        for axis in (0, 1):
            line = sorted(g for g in rows if g[1 - axis] == fixed)
            pairs += [(a, b) for a, b in itertools.pairwise(line) if rows[a] and not rows[b]]
    assert len(pairs) >= 4
    for good, bad in pairs:
        ok = solver.solve(mech, good, 5e-6, 5 * mech.period, samples=11)
        forced = solver.solve(mech, bad, 5e-6, 5 * mech.period, samples=11)
        assert ok.completed and ok.max_abs_v_tip < 0.01 * mech.L, good
        assert forced.status == "diverged", bad
