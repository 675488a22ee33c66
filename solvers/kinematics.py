"""Rigid-body kinematics of the quick-return mechanism, eqs. (14)-(16), theta = theta_dot t,
and the two structures every compiled time loop reads by name: the mechanism's parameter
vector (``kin_params``, entries K_THETA_DOT .. K_C) and a step's kinematic frame
(``frame``, entries X1 .. TIP_P).

``state`` is compiled once and serves both the vectorized public call and the solvers'
compiled time loops, so the formulas exist in exactly one place.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

from qrbench.solvers.jit import JIT
from qrbench.solvers.mechanism import Mechanism
from qrbench.solvers.tip import tip_coefficients

NAMES = ("theta", "x1", "x1_t", "x1_tt", "phi", "phi_t", "phi_tt", "beta", "beta_t", "beta_tt")


class Kinematics(NamedTuple):
    """Crank angle [rad], joint position x1 [length] and rod/link angles [rad] with their
    first and second time derivatives [1/s, 1/s^2]."""

    theta: np.ndarray
    x1: np.ndarray
    x1_t: np.ndarray
    x1_tt: np.ndarray
    phi: np.ndarray
    phi_t: np.ndarray
    phi_tt: np.ndarray
    beta: np.ndarray
    beta_t: np.ndarray
    beta_tt: np.ndarray


@numba.njit(**JIT)
def rod_state(t, theta_dot, r, H):
    """Eqs. (14)-(15) at time t: theta, x1, x1_t, x1_tt, sin(phi), cos(phi), phi_t, phi_tt."""
    theta = theta_dot * t
    return (theta, *rod_state_sc(np.sin(theta), np.cos(theta), theta_dot, r, H))


@numba.njit(**JIT)
def rod_state_sc(s, c, theta_dot, r, H):
    """``rod_state`` from s, c = sin(theta), cos(theta), for loops that advance the crank
    angle by rotation instead of calling sin and cos every step."""
    rH = r * H
    x1 = np.sqrt(r * r + H * H + 2.0 * rH * c)  # (15a)
    inv = 1.0 / x1
    x1_t = -rH * theta_dot * s * inv  # (15b)
    x1_tt = (-x1 * rH * theta_dot * theta_dot * c + x1_t * rH * theta_dot * s) * inv * inv  # (15c)
    # sin(phi) of (14a); cos(phi) = (H + r cos(theta))/x1 from the same triangle
    sp = r * s * inv
    cp = (H + r * c) * inv
    # (14b) with cos(theta - phi) = (H cos(theta) + r)/x1
    phi_t = r * theta_dot * (H * c + r) * inv * inv
    phi_tt = rH * theta_dot * theta_dot * (r * r - H * H) * s * (inv * inv) ** 2  # (14c)
    return x1, x1_t, x1_tt, sp, cp, phi_t, phi_tt


@numba.njit(**JIT)
def link_state(sp, cp, phi_t, phi_tt, L, D):
    """Eqs. (16a-c): beta, beta_t, beta_tt of the rigid link BC from the rod's swing."""
    sb = L * (1.0 - cp) / D
    cb = np.sqrt(1.0 - sb * sb)
    beta_t = L * phi_t * sp / (D * cb)  # (16b)
    beta_tt = (L * phi_tt * sp + L * phi_t * phi_t * cp + D * beta_t * beta_t * sb) / (
        D * cb
    )  # (16c)
    return np.arcsin(sb), beta_t, beta_tt  # (16a)


@numba.njit(**JIT)
def state(t, theta_dot, r, H, L, D):
    """All of eqs. (14a-c), (15a-c), (16a-c) at time t (scalar or array)."""
    theta, x1, x1_t, x1_tt, sp, cp, phi_t, phi_tt = rod_state(t, theta_dot, r, H)
    beta, beta_t, beta_tt = link_state(sp, cp, phi_t, phi_tt, L, D)
    return theta, x1, x1_t, x1_tt, np.arcsin(sp), phi_t, phi_tt, beta, beta_t, beta_tt  # (14a)


def kinematics(mech: Mechanism, t) -> Kinematics:
    """All ten kinematic quantities at the times t [s] (any shape)."""
    t = np.asarray(t, dtype=float)
    out = state(t.ravel(), mech.theta_dot, mech.r, mech.H, mech.L, mech.D)
    return Kinematics(*(np.reshape(q, t.shape) for q in out))


# the mechanism as the compiled loops read it: ``kin_params(mech)[K_L]`` is L. Numba reads
# module-level integers as constants, so compiled code names each entry at no cost.
KIN_FIELDS = ("theta_dot", "r", "H", "L", "D", "EI", "rhoA", "m_BC", "m_C", "F", "eta", "c")
K_THETA_DOT, K_R, K_H, K_L, K_D, K_EI, K_RHOA, K_M_BC, K_M_C, K_F, K_ETA, K_C = range(12)
# the kinematic frame of a step: ``frame(t, kin)[X1]`` is x1 [length]; x1_t, x1_tt, phi_t,
# phi_tt their rates; TIP_M .. TIP_P the tip balance's coefficients (``tip_coefficients``)
X1, X1_T, X1_TT, PHI_T, PHI_TT, TIP_M, TIP_C, TIP_K, TIP_P = range(9)


def kin_params(mech: Mechanism) -> np.ndarray:
    """The mechanism as the float vector the compiled loops read (entries K_*)."""
    return np.array([getattr(mech, name) for name in KIN_FIELDS], dtype=float)


@numba.njit(**JIT)
def frame(t, kin):
    """The kinematic frame at t [s]: joint and rod-swing kinematics and the tip balance's
    coefficients (zeros for a free tip), entries named X1 .. TIP_P."""
    theta = kin[K_THETA_DOT] * t
    return frame_sc(np.sin(theta), np.cos(theta), kin)


@numba.njit(**JIT)
def frame_sc(s, c, kin):
    """``frame`` from s, c = sin(theta), cos(theta) of the crank angle."""
    theta_dot, r, H, L, D = kin[K_THETA_DOT], kin[K_R], kin[K_H], kin[K_L], kin[K_D]
    m_BC, m_C, F = kin[K_M_BC], kin[K_M_C], kin[K_F]
    x1, x1_t, x1_tt, sp, cp, phi_t, phi_tt = rod_state_sc(s, c, theta_dot, r, H)
    if m_BC > 0.0 or m_C > 0.0 or F != 0.0:
        beta, beta_t, beta_tt = link_state(sp, cp, phi_t, phi_tt, L, D)
        M, C, K, P = tip_coefficients(
            m_BC, m_C, F, L, D, sp, cp, phi_t, phi_tt, beta, beta_t, beta_tt
        )
    else:
        M, C, K, P = 0.0, 0.0, 0.0, 0.0
    return (x1, x1_t, x1_tt, phi_t, phi_tt, M, C, K, P)


@numba.njit(**JIT)
def frozen_frame(x1, tip_mass=0.0):
    """``frame`` with the joint frozen at x1 [length] and the crank at rest: every rate and
    every tip coefficient zero but the tip mass M [mass] (the frozen-joint checks)."""
    return (x1, 0.0, 0.0, 0.0, 0.0, tip_mass, 0.0, 0.0, 0.0)
