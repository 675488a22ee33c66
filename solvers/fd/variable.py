"""fdm-variable: the paper's variable-grid method (section 3.2, Appendix B).

Each region is mapped onto [0, 1], xi1 = x / x1 (18) and xi2 = (x - x1)/(L - x1) (19), so the
joint is always a grid line: n intervals of h1 = 1/n in region 1, m of h2 = 1/m in region 2.
The mapping brings the convective terms of (B.1)-(B.2); they are differenced as eq. (30)
does, central in space and, for the mixed term v_xi_t, backward in time, so the scheme stays
explicit. (Eq. (30) prints x1j^2 under the first convective term; (B.1) needs x1j: docs/MODEL.md,
slip 7.) Slope and curvature continuity (13e, f) fix the two ghost values beside the joint;
with Kelvin-Voigt damping, slope and total-moment continuity (docs/MODEL.md, section 3).

State layout, one array: region 1 nodes 0..n at 1..n+1 with ghosts u_{-1} at 0 and u_{n+1}
at n+2; region 2 nodes 0..m at n+4..n+m+4 with ghosts w_{-1} at n+3 and w_{m+1} at n+m+5;
then the scratch of a damped run (``advance``), each node's stiffness term at the level before:
region 1 at n+m+6..2n+m+6, region 2 at 2n+m+7..2n+2m+7; the slots of the joint node of each
region hold that side's joint curvature instead (``kelvin_voigt_ghosts``), the tip's its psi
(``solvers.fd.common.tip_step``).
"""

from __future__ import annotations

from typing import ClassVar

import numba
import numpy as np

from qrbench.solvers.base import Raw, Solver, Verdict
from qrbench.solvers.fd.common import damping_coefficients, tip_step
from qrbench.solvers.fd.loads import nodal_loads
from qrbench.solvers.fd.march import run_march
from qrbench.solvers.hints import Hints, region_lengths
from qrbench.solvers.jit import JIT
from qrbench.solvers.kinematics import K_EI, K_ETA, K_L, K_RHOA, PHI_T, PHI_TT, X1, X1_T, X1_TT
from qrbench.solvers.mechanism import Mechanism
from qrbench.solvers.stability import k_max, mu_v1, mu_v2, mu_violations


@numba.njit(**JIT)
def kelvin_voigt_ghosts(u3, u2, u1, w1, w2, w3, rho, H1, E, tau, K1p, K2p):
    """Ghost values u_{n+1} (region 1) and w_{-1} (region 2) from slope continuity and
    continuity of the total moment EI (v'' + eta v_txx) (docs/MODEL.md, section 3), each
    side's slope, curvature K = v'' and T = v''' at the joint taken from the five-point
    Lagrange interpolant through its last three nodes, the joint (v = 0) and its ghost.
    u_k = u_{n-k} and w_k are the nodes nearest the joint; rho = H1 / H2 is the ratio of the
    physical spacings H1 = h1 x1 and H2 = h2 (L - x1). (Three-point central differences here
    would be O(h^2) too, but with a joint error several times the interior's.)

    Along the joint the rate at fixed x is v_txx = d/dt v''(x1(t)) - x1_t v''', so the
    moment condition is K + eta ((K - Kp) / k - x1_t T), equal on both sides: backward in
    time, as the damping pass takes every rate, Kp being the side's curvature at the level
    before. With E = eta / k and tau = eta x1_t / H1 both conditions are linear in the
    ghosts; E = tau = 0 is the elastic curvature continuity (13f). Returns (g1, g2, K1, K2),
    K1 and K2 [1/length] the next level's Kp."""
    # H1 v' = A1 + g1/4, H1^2 v'' = B1 + 11 g1/12, H1^3 v''' = C1 + 3 g1/2; mirrored in
    # region 2 (g2 with -1/4, 11/12, -3/2)
    A1 = -u3 / 12.0 + u2 / 2.0 - 1.5 * u1
    B1 = -u3 / 12.0 + u2 / 3.0 + u1 / 2.0
    C1 = 0.5 * u3 - 3.0 * u2 + 6.0 * u1
    A2 = 1.5 * w1 - w2 / 2.0 + w3 / 12.0
    B2 = w1 / 2.0 + w2 / 3.0 - w3 / 12.0
    C2 = -6.0 * w1 + 3.0 * w2 - 0.5 * w3
    S = 4.0 * (rho * A2 - A1)  # slope continuity: g1 + rho g2 = S
    a = (1.0 + E) * 11.0 / 12.0 - 1.5 * tau
    b = (1.0 + E) * rho * rho * 11.0 / 12.0 + 1.5 * tau * rho**3
    R = (1.0 + E) * (rho * rho * B2 - B1) + tau * (C1 - rho**3 * C2) + E * H1 * H1 * (K1p - K2p)
    g2 = (S * a - R) / (rho * a + b)
    g1 = S - rho * g2
    iH1sq = 1.0 / (H1 * H1)  # H2 = H1 / rho
    return g1, g2, (B1 + 11.0 / 12.0 * g1) * iH1sq, (B2 + 11.0 / 12.0 * g2) * rho * rho * iH1sq


