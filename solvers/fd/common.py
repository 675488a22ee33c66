"""Pieces both finite-difference grids share: the tip node with the corrected tip balance
(13h), the damping terms, and the frozen-joint operator. The shared time loop is
``solvers.fd.march``.

Damping (docs/MODEL.md, sections 3 and 5) stays explicit: the Kelvin-Voigt term
EI eta v_txxxx is eta/k times the backward difference of each node's stiffness term, and the
external c v_t is c times the backward difference of v. Each grid adds them in the loop of
its own step: one compiled body (``advance``) with a ``damped`` flag that each of its two
callers (``step``, ``damped_step``: written out in each module, as numba caches no
closure) passes as a constant, so the undamped step keeps its speed and the damped one
makes a single pass. Each level's stiffness terms are kept in the scratch entries of the next
level's array. The price is a stricter step limit (``solvers.stability.damped_mu_limit``).
"""

from __future__ import annotations

import numba
import numpy as np

from qrbench.solvers.jit import JIT
from qrbench.solvers.kinematics import (
    K_C,
    K_ETA,
    K_RHOA,
    PHI_T,
    PHI_TT,
    TIP_C,
    TIP_K,
    TIP_M,
    TIP_P,
    frozen_frame,
    kin_params,
)


@numba.njit(**JIT)
def damping_coefficients(kin, k):
    """(eta / k, k c / rhoA) for a step of k [s]: the factors of the backward differences of
    the stiffness term and of v (zeros for an undamped rod)."""
    return kin[K_ETA] / k, k * kin[K_C] / kin[K_RHOA]


@numba.njit(**{**JIT, "inline": "always"})
def tip_step(v_m2, v_m1, v_m, v_prev, x_tip, hp, k, rhoA, EI, fr, eta_k, c_v, psi_prev):
    """(v(L) at the next level, the tip's psi) from the PDE at the tip node with ghost nodes
    from v''(L) = 0 and EI v'''(L) = M v_tt + C v_t + K v + P (see ``solvers.tip``).

    With v''(L) = 0 and the shear ghost, the 5-point stencil at the tip reduces to
    2 (v_{m-2} - 2 v_{m-1} + v_m) / hp^4 + 2 v'''(L) / hp; the tip mass joins the half cell
    rhoA hp / 2, and v_t is the central difference, so the update stays explicit.
    ``hp`` is the physical node spacing at the tip [length].

    Damping (``damping_coefficients``' eta_k and c_v, zeros for an undamped rod): the
    balance fixes the whole shear, so Kelvin-Voigt acts on the free part of the stencil
    alone, 2 psi / hp with psi = (v_{m-2} - 2 v_{m-1} + v_m) / hp^3, about -v'''(L). psi is
    what is differenced against the level before's ``psi_prev``: the free part itself is
    about -2 v'''(L) / hp, and where hp moves with the joint (the variable grid) its
    difference would carry -2 v'''(L) d(1/hp)/dt, a force eta EI v'''(L) x1_t / (L - x1) on
    the tip that no grid refines away. External damping on the half cell, with v_t backward
    as in the interior."""
    phi_t, phi_tt = fr[PHI_T], fr[PHI_TT]
    M, C, K, P = fr[TIP_M], fr[TIP_C], fr[TIP_K], fr[TIP_P]
    inv_h = 1.0 / hp
    psi = (v_m2 - 2.0 * v_m1 + v_m) * inv_h**3
    d4_free = 2.0 * psi * inv_h
    # the balance times k^2: (mu + c) v+ = k^2 rhs + mu (2 v - v-) + c v-, one division
    mu = rhoA + 2.0 * M * inv_h
    c = C * inv_h * k
    rhs = rhoA * (-x_tip * phi_tt + phi_t**2 * v_m) - EI * d4_free - 2.0 * (K * v_m + P) * inv_h
    damping = 0.0  # an undamped caller's zeros drop this at compile time
    if eta_k != 0.0 or c_v != 0.0:
        damping = eta_k * k * k * EI * 2.0 * inv_h * (psi - psi_prev) + rhoA * c_v * (v_m - v_prev)
    return (k * k * rhs + mu * (2.0 * v_m - v_prev) + c * v_prev - damping) / (mu + c), psi


def frozen_operator(
    step, size, unknowns, ipar, mech, x1, prepare=None, tip_mass=0.0
) -> np.ndarray:
    """The matrix A of v_tt = A v over the unknowns, with the joint frozen at x1 and the
    crank at rest (every rate zero), read off the compiled ``step`` itself: one step of
    size k = 1 from v^{j-1} = v^j = e_c gives v^{j+1} - v^j = A e_c.

    ``prepare(v)`` fills dependent entries (the fixed grid's slaves) before each probe;
    ``tip_mass`` [mass] is the M of the tip balance (13h) with the crank at rest."""
    kin = kin_params(mech)
    fr = frozen_frame(x1, tip_mass)
    A = np.zeros((unknowns.size, unknowns.size))
    for c, idx in enumerate(unknowns):
        v = np.zeros(size)
        v[idx] = 1.0
        if prepare is not None:
            prepare(v)
        vn = np.zeros(size)
        step(v, v.copy(), vn, ipar.copy(), kin, 1.0, fr, fr)
        A[:, c] = (vn - v)[unknowns]
    return A


def operator_frequencies(A: np.ndarray, count: int) -> np.ndarray:
    """The lowest ``count`` natural frequencies [rad/s] of v_tt = A v."""
    lam = np.sort(-np.linalg.eigvals(A).real)
    return np.sqrt(lam[:count])
