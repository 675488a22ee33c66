"""Appendix A re-derived from the three-point Lagrange formula (17) and its five-point
analogue, and checked on polynomials."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from qrbench.solvers.fd.fixed import a1_weights, a2_weights, slave_ratios


def lagrange_weights(points, x, order):
    """Weights of f^(order)(x) in f(x) = sum zeta_i(x) f(a_i), zeta_i of eq. (17)."""
    X = sp.Symbol("X")
    gamma = sp.prod([X - a for a in points])
    weights = []
    for a in points:
        zeta = sp.cancel(gamma / ((X - a) * sp.diff(gamma, X).subs(X, a)))
        weights.append(sp.simplify(sp.diff(zeta, X, order).subs(X, x)))
    return weights


P = sp.Symbol("p")  # the joint at x1 = (i_r + p) h; lengths in units of h, origin at i_r


def test_a3_a4_from_equal_slope_and_curvature():
    # region 1 through (i_r - 1, i_r, x1), region 2 through (x1, i_r + 1, i_r + 2), v(x1) = 0
    vm1, v0, v1, v2 = sp.symbols("vm1 v0 v1 v2")
    left, right = [-1, 0, P], [P, 1, 2]
    s1 = sum(w * f for w, f in zip(lagrange_weights(left, P, 1), [vm1, v0, 0], strict=True))
    s2 = sum(w * f for w, f in zip(lagrange_weights(right, P, 1), [0, v1, v2], strict=True))
    c1 = sum(w * f for w, f in zip(lagrange_weights(left, P, 2), [vm1, v0, 0], strict=True))
    c2 = sum(w * f for w, f in zip(lagrange_weights(right, P, 2), [0, v1, v2], strict=True))
    sol = sp.solve([s1 - s2, c1 - c2], [v0, v1], dict=True)[0]
    # the printed (A.3) and (A.4) hold for the solution
    a3 = (P - 2) / (1 - P) * v1 - (P + 1) / P * v0 + P / (P + 1) * vm1 - (P - 1) / (2 - P) * v2
    a4 = v1 / (1 - P) - v0 / P + vm1 / (P + 1) - v2 / (2 - P)
    assert sp.simplify(a3.subs(sol)) == 0 and sp.simplify(a4.subs(sol)) == 0
    f = sp.lambdify((vm1, v2, P), (sol[v0] / P, sol[v1] / (P - 1)))
    for p in (0.01, 0.3, 0.5, 0.77, 0.999):
        ours = slave_ratios(9.0, 0.3, -1.7, 5.0, p, False)  # v_{s-2}, v_{s+3} unused here
        np.testing.assert_allclose(ours[:2], f(0.3, -1.7, p), rtol=1e-13)
        assert ours[2] == 0.0  # quadratics carry no third derivative, so no moment jump


@pytest.mark.parametrize("e, a, jump_prev", [(0.0, 0.0, 0.0), (0.7, 0.0, 0.3),
                                               (0.9, 0.02, -0.4), (0.4, -0.05, 0.0)])
def test_four_point_curvature_slaves(e, a, jump_prev):
    """The default scheme keeps (A.3) and takes the curvature from cubic interpolants. With
    Kelvin-Voigt damping its curvature jump c = h^2 [v''] obeys the moment condition
    c = e c_prev + a h^3 [v'''] (e = a = c_prev = 0: the elastic (13f))."""
    vm2, vm1, v0, v1, v2, v3 = sp.symbols("vm2 vm1 v0 v1 v2 v3")
    left, right = ([-2, -1, 0, P], [vm2, vm1, v0, 0]), ([P, 1, 2, 3], [0, v1, v2, v3])

    def jump(sides, order):  # left minus right: the interpolants' derivative at the joint
        (lp, lv), (rp, rv) = sides
        return (sum(w * f for w, f in zip(lagrange_weights(lp, P, order), lv, strict=True))
                - sum(w * f for w, f in zip(lagrange_weights(rp, P, order), rv, strict=True)))

    slope = jump((([-1, 0, P], [vm1, v0, 0]), ([P, 1, 2], [0, v1, v2])), 1)
    curv, third = jump((left, right), 2), jump((left, right), 3)
    sol = sp.solve([slope, curv - (e * jump_prev + a * third)], [v0, v1], dict=True)[0]
    f = sp.lambdify((vm2, vm1, v2, v3, P), (sol[v0] / P, sol[v1] / (P - 1), curv.subs(sol)))
    for p in (-0.05, 0.01, 0.4, 0.77, 0.999, 1.05):
        args = (0.8, 0.3, -1.7, 0.4)
        np.testing.assert_allclose(slave_ratios(*args, p, True, e, a, jump_prev), f(*args, p),
                                   rtol=1e-10, atol=1e-11)  # fmt: skip


def test_a1_a2_are_five_point_lagrange_fourth_derivatives():
    w_a1 = lagrange_weights([-3, -2, -1, 0, P], -1, 4)[:4]  # node i_r - 1, joint weight dropped
    w_a2 = lagrange_weights([P, 1, 2, 3, 4], 2, 4)[1:]  # node i_r + 2
    for p in (0.05, 0.4, 0.93):
        np.testing.assert_allclose(a1_weights(p), [float(w.subs(P, p)) for w in w_a1], rtol=1e-13)
        np.testing.assert_allclose(a2_weights(p), [float(w.subs(P, p)) for w in w_a2], rtol=1e-13)


@pytest.mark.parametrize("p", [0.02, 0.35, 0.8, 0.98])
def test_polynomials_are_reproduced(p):
    rng = np.random.default_rng(int(p * 100))
    # quadratics on both sides that meet the joint conditions: zero at p, equal slope/curvature
    slope, curv = rng.normal(size=2)
    q = np.polynomial.Polynomial([-slope * p + curv / 2 * p * p, slope - curv * p, curv / 2])
    assert abs(q(p)) < 1e-12
    # one quadratic serves both regions, so the slaves must lie on it, in both schemes
    for cubic in (False, True):
        r0, r1, _ = slave_ratios(q(-2.0), q(-1.0), q(2.0), q(3.0), p, cubic)
        assert np.allclose((p * r0, (p - 1) * r1), (q(0.0), q(1.0)), atol=1e-12)
    # a quartic vanishing at the joint: (A.1) and (A.2) give its exact fourth derivative
    quartic = np.polynomial.Polynomial.fromroots([p, *rng.normal(size=3)]) * rng.normal()
    d4 = quartic.deriv(4)(0.0)
    assert np.dot(a1_weights(p), quartic(np.array([-3.0, -2.0, -1.0, 0.0]))) == pytest.approx(d4)
    assert np.dot(a2_weights(p), quartic(np.array([1.0, 2.0, 3.0, 4.0]))) == pytest.approx(d4)


@pytest.mark.parametrize("H1, H2", [(0.02, 0.02), (0.017, 0.011), (0.009, 0.03)])
def test_variable_grid_joint_ghosts_continue_a_quartic(H1, H2):
    """With both regions sampling one quartic that vanishes at the joint, the ghosts from
    slope and curvature continuity are that quartic's values one spacing past the joint."""
    from qrbench.solvers.fd.variable import joint_ghosts

    rng = np.random.default_rng(3)
    q = np.polynomial.Polynomial(np.r_[0.0, rng.normal(size=4)])  # q(0) = 0
    g1, g2 = joint_ghosts(q(-3 * H1), q(-2 * H1), q(-H1), q(H2), q(2 * H2), q(3 * H2), H1 / H2)
    scale = np.abs(q(np.linspace(-3 * H1, 3 * H2, 7))).max()
    assert abs(g1 - q(H1)) < 1e-12 * scale and abs(g2 - q(-H2)) < 1e-12 * scale
