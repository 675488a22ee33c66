"""Closed-form results for the overhanging beam: pinned at O (x = 0), pinned at the joint
x1, free (or carrying a point mass M) at L.

These are the references of the independent checks (docs/MODEL.md, section 8): the natural
frequencies, and the quasi-static deflection under the inertial load -rhoA x phi_tt; the
mode shapes are the Galerkin basis (Beale and Scott's pinned-pinned overhanging beam modes).
Region 1 is 0 <= x <= x1, region 2 is x1 <= x <= L with s = x - x1 and b = L - x1.
"""

from __future__ import annotations

import numba
import numpy as np

from qrbench.solvers.jit import JIT
from qrbench.solvers.mechanism import Mechanism


def _region1(beta, x, x1):
    """sinh(beta x) / cosh(beta x1) for 0 <= x <= x1, from decaying exponentials only (the
    ratio of the two hyperbolic functions overflows and loses digits for large beta)."""
    return (np.exp(beta * (x - x1)) - np.exp(-beta * (x + x1))) / (1.0 + np.exp(-2.0 * beta * x1))


def _region1_even(beta, x, x1):
    """cosh(beta x) / cosh(beta x1), the x-derivative of ``_region1`` over beta, from
    decaying exponentials likewise."""
    return (np.exp(beta * (x - x1)) + np.exp(-beta * (x + x1))) / (1.0 + np.exp(-2.0 * beta * x1))


@numba.njit(**JIT)
def _region2(beta, s, b):
    """The basis of region 2 that vanishes at s = 0 and stays O(1) for any beta:
    sin(beta s), f2 = cos(beta s) - exp(-beta s), f3 = exp(-beta (b - s)) - exp(-beta (b + s)),
    and their first three s-derivatives over beta^k, as an array (4, 3, s.size) indexed
    [derivative, function, point]. (sinh and cos - cosh span the same space, but both grow as
    exp(beta s)/2: a determinant or null vector in them loses digits as exp(beta b).)"""
    out = np.empty((4, 3, s.size))
    for k in range(s.size):
        sn, cs = np.sin(beta * s[k]), np.cos(beta * s[k])
        e0, eb, es = np.exp(-beta * s[k]), np.exp(-beta * (b - s[k])), np.exp(-beta * (b + s[k]))
        out[0, 0, k], out[0, 1, k], out[0, 2, k] = sn, cs - e0, eb - es
        out[1, 0, k], out[1, 1, k], out[1, 2, k] = cs, -sn + e0, eb + es
        out[2, 0, k], out[2, 1, k], out[2, 2, k] = -sn, -cs - e0, eb - es
        out[3, 0, k], out[3, 1, k], out[3, 2, k] = -cs, sn + e0, eb + es
    return out


@numba.njit(**JIT)
def _frequency_matrix(beta, x1, b, mass_ratio):
    """Rows: v1(x1) = 0, slope and curvature continuity, v2''(b) = 0, and the tip shear
    EI v2'''(b) = -M omega^2 v2(b), each over its power of beta. Every entry is O(1) for any
    beta, so the determinant changes sign only at roots and the null vector keeps its
    digits.

    Unknowns (A, B, C, D, E): v1 = A sin(beta x) + B sinh(beta x)/cosh(beta x1), and
    v2 = C sin(beta s) + D f2(s) + E f3(s) of ``_region2``. ``mass_ratio`` is
    M beta / rhoA (dimensionless)."""
    s1, c1, t1 = np.sin(beta * x1), np.cos(beta * x1), np.tanh(beta * x1)
    ends = _region2(beta, np.array([0.0, b]), b)
    m = np.zeros((5, 5))
    m[0, 0], m[0, 1] = s1, t1
    m[1, 0], m[1, 1] = c1, 1.0
    m[2, 0], m[2, 1] = -s1, t1
    for k in range(3):
        m[1, 2 + k] = -ends[1, k, 0]
        m[2, 2 + k] = -ends[2, k, 0]
        m[3, 2 + k] = ends[2, k, 1]
        m[4, 2 + k] = ends[3, k, 1] + mass_ratio * ends[0, k, 1]
    return m


@numba.njit(**JIT)
def _determinants(beta, x1, b, mass_per_rhoA):
    """The frequency determinant at each of the values ``beta`` [1/length];
    ``mass_per_rhoA`` is M / rhoA [length]. Gaussian elimination with partial pivoting,
    as LAPACK's, in place: the root search takes thousands of 5 x 5 determinants per joint
    position, for which a library call's overhead is most of the time."""
    out = np.empty(beta.size)
    for q in range(beta.size):
        m = _frequency_matrix(beta[q], x1, b, mass_per_rhoA * beta[q])
        d = 1.0
        for k in range(5):
            p = k
            for i in range(k + 1, 5):
                if abs(m[i, k]) > abs(m[p, k]):
                    p = i
            if m[p, k] == 0.0:
                d = 0.0
                break
            if p != k:
                for j in range(k, 5):
                    m[k, j], m[p, j] = m[p, j], m[k, j]
                d = -d
            d *= m[k, k]
            for i in range(k + 1, 5):
                f = m[i, k] / m[k, k]
                for j in range(k + 1, 5):
                    m[i, j] -= f * m[k, j]
        out[q] = d
    return out


