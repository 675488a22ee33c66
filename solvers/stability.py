"""The paper's sufficient stability conditions (section 4) as plain functions, and their
extension to the damped stencils.

Every number is dimensionless; ``k`` is the time step [s]. The variable-grid criteria use
the shortest lengths each region takes, H - r and L - H - r (docs/MODEL.md, slip 1: eq. (34)
prints L - H + r, but Table 2 is reproduced only with L - H - r).
"""

from __future__ import annotations

import math

from qrbench.solvers.mechanism import Mechanism

MU_LIMIT = 0.5  # eqs. (28), (33), (34)
RK4_REACH = 2.0 * math.sqrt(2.0)  # RK4's stability interval on the imaginary axis
GROWTH_TOL = 1e-9  # real parts up to this fraction of rho are rounding (seen: 3e-16)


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


def damped_mu_limit(mech: Mechanism, k: float) -> float:
    """The bound on a k / h^2 for the damped explicit stencils (docs/MODEL.md, section 5).

    For a mode with v_tt = -lam v, the backward-differenced damping gives the recurrence
    z^2 - (2 - A - B) z + (1 - B) = 0 with A = k^2 lam and B = k lam eta + k c / rhoA; both
    roots lie inside the unit circle iff A + 2 B < 4. With the stencil's largest
    lam = 16 a^2 / h^4 this is 16 mu^2 (1 + 2 eta / k) + 2 k c / rhoA < 4, i.e.
    mu < 0.5 sqrt((1 - k c / (2 rhoA)) / (1 + 2 eta / k)); MU_LIMIT without damping."""
    room = 1.0 - k * mech.c / (2.0 * mech.rhoA)
    return MU_LIMIT * math.sqrt(max(room, 0.0) / (1.0 + 2.0 * mech.eta / k))


def mu_violations(mech: Mechanism, k: float, criteria) -> list[str]:
    """A line for each (name, value, equation) of ``criteria`` at or above the bound of a
    step k [s]: MU_LIMIT, or ``damped_mu_limit`` for a damped rod, named as such."""
    limit = damped_mu_limit(mech, k)
    note = ", damped: docs/MODEL.md section 5" if limit < MU_LIMIT else ""
    return [f"{name} = {value:.4f} >= {limit:.4g} (eq. {eq}{note})"
            for name, value, eq in criteria if value >= limit]  # fmt: skip


def k_max(mech: Mechanism, h: float) -> float:
    """The largest step [s] with a k / h^2 below ``damped_mu_limit`` for spacing h [length]:
    the positive root of 16 a^2 k^2 / h^4 + 2 k (16 a^2 eta / h^4 + c / rhoA) = 4."""
    quad = 16.0 * mech.a**2 / h**4
    lin = 2.0 * (quad * mech.eta + mech.c / mech.rhoA)
    return 8.0 / (lin + math.sqrt(lin * lin + 16.0 * quad))


def rk4_violations(mech: Mechanism, grid, k: float, rho: float, growth: float) -> list[str]:
    """The fourth-order variable grid's conditions, each broken one said: RK4 is stable
    while k rho < 2 sqrt(2), rho [1/s] the semi-discrete operator's spectral radius, on a
    grid whose operator has no growing mode (largest real part ``growth`` [1/s] within
    rounding of zero; where it has one, no step helps)."""
    violated = []
    if growth > GROWTH_TOL * rho:
        n, m = grid
        ratio = (mech.H * m) / (n * (mech.L - mech.H))
        violated.append(f"closure_ok = false: the joint's closure at H1/H2 = {ratio:.3g} "
                        f"(mean joint) has modes growing at {growth:.4g} 1/s, "
                        f"{growth / rho:.2g} of rho: use spacings closer to equal "
                        "(docs/MODEL.md section 5)")  # fmt: skip
    if k * rho >= RK4_REACH:
        violated.append(f"k_rho = {k * rho:.4f} >= {RK4_REACH:.4f} (RK4 on the imaginary "
                        "axis; rho the computed spectral radius: docs/MODEL.md section 5)")
    return violated
