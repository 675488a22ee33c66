"""The moving-node FEM's loads (docs/MODEL.md, section 10). The forces of the pin O and of
the joint J are the constraint forces of the two pinned deflections: each is its row of
M a + D v + K d - f, with a from the constrained equations, the variationally consistent
reaction (differencing the elements' piecewise-constant v''' would converge a whole order
slower). The link's force comes from the tip balance (13h), which the tip's row carries. The
moment is each element's own: EI (v'' + eta v_txx) from the Hermite cubics and the material
rate of their curvature (the Kelvin-Voigt term of ``fem.matrices``), at POINTS points an
element; the joint's is the mean of its two one-sided values."""

from __future__ import annotations

import numpy as np

from qrbench.solvers.fem.matrices import (
    BW,
    _hermite,
    assemble,
    band_solve,
    constants,
    constrain,
)
from qrbench.solvers.kinematics import X1, X1_T, frame, kin_params
from qrbench.solvers.loads import Loads, assembled, tip_force
from qrbench.solvers.mechanism import Mechanism

POINTS = 5  # moment points an element, both ends included


def element_loads(mech: Mechanism, n1: int, n2: int, t: np.ndarray,
                  states: np.ndarray) -> Loads:  # fmt: skip
    """The loads at the times t [s] from the states (d, v) of grid n1, n2, one row a time."""
    c1, c2 = constants(n1, n2)
    kin = kin_params(mech)
    nd = 2 * (n1 + n2 + 1)
    tip = nd - 2
    S, rhs, w = np.zeros((nd, 2 * BW + 1)), np.zeros(nd), np.zeros((9, 4))
    dpp, vpp, app = np.zeros(nd + 2 * BW), np.zeros(nd + 2 * BW), np.zeros(nd + 2 * BW)
    rows = (n1 + n2) * POINTS
    x_out, M_out = np.zeros((t.size, rows)), np.zeros((t.size, rows))
    M_J, R_J, R_O, F_B = (np.zeros(t.size) for _ in range(4))
    for p in range(t.size):
        fr = frame(t[p], kin)
        d, v = states[p, :nd], states[p, nd:]
        dpp[BW:-BW], vpp[BW:-BW] = d, v
        assemble(c1, c2, n1, n2, kin, fr, 1.0, 0.0, 0.0, dpp, vpp, S, rhs, w)
        mass, force = S.copy(), rhs.copy()
        for c in (0, 2 * n1):
            constrain(S, rhs, c)
        band_solve(S, rhs)
        app[BW:-BW] = rhs
        R_O[p], R_J[p] = (reaction(mass, force, app, c) for c in (0, 2 * n1))
        F_B[p] = tip_force(fr, d[tip], v[tip], app[BW + tip])
        x_out[p], M_out[p] = moments(mech, n1, n2, fr[X1], fr[X1_T], d, v)
        M_J[p] = 0.5 * (M_out[p, n1 * POINTS - 1] + M_out[p, n1 * POINTS])
    slope = states[:, 2 * n1 + 1]  # the joint node's slope DOF, v'(x1)
    return assembled(mech, t, x_out, M_out, M_J, R_J, R_O, F_B, slope)


def reaction(mass: np.ndarray, force: np.ndarray, app: np.ndarray, c: int) -> float:
    """Row c of M a - (f - D v - K d): the band ``mass`` of M, ``force`` = f - D v - K d and
    the accelerations a padded by BW zeros at each end (``app``)."""
    return float(mass[c] @ app[c : c + 2 * BW + 1] - force[c])


def moments(mech: Mechanism, n1: int, n2: int, x1: float, x1_t: float, d: np.ndarray,
            v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(x, M) at POINTS points of every element, region 1's then region 2's: M = EI (v'' +
    eta v_txx) with s^2 v_xx = N'' q and s^2 v_txx = N'' q_t + g (2 N'' + (xi - xi0) N''') q
    for the element's xi-DOFs q = S z (docs/MODEL.md, section 3)."""
    eta = np.linspace(0.0, 1.0, POINTS)
    xs, ms = [], []
    for off, n, s, s_t, xi0, x0 in ((0, n1, x1, x1_t, 0.0, 0.0),
                                    (2 * n1, n2, mech.L - x1, -x1_t, 1.0, x1)):  # fmt: skip
        he = 1.0 / n
        d2N = _hermite(eta, he)[2]
        d3N = np.array([12.0, 6.0 * he, -12.0, 6.0 * he]) / he**3
        dofs = off + 2 * np.arange(n)[:, None] + np.arange(4)  # (element, local DOF)
        scale = np.array([1.0, s, 1.0, s])
        q = d[dofs] * scale
        xi = (np.arange(n)[:, None] + eta) * he  # (element, point)
        curvature = q @ d2N / s**2
        if mech.eta > 0.0:
            g = x1_t / (mech.L - x1) if xi0 else -x1_t / x1
            q_t = v[dofs] * scale + d[dofs] * np.array([0.0, s_t, 0.0, s_t])
            rate = q_t @ d2N + g * (2.0 * (q @ d2N) + (xi - xi0) * (q @ d3N)[:, None])
            curvature = curvature + mech.eta * rate / s**2
        xs.append((x0 + xi * s).ravel())
        ms.append(mech.EI * curvature.ravel())
    return np.concatenate(xs), np.concatenate(ms)
