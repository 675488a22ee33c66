"""fdm-variable-4: the variable grid of section 3.2 at fourth order in space and time.

The same mapped regions as ``fd.variable`` (eqs. 18-19: n intervals of h1 = 1/n over
0 <= x <= x1, m of h2 = 1/m over x1 <= x <= L, the joint always a node), and the same
mapped equations (B.1)-(B.2), written once for both regions with zeta = xi - xi0 (xi0 = 0 in
region 1, 1 in region 2), s the region's length and g = -x1_t/x1 (region 1) or x1_t/(L - x1)
(region 2), so that xi_t = g zeta at fixed x:

    v_tt = -(a^2 / s^4) v_zzzz + phi_t^2 v - x phi_tt
           - 2 g zeta v_zt - g^2 zeta^2 v_zz - (g_t + g^2) zeta v_z            (B.1), (B.2)

(``fd.variable`` differences the same terms, eq. 30). Here every term is differenced at
fourth order: v_zzzz by the seven-point central stencil at every node, v_zz and v_z by
five points (beside the joint and the tip by six- and five-point one-sided ones within the
nodes: the rates have no ghosts). The ghosts the central v_zzzz reaches come from
conditions the solution obeys at every instant, each differenced to O(h^8) in the ghost
(docs/MODEL.md, section 4.2a):

* at O, v = v'' = 0 (13a, b) and the equation give v'''' = v^(6) = 0 there too, so the odd
  reflection v(-x) = -v(x) is exact: the three ghosts are mirrored nodes;
* at the joint, two ghosts on each side (``joint_ghosts``): v', v'' continuous (13e, f),
  v'''' continuous (v = 0 at the moving joint at every instant makes v_tt, and so v''''
  of (12), agree on both sides) and EI [v^(5)] + rhoA x1_t^2 [v'''] = 0 ((12)
  differentiated in x), with eight-point one-sided derivatives;
* at the tip, three ghosts from v''(L) = 0 (13g), v^(6)(L) = 0 (v'' = 0 at every instant,
  through (12)) and EI v'''(L) = M v_tt + C v_t + K v + P (13h, corrected), with
  nine-point derivatives; the tip node carries the equation itself, whose acceleration
  enters the shear through M (a scalar equation solved each stage).

One-sided v_zzzz stencils with only the two printed conditions per end converge as well on
the frozen joint, but their operator has modes growing at up to 2 % of its spectral radius.

Time: classical Runge-Kutta 4 on the first-order system (v, v_t at fixed xi), explicit, so
the step is bounded by the spectral radius rho of the semi-discrete operator: k rho < 2
sqrt(2), the extent of RK4's stability region along the imaginary axis, where a
conservative beam's eigenvalues lie. rho is computed from the operator itself (``operator``)
at the two crank angles where a region is shortest (docs/MODEL.md, section 5).

State layout, one array of four fields of F = n + m + 12 entries: the deflections v, the
rates scaled by the step p = k v_t (so every entry is a length), and the stage increments
(two fields). In a field, region 1's nodes -3..n+2 are at 0..n+5 (ghosts -3..-1, n+1 and
n+2) and region 2's nodes -2..m+3 at n+6..n+m+11 (ghosts -2, -1 and m+1..m+3). ``ipar`` =
(n, m, steps taken), the count giving the stage times.
"""

from __future__ import annotations

import functools
import math
from dataclasses import replace

import numba
import numpy as np

from qrbench.solvers.base import Raw, Verdict
from qrbench.solvers.fd.march import run_march
from qrbench.solvers.fd.stencils4 import (
    D1L,
    D1R,
    D2L,
    D2R,
    D4C,
    TIP_FREE,
    TIP_GAIN,
    TIP_SHEAR,
    joint_ghosts,
)
from qrbench.solvers.fd.variable import VariableGrid, mapped_snapshot
from qrbench.solvers.jit import JIT
from qrbench.solvers.kinematics import (
    K_EI,
    K_L,
    K_RHOA,
    K_THETA_DOT,
    PHI_T,
    PHI_TT,
    TIP_C,
    TIP_K,
    TIP_M,
    TIP_P,
    X1,
    X1_T,
    X1_TT,
    frame,
    kin_params,
)
from qrbench.solvers.mechanism import Mechanism
from qrbench.solvers.stability import GROWTH_TOL, RK4_REACH, rk4_violations


