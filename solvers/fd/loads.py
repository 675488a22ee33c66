"""The variable grids' loads (docs/MODEL.md, section 10), from their nodal values by
one-sided stencils: each region's nodes, the joint a node of both, a derivative at a point
from the polynomial through the STENCIL nearest points of its region (v'' to O(h^3), v'''
to O(h^2) on the region's spacing). The link's force is -EI v'''(L) of region 2's last
points. The Kelvin-Voigt part of the moment, eta EI v_txx, needs the rate the grids do not
keep: with eta > 0 they report none. The fixed grid reports none either: the joint crossing
its nodes leaves content at the grid's scale that third differences amplify, so they
diverge with refinement (docs/MODEL.md, section 10)."""

from __future__ import annotations

import math

import numpy as np

from qrbench.solvers.kinematics import kinematics
from qrbench.solvers.loads import Loads, assembled
from qrbench.solvers.mechanism import Mechanism

STENCIL = 5  # points a derivative is taken from: a quartic through them


def derivatives(x: np.ndarray, v: np.ndarray, at: np.ndarray, k: int) -> np.ndarray:
    """The k-th derivative at each point of ``at`` of the polynomial through the STENCIL
    points of (x, v) nearest to it (all of them, if fewer), in one batched solve."""
    at = np.asarray(at, float)
    near = np.argsort(np.abs(x[None, :] - at[:, None]), axis=1, kind="stable")[:, :STENCIL]
    size = near.shape[1]
    if k >= size:
        return np.zeros(at.size)
    offset = x[near] - at[:, None]
    scale = np.max(np.abs(offset), axis=1)
    scale[scale == 0.0] = 1.0
    powers = (offset / scale[:, None])[..., None] ** np.arange(size)
    coef = np.linalg.solve(powers, v[near][..., None])[..., 0]
    return math.factorial(k) * coef[:, k] / scale**k


def derivative(x: np.ndarray, v: np.ndarray, at: float, k: int) -> float:
    """``derivatives`` at the one point ``at``."""
    return float(derivatives(x, v, np.array([at]), k)[0])


def nodal_loads(mech: Mechanism, t: np.ndarray, x_snap: np.ndarray,
                v_snap: np.ndarray) -> Loads | None:  # fmt: skip
    """The loads at the times t [s] from the nodal profiles (x_snap, v_snap), one row a
    time; None with Kelvin-Voigt damping (the module docstring)."""
    if mech.eta > 0.0:
        return None
    x1s = kinematics(mech, t).x1
    width = x_snap.shape[1] + 1  # the nodes and the joint
    x_out, M_out = np.zeros((t.size, width)), np.zeros((t.size, width))
    M_J, R_J, R_O, F_B, slope = (np.zeros(t.size) for _ in range(5))
    for p in range(t.size):
        x, v, x1 = x_snap[p], v_snap[p], float(x1s[p])
        tol = 1e-12 * mech.L
        left, right = x < x1 - tol, x > x1 + tol  # the node on the joint is the joint itself
        x_a, v_a = np.r_[x[left], x1], np.r_[v[left], 0.0]
        x_b, v_b = np.r_[x1, x[right]], np.r_[0.0, v[right]]
        sides = [mech.EI * derivative(x_a, v_a, x1, 2), mech.EI * derivative(x_b, v_b, x1, 2)]
        M_J[p] = 0.5 * (sides[0] + sides[1])
        R_J[p] = mech.EI * (derivative(x_b, v_b, x1, 3) - derivative(x_a, v_a, x1, 3))
        R_O[p] = mech.EI * derivative(x_a, v_a, 0.0, 3)
        F_B[p] = -mech.EI * derivative(x_b, v_b, mech.L, 3)
        slope[p] = 0.5 * (derivative(x_a, v_a, x1, 1) + derivative(x_b, v_b, x1, 1))
        # the joint twice where a node sits on it: every row has a point more than the nodes
        joint = np.full(width - int(left.sum() + right.sum()), x1)
        x_out[p] = np.r_[x[left], joint, x[right]]
        M_out[p] = np.r_[mech.EI * derivatives(x_a, v_a, x[left], 2),
                         np.full(joint.size, M_J[p]),
                         mech.EI * derivatives(x_b, v_b, x[right], 2)]  # fmt: skip
    return assembled(mech, t, x_out, M_out, M_J, R_J, R_O, F_B, slope)
