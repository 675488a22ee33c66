"""The tip balance (13h) re-derived with sympy from T_BC, T_C and delta W (eqs. 6, 7, 10),
against the coefficients the solvers use."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from qrbench.solvers.tip import tip_coefficients


@pytest.fixture(scope="module")
def derived():
    t = sp.symbols("t")
    L, D, m_BC, m_C, F = sp.symbols("L D m_BC m_C F", positive=True)
    phi, beta, v = (sp.Function(n)(t) for n in ("phi", "beta", "v"))
    # positions after eqs. (6) and (7); u_L = 0 because the neutral axis does not stretch
    X_BC = -L * sp.sin(phi) + D / 2 * sp.cos(beta) - v * sp.cos(phi)
    Y_BC = -D / 2 * sp.sin(beta) - v * sp.sin(phi)
    X_C = D * sp.cos(beta) - L * sp.sin(phi) - v * sp.cos(phi)
    I_BC = m_BC * D**2 / 12
    T = (m_BC * (X_BC.diff(t) ** 2 + Y_BC.diff(t) ** 2) + I_BC * beta.diff(t) ** 2
         + m_C * X_C.diff(t) ** 2) / 2  # fmt: skip
    vt = sp.Symbol("vt")  # dT/d(v_t): differentiate with v_t as a plain symbol
    dT_dvt = sp.diff(T.subs(v.diff(t), vt), vt).subs(vt, v.diff(t))
    lagrange = sp.diff(dT_dvt, t) - sp.diff(T, v)
    Q = F * sp.diff(X_C, v)  # delta W = F delta X_C (10)
    # Hamilton: the boundary term of the beam, EI v'''(L) delta v_L, balances -lagrange + Q
    shear = sp.expand(lagrange - Q)
    syms = sp.symbols("phi0 phi1 phi2 beta0 beta1 beta2 v0 v1 v2")
    subs = {}
    for f, (s0, s1, s2) in ((phi, syms[0:3]), (beta, syms[3:6]), (v, syms[6:9])):
        subs[f.diff(t, 2)] = s2
        subs[f.diff(t)] = s1
        subs[f] = s0
    shear = shear.subs(subs)
    v0, v1, v2 = syms[6:9]
    poly = sp.Poly(shear, v2, v1, v0)
    coef = {
        "M": poly.coeff_monomial(v2),
        "C": poly.coeff_monomial(v1),
        "K": poly.coeff_monomial(v0),
        "P": shear.subs({v2: 0, v1: 0, v0: 0}),
    }
    args = (m_BC, m_C, F, L, D, *syms[0:6])
    return {k: sp.lambdify(args, sp.simplify(e), "numpy") for k, e in coef.items()}, coef, syms


def test_coefficients_match_the_symbolic_derivation(derived):
    funcs, _, _ = derived
    rng = np.random.default_rng(7)
    for _ in range(50):
        m_BC, m_C, F = rng.uniform(0, 10, 3)
        L, D = rng.uniform(0.5, 2.0, 2)
        phi, phi_t, phi_tt = rng.uniform(-0.4, 0.4), rng.normal(0, 100), rng.normal(0, 1e4)
        beta, beta_t, beta_tt = rng.uniform(-0.2, 0.2), rng.normal(0, 50), rng.normal(0, 1e3)
        ours = tip_coefficients(m_BC, m_C, F, L, D, np.sin(phi), np.cos(phi), phi_t, phi_tt,
                                beta, beta_t, beta_tt)  # fmt: skip
        args = (m_BC, m_C, F, L, D, phi, phi_t, phi_tt, beta, beta_t, beta_tt)
        for name, value in zip("MCKP", ours, strict=True):
            assert value == pytest.approx(funcs[name](*args), rel=1e-10, abs=1e-9), name


def test_coriolis_coefficient_is_two_not_three(derived):
    _, coef, syms = derived
    phi0, phi1 = syms[0], syms[1]
    m_C = sp.Symbol("m_C", positive=True)
    # (13h) prints 3 v_L_t phi_t cos sin in the m_C bracket; the Lagrangian gives 2
    assert sp.simplify(coef["C"] + 2 * m_C * phi1 * sp.sin(phi0) * sp.cos(phi0)) == 0


def test_free_tip_without_link_slider_and_load():
    assert tip_coefficients(0.0, 0.0, 0.0, 1.0, 1.2, 0.1, 0.99, 5.0, 30.0, 0.01, 1.0, 2.0) == (
        0.0, 0.0, 0.0, 0.0,
    )  # fmt: skip


def test_a_positive_slider_load_pulls_the_tip_towards_minus_v():
    """The sign docs/MODEL.md (section 1) and every case file state for F: a positive load
    pushes the slider from B towards C (+X), so its work is -F cos phi delta v_L and the
    rod's tip, held statically by the joint, deflects towards -v, by F cos phi of the load."""
    from qrbench.cases import load_case
    from qrbench.solvers.overhang import quasi_static

    mech = load_case("S0")
    for phi in (0.0, 0.3):
        *_, P = tip_coefficients(0.0, 0.0, 100.0, mech.L, 1.2 * mech.L, np.sin(phi), np.cos(phi),
                                 0.0, 0.0, 0.0, 0.0, 0.0)  # fmt: skip
        assert P == pytest.approx(100.0 * np.cos(phi))
        tip = quasi_static(mech, mech.H, 0.0, np.array([mech.L]), tip_force=P)[0]
        # the overhang b = L - H as a cantilever from the joint's pinned span: the closed
        # form v_L = -P b^2 (x1 + b) / (3 EI) for a load -P at the tip
        b = mech.L - mech.H
        assert tip < 0 and tip == pytest.approx(-P * b**2 * (mech.H + b) / (3 * mech.EI))
