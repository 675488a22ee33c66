"""The force balance at the rod's tip B with the rigid link BC, slider C and load F (13h).

Lagrange's equation for v_L = v(L, t), with T_BC and T_C of eqs. (6)-(7) (u_L = 0) and
delta W of eq. (10), together with the beam's boundary term, gives

    EI v'''(L) = M v_L_tt + C v_L_t + K v_L + P                      (13h, corrected)

with coefficients that depend on time only through the kinematics. Corrections against the
print (docs/MODEL.md, slips 2, 3, 5): the elastic term is the shear EI v'''(L), not EI v_L'';
the Coriolis coefficient in the m_C bracket is 2, not 3; u_L = 0. With m_BC = m_C = F = 0
the tip is free: v''(L) = v'''(L) = 0. ``tests/test_tip.py`` re-derives every coefficient
with sympy from T_BC, T_C and delta W.
"""

from __future__ import annotations

import numba
import numpy as np

from qrbench.solvers.jit import JIT


@numba.njit(**JIT)
def tip_coefficients(m_BC, m_C, F, L, D, sp, cp, phi_t, phi_tt, beta, beta_t, beta_tt):
    """(M, C, K, P) of EI v'''(L) = M v_L_tt + C v_L_t + K v_L + P.

    M [mass], C [mass/s], K [mass/s^2], P [force]; sp, cp = sin(phi), cos(phi), beta in
    rad, rates in 1/s and 1/s^2.
    """
    sb, cb = np.sin(beta), np.cos(beta)
    M = m_BC + m_C * cp * cp
    C = -2.0 * m_C * sp * cp * phi_t
    K = -m_BC * phi_t**2 - m_C * cp * (cp * phi_t**2 + sp * phi_tt)
    P = (
        -m_BC
        * (
            L * sp * cp * phi_t**2
            - L * cp * cp * phi_tt
            - 0.5 * D * (beta_t**2 * (cp * cb - sp * sb) + beta_tt * (sp * cb + cp * sb))
        )
        + m_C * cp * (D * cb * beta_t**2 + D * sb * beta_tt - L * sp * phi_t**2 + L * cp * phi_tt)
        + F * cp
    )
    return M, C, K, P


def reference_mass(mech) -> float:
    """M of (13h) with the rod at phi = 0, m_BC + m_C [mass]: the tip inertia the Galerkin
    modes carry (``solvers.galerkin.modal``)."""
    return mech.m_BC + mech.m_C