@numba.njit(**JIT)
def _dot(y, start, w):
    s = 0.0
    for q in range(w.size):
        s += w[q] * y[start + q]
    return s


@numba.njit(**JIT)
def _row(y, p0, q, i, w2, s2, w1, s1, c4, c0, cx, c2, c1, cm):
    """k^2 v_tt at the node of slot q (zeta / h = i): the central v_zzzz, and v_zz, v_z
    and the rates' v_z from the weights w starting at slot offsets s."""
    return (-c4 * _dot(y, q - 3, D4C) + c0 * y[q] - cx - c2 * i * i * _dot(y, q + s2, w2)
            - c1 * i * _dot(y, q + s1, w1) - cm * i * _dot(y, p0 + q + s1, w1))  # fmt: skip


@numba.njit(**JIT)
def _central(y, K, F, q0, q1, i0, c4, c0, cx, x0, c2, c1, cm):
    """``_row`` for the slots q0 <= q < q1 whose stencils are all central, written out
    (zeta / h = i0 at q0, x = (x0 + q - q0) H at slot q, cx = k^2 H phi_tt)."""
    c4, c2, c1, cm = c4 / 6.0, c2 / 12.0, c1 / 12.0, cm / 12.0
    i, x = i0, x0
    for q in range(q0, q1):
        a, b, c = y[q - 1] + y[q + 1], y[q - 2] + y[q + 2], y[q - 3] + y[q + 3]
        d4 = -c + 12.0 * b - 39.0 * a + 56.0 * y[q]
        d2 = -b + 16.0 * a - 30.0 * y[q]
        d1 = y[q - 2] - y[q + 2] + 8.0 * (y[q + 1] - y[q - 1])
        d1p = y[F + q - 2] - y[F + q + 2] + 8.0 * (y[F + q + 1] - y[F + q - 1])
        K[q] = y[F + q]
        K[F + q] = -c4 * d4 + c0 * y[q] - cx * x - i * (c2 * i * d2 + c1 * d1 + cm * d1p)
        i += 1.0
        x += 1.0


