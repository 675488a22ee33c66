"""fdm-fixed: the paper's fixed-grid method (section 3.1, Appendix A).

Nodes x_i = i h, h = L / N_f. The joint sits at x1 = (s + p) h between the slave pair s, s+1
(the paper's i_r, i_r + 1). The slaves carry no equation of motion: their values follow from
slope and curvature continuity (13e, f) through the three-point Lagrange interpolants (17) on
either side, (A.3)-(A.4). Nodes s-1 and s+2 use the unequal-interval five-point stencils
(A.1)-(A.2), which reach the joint itself (v = 0); every other node uses eq. (21a).

Solving (A.3)-(A.4) in closed form, with A = v_{s-1}/(1+p) and B = v_{s+2}/(2-p), gives

    v_s = p (2A - B)/3,    v_{s+1} = (1 - p)(2B - A)/3,

regular for every p, so the 1/p and 1/(1-p) weights of (A.1)-(A.2) on the slaves cancel.
``tests/test_stencils.py`` re-derives all of this from eq. (17).

Two schemes:

* default (beyond the paper): curvature continuity from four-point interpolants (the
  three-point curvature of (A.4) is O(h) and costs the scheme its second order), with
  Kelvin-Voigt damping the continuity of the total moment instead (``slave_ratios``); the slave
  ratios fed to (A.1)-(A.2), so every stencil stays regular; and a slave pair that is kept
  while -BAND <= p <= 1 + BAND and then moved to the pair around the joint, the node leaving
  the pair starting its equation of motion from its interpolated values at both time levels.
  Any N_f with mu_f < 0.5 runs, whether the joint crosses nodes or not.
* ``strict_geometry=true`` (the paper as printed): (A.3)-(A.4), the pair floor(x1/h) at every
  step, the printed 1/p weights on the stored slave values, and slaves at level j+1 computed
  with p_j (Step 2 precedes Step 3 in section 3.1). Where the joint crosses a node this
  amplifies the lag of the slaves by 1/p, which is what the paper saw diverge.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from qrbench.solvers.base import Raw, Solver, SolverError, Verdict
from qrbench.solvers.fd.common import damping_coefficients, tip_step
from qrbench.solvers.fd.march import run_march
from qrbench.solvers.hints import Hints
from qrbench.solvers.jit import JIT
from qrbench.solvers.kinematics import K_EI, K_L, K_RHOA, PHI_T, PHI_TT, X1, X1_T
from qrbench.solvers.mechanism import Mechanism
from qrbench.solvers.stability import geometry_ok, i_r, k_max, mu_f, mu_violations

# Hysteresis of the slave pair [cells]. Past the pair (p < 0 or p > 1) the joint stencils
# extrapolate, and from about 0.033 cell out a mode localized at the joint (it decays over
# about 27 cells) rises above the interior's 16 a^2/h^4: the band of 0.05 used before put it
# at 16.0105 a^2/h^4, so grids just below mu_f = 0.5 diverged (N_f = 2646 at k = 1e-9 s).
# Within 0.025 the spectrum stays below 16 a^2/h^4 (tests/test_fdm.py).
BAND = 0.025


@numba.njit(**JIT)
def slave_ratios(v_m2, v_m1, v_p2, v_p3, p, cubic, e=0.0, a=0.0, jump_prev=0.0):
    """(v_s / p, v_{s+1} / (p - 1), jump) from slope and curvature continuity at
    x1 = (s + p) h, given the dynamic values v_{s-2}, v_{s-1}, v_{s+2}, v_{s+3}; both ratios
    are regular for -1 < p < 2, so the slaves vanish as the joint reaches them.

    ``cubic=False``: (A.3)-(A.4) as printed, three-point interpolants (17) on both sides.
    ``cubic=True``: slope (A.3) as printed, curvature from four-point interpolants through
    (s-2, s-1, s, x1) and (x1, s+1, s+2, s+3); the three-point curvature is only O(h) and
    makes the whole scheme first order. With Kelvin-Voigt damping the curvature condition
    is the continuity of the total moment (docs/MODEL.md, section 3): the jump
    J = v''(x1-) - v''(x1+) obeys (1 + E) J - tau [v'''] = E J_prev, backward in time,
    with E = eta / k and tau = eta x1_t; in units of h (``jump`` = h^2 J) that is
    jump = e jump_prev + a h^3 [v'''], e = E / (1 + E) and a = tau / (h (1 + E)), both zero
    for the elastic rod (13f). The cubics' [v'''] is what carries the jump: the three-point
    scheme has none, so it returns jump 0."""
    if not cubic:
        A = v_m1 / (1.0 + p)
        B = v_p2 / (2.0 - p)
        return (2.0 * A - B) / 3.0, (A - 2.0 * B) / 3.0, 0.0
    # h^2 [v''] and h^3 [v'''] = (r0, r1 terms) + the known terms; tests/test_stencils.py
    # derives every coefficient from eq. (17) and its four-point analogue
    c_known = (4.0 * (v_m1 - v_p2) - (2.0 * p + 1.0) / (p + 2.0) * v_m2
               + (2.0 * p - 3.0) / (p - 3.0) * v_p3)  # fmt: skip
    t_known = 3.0 * (2.0 * v_m1 / (p + 1.0) - 2.0 * v_p2 / (p - 2.0) - v_m2 / (p + 2.0)
                     + v_p3 / (p - 3.0))  # fmt: skip
    # slope (A.3): m00 r0 + m01 r1 = b0; the moment: m10 r0 + m11 r1 = b1
    m00, m01 = -(1.0 + p), 2.0 - p
    b0 = -(p / (p + 1.0) * v_m1 + (p - 1.0) / (p - 2.0) * v_p2)
    m10, m11 = 3.0 * a - (2.0 * p + 3.0), 2.0 * p - 5.0 - 3.0 * a
    b1 = e * jump_prev - c_known + a * t_known
    det = m00 * m11 - m01 * m10
    r0 = (b0 * m11 - m01 * b1) / det
    r1 = (m00 * b1 - m10 * b0) / det
    return r0, r1, e * jump_prev + a * (t_known + 3.0 * (r1 - r0))


@numba.njit(**JIT)
def a1_weights(p):
    """h^4 v'''' at node s-1 from (A.1): weights on v_{s-3}, v_{s-2}, v_{s-1}, v_s."""
    return 4.0 / (3.0 + p), -12.0 / (2.0 + p), 12.0 / (1.0 + p), -4.0 / p


@numba.njit(**JIT)
def a2_weights(p):
    """h^4 v'''' at node s+2 from (A.2): weights on v_{s+1}, v_{s+2}, v_{s+3}, v_{s+4}."""
    return 4.0 / (p - 1.0), 12.0 / (2.0 - p), -12.0 / (3.0 - p), 4.0 / (4.0 - p)


