"""The paper's sufficient stability conditions (section 4) as plain functions.

Every number is dimensionless; ``k`` is the time step [s]. The variable-grid criteria use
the shortest lengths each region takes, H - r and L - H - r (docs/MODEL.md, slip 1: eq. (34)
prints L - H + r, but Table 2 is reproduced only with L - H - r).
"""

from __future__ import annotations

import math

from .mechanism import Mechanism

MU_LIMIT = 0.5  # eqs. (28), (33), (34)


def mu_f(mech: Mechanism, N_f: int, k: float) -> float:
    """Eq. (28): mu_f = a k / h^2 with h = L / N_f."""
    h = mech.L / N_f
    return mech.a * k / h**2


def i_r(mech: Mechanism, N_f: int) -> int:
    """The node index i_r of eq. (29): the last fixed node left of the joint's whole range."""
    return math.floor(N_f * (mech.H - mech.r) / mech.L)


def geometry_ok(mech: Mechanism, N_f: int) -> bool:
    """Eq. (29): N_f (H + r)/L - 1 < i_r < N_f (H - r)/L for an integer i_r, i.e. the joint
    never reaches a fixed node over a revolution."""
    lo = N_f * (mech.H - mech.r) / mech.L
    hi = N_f * (mech.H + mech.r) / mech.L
    ir = i_r(mech, N_f)
    return hi - 1.0 < ir < lo


def mu_v1(mech: Mechanism, n: int, k: float) -> float:
    """Eq. (33): a k / ((H - r)^2 h1^2) with h1 = 1/n."""
    return mech.a * k * n**2 / (mech.H - mech.r) ** 2


def mu_v2(mech: Mechanism, m: int, k: float) -> float:
    """Eq. (34) with region 2's shortest length: a k / ((L - H - r)^2 h2^2), h2 = 1/m."""
    return mech.a * k * m**2 / (mech.L - mech.H - mech.r) ** 2


def k_max_for_mu(mu: float, k: float) -> float:
    """The time step at which a criterion that is linear in k reaches MU_LIMIT."""
    return k * MU_LIMIT / mu