@numba.njit(**JIT)
def rates(y, K, ws, n, m, kin, k, fr):
    """The stage increments K = k (v_t, v_tt) scaled as the state, (p, k^2 v_tt), from the
    deflections and scaled rates in y (whose ghosts it writes first)."""
    L, EI, rhoA = kin[K_L], kin[K_EI], kin[K_RHOA]
    aa = EI / rhoA
    x1, x1_t, x1_tt, phi_t, phi_tt = fr[X1], fr[X1_T], fr[X1_TT], fr[PHI_T], fr[PHI_TT]
    ell = L - x1
    F = n + m + 12
    o1, o2 = 3, n + 8  # slots of v at O and at the joint's region-2 node
    kk = k * k
    for j in range(1, 4):  # the odd reflection at O
        y[o1 - j] = -y[o1 + j]
        y[F + o1 - j] = -y[F + o1 + j]
    H1, H2 = x1 / n, ell / m
    joint_ghosts(y, ws, o1, o2, n, H1 / H2, rhoA * x1_t * x1_t * H1 * H1 / EI)
    # the tip's ghosts for v'' = v^(6) = 0 and a unit shear, then the tip balance (13h)
    # through the tip row: its acceleration enters the shear through M
    t = o2 + m
    for g in range(3):
        z = 0.0
        for q in range(6):
            z += TIP_FREE[g, q] * y[t - 5 + q]
        y[t + 1 + g] = z
    c4_2 = kk * aa / H2**4
    a0 = -c4_2 * _dot(y, t - 3, D4C) + kk * (phi_t * phi_t * y[t] - L * phi_tt)
    beta = -TIP_GAIN / (rhoA * H2)  # k^2 v_tt(L) per unit k^2 Q
    M, C, Kt, P = fr[TIP_M], fr[TIP_C], fr[TIP_K], fr[TIP_P]
    rest = C * k * y[F + t] + kk * (Kt * y[t] + P)  # k^2 (C v_t + K v + P)
    acc = (a0 + beta * rest) / (1.0 - beta * M)  # k^2 v_tt(L)
    shear = (M * acc + rest) * H2**3 / (EI * kk)  # H2^3 v'''(L)
    for g in range(3):
        y[t + 1 + g] += TIP_SHEAR[g] * shear
    # region 1: zeta = xi, x = xi x1
    g = -x1_t / x1
    c4 = kk * aa / H1**4
    c0 = kk * phi_t * phi_t
    c2 = kk * g * g
    c1 = kk * (-(x1_tt * x1 - x1_t * x1_t) / (x1 * x1) + g * g)
    cm = 2.0 * k * g
    cx = kk * H1 * phi_tt
    _central(y, K, F, o1 + 1, o1 + n - 1, 1.0, c4, c0, cx, 1.0, c2, c1, cm)
    q = o1 + n - 1
    K[q] = y[F + q]
    K[F + q] = _row(y, F, q, n - 1.0, D2R, -4, D1R, -3, c4, c0, cx * (n - 1), c2, c1, cm)
    # region 2: zeta = xi2 - 1, x = x1 + xi2 ell
    g = x1_t / ell
    c2 = kk * g * g
    c1 = kk * ((x1_tt * ell + x1_t * x1_t) / (ell * ell) + g * g)
    cm = 2.0 * k * g
    cx = kk * H2 * phi_tt
    q = o2 + 1
    K[q] = y[F + q]
    K[F + q] = _row(y, F, q, 1.0 - m, D2L, -1, D1L, -1, c4_2, c0, kk * x1 * phi_tt + cx, c2,
                    c1, cm)  # fmt: skip
    _central(y, K, F, o2 + 2, o2 + m - 1, 2.0 - m, c4_2, c0, cx, 2.0 + x1 / H2, c2, c1, cm)
    q = o2 + m - 1
    K[q] = y[F + q]
    K[F + q] = _row(y, F, q, -1.0, D2R, -4, D1R, -3, c4_2, c0, kk * (L - H2) * phi_tt, c2,
                    c1, cm)  # fmt: skip
    K[t] = y[F + t]
    K[F + t] = acc


@numba.njit(**JIT)
def step(v, vp, vn, ipar, kin, k, fr, fr_next):
    """One classical RK4 step from v to vn (vp, the level before, is free: the stages'
    state; the second half of vn holds the stage increments)."""
    n, m = ipar[0], ipar[1]
    F2 = 2 * (n + m + 12)
    fm = frame((ipar[2] + 0.5) * k, kin)
    ipar[2] += 1
    K = vn[F2 : 2 * F2]
    ws = np.empty(30)  # the joint's linear system (``joint_ghosts``)
    rates(v, K, ws, n, m, kin, k, fr)
    for q in range(F2):
        vn[q] = v[q] + K[q] / 6.0
        vp[q] = v[q] + 0.5 * K[q]
    rates(vp, K, ws, n, m, kin, k, fm)
    for q in range(F2):
        vn[q] += K[q] / 3.0
        vp[q] = v[q] + 0.5 * K[q]
    rates(vp, K, ws, n, m, kin, k, fm)
    for q in range(F2):
        vn[q] += K[q] / 3.0
        vp[q] = v[q] + K[q]
    rates(vp, K, ws, n, m, kin, k, fr_next)
    for q in range(F2):
        vn[q] += K[q] / 6.0


@numba.njit(**JIT)
def snapshot(v, x1, ipar, kin, x_row, v_row):
    mapped_snapshot(v, x1, ipar, kin, 3, ipar[0] + 8, x_row, v_row)


def unknowns(n: int, m: int) -> np.ndarray:
    """Slots of the nodal deflections that move: region 1's 1..n-1, region 2's 1..m."""
    return np.r_[np.arange(4, n + 3), np.arange(n + 9, n + m + 9)]


