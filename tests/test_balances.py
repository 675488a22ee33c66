"""The rod's balance laws at every sample of a revolution, from each method's own
deflections and loads (docs/MODEL.md, section 10): the transverse force and the moment of
region 1 about the joint (the forces of the pin O, the joint J and the link BC against the
rod's inertia), and the power (the crank's torque and the link's force against the rate of
the rod's energy). The inertia and the rates come from the method's deflection profiles by
central differences in time, independent of how the method made its loads; the residuals
shrink as the method is refined. S1, undamped: the link and slider load the tip."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import trapezoid
from scipy.interpolate import CubicSpline

from qrbench.cases import load_case
from qrbench.registry import solver_for
from qrbench.solvers.kinematics import kinematics

PROFILES = 1200  # profiles a revolution: the rates are central differences over T / PROFILES
XS = np.linspace(0.0, 1.0, 801)  # of L: the common points the profiles are brought to


def _on(x: np.ndarray, v: np.ndarray, x1: float, xs: np.ndarray) -> np.ndarray:
    """A profile at the points xs: a cubic spline through each region's values and the
    joint's v(x1) = 0 (v'' is continuous there, v''' jumps)."""
    out = np.empty_like(xs)
    for side, keep in ((xs <= x1, x < x1), (xs > x1, x > x1)):
        px, pv = np.r_[x[keep], x1], np.r_[v[keep], 0.0]
        order = np.argsort(px)
        out[side] = CubicSpline(px[order], pv[order])(xs[side])
    return out


def residuals(name: str, grid: str, steps: int, profiles: int = PROFILES) -> dict[str, float]:
    """Over one revolution of S1 in ``steps`` steps, with ``profiles`` profiles, the largest
    residual of each balance over the largest of its terms:

    - force: int_0^L f dx - (R_O + R_J + F_B), over max |R_J|;
    - moment: R_O x1 - M_J - int_0^x1 (x1 - x) f dx, over max |R_O x1|;
    - power: dE/dt - T_A theta_dot - F_B w(L) - int rhoA phi_t^2 v w dx, over
      max |T_A theta_dot|, with E = int rhoA w^2 / 2 + int M^2 / (2 EI),

    f = rhoA (v_tt + x phi_tt - v phi_t^2) and w = x phi_t + v_t at fixed x (multiply (12)
    by w and integrate by parts: the joint's and the tip's shear give the power of R_J and
    F_B, and R_J w(x1) is the crank's power T_A theta_dot)."""
    mech = load_case("S1")
    T, stride = mech.period, steps // profiles
    dt, xs = T / steps, XS * mech.L
    times = np.arange(0, steps + 1, stride) * dt
    sol = solver_for(name, ()).solve(mech, grid, dt, T, samples=2, snapshots=times.size,
                                     loads=times)  # fmt: skip
    assert np.allclose(sol.t_snap, times, rtol=0.0, atol=1e-9 * T)
    kin, loads, d = kinematics(mech, times), sol.loads, stride * dt
    v = np.array([_on(x, p, x1, xs) for x, p, x1 in zip(sol.x_snap, sol.v_snap, kin.x1,
                                                         strict=True)])  # fmt: skip
    mid = slice(1, -1)  # the times with a profile on either side
    v_t, v_tt = (v[2:] - v[:-2]) / (2 * d), (v[2:] - 2 * v[mid] + v[:-2]) / d**2
    phi_t, phi_tt, x1 = kin.phi_t[mid, None], kin.phi_tt[mid, None], kin.x1[mid]
    f = mech.rhoA * (v_tt + xs * phi_tt - v[mid] * phi_t**2)
    R_O, R_J, F_B = loads.R_O[mid], loads.R_J[mid], loads.F_B[mid]
    force = trapezoid(f, xs, axis=1) - (R_O + R_J + F_B)
    arm = np.where(xs <= x1[:, None], x1[:, None] - xs, 0.0)
    moment = R_O * x1 - loads.M_J[mid] - trapezoid(arm * f, xs, axis=1)
    w = xs * phi_t + v_t
    order = np.argsort(loads.x, axis=1)
    strain = trapezoid(np.take_along_axis(loads.M, order, 1) ** 2,
                       np.take_along_axis(loads.x, order, 1), axis=1) / (2 * mech.EI)
    E = 0.5 * mech.rhoA * trapezoid(w**2, xs, axis=1) + strain[mid]
    inner = slice(1, -1)  # of the mid times: those with E on either side
    crank = loads.T_A[mid][inner] * mech.theta_dot
    centrifugal = mech.rhoA * trapezoid((phi_t**2 * v[mid] * w)[inner], xs, axis=1)
    power = (E[2:] - E[:-2]) / (2 * d) - crank - (F_B * w[:, -1])[inner] - centrifugal
    return {"force": np.max(np.abs(force)) / np.max(np.abs(R_J)),
            "moment": np.max(np.abs(moment)) / np.max(np.abs(R_O * x1)),
            "power": np.max(np.abs(power)) / np.max(np.abs(crank))}


@pytest.mark.parametrize(("name", "coarse", "fine", "within"), [
    ("fem", ("8,6", 6000, PROFILES), ("32,24", 12000, PROFILES), 2e-4),
    # galerkin's loads cost far more a sample than fem's: half the profiles
    ("galerkin", ("4", 6000, PROFILES // 2), ("12", 12000, PROFILES // 2), 5e-4),
])  # fmt: skip
def test_the_balances_hold_to_the_discretisation_and_the_power_balance_converges(
        name, coarse, fine, within):  # fmt: skip
    """fem and galerkin at fine settings hold every balance to ``within`` of its largest
    term; the power balance (which neither method's loads are made from) converges.
    galerkin's force and moment balances are how it makes R_O and R_J, so for it they
    check its accelerations against its deflections."""
    rough, good = residuals(name, *coarse), residuals(name, *fine)
    assert max(good.values()) < within, good
    assert good["power"] < rough["power"] / 2.0, (rough, good)


def test_the_variable_grids_balances_converge_at_second_order():
    """fdm-variable's loads come from one-sided stencils (v''' to O(h^2)), and its profiles
    carry the explicit scheme's own error at the scale of its step, which the second
    differences in time amplify (so they are taken over T / 300): its residuals are larger,
    and each shrinks as the grid is halved (the step at a quarter) by more than 2.5, order 2
    being 4."""
    rough, good = residuals("fdm-variable", "12,8", 60000, 300), \
        residuals("fdm-variable", "24,16", 240000, 300)  # fmt: skip
    for balance in rough:
        assert good[balance] < rough[balance] / 2.5, (balance, rough, good)
    assert max(good.values()) < 0.1, good
