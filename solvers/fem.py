"""fem: moving-node cubic Hermite beam elements, the paper's FEM comparator done properly.

Region r (1: 0 <= x <= x1, 2: x1 <= x <= L) of length s_r(t) (x1, L - x1) is mapped onto
xi in [0, 1] exactly as the variable grid maps it (eqs. 18-19), and cut into n_r equal
elements, so the nodes ride with the regions and one node always sits on the joint. On each
region v = w(xi, t) = N(xi) q with Hermite cubics N in xi and nodal values and xi-slopes q;
the generalized coordinates are the nodal values and *physical* slopes z, q = S(t) z with
S = diag(1, s_r, 1, s_r, ...), so one rotation is shared at the joint (slope continuity
built in, curvature continuity natural) and v = 0 there and at O.

The material velocity v_t|x = w_t + g (xi - xi0) w_xi (g = -x1_t/x1, xi0 = 0 in region 1;
g = x1_t/(L - x1), xi0 = 1 in region 2) carries the convective terms of the moving nodes into
the kinetic energy of eq. (4); with U of eq. (9) and the tip's T_BC, T_C and delta W (the
coefficients of ``solvers.tip``), Lagrange's equations give

    A z_tt + (A_t + B - B^T) z_t + (B_t - C + K) z = b - a_t

for T = z_t^T A z_t / 2 + z_t^T B z + z^T C z / 2 + z_t^T a + z^T b (+ terms free of z).
Each of A, B, C, K is a fixed combination of four constant banded matrices of xi-integrals
(N^T N, (xi - xi0) N^T N', (xi - xi0)^2 N'^T N', N''^T N'') with scalars of the kinematics,
so a step assembles O(n) band entries and solves one banded system; nothing is re-integrated.
Time integration: Newmark average acceleration (``solvers.newmark``), unconditionally
stable and energy-conserving for frozen coefficients, so dt is chosen by accuracy alone.
"""

from __future__ import annotations

import functools
import math

import numba
import numpy as np

from .base import PeriodicStepper, Raw, Solver, Verdict
from .jit import JIT
from .kinematics import (
    K_C,
    K_EI,
    K_ETA,
    K_L,
    K_RHOA,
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
    frozen_frame,
    kin_params,
)
from .loop import (
    STOP,
    any_beyond,
    node_check_due,
    record,
    snapshot_due,
    stop_asked,
    tip_diverged,
)
from .mechanism import Mechanism
from .newmark import correct, predict, substeps

BW = 3  # half bandwidth: two DOFs per node, neighbours only
GAUSS_X, GAUSS_W = np.polynomial.legendre.leggauss(5)  # exact for the degree-8 integrands


def _hermite(eta: np.ndarray, he: float):
    """Cubic Hermite shape functions on an element of xi-length he, with xi-derivatives."""
    N = np.array([1 - 3 * eta**2 + 2 * eta**3, he * (eta - 2 * eta**2 + eta**3),
                  3 * eta**2 - 2 * eta**3, he * (-(eta**2) + eta**3)])  # fmt: skip
    dN = np.array([-6 * eta + 6 * eta**2, he * (1 - 4 * eta + 3 * eta**2),
                   6 * eta - 6 * eta**2, he * (-2 * eta + 3 * eta**2)]) / he  # fmt: skip
    d2N = np.array([-6 + 12 * eta, he * (-4 + 6 * eta), 6 - 12 * eta, he * (-2 + 6 * eta)]) / he**2
    return N, dN, d2N