def operator(kin: np.ndarray, grid, fr) -> np.ndarray:
    """The matrix J of y_t = J y + f over the moving nodes' (v, v_t) at the frame ``fr``
    (``kinematics.frame``) of the mechanism's ``kin_params``, read off ``rates`` itself
    with k = 1 (the increments are then (v_t, v_tt)); the forcing (-x phi_tt and the tip's
    P) is left out."""
    n, m = grid
    F = n + m + 12
    fr = (fr[X1], fr[X1_T], fr[X1_TT], fr[PHI_T], 0.0, fr[TIP_M], fr[TIP_C], fr[TIP_K], 0.0)
    cols = np.r_[unknowns(n, m), F + unknowns(n, m)]
    J = np.zeros((cols.size, cols.size))
    for c, slot in enumerate(cols):
        y, K = np.zeros(2 * F), np.zeros(2 * F)
        y[slot] = 1.0
        rates(y, K, np.empty(30), n, m, kin, 1.0, fr)
        J[:, c] = K[cols]
    return J


@functools.lru_cache(maxsize=4096)
def _spectrum(kin_key: tuple, grid) -> tuple[float, float]:
    kin = np.array(kin_key)  # a tuple for the cache's key
    period = 2.0 * math.pi / kin[K_THETA_DOT]
    mu = np.concatenate([np.linalg.eigvals(operator(kin, grid, frame(t, kin)))
                         for t in (0.0, 0.5 * period)])  # fmt: skip
    return float(np.max(np.abs(mu))), float(np.max(mu.real))


def spectrum(mech: Mechanism, grid) -> tuple[float, float]:
    """(spectral radius rho, largest real part) [1/s] of the semi-discrete operator at
    theta = 0 and pi, where region 2 and region 1 are shortest and the spacing ratio
    H1 / H2 takes its extremes. There x1_t = 0: the convective rate terms vanish, the
    phi_t^2 and x1_tt terms are all the crank adds, and a sound grid's eigenvalues lie on
    the imaginary axis (real parts of rounding size). The joint's closure is not sound for
    every ratio: on S0, n = 3 with m >= 8 (H1 / H2 near 4 and above) has modes growing at
    80 % of rho (1.9e5 1/s)."""
    return _spectrum(tuple(kin_params(mech)), tuple(grid))


class VariableGrid4(VariableGrid):
    """The variable grid at fourth order (RK4 in time): fdm-variable's regions, grid spec
    and ladder, its own stencils, step and limit; no damping."""

    name = "fdm-variable-4"
    grid_help = "'n,m' (intervals in regions 1 and 2, n >= 3 and m >= 6, e.g. '8,8')"
    min_grid = (3, 6)
    plan_bound = 24
    models_damping = ()
    # fdm-variable's hints (the ladder split by region) with its own reach, cost and orders:
    # RK4 in time, seven-point differences in space
    hints = replace(VariableGrid.hints, search_bound=120, step_cost=(1.3e-6, 1.9e-8),
                    error_orders=lambda opts: (4.0, 4.0))

    def stability(self, mech: Mechanism, grid, dt: float) -> Verdict:
        """The conditions of ``stability.rk4_violations`` (k rho < 2 sqrt(2) on a grid whose
        operator has no growing mode, ``closure_ok``), rho and the growth from
        ``spectrum``."""
        rho, growth = spectrum(mech, grid)
        closure_ok = growth <= GROWTH_TOL * rho
        return Verdict(stable=closure_ok and dt * rho < RK4_REACH,
                       criteria={"k_rho": dt * rho}, checks={"closure_ok": closure_ok},
                       violated=tuple(rk4_violations(mech, grid, dt, rho, growth)),
                       dt_max=RK4_REACH / rho if closure_ok else 0.0)  # fmt: skip

    def integrate(self, mech, grid, dt, n_steps, sample_steps, snap_steps, v_bound) -> Raw:
        n, m = grid
        ipar = np.array([n, m, 0], dtype=np.int64)
        return run_march(step, snapshot, 4 * (n + m + 12), n + m + 8, n + m + 1, ipar, mech, dt,
                         n_steps, sample_steps, snap_steps, v_bound, three_level=False)  # fmt: skip