@numba.njit(**JIT)
def joint_d4(v, s, p, strict):
    """h^4 v'''' at nodes s-1 and s+2 (array index = node + 1). The default scheme feeds
    (A.1)-(A.2) the slave ratios, so the 1/p and 1/(p-1) weights cancel exactly; the strict
    scheme multiplies the printed weights with the stored slaves."""
    w0, w1, w2, w3 = a1_weights(p)
    z0, z1, z2, z3 = a2_weights(p)
    if strict:
        left = w3 * v[s + 1]
        right = z0 * v[s + 2]
    else:
        left = -4.0 * v[-2]  # (-4/p) v_s, with the ratio stored by set_slaves
        right = 4.0 * v[-1]  # (4/(p-1)) v_{s+1}
    d4_a = w0 * v[s - 2] + w1 * v[s - 1] + w2 * v[s] + left
    d4_b = right + z1 * v[s + 3] + z2 * v[s + 4] + z3 * v[s + 5]
    return d4_a, d4_b


@numba.njit(**JIT)
def set_slaves(v, s, p, cubic, e=0.0, a=0.0, jump_prev=0.0):
    """Write v_s and v_{s+1} (array indices s+1, s+2) from the dynamic nodes around them,
    and their ratios v_s/p, v_{s+1}/(p-1) in the state's last two entries for joint_d4;
    returns the joint's curvature jump (``slave_ratios``)."""
    r0, r1, jump = slave_ratios(v[s - 1], v[s], v[s + 3], v[s + 4], p, cubic, e, a, jump_prev)
    v[s + 1] = p * r0
    v[s + 2] = (p - 1.0) * r1
    v[-2] = r0
    v[-1] = r1
    return jump


