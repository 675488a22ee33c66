"""Eqs. (14)-(16): every derivative against a high-order numerical derivative of its parent,
phi against the atan2 form, and the joint's range."""

from __future__ import annotations

import numpy as np
import pytest

from qrbench.solvers.kinematics import NAMES, kinematics

# 8th-order central difference weights for the first derivative, offsets 1..4
W8 = np.array([4 / 5, -1 / 5, 4 / 105, -1 / 280])


def derivative(f, t, h):
    return sum(w * (f(t + j * h) - f(t - j * h)) for j, w in enumerate(W8, start=1)) / h


PAIRS = [("x1", "x1_t"), ("x1_t", "x1_tt"), ("phi", "phi_t"), ("phi_t", "phi_tt"),
         ("beta", "beta_t"), ("beta_t", "beta_tt")]  # fmt: skip


@pytest.mark.parametrize("case", ["S0", "S1", "L0"])
@pytest.mark.parametrize("parent, child", PAIRS)
def test_derivatives_agree_with_numerical_ones(request, case, parent, child):
    mech = request.getfixturevalue(case)
    t = np.linspace(0.0, mech.period, 401)
    h = mech.period / 4000.0
    numeric = derivative(lambda s: getattr(kinematics(mech, s), parent), t, h)
    exact = getattr(kinematics(mech, t), child)
    rel = np.max(np.abs(numeric - exact)) / np.max(np.abs(exact))
    assert rel < 1e-8, f"{case} d({parent})/dt vs {child}: {rel:.2e}"


@pytest.mark.parametrize("case", ["S0", "L0"])
def test_phi_equals_atan2_form_and_joint_stays_in_range(request, case):
    mech = request.getfixturevalue(case)
    t = np.linspace(0.0, mech.period, 1001)
    k = kinematics(mech, t)
    theta = mech.theta_dot * t
    atan2 = np.arctan2(mech.r * np.sin(theta), mech.H + mech.r * np.cos(theta))
    np.testing.assert_allclose(k.phi, atan2, rtol=0, atol=1e-14)
    assert np.all(k.x1 >= mech.H - mech.r - 1e-12) and np.all(k.x1 <= mech.H + mech.r + 1e-12)
    assert k.x1.max() == pytest.approx(mech.H + mech.r) and k.x1.min() == pytest.approx(
        mech.H - mech.r, rel=1e-6
    )
    assert np.max(np.abs(k.phi)) == pytest.approx(mech.phi_max, rel=1e-5)


def test_vectorized_and_scalar_calls_agree(S1):
    t = np.array([[0.0, 0.01], [0.02, 0.03]])
    k = kinematics(S1, t)
    assert k.x1.shape == (2, 2) and len(NAMES) == len(k)
    assert kinematics(S1, 0.02).beta_tt == pytest.approx(k.beta_tt[1, 0], rel=1e-15)