@numba.njit(**JIT)
def joint_ghosts(u3, u2, u1, w1, w2, w3, rho):
    """The ghosts (g1, g2) of an undamped rod: slope and curvature continuity (13e, f)."""
    g1, g2, _, _ = kelvin_voigt_ghosts(u3, u2, u1, w1, w2, w3, rho, 1.0, 0.0, 0.0, 0.0, 0.0)
    return g1, g2


@numba.njit(**JIT)
def slope(q, base, i, lo, hi):
    """Twice the xi-derivative, in units of 1/h, of the stored terms q[base + lo .. base + hi]
    at node i: central inside, second-order one-sided at the ends (first order or zero on the
    smallest regions)."""
    if lo < i < hi:
        return q[base + i + 1] - q[base + i - 1]
    d = 1 if i == lo else -1  # one-sided, into the region
    if lo <= i + 2 * d <= hi:
        return -d * (3.0 * q[base + i] - 4.0 * q[base + i + d] + q[base + i + 2 * d])
    if lo <= i + d <= hi:
        return 2.0 * d * (q[base + i + d] - q[base + i])
    return 0.0


@numba.njit(**{**JIT, "inline": "always"})
def advance(v, vp, vn, ipar, kin, k, fr, fr_next, damped):
    """One explicit step of (B.1) in region 1 and (B.2) in region 2, central differences in
    space, v_tt and v_xi central and v_xi_t backward in time as in eq. (30).

    ``damped`` (a constant of each caller, so the compiler drops the branches it does not
    take) adds the damping terms (``solvers.fd.common``) in the same loops, with the material rate
    at fixed x (v_t|x = v_t|xi + xi_t v_xi, xi_t = -xi x1_t/x1 in region 1 and
    (xi2 - 1) x1_t/(L - x1) in region 2): c v_t|x takes v_xi central; the Kelvin-Voigt term
    eta (v_xxxx)_t|x takes each node's stiffness term q of level j, stored in vn's scratch
    for the next step, against the one the array of level j holds, and their xi-derivative
    (``slope``: central, so a node's is added once its right neighbour's q is known; region 1
    from q(0) = 0, the scratch of node 0 that stays zero; region 2 short of the tip, whose
    term is its own)."""
    n, m = ipar[0], ipar[1]
    L, EI, rhoA = kin[K_L], kin[K_EI], kin[K_RHOA]
    aa = EI / rhoA  # a^2 of eq. (21)
    x1, x1_t, x1_tt, phi_t, phi_tt = fr[X1], fr[X1_T], fr[X1_TT], fr[PHI_T], fr[PHI_TT]
    ell = L - x1
    h1, h2 = 1.0 / n, 1.0 / m
    o = n + 4  # index of w_0
    sc1, sc2 = n + m + 6, 2 * n + m + 7  # scratch of node 0 of each region (``layout``)
    eta_k, c_v = damping_coefficients(kin, k)
    if not damped:
        eta_k, c_v = 0.0, 0.0
    eta = eta_k * k
    # ghosts at level j: pinned O (v'' = 0), the joint (13e, f), the tip (v'' = 0)
    v[0] = -v[2]
    v[o + m + 1] = 2.0 * v[o + m] - v[o + m - 1]
    ix1, iell = 1.0 / x1, 1.0 / ell  # divisions dominate the short loops: two per step
    rho = x1 * iell * m * h1
    u1 = x1_t * ix1
    if damped and kin[K_ETA] > 0.0:
        # Kelvin-Voigt: the joint curvatures of the level before are kept in two scratch
        # slots no node uses
        g1, g2, vn[sc1 + n], vn[sc2] = kelvin_voigt_ghosts(
            v[n - 2], v[n - 1], v[n], v[o + 1], v[o + 2], v[o + 3], rho, x1 * h1,
            eta_k, eta * u1 * n, v[sc1 + n], v[sc2])  # fmt: skip
    else:
        g1, g2 = joint_ghosts(v[n - 2], v[n - 1], v[n], v[o + 1], v[o + 2], v[o + 3], rho)
    v[n + 2] = g1
    v[o - 1] = g2
    # (B.1) at xi = i h1; every 1/h and 1/k is folded into a per-step coefficient, and the
    # damping's c (v - vp) and eta_k (q - q_prev) into those of v, vp and q
    kk = k * k
    c_mix = k * u1  # k^2 (2 x1_t/x1) / (2 k), times xi/h1 = i below
    c_2 = kk * u1 * u1
    c_1 = kk * (x1_tt * ix1 - 2.0 * u1 * u1) * 0.5 + 0.5 * u1 * k * c_v
    c_4 = kk * aa * (n * ix1) ** 4
    c_x = kk * x1 * phi_tt * h1
    c_0 = kk * phi_t**2
    c_a, c_b, c_q = 2.0 + c_0 - c_v, 1.0 - c_v, 1.0 + eta_k
    w_q = 0.5 * u1 * eta  # the Kelvin-Voigt convective term per unit xi/h1 and slope
    # a sliding window over v and vp keeps each value in a register for five nodes
    a0, a1, a2, a3 = v[0], v[1], v[2], v[3]
    b0, b1 = vp[1], vp[2]
    qa, qb = 0.0, 0.0  # q of the two nodes before
    held = first = 0.0  # a damped node's value, written once its slope of q is known
    xi = 0.0  # xi / h1, as a float: no integer conversion in the loop
    for i in range(1, n):
        xi += 1.0
        a4 = v[i + 3]
        b2 = vp[i + 2]
        d1 = a3 - a1
        d2 = a3 - 2.0 * a2 + a1
        q = c_4 * (a4 - 4.0 * a3 + 6.0 * a2 - 4.0 * a1 + a0)
        value = (
            c_a * a2
            - c_b * b1
            + xi * (c_mix * (d1 - b2 + b0) - xi * c_2 * d2 + c_1 * d1 - c_x)
            - c_q * q
        )
        if damped:  # the node before is written now, with its slope of q
            vn[sc1 + i] = q
            if i >= 2:
                vn[i] = held + w_q * (xi - 1.0) * (q - qa)
            held = value + eta_k * v[sc1 + i]
            qa, qb = qb, q
        else:
            vn[i + 1] = value
        a0, a1, a2, a3 = a1, a2, a3, a4
        b0, b1 = b1, b2
    if damped:
        vn[n] = held + w_q * (n - 1) * slope(vn, sc1, n - 1, 0, n - 1)
    # (B.2) at eta = xi2 - 1 = (i - m) h2, physical x = x1 + i h2 (L - x1)
    u2 = x1_t * iell
    c_mix = k * u2
    c_2 = kk * u2 * u2
    c_1 = kk * (x1_tt * iell + 2.0 * u2 * u2) * 0.5 + 0.5 * u2 * k * c_v
    c_4 = kk * aa * (m * iell) ** 4
    c_x = kk * phi_tt
    w_q = 0.5 * u2 * eta
    a0, a1, a2, a3 = v[o - 1], v[o], v[o + 1], v[o + 2]
    b0, b1 = vp[o], vp[o + 1]
    e = -float(m)  # eta / h2, advanced as a float
    x = x1  # the node's physical position
    dx = h2 * ell
    for i in range(1, m):
        e += 1.0
        x += dx
        a4 = v[o + i + 2]
        b2 = vp[o + i + 1]
        d1 = a3 - a1
        d2 = a3 - 2.0 * a2 + a1
        q = c_4 * (a4 - 4.0 * a3 + 6.0 * a2 - 4.0 * a1 + a0)
        value = (
            c_a * a2
            - c_b * b1
            - e * (c_mix * (d1 - b2 + b0) + e * c_2 * d2 + c_1 * d1)
            - c_x * x
            - c_q * q
        )
        if damped:  # as in region 1; node 1, one-sided, waits for the loop's end
            vn[sc2 + i] = q
            if i >= 3:
                vn[o + i - 1] = held - w_q * (e - 1.0) * (q - qa)
            if i == 1:
                first = value + eta_k * v[sc2 + i]
            else:
                held = value + eta_k * v[sc2 + i]
            qa, qb = qb, q
        else:
            vn[o + i] = value
        a0, a1, a2, a3 = a1, a2, a3, a4
        b0, b1 = b1, b2
    if damped:
        vn[o + 1] = first - w_q * (1 - m) * slope(vn, sc2, 1, 1, m - 1)
        if m > 2:
            vn[o + m - 1] = held + w_q * slope(vn, sc2, m - 1, 1, m - 1)
    # the tip, where every convective coefficient of (B.2) vanishes
    q = o + m
    vn[q], psi = tip_step(v[q - 2], v[q - 1], v[q], vp[q], L, h2 * ell, k, rhoA, EI, fr, eta_k,
                          c_v, v[sc2 + m] if damped else 0.0)  # fmt: skip
    if damped:
        vn[sc2 + m] = psi