@numba.njit(**{**JIT, "inline": "always"})
def advance(v, vp, vn, ipar, kin, k, fr, fr_next, damped):
    """Eq. (21a) at the regular nodes, (A.1)-(A.2) beside the joint, the tip balance at L;
    then the slaves (A.3)-(A.4) at level j+1. ``ipar`` = (N_f, s, strict, s of this level,
    s of the level before), s moved here. ``damped`` (a constant of each caller, so the
    compiler drops the branches it does not take) adds the damping terms (``solvers.fd.common``) in
    the same loop: each dynamic node's stiffness term of level j, stored at index
    N_f + 3 + node of vn for the next step, against the one the array of level j holds. A
    node that was a slave at level j-1 has none stored: it goes without the Kelvin-Voigt
    rate for one step."""
    N, s, strict, s_prev = ipar[0], ipar[1], ipar[2] != 0, ipar[4]
    L, EI, rhoA = kin[K_L], kin[K_EI], kin[K_RHOA]
    eta_k, c_v = damping_coefficients(kin, k)
    if not damped:
        eta_k, c_v = 0.0, 0.0
    scr = N + 3
    h = L / N
    kk = k * k
    c_4 = kk * EI / (rhoA * h**4)
    c_0 = kk * fr[PHI_T] ** 2
    c_x = kk * fr[PHI_TT] * h
    a_v, a_vp, a_f = 2.0 + c_0 - c_v, 1.0 - c_v, 1.0 + eta_k
    p = fr[X1] / h - s
    v[0] = -v[2]  # pinned O: v''(0) = 0
    v[N + 2] = 2.0 * v[N + 1] - v[N]  # v''(L) = 0
    d4_a, d4_b = joint_d4(v, s, p, strict)
    x = 0.0  # the node's position in cells, as a float: no integer conversion in the loop
    for i in range(1, N):
        x += 1.0
        q = i + 1
        if i == s - 1:
            d4_i = d4_a
        elif i == s + 2:
            d4_i = d4_b
        elif i == s or i == s + 1:
            continue
        else:  # the five-point stencil of eq. (21a)
            d4_i = v[q + 2] - 4.0 * v[q + 1] + 6.0 * v[q] - 4.0 * v[q - 1] + v[q - 2]
        f = c_4 * d4_i
        # c_v (v - vp) and eta_k (f - f_prev) folded into the coefficients (1 and 2 + c_0
        # when undamped)
        value = a_v * v[q] - a_vp * vp[q] - c_x * x - a_f * f
        if damped:
            value += eta_k * v[scr + i]
            vn[scr + i] = f
        vn[q] = value
    vn[N + 1], psi = tip_step(v[N - 1], v[N], v[N + 1], vp[N + 1], L, h, k, rhoA, EI, fr, eta_k,
                              c_v, v[scr + N] if damped else 0.0)  # fmt: skip
    ipar[3] = s
    if damped:
        for i in (s_prev, s_prev + 1):  # slaves at j-1, if dynamic now: f_prev = f
            if i != s and i != s + 1 and 0 < i < N:
                vn[i + 1] += eta_k * (vn[scr + i] - v[scr + i])
        vn[scr + N] = psi
        ipar[4] = s
        jump_at = scr + N + 1
        e = eta_k / (1.0 + eta_k)
        a = eta_k * k * fr_next[X1_T] / (h * (1.0 + eta_k))
        ipar[1], vn[jump_at] = next_slaves(vn, s, p, h, strict, fr_next, e, a, v[jump_at])
    else:
        ipar[1], _ = next_slaves(vn, s, p, h, strict, fr_next, 0.0, 0.0, 0.0)


@numba.njit(**JIT)
def step(v, vp, vn, ipar, kin, k, fr, fr_next):
    """One step of an undamped run (``advance``)."""
    advance(v, vp, vn, ipar, kin, k, fr, fr_next, False)


@numba.njit(**JIT)
def damped_step(v, vp, vn, ipar, kin, k, fr, fr_next):
    """One step of a damped run (``advance``, the state with its scratch)."""
    advance(v, vp, vn, ipar, kin, k, fr, fr_next, True)


@numba.njit(**JIT)
def next_slaves(vn, s, p, h, strict, fr_next, e, a, jump_prev):
    """Write the slaves at level j+1 and return their pair and the joint's curvature jump
    (``slave_ratios``, whose e, a and jump_prev of level j are passed through): the printed
    scheme still uses p_j (and moves the pair to floor(x1/h) at every step), the default
    p_{j+1} (and moves the pair once the joint leaves it by more than BAND)."""
    if strict:
        set_slaves(vn, s, p, False)
        return int(math.floor(fr_next[X1] / h)), 0.0
    p_next = fr_next[X1] / h - s
    jump = set_slaves(vn, s, p_next, True, e, a, jump_prev)
    if -BAND <= p_next <= 1.0 + BAND:
        return s, jump
    # the node leaving the pair starts its equation of motion from these interpolated values
    s_next = int(math.floor(fr_next[X1] / h))
    jump = set_slaves(vn, s_next, fr_next[X1] / h - s_next, True, e, a, jump_prev)
    return s_next, jump


