"""Closed-form results for the overhanging beam: pinned at O (x = 0), pinned at the joint
x1, free (or carrying a point mass M) at L.

These are the references of the independent checks (docs/MODEL.md, section 8): the natural
frequencies, and the quasi-static deflection under the inertial load -rhoA x phi_tt; the
mode shapes are the Galerkin basis (Beale and Scott's pinned-pinned overhanging beam modes).
Region 1 is 0 <= x <= x1, region 2 is x1 <= x <= L with s = x - x1 and b = L - x1.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq

from .mechanism import Mechanism


def _frequency_matrix(beta, x1: float, b: float, mass_ratio) -> np.ndarray:
    """Rows: v1(x1) = 0, slope and curvature continuity, v2''(b) = 0, and the tip shear
    EI v2'''(b) = -M omega^2 v2(b); columns scaled by cosh so the determinant stays finite.
    ``beta`` may be an array: the result then stacks one 5 x 5 matrix per value.

    Unknowns: v1 = A sin(bx) + B' sinh(bx)/cosh(b x1),
    v2 = C sin(bs) + (D' sinh(bs) + E' (cos(bs) - cosh(bs)))/cosh(bb).
    ``mass_ratio`` is M beta / rhoA (dimensionless)."""
    beta = np.asarray(beta, dtype=float)
    s1, c1 = np.sin(beta * x1), np.cos(beta * x1)
    t1 = np.tanh(beta * x1)
    sb, cb = np.sin(beta * b), np.cos(beta * b)
    tb, sechb = np.tanh(beta * b), 1.0 / np.cosh(beta * b)
    mu = mass_ratio * np.ones_like(beta)
    zero, one = np.zeros_like(beta), np.ones_like(beta)
    rows = [
        [s1, t1, zero, zero, zero],
        [c1, one, -one, -sechb, zero],
        [-s1, t1, zero, zero, 2.0 * sechb],
        [zero, zero, -sb, tb, -cb * sechb - 1.0],
        [zero, zero, -cb + mu * sb, 1.0 + mu * tb, sb * sechb - tb + mu * (cb * sechb - 1.0)],
    ]
    return np.moveaxis(np.array(rows), (0, 1), (-2, -1))


def _roots(mech: Mechanism, x1: float, count: int, tip_mass: float) -> np.ndarray:
    """The lowest ``count`` roots beta [1/length] of the frequency determinant."""
    b = mech.L - x1

    def det(beta_L):
        beta = np.asarray(beta_L) / mech.L
        return np.linalg.det(_frequency_matrix(beta, x1, b, tip_mass * beta / mech.rhoA))

    grid = np.arange(0.05, 4.0 * (count + 2) + 10.0, 0.01)
    values = det(grid)
    change = np.nonzero(np.sign(values[:-1]) * np.sign(values[1:]) <= 0)[0][:count]
    if change.size < count:
        raise RuntimeError(f"only {change.size} roots of the frequency equation found")
    roots = [brentq(lambda g: float(det(g)), grid[i], grid[i + 1], xtol=1e-14, rtol=1e-15)
             for i in change]  # fmt: skip
    return np.array(roots) / mech.L


def frequencies(mech: Mechanism, x1: float, count: int = 4, tip_mass: float = 0.0) -> np.ndarray:
    """The lowest ``count`` natural frequencies omega [rad/s] of the rod with the joint
    frozen at x1 and a point mass ``tip_mass`` at L (0: free tip)."""
    return mech.a * _roots(mech, x1, count, tip_mass) ** 2


def modes(mech: Mechanism, x1: float, count: int, x: np.ndarray, weights: np.ndarray,
          tip_mass: float = 0.0, curvature: bool = False):  # fmt: skip
    """(omega [rad/s], Y) of the overhanging beam with a point mass ``tip_mass`` [mass] at L
    (0: the free tip): Y[i] is mode i at the points x, scaled so that
    sum(weights * rhoA * Y_i^2) + tip_mass Y_i(L)^2 = 1 (``weights`` a quadrature over
    [0, L]) and signed so that its slope at O is positive. With a mass the modes carry the
    tip shear, EI Y_i'''(L) = -omega_i^2 tip_mass Y_i(L). ``curvature``: also Y_xx at x,
    (omega, Y, Y_xx)."""
    beta = _roots(mech, x1, count, tip_mass)
    b = mech.L - x1
    x = np.asarray(x, dtype=float)
    Y = np.zeros((count, x.size))
    Yxx = np.zeros((count, x.size))
    left = x <= x1
    s = x[~left] - x1
    for i, bt in enumerate(beta):
        # the null vector of the 5 x 5 system gives (A, B', C, D', E')
        _, _, vt = np.linalg.svd(_frequency_matrix(bt, x1, b, tip_mass * bt / mech.rhoA))
        A, B, C, D, E = vt[-1]

        def right(s, bt=bt, C=C, D=D, E=E):
            return C * np.sin(bt * s) + (
                D * np.sinh(bt * s) + E * (np.cos(bt * s) - np.cosh(bt * s))
            ) / np.cosh(bt * b)

        xl = x[left]
        Y[i, left] = A * np.sin(bt * xl) + B * np.sinh(bt * xl) / np.cosh(bt * x1)
        Y[i, ~left] = right(s)
        if curvature:
            Yxx[i, left] = bt**2 * (-A * np.sin(bt * xl) + B * np.sinh(bt * xl)
                                    / np.cosh(bt * x1))  # fmt: skip
            Yxx[i, ~left] = bt**2 * (-C * np.sin(bt * s) + (
                D * np.sinh(bt * s) - E * (np.cos(bt * s) + np.cosh(bt * s))) / np.cosh(bt * b))
        norm = np.sqrt(np.sum(weights * mech.rhoA * Y[i] ** 2) + tip_mass * right(b) ** 2)
        scale = np.sign(A + B / np.cosh(bt * x1)) / norm
        Y[i] *= scale
        Yxx[i] *= scale
    omega = mech.a * beta**2
    return (omega, Y, Yxx) if curvature else (omega, Y)


def quasi_static(
    mech: Mechanism, x1: float, phi_tt: float, x: np.ndarray, tip_force: float = 0.0
) -> np.ndarray:
    """Static deflection v(x) [length] under q = -rhoA x phi_tt with the joint at x1.

    Solves EI v'''' = q in each region (cubic plus the particular x^5 term) with
    v(0) = v''(0) = 0, v(x1-) = v(x1+) = 0, v' and v'' continuous at x1, v''(L) = 0 and
    EI v'''(L) = tip_force (the static part of the tip balance; 0 for a free tip).
    """
    q5 = -mech.rhoA * phi_tt / (120.0 * mech.EI)  # v_p = q5 x^5

    def rows(xx: float, order: int) -> np.ndarray:
        """d^order/dx^order of (1, x, x^2, x^3) at xx."""
        basis = np.polynomial.polynomial.polyder(np.eye(4), order, axis=0) if order else np.eye(4)
        return np.array([np.polynomial.polynomial.polyval(xx, basis[:, j]) for j in range(4)])

    def vp(xx: float, order: int) -> float:
        coef = np.polynomial.polynomial.polyder([0, 0, 0, 0, 0, q5], order)
        return float(np.polynomial.polynomial.polyval(xx, coef))

    Z = np.zeros(4)
    A = np.array(
        [
            np.r_[rows(0.0, 0), Z],
            np.r_[rows(0.0, 2), Z],
            np.r_[rows(x1, 0), Z],
            np.r_[Z, rows(x1, 0)],
            np.r_[rows(x1, 1), -rows(x1, 1)],
            np.r_[rows(x1, 2), -rows(x1, 2)],
            np.r_[Z, rows(mech.L, 2)],
            np.r_[Z, rows(mech.L, 3)],
        ]
    )
    rhs = -np.array(
        [vp(0.0, 0), vp(0.0, 2), vp(x1, 0), vp(x1, 0), 0.0, 0.0, vp(mech.L, 2), vp(mech.L, 3)]
    )
    rhs[7] += tip_force / mech.EI
    c = np.linalg.solve(A, rhs)
    x = np.asarray(x, dtype=float)
    c1 = np.r_[c[:4], 0.0, q5]
    c2 = np.r_[c[4:], 0.0, q5]
    P = np.polynomial.polynomial
    return np.where(x <= x1, P.polyval(x, c1), P.polyval(x, c2))


def loss_factor_eta(mech: Mechanism, loss: float) -> float:
    """The Kelvin-Voigt retardation time eta [s] that gives the loss factor ``loss``
    (2 zeta) at the first mode of the rod with the joint at its mean position H and the tip's
    reference mass: eta = loss / omega_1 (docs/MODEL.md, section 3)."""
    from .tip import reference_mass

    return loss / frequencies(mech, mech.H, 1, tip_mass=reference_mass(mech))[0]