@numba.njit(**JIT)
def step(v, vp, vn, ipar, kin, k, fr, fr_next):
    """One step of an undamped run (``advance``)."""
    advance(v, vp, vn, ipar, kin, k, fr, fr_next, False)


@numba.njit(**JIT)
def damped_step(v, vp, vn, ipar, kin, k, fr, fr_next):
    """One step of a damped run (``advance``, the state with its scratch)."""
    advance(v, vp, vn, ipar, kin, k, fr, fr_next, True)




@numba.njit(**JIT)
def mapped_snapshot(v, x1, ipar, kin, o1, o2, x_row, v_row):
    """The nodes of both mapped regions at their physical x, region 1's node 0 at index o1
    of the state and region 2's at o2 (the joint, shared, taken from region 1)."""
    n, m = ipar[0], ipar[1]
    ell = kin[K_L] - x1
    for i in range(n + 1):
        x_row[i] = i * x1 / n
        v_row[i] = v[o1 + i]
    for i in range(1, m + 1):
        x_row[n + i] = x1 + i * ell / m
        v_row[n + i] = v[o2 + i]


@numba.njit(**JIT)
def snapshot(v, x1, ipar, kin, x_row, v_row):
    mapped_snapshot(v, x1, ipar, kin, 1, ipar[0] + 4, x_row, v_row)