@numba.njit(**JIT)
def snapshot(v, x1, ipar, kin, x_row, v_row):
    N = ipar[0]
    for i in range(N + 1):
        x_row[i] = i * kin[K_L] / N
        v_row[i] = v[i + 1]


def state_size(N_f: int, damped: bool = False) -> int:
    """Nodes 0..N_f at 1..N_f+1, ghosts at 0 and N_f+2, in a damped run the scratch of
    nodes 0..N_f at N_f+3..2 N_f+3 (``scratch``) and the joint's curvature jump at
    2 N_f+4, then the two slave ratios. (Undamped runs go without: the longer arrays alone
    cost the step a third of its speed.)"""
    return 2 * N_f + 7 if damped else N_f + 5


def scratch(N_f: int) -> slice:
    """Where a level's array keeps the stiffness terms of the level before (``advance``;
    the tip's slot its psi, ``solvers.fd.common.tip_step``)."""
    return slice(N_f + 3, 2 * N_f + 4)


def slave_range(mech: Mechanism, N_f: int) -> tuple[int, int]:
    """Lowest and highest slave-pair index s over a revolution: s is always floor(x1/h) of
    a joint position that occurs, whichever scheme moves it."""
    h = mech.L / N_f
    return math.floor((mech.H - mech.r) / h), math.floor((mech.H + mech.r) / h)


class FixedGrid(Solver):
    """Fixed grid with interpolated stencils at the joint; grid spec ``N_f``."""

    name = "fdm-fixed"
    grid_fields = ("N_f",)
    grid_help = "'N_f' (intervals over L, e.g. '36')"
    min_grid = (5,)
    plan_bound = 70
    options = {"strict_geometry": False}
    models_damping = ("eta", "c")
    # central differences in time; in space second order (the printed scheme's three-point
    # curvature at the joint: first)
    hints = Hints(search_bound=300, step_cost=(9.4e-8, 1.0e-9),
                  error_orders=lambda opts: (2.0, 1.0 if opts["strict_geometry"] else 2.0))

    def size(self, grid) -> int:
        return grid[0] - 1  # interior nodes

    def check_model(self, mech: Mechanism) -> None:
        """Also refuse Kelvin-Voigt damping in the printed scheme: its three-point slaves
        carry no v''', so they can only impose the elastic curvature continuity (13f), not
        the continuity of the total moment (``slave_ratios``)."""
        super().check_model(mech)
        if self.opts["strict_geometry"] and mech.eta > 0.0:
            raise SolverError(f"fdm-fixed with strict_geometry=true does not model "
                              f"Kelvin-Voigt damping eta = {mech.eta:g} (its slaves keep the "
                              f"elastic joint condition); drop the option or set eta to 0")

    def stability(self, mech: Mechanism, grid, dt: float) -> Verdict:
        """Eq. (28) mu_f < 0.5 (less with damping, ``damped_mu_limit``); eq. (29) in the
        paper's strict scheme; and room for the joint stencils (nodes s-3 .. s+4 with s the
        slave pair) in either scheme."""
        (N,) = grid
        mu = mu_f(mech, N, dt)
        geo = geometry_ok(mech, N)
        lo, hi = slave_range(mech, N)
        fits = lo >= 2 and hi <= N - 3
        violated = mu_violations(mech, dt, (("mu_f", mu, 28),))
        if self.opts["strict_geometry"] and not geo:
            violated.append(f"geometry constraint (29) fails: the joint reaches a node (i_r = "
                            f"{i_r(mech, N)})")  # fmt: skip
        if not fits:
            violated.append("the joint stencils need nodes s-3 .. s+4 inside the rod")
        structural = (self.opts["strict_geometry"] and not geo) or not fits
        return Verdict(
            stable=not violated,
            criteria={"mu_f": mu},
            checks={"geometry_ok": geo, "stencil_fits": fits},
            violated=tuple(violated),
            dt_max=0.0 if structural else k_max(mech, mech.L / N),
        )

    def integrate(self, mech, grid, dt, n_steps, sample_steps, snap_steps, v_bound) -> Raw:
        (N,) = grid
        lo, hi = slave_range(mech, N)
        if lo < 2 or hi > N - 3:
            raise SolverError(f"grid: N_f = {N} leaves no room for the joint stencils")
        x1_0 = mech.H + mech.r  # theta = 0
        s = math.floor(x1_0 * N / mech.L)
        ipar = np.array([N, s, int(self.opts["strict_geometry"]), s, s], np.int64)
        damped = mech.damped
        return run_march(
            damped_step if damped else step, snapshot, state_size(N, damped), N + 1, N + 1, ipar,
            mech, dt, n_steps, sample_steps, snap_steps, v_bound,
        )  # fmt: skip