def region_integrals(n: int, xi0: float):
    """Constant xi-integrals of one region with n elements, local DOFs (w_i, w_xi_i) per node,
    assembled straight into band storage band[i, BW + j - i] = A[i, j] (O(n) memory and time):
    A0 = int N^T N, B1 = int (xi-xi0) N^T N' and its transpose, C2 = int (xi-xi0)^2 N'^T N',
    K4 = int N''^T N'', K3 = int (xi-xi0) N''^T N''' (the Kelvin-Voigt term's convective
    part), and vectors f0 = int N, f1 = int xi N, e1 = int (xi-xi0) N',
    e2 = int (xi-xi0) xi N'."""
    nd = 2 * (n + 1)
    he = 1.0 / n
    eta = 0.5 * (GAUSS_X + 1.0)
    N, dN, d2N = _hermite(eta, he)
    d3N = np.array([12.0, 6.0 * he, -12.0, 6.0 * he])[:, None] / he**3 * np.ones_like(eta)
    xi = (np.arange(n)[:, None] + eta) * he  # (element, Gauss point)
    c = xi - xi0
    w = np.broadcast_to(0.5 * GAUSS_W * he, xi.shape)
    rows = 2 * np.arange(n)[:, None] + np.arange(4)  # (element, local DOF)
    r = np.broadcast_to(rows[:, :, None], (n, 4, 4))
    o = BW + rows[:, None, :] - rows[:, :, None]

    def band(P, Q, weight) -> np.ndarray:
        out = np.zeros((nd, 2 * BW + 1))
        np.add.at(out, (r, o), np.einsum("aq,bq,eq->eab", P, Q, weight))
        return out

    def vector(P, weight) -> np.ndarray:
        out = np.zeros(nd)
        np.add.at(out, rows, np.einsum("aq,eq->ea", P, weight))
        return out

    return (band(N, N, w), band(N, dN, w * c), band(dN, N, w * c), band(dN, dN, w * c * c),
            band(d2N, d2N, w), band(d2N, d3N, w * c), vector(N, w), vector(N, w * xi),
            vector(dN, w * c), vector(dN, w * c * xi))  # fmt: skip