def layout(n: int, m: int, damped: bool = False) -> tuple[int, int, np.ndarray]:
    """(array size, index of v(L), indices of the unknowns) of the state array; a damped
    run's has the scratch (``scratch``) from n + m + 6 on. (Undamped runs go without: the
    longer arrays alone cost the step a third of its speed.)"""
    size = 2 * (n + m) + 8 if damped else n + m + 6
    unknowns = np.r_[np.arange(2, n + 1), np.arange(n + 5, n + m + 5)]
    return size, n + m + 4, unknowns


def scratch(n: int, m: int) -> slice:
    """Where a damped run's array of a level keeps the stiffness terms of the level before
    (``advance``)."""
    return slice(n + m + 6, 2 * (n + m) + 8)


class VariableGrid(Solver):
    """Coordinate-transformed grid; grid spec ``n,m`` (intervals in regions 1 and 2)."""

    name = "fdm-variable"
    grid_fields = ("n", "m")
    grid_help = "'n,m' (intervals in regions 1 and 2, e.g. '14,14')"
    min_grid = (2, 2)
    plan_bound = 40
    models_damping: ClassVar[tuple[str, ...]] = ("eta", "c")
    # central differences in time and in both mapped coordinates
    hints = Hints(search_bound=200, grid_weights=region_lengths, step_cost=(8.8e-8, 1.3e-9),
                  error_orders=lambda opts: (2.0, 2.0))

    def size(self, grid) -> int:
        return sum(grid) - 1  # interior nodes of both regions

    def stability(self, mech: Mechanism, grid, dt: float) -> Verdict:
        """Eqs. (33)-(34): mu_v1 < 0.5 and mu_v2 < 0.5 at the shortest region lengths (less
        with damping, ``damped_mu_limit``)."""
        n, m = grid
        mv1, mv2 = mu_v1(mech, n, dt), mu_v2(mech, m, dt)
        violated = mu_violations(mech, dt, (("mu_v1", mv1, 33), ("mu_v2", mv2, 34)))
        shortest = min((mech.H - mech.r) / n, (mech.L - mech.H - mech.r) / m)
        return Verdict(
            stable=not violated,
            criteria={"mu_v1": mv1, "mu_v2": mv2},
            violated=tuple(violated),
            dt_max=k_max(mech, shortest),
        )

    def integrate(self, mech, grid, dt, n_steps, sample_steps, snap_steps, v_bound) -> Raw:
        n, m = grid
        damped = mech.damped
        size, tip, _ = layout(n, m, damped)
        ipar = np.array([n, m], dtype=np.int64)
        return run_march(
            damped_step if damped else step, snapshot, size, tip, n + m + 1, ipar, mech, dt,
            n_steps, sample_steps, snap_steps, v_bound,
        )  # fmt: skip

    def loads(self, mech, grid, dt, steps, raw):
        """One-sided stencils on the nodal values (``fd.loads``)."""
        return nodal_loads(mech, steps * dt, raw.x_snap, raw.v_snap)