def _roots(mech: Mechanism, x1: float, count: int, tip_mass: float,
           near: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
    """The lowest ``count`` roots beta [1/length] of the frequency determinant: sign changes
    on a grid of beta L in steps of 0.01 (or, given ``near``, roots of a nearby joint
    position, a bracket of that width around each), then regula falsi (Illinois) on all
    brackets at once to the last bit."""
    b = mech.L - x1

    def det(beta_L):
        return _determinants(np.atleast_1d(beta_L) / mech.L, x1, b, tip_mass / mech.rhoA)

    lo: np.ndarray | None = None
    hi: np.ndarray | None = None
    if near is not None:
        lo, hi = near * mech.L - 0.005, near * mech.L + 0.005
        if not np.all(np.sign(det(lo)) * np.sign(det(hi)) < 0):
            lo = None  # a root moved out of its bracket: search afresh
    if lo is None:
        grid = np.arange(0.05, 4.0 * (count + 2) + 10.0, 0.01)
        values = det(grid)
        change = np.nonzero(np.sign(values[:-1]) * np.sign(values[1:]) <= 0)[0][:count]
        if change.size < count:
            raise RuntimeError(f"only {change.size} roots of the frequency equation found")
        lo, hi = grid[change], grid[change + 1]
    assert lo is not None and hi is not None
    f_lo, f_hi = det(lo), det(hi)
    for _ in range(100):  # Illinois regula falsi on every bracket at once
        mid = hi - f_hi * (hi - lo) / (f_hi - f_lo)
        f_mid = det(mid)
        flip = np.sign(f_mid) * np.sign(f_hi) < 0
        lo, f_lo = np.where(flip, hi, lo), np.where(flip, f_hi, 0.5 * f_lo)
        hi, f_hi = mid, f_mid
        if np.all((np.abs(hi - lo) <= 4e-16 * hi) | (f_mid == 0.0)):
            break
    return hi / mech.L


def frequencies(mech: Mechanism, x1: float, count: int = 4, tip_mass: float = 0.0) -> np.ndarray:
    """The lowest ``count`` natural frequencies omega [rad/s] of the rod with the joint
    frozen at x1 and a point mass ``tip_mass`` at L (0: free tip)."""
    return mech.a * _roots(mech, x1, count, tip_mass) ** 2


def modes(mech: Mechanism, x1: float, count: int, x: np.ndarray, weights: np.ndarray,
          tip_mass: float = 0.0, curvature: bool = False,
          near: np.ndarray | None = None):  # fmt: skip
    """(omega [rad/s], Y) of the overhanging beam with a point mass ``tip_mass`` [mass] at L
    (0: the free tip): Y[i] is mode i at the points x, scaled so that
    sum(weights * rhoA * Y_i^2) + tip_mass Y_i(L)^2 = 1 (``weights`` a quadrature over
    [0, L]) and signed so that its slope at O is positive. With a mass the modes carry the
    tip shear, EI Y_i'''(L) = -omega_i^2 tip_mass Y_i(L). ``curvature``: also Y_xx at x,
    (omega, Y, Y_xx)."""
    omega, Y = mode_derivatives(mech, x1, count, x, x > x1, weights, tip_mass, near)
    return (omega, Y[0], Y[2]) if curvature else (omega, Y[0])


def mode_derivatives(mech: Mechanism, x1: float, count: int, x: np.ndarray, right: np.ndarray,
                     weights: np.ndarray, tip_mass: float = 0.0,
                     near: np.ndarray | None = None):  # fmt: skip
    """(omega [rad/s], Y) as ``modes`` gives them, with Y[k, i] the k-th x-derivative
    (k = 0..3) of mode i at the points x, each point taken in region 2 where ``right`` and
    in region 1 elsewhere: a point beyond its region continues that region's closed form,
    so both one-sided values at the joint (x = x1) are there, and the x1-rates of either
    at fixed x. The points with weight carry the norm; a continued point must have none."""
    beta = _roots(mech, x1, count, tip_mass, near)
    b = mech.L - x1
    x = np.asarray(x, dtype=float)
    right = np.asarray(right, dtype=bool)
    Y = np.zeros((4, count, x.size))
    xl, s = x[~right], x[right] - x1
    for i, bt in enumerate(beta):
        # the null vector of the 5 x 5 system gives (A, B, C, D, E)
        _, _, vt = np.linalg.svd(_frequency_matrix(bt, x1, b, tip_mass * bt / mech.rhoA))
        A, B, C, D, E = vt[-1]
        sn, cs = np.sin(bt * xl), np.cos(bt * xl)
        sh, ch = _region1(bt, xl, x1), _region1_even(bt, xl, x1)
        f = _region2(bt, s, b)
        for k in range(4):
            # d^k/dx^k of sin and of sinh: sin, cos, -sin, -cos and sinh, cosh, sinh, cosh
            trig = (sn, cs, -sn, -cs)[k]
            hyp = (sh, ch)[k % 2]
            Y[k, i, ~right] = bt**k * (A * trig + B * hyp)
            Y[k, i, right] = bt**k * (C * f[k, 0] + D * f[k, 1] + E * f[k, 2])
        tip = _region2(bt, np.array([b]), b)[0, :, 0] @ np.array([C, D, E])
        norm = np.sqrt(np.sum(weights * mech.rhoA * Y[0, i] ** 2) + tip_mass * tip**2)
        Y[:, i] *= np.sign(A + B / np.cosh(bt * x1)) / norm
    return mech.a * beta**2, Y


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


def first_frequency(mech: Mechanism) -> float:
    """omega_1 [rad/s]: the first natural frequency of the rod with the joint at its mean
    position H and the tip's reference mass, the one loss factors and resonances refer to."""
    from qrbench.solvers.tip import reference_mass

    return float(frequencies(mech, mech.H, 1, tip_mass=reference_mass(mech))[0])


def loss_factor_eta(mech: Mechanism, loss: float) -> float:
    """The Kelvin-Voigt retardation time eta [s] that gives the loss factor ``loss``
    (2 zeta) at the first mode: eta = loss / omega_1 (docs/MODEL.md, section 3)."""
    return loss / first_frequency(mech)