def _band_entries(nd: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(row i, band column BW + j - i, dense column j) of every band entry of an nd x nd
    matrix with |i - j| <= BW."""
    rows = np.repeat(np.arange(nd), 2 * BW + 1)
    offsets = np.tile(np.arange(2 * BW + 1), nd)
    cols = rows + offsets - BW
    inside = (cols >= 0) & (cols < nd)
    return rows[inside], offsets[inside], cols[inside]


def band_to_dense(band: np.ndarray) -> np.ndarray:
    """Band storage band[i, BW + j - i] -> dense A[i, j] (scipy-mol's Jacobian takes it often)."""
    i, o, j = _band_entries(band.shape[0])
    A = np.zeros((band.shape[0],) * 2)
    A[i, j] = band[i, o]
    return A


@numba.njit(**JIT)
def _region(cst, off, shared, nd, rho, EI, s, s_t, s_tt, g, g_t, a, b, a_t, b_t, phi_t,
            phi_tt, cv, wm, wd, wk, dpp, vpp, S, rhs, w):  # fmt: skip
    """Write one region at the global offset ``off``: wm A + wd D + wk K into the band S
    (D = A_t + B - B^T, K = B_t - C + K_el) and b - a_t - D v - K d into rhs, with d, v
    the vectors ``dpp``, ``vpp`` padded by BW zeros at each end; the first ``shared`` rows
    (the joint node, shared with the region before) add to what is there, the rest are
    overwritten. ``cst``: the region's constant integrals (see ``constants``).

    Entry (i, j) scales the constant integrals by s_i s_j with s_i = 1 for a value DOF and
    s for a slope DOF, and by the slope indicators d_i, d_j; so every coefficient depends
    on the class 2 d_i + d_j alone, and the four classes are formed once per call, into
    the work array ``w`` (9, 4). External damping ``cv`` [mass/(length s)] comes from the
    Rayleigh function int cv v_t^2 / 2 with the material rate v_t: cv / rho times the
    kinetic energy's A (into D) and B (into K). Kelvin-Voigt damping: ``_kelvin_voigt``."""
    # no views of cst or w here: each view costs a reference count in the loop. Per class,
    # ss = s_i s_j and sd = s_i d_j take (1, 0), (s, 1), (s, 0), (s^2, s); with rs = rho s:
    # M: rs ss; D: (rho s_t ss + 2 rs s_t sd) A0 + rs g ss (B1 - B1^T);
    # K: (sd (rho s_t^2 + rs s_tt) - rs phi_t^2 ss) A0 + (ss (rho s_t g + rs g_t)
    #    + rs g s_t sd) B1 - rs g s_t sd B1^T - rs g^2 ss C2 + EI / s^3 ss K4
    # external damping adds cv / rho times A to D and times B to K: cv s to da1, cv s s_t to
    # ka1 and cv s g to kb1
    rs, cs = rho * s, cv * s
    da1, da2 = rho * s_t + cs, 2.0 * rs * s_t
    db = rs * g
    ka1, ka2 = rho * s_t * s_t + rs * s_tt + cs * s_t, rs * phi_t * phi_t
    kb1, kb2 = rho * s_t * g + rs * g_t + cs * g, rs * g * s_t
    kc, kk = rs * g * g, EI / s**3
    for c in range(4):
        ss = (1.0, s, s, s * s)[c]
        sd = (0.0, 1.0, 0.0, s)[c]
        w[0, c] = rs * ss
        w[1, c] = da1 * ss + da2 * sd
        w[2, c] = db * ss
        w[3, c] = -db * ss
        w[4, c] = ka1 * sd - ka2 * ss
        w[5, c] = kb1 * ss + kb2 * sd
        w[6, c] = -kb2 * sd
        w[7, c] = -kc * ss
        w[8, c] = kk * ss
    for i in range(nd):
        # entries outside the matrix are zero in every constant band and meet the padding
        # of d and v: no bounds to test; along a row the class alternates with o, so each
        # parity of o has one class
        row = off + i
        r = 0.0
        for par in range(2):
            c = 2 * (i % 2) + (i + par + BW) % 2
            m, da, db, dt_, ka = w[0, c], w[1, c], w[2, c], w[3, c], w[4, c]
            kb, kt, kc, kk = w[5, c], w[6, c], w[7, c], w[8, c]
            for o in range(par, 2 * BW + 1, 2):
                a0, b1, b1t = cst[i, o, 0], cst[i, o, 1], cst[i, o, 2]
                dd = da * a0 + db * b1 + dt_ * b1t
                kk_ = ka * a0 + kb * b1 + kt * b1t + kc * cst[i, o, 3] + kk * cst[i, o, 4]
                value = wm * m * a0 + wd * dd + wk * kk_
                S[row, o] = value + S[row, o] if i < shared else value
                r += dd * vpp[row + o] + kk_ * dpp[row + o]
        di = float(i % 2)
        si = 1.0 + (s - 1.0) * di
        F = a * cst[i, 0, 5] + b * cst[i, 0, 6]
        F_t = a_t * cst[i, 0, 5] + b_t * cst[i, 0, 6]
        E = a * cst[i, 0, 7] + b * cst[i, 0, 8]
        vec_b = rho * s * phi_t * (s_t * di * F + g * si * E)
        vec_a_t = rho * (s_t * phi_t * si * F + s * phi_tt * si * F + s * phi_t * s_t * di * F
                         + s * phi_t * si * F_t)  # fmt: skip
        r = vec_b - vec_a_t - r
        rhs[row] = r + rhs[row] if i < shared else r


@numba.njit(**JIT)
def _kelvin_voigt(cst, off, nd, EI, eta, s, s_t, g, wd, wk, dpp, vpp, S, rhs):
    """Add one region's Kelvin-Voigt terms to S and rhs as ``_region`` adds the rest (a
    pass of its own: undamped runs do not pay for it). They come from the Rayleigh function
    int eta EI v_txx^2 / 2 with the material rate of each element's curvature,
    s^2 v_txx = N'' (S z_t + S_t z) + g (2 N'' + (xi - xi0) N''') S z: eta EI / s^3 times
    S K4 S into D and S K4 S_t + g S (2 K4 + K3) S into K. (Where element boundaries move,
    the jump of the discrete curvature sweeps past fixed points; the elementwise rate leaves
    that out, as the elastic joint conditions leave out the moment's rate: docs/MODEL.md 3.)"""
    kv = eta * EI / s**3
    for i in range(nd):
        row = off + i
        r = 0.0
        for par in range(2):
            c = 2 * (i % 2) + (i + par + BW) % 2
            ss = (1.0, s, s, s * s)[c]
            sd = (0.0, 1.0, 0.0, s)[c]
            dk, k4, k3 = kv * ss, kv * (s_t * sd + 2.0 * g * ss), kv * g * ss
            for o in range(par, 2 * BW + 1, 2):
                dd = dk * cst[i, o, 4]
                kk_ = k4 * cst[i, o, 4] + k3 * cst[i, o, 9]
                S[row, o] += wd * dd + wk * kk_
                r += dd * vpp[row + o] + kk_ * dpp[row + o]
        rhs[row] -= r


@numba.njit(**JIT)
def assemble(c1, c2, n1, n2, kin, fr, wm, wd, wk, dpp, vpp, S, rhs, w):
    """At one frame: the band S = wm M + wd D + wk K ((1, h/2, h^2/4): the Newmark matrix of
    a step h; (1, 0, 0): the mass matrix) and rhs = f - D v - K d, with d and v padded by BW
    zeros at each end (``dpp``, ``vpp``); ``w``: a (9, 4) work array. Nothing of M, D, K
    is stored but this sum."""
    L, EI, rhoA, eta, cv = kin[K_L], kin[K_EI], kin[K_RHOA], kin[K_ETA], kin[K_C]
    x1, x1_t, x1_tt, phi_t, phi_tt = fr[X1], fr[X1_T], fr[X1_TT], fr[PHI_T], fr[PHI_TT]
    ell = L - x1
    # region 1: s = x1, xi_t = -xi x1_t/x1, x = xi x1
    _region(c1, 0, 0, 2 * (n1 + 1), rhoA, EI, x1, x1_t, x1_tt, -x1_t / x1,
            -(x1_tt * x1 - x1_t * x1_t) / (x1 * x1), 0.0, x1, 0.0, x1_t, phi_t, phi_tt,
            cv, wm, wd, wk, dpp, vpp, S, rhs, w)  # fmt: skip
    if eta > 0.0:
        _kelvin_voigt(c1, 0, 2 * (n1 + 1), EI, eta, x1, x1_t, -x1_t / x1, wd, wk, dpp, vpp, S,
                      rhs)  # fmt: skip
    # region 2: s = L - x1, xi_t = (xi - 1) x1_t/(L - x1), x = x1 + xi (L - x1)
    _region(c2, 2 * n1, 2, 2 * (n2 + 1), rhoA, EI, ell, -x1_t, -x1_tt, x1_t / ell,
            (x1_tt * ell + x1_t * x1_t) / (ell * ell), x1, ell, x1_t, -x1_t, phi_t, phi_tt,
            cv, wm, wd, wk, dpp, vpp, S, rhs, w)  # fmt: skip
    if eta > 0.0:
        _kelvin_voigt(c2, 2 * n1, 2 * (n2 + 1), EI, eta, ell, -x1_t, x1_t / ell, wd, wk, dpp,
                      vpp, S, rhs)  # fmt: skip
    # the tip balance (13h): M v_tt + C v_t + K v + P joins the equation of v(L)
    tip = 2 * (n1 + n2)
    S[tip, BW] += wm * fr[TIP_M] + wd * fr[TIP_C] + wk * fr[TIP_K]
    rhs[tip] -= fr[TIP_P] + fr[TIP_C] * vpp[tip + BW] + fr[TIP_K] * dpp[tip + BW]


@numba.njit(**JIT)
def band_solve(band, rhs):
    """Solve in place (both overwritten) by block elimination over the nodes: the band couples
    each node's pair of DOFs (value, slope) with its neighbours' only, so the matrix is
    block tridiagonal with 2 x 2 blocks, and each pivot block is inverted in closed form (no
    pivoting across nodes: the Newmark matrix is dominated by the symmetric positive definite
    M + dt^2/4 K)."""
    nb = rhs.size // 2
    for k in range(nb):
        i = 2 * k
        a, b, c, d = band[i, BW], band[i, BW + 1], band[i + 1, BW - 1], band[i + 1, BW]
        inv = 1.0 / (a * d - b * c)
        p00, p01, p10, p11 = d * inv, -b * inv, -c * inv, a * inv
        r0, r1 = rhs[i], rhs[i + 1]
        x0, x1 = p00 * r0 + p01 * r1, p10 * r0 + p11 * r1
        rhs[i], rhs[i + 1] = x0, x1
        if k + 1 == nb:
            break
        # the upper block becomes P^-1 U, then the next pivot block and rhs are updated
        u00, u01 = band[i, BW + 2], band[i, BW + 3]
        u10, u11 = band[i + 1, BW + 1], band[i + 1, BW + 2]
        w00, w01 = p00 * u00 + p01 * u10, p00 * u01 + p01 * u11
        w10, w11 = p10 * u00 + p11 * u10, p10 * u01 + p11 * u11
        band[i, BW + 2], band[i, BW + 3] = w00, w01
        band[i + 1, BW + 1], band[i + 1, BW + 2] = w10, w11
        j = i + 2
        l00, l01 = band[j, BW - 2], band[j, BW - 1]
        l10, l11 = band[j + 1, BW - 3], band[j + 1, BW - 2]
        band[j, BW] -= l00 * w00 + l01 * w10
        band[j, BW + 1] -= l00 * w01 + l01 * w11
        band[j + 1, BW - 1] -= l10 * w00 + l11 * w10
        band[j + 1, BW] -= l10 * w01 + l11 * w11
        rhs[j] -= l00 * x0 + l01 * x1
        rhs[j + 1] -= l10 * x0 + l11 * x1
    for k in range(nb - 2, -1, -1):
        i = 2 * k
        x0, x1 = rhs[i + 2], rhs[i + 3]
        rhs[i] -= band[i, BW + 2] * x0 + band[i, BW + 3] * x1
        rhs[i + 1] -= band[i + 1, BW + 1] * x0 + band[i + 1, BW + 2] * x1


@numba.njit(**JIT)
def _constrain(band, rhs, c):
    """Row c of the system becomes a_c = 0 (a DOF held at zero: v at O, v at the joint)."""
    for o in range(2 * BW + 1):
        band[c, o] = 0.0
    band[c, BW] = 1.0
    rhs[c] = 0.0


@numba.njit(**JIT)
def acceleration(c1, c2, n1, n2, kin, fr, dpp, vpp, S, rhs, w):
    """The semi-discrete acceleration at one frame: M a = f - D v - K d with v held at zero
    at O and at the joint, solved into ``rhs`` (d, v padded as for ``assemble``; S and w
    work arrays)."""
    assemble(c1, c2, n1, n2, kin, fr, 1.0, 0.0, 0.0, dpp, vpp, S, rhs, w)
    _constrain(S, rhs, 0)
    _constrain(S, rhs, 2 * n1)
    band_solve(S, rhs)


@numba.njit(**JIT)
def derivative(t, y, free, c1, c2, n1, n2, kin, dpp, vpp, S, rhs, w, out):
    """y' = (v, a) of the state y = (d, v) over the ``free`` DOFs at time t [s], into
    ``out``: the semi-discretization handed to a general integrator (the method of lines;
    the work arrays as for ``acceleration``)."""
    nf = free.size
    for k in range(nf):
        dpp[BW + free[k]] = y[k]
        vpp[BW + free[k]] = y[nf + k]
        out[k] = y[nf + k]
    acceleration(c1, c2, n1, n2, kin, frame(t, kin), dpp, vpp, S, rhs, w)
    for k in range(nf):
        out[nf + k] = rhs[free[k]]


@numba.njit(**JIT)
def newmark(c1, c2, n1, n2, kin, dt, ends, n_steps, d, v, sample_steps, out_tip, snap_steps, out_x,
            out_v, frozen_x1, v_bound, peak, stop):  # fmt: skip
    """Average-acceleration Newmark steps (``ends``: the substeps of ``solvers.newmark``)
    from the state (d, v) at t = 0, updated in place; tip samples at ``sample_steps``,
    nodal deflections over physical x at ``snap_steps``. Every work array is made once.
    ``frozen_x1`` > 0 freezes the joint there with every rate zero (for the energy and
    frequency checks). The run diverges when |v(L)| exceeds ``v_bound`` or turns non-finite
    at a step, or any nodal deflection does at a node check (``solvers.loop``, whose
    contract the loop keeps); ``peak[0]`` is raised to the largest |v(L)| of every step.
    Returns (steps done, diverged)."""
    nd = d.size
    S = np.zeros((nd, 2 * BW + 1))
    rhs = np.zeros(nd)
    # the predicted state, padded by BW zeros at each end for the assembly's residual
    dpp, vpp = np.zeros(nd + 2 * BW), np.zeros(nd + 2 * BW)
    dp, vp = dpp[BW : BW + nd], vpp[BW : BW + nd]
    acc = np.zeros(nd)
    w = np.zeros((9, 4))
    fixed = (0, 2 * n1)
    tip = 2 * (n1 + n2)

    def frame_at(t):
        if frozen_x1 > 0.0:
            return frozen_frame(frozen_x1)
        return frame(t, kin)

    # a_0 from M a_0 = f - D v - K d at t = 0
    dp[:] = d
    vp[:] = v
    acceleration(c1, c2, n1, n2, kin, frame_at(0.0), dpp, vpp, S, rhs, w)
    acc[:] = rhs
    s_i, p_i = record(0, sample_steps, 0, d[tip], out_tip), 0
    if snapshot_due(0, snap_steps, 0):
        snapshot(d, n1, n2, frame_at(0.0)[X1], kin[K_L], out_x[0], out_v[0])
        p_i = 1
    for j in range(n_steps):
        if stop_asked(j, stop):
            return j, False
        prev = 0.0
        for end in ends:
            h = (end - prev) * dt
            prev = end
            predict(d, v, acc, h, dp, vp)
            assemble(c1, c2, n1, n2, kin, frame_at((j + end) * dt), 1.0, 0.5 * h, 0.25 * h * h,
                     dpp, vpp, S, rhs, w)  # fmt: skip
            for c in fixed:
                _constrain(S, rhs, c)
            band_solve(S, rhs)
            acc[:] = rhs
            correct(dp, vp, acc, h, d, v)
        if tip_diverged(d[tip], v_bound, peak):
            return j + 1, True
        if node_check_due(j + 1, n_steps) and any_beyond(d, 0, 2, v_bound):  # deflections
            return j + 1, True
        s_i = record(s_i, sample_steps, j + 1, d[tip], out_tip)
        if snapshot_due(p_i, snap_steps, j + 1):
            snapshot(d, n1, n2, frame_at((j + 1) * dt)[X1], kin[K_L], out_x[p_i], out_v[p_i])
            p_i += 1
    return n_steps, False


@numba.njit(**JIT)
def snapshot(d, n1, n2, x1, L, x_row, v_row):
    """Nodal deflections at the nodes' physical positions (they ride with the regions)."""
    for i in range(n1 + n2 + 1):
        x_row[i] = x1 * i / n1 if i <= n1 else x1 + (L - x1) * (i - n1) / n2
        v_row[i] = d[2 * i]


class MovingNodeFEM(Solver, PeriodicStepper):
    """Moving-node cubic Hermite elements; grid spec ``n1,n2`` (elements per region)."""

    name = "fem"
    grid_fields = ("n1", "n2")
    grid_help = "'n1,n2' (elements in regions 1 and 2, e.g. '3,3')"
    min_grid = (1, 1)
    plan_bound = 12
    search_bound = 48
    models_damping = ("eta", "c")
    options = {"time_order": 2}
    search_options = {"time_order": (2, 4)}

    def __init__(self, **options):
        super().__init__(**options)
        self.ends = substeps(self.opts["time_order"])

    def grid_weights(self, mech: Mechanism) -> tuple[float, ...]:
        return mech.mean_regions

    def setup(self, mech: Mechanism, grid) -> None:
        constants(*grid)  # the constant integrals, outside the timed solve

    def size(self, grid) -> int:
        return 2 * sum(grid)  # nodal values and slopes, less the two pinned values

    def stability(self, mech: Mechanism, grid, dt: float) -> Verdict:
        """Average acceleration is unconditionally stable for frozen coefficients; the
        coefficients here vary with the crank, slowly against the rod's periods, and a long
        run checks that no numerical growth appears (``tests/test_fem.py``). A parametric
        resonance of the mechanism itself would be physics, not the integrator.
        ``omega_max_dt`` says how coarsely the highest element mode is resolved."""
        w_max = self.highest_frequency(mech, grid)
        return Verdict(stable=True, criteria={"omega_max_dt": w_max * dt}, dt_max=math.inf)

    def highest_frequency(self, mech: Mechanism, grid) -> float:
        return omega_max(mech, grid)

    def free_dofs(self, grid) -> np.ndarray:
        """DOFs not held at zero (``free_dofs`` of the grid spec)."""
        return free_dofs(*self.parse_grid(grid))

    def state_size(self, grid) -> int:
        return 2 * self.free_dofs(grid).size

    def advance(self, mech: Mechanism, grid, dt: float, n_steps: int, state: np.ndarray,
                sample_steps: np.ndarray | None = None, frozen_x1: float = 0.0):  # fmt: skip
        """From (d, v) over the free DOFs at theta = 0, n_steps steps on: (state, tip
        samples, diverged). Affine in the state, which ``solvers.floquet`` relies on;
        ``frozen_x1`` > 0 freezes the joint there (every rate zero)."""
        n1, n2 = self.parse_grid(grid)
        c1, c2 = constants(n1, n2)
        free = self.free_dofs(grid)
        nd = 2 * (n1 + n2 + 1)
        d, v = np.zeros(nd), np.zeros(nd)
        d[free], v[free] = state[: free.size], state[free.size :]
        steps = np.zeros(0, np.int64) if sample_steps is None else sample_steps
        tip = np.full(steps.size, np.nan)
        none = np.zeros((0, n1 + n2 + 1))
        _, diverged = newmark(c1, c2, n1, n2, kin_params(mech), dt, self.ends, n_steps, d, v,
                              steps, tip, np.zeros(0, np.int64), none, none, frozen_x1,
                              self.divergence_bound(mech), np.zeros(1), STOP)  # fmt: skip
        return np.r_[d[free], v[free]], tip, diverged

    def integrate(self, mech, grid, dt, n_steps, sample_steps, snap_steps, v_bound) -> Raw:
        n1, n2 = grid
        c1, c2 = constants(n1, n2)
        nd = 2 * (n1 + n2 + 1)
        out_tip = np.full(sample_steps.size, np.nan)
        out_x = np.full((snap_steps.size, n1 + n2 + 1), np.nan)
        out_v = np.full((snap_steps.size, n1 + n2 + 1), np.nan)
        peak = np.zeros(1)
        done, diverged = newmark(
            c1, c2, n1, n2, kin_params(mech), dt, self.ends, n_steps, np.zeros(nd), np.zeros(nd),
            sample_steps, out_tip, snap_steps, out_x, out_v, 0.0, v_bound, peak, STOP,
        )  # fmt: skip
        return Raw(out_tip, out_x, out_v, done, diverged, float(peak[0]))


@functools.lru_cache(maxsize=64)
def constants(n1: int, n2: int) -> tuple[np.ndarray, np.ndarray]:
    """Both regions' constant integrals (made once per grid and shared: not to be written)
    for the loop, as (nd, 2 BW + 1, 10) arrays: at each band entry the values of A0, B1,
    B1^T, C2 and K4 side by side, then the four vectors f0, f1, e1, e2 in column 0, then
    K3."""
    out = []
    for n, xi0 in ((n1, 0.0), (n2, 1.0)):
        A0, B1, B1T, C2, K4, K3, f0, f1, e1, e2 = region_integrals(n, xi0)
        nd = A0.shape[0]
        stack = np.zeros((nd, 2 * BW + 1, 10))
        stack[:, :, 9] = K3
        for k, M in enumerate((A0, B1, B1T, C2, K4)):
            stack[:, :, k] = M
        for k, vec in enumerate((f0, f1, e1, e2)):
            stack[:, 0, 5 + k] = vec
        out.append(stack)
    return out[0], out[1]


def matrices(grid, kin: np.ndarray, fr, sparse: bool = False):
    """Dense M, D, K of M z_tt + D z_t + K z = f over the free DOFs at the frame ``fr``
    (``solvers.fd.frame``) of the mechanism's ``kin_params``; ``sparse``: as scipy CSR
    matrices, in memory and time proportional to the elements."""
    n1, n2 = grid
    c1, c2 = constants(n1, n2)
    nd = 2 * (n1 + n2 + 1)
    free = free_dofs(n1, n2)
    zero = np.zeros(nd + 2 * BW)
    out = []
    for weights in ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)):
        S = np.zeros((nd, 2 * BW + 1))
        assemble(c1, c2, n1, n2, kin, fr, *weights, zero, zero, S, np.zeros(nd),
                 np.zeros((9, 4)))  # fmt: skip
        out.append(_band_to_sparse(S)[free][:, free] if sparse else
                   band_to_dense(S)[np.ix_(free, free)])  # fmt: skip
    return out[0], out[1], out[2]


