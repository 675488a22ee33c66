"""The Galerkin method's loads (docs/MODEL.md, section 10). The moment is the modal sum of
the modes' closed-form curvatures, EI (v'' + eta v_txx) with v_txx = sum (q_t,k Y_k'' +
x1_t q_k dY_k''/dx1) at fixed x. The forces come from the rod's balance, not from modal sums
of v''' (a shear the modes carry only as they converge, slowly under a tip load): the link's
from the tip balance (13h) with the tip's modal motion, the pin's from the moment balance of
region 1 about the joint, the joint's from the transverse balance of the whole rod, each
with the distributed load rhoA a + c v_t by quadrature (a = v_tt + x phi_tt - v phi_t^2 at
fixed x, with the basis' x1-rates by central differences)."""

from __future__ import annotations

import numpy as np

from qrbench.solvers.galerkin.table import quadrature
from qrbench.solvers.kinematics import frame, kin_params, kinematics
from qrbench.solvers.loads import Loads, assembled, tip_force
from qrbench.solvers.mechanism import Mechanism
from qrbench.solvers.overhang import mode_derivatives

STEP_X1 = 1e-4  # of L: the x1-step of the basis' rates, first and second (error ~1e-8)


def basis(mech: Mechanism, x1: float, count: int, x: np.ndarray, right: np.ndarray,
          tip_mass: float, near) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(beta, Y): the modes of the joint at x1 at the points x (in region 2 where ``right``),
    Y[k] their k-th x-derivatives, normalized by their own quadrature."""
    xs, ws = quadrature(mech, x1)
    omega, Y = mode_derivatives(mech, x1, count, np.r_[xs, x], np.r_[xs > x1, right],
                                np.r_[ws, np.zeros(x.size)], tip_mass, near)  # fmt: skip
    return np.sqrt(omega / mech.a), Y[:, :, xs.size :]


def modal_loads(mech: Mechanism, count: int, tip_mass: float, t: np.ndarray,
                states: np.ndarray, q_tt: np.ndarray, points: int) -> Loads:  # fmt: skip
    """The loads at the times t [s] from the modal states (q, q_t) and accelerations q_tt
    of ``count`` modes carrying ``tip_mass``, the moment profile at ``points`` points along
    the rod and at the joint."""
    kin, params = kinematics(mech, t), kin_params(mech)
    x_rod = np.linspace(0.0, mech.L, points)
    x_out, M_out = np.zeros((t.size, points + 1)), np.zeros((t.size, points + 1))
    M_J, R_J, R_O, F_B, slope = (np.zeros(t.size) for _ in range(5))
    near, h = None, STEP_X1 * mech.L
    for p in range(t.size):
        x1, x1_t, x1_tt = float(kin.x1[p]), float(kin.x1_t[p]), float(kin.x1_tt[p])
        xq, wq = quadrature(mech, x1)  # its last point is the tip
        # the quadrature's points, the rod's, and the joint from each side
        x = np.r_[xq, x_rod, x1, x1]
        right = np.r_[xq > x1, x_rod > x1, False, True]
        near, Y = basis(mech, x1, count, x, right, tip_mass, near)
        Yp, Ym = (basis(mech, x1 + s, count, x, right, tip_mass, near)[1] for s in (h, -h))
        Y_x1, Y_x1x1 = (Yp - Ym) / (2.0 * h), (Yp - 2.0 * Y + Ym) / h**2
        q, q_t = states[p, :count], states[p, count:]

        def field(c, Z):  # sum_k c_k Z[.., k, ..] at every point
            return np.einsum("i,dij->dj", c, Z)

        v, v_x1 = field(q, Y), field(q, Y_x1)
        v_t = field(q_t, Y) + x1_t * v_x1  # the rate at fixed x, each x-derivative
        v_tt = (field(q_tt[p], Y) + 2.0 * x1_t * field(q_t, Y_x1) + x1_tt * v_x1
                + x1_t**2 * field(q, Y_x1x1))[0]  # fmt: skip
        moment = mech.EI * (v[2] + mech.eta * v_t[2])
        M_J[p] = 0.5 * (moment[-2] + moment[-1])
        slope[p] = 0.5 * (v[1, -2] + v[1, -1])
        n = xq.size
        load = (mech.rhoA * (v_tt[:n] + xq * kin.phi_tt[p] - v[0, :n] * kin.phi_t[p] ** 2)
                + mech.c * v_t[0, :n])  # fmt: skip
        F_B[p] = tip_force(frame(t[p], params), v[0, n - 1], v_t[0, n - 1], v_tt[n - 1])
        R_O[p] = (M_J[p] + np.sum((wq * (x1 - xq) * load)[xq < x1])) / x1
        R_J[p] = np.sum(wq * load) - R_O[p] - F_B[p]
        order = np.argsort(np.r_[x_rod, x1], kind="stable")
        x_out[p] = np.r_[x_rod, x1][order]
        M_out[p] = np.r_[moment[n : n + points], M_J[p]][order]
    return assembled(mech, t, x_out, M_out, M_J, R_J, R_O, F_B, slope)