def _band_to_sparse(band: np.ndarray):
    from scipy.sparse import csr_matrix

    i, o, j = _band_entries(band.shape[0])
    return csr_matrix((band[i, o], (i, j)), shape=(band.shape[0],) * 2)


def frozen_matrices(mech: Mechanism, grid, x1: float, tip_mass: float = 0.0,
                    sparse: bool = False):  # fmt: skip
    """Mass and stiffness over the free DOFs with the joint frozen at x1 (rates zero),
    dense or (``sparse``) CSR."""
    M, _, K = matrices(grid, kin_params(mech), frozen_frame(x1, tip_mass), sparse)
    return M, K


DENSE_EIGEN_DOFS = 400  # above this many DOFs the top frequency comes from ARPACK


def omega_max(mech: Mechanism, grid) -> float:
    """The highest natural frequency [rad/s] of the grid with the joint frozen at its mean
    position H: K x = w^2 M x, both symmetric, M positive definite. Dense for small grids;
    beyond DENSE_EIGEN_DOFS by Lanczos on the sparse matrices (a dense eigensolve of
    2000,2000 took 100 s and 1.5 GB; they agree to 2e-15 where both run)."""
    if 2 * sum(grid) <= DENSE_EIGEN_DOFS:
        M, K = frozen_matrices(mech, grid, mech.H)
        return math.sqrt(max(np.linalg.eigvals(np.linalg.solve(M, K)).real))
    from scipy.sparse.linalg import eigsh

    M, K = frozen_matrices(mech, grid, mech.H, sparse=True)
    top = eigsh(K.tocsc(), k=1, M=M.tocsc(), which="LA", return_eigenvectors=False)[0]
    return math.sqrt(top)


def free_dofs(n1: int, n2: int) -> np.ndarray:
    """DOFs not held at zero (v at O and at the joint are)."""
    return np.setdiff1d(np.arange(2 * (n1 + n2 + 1)), [0, 2 * n1])
