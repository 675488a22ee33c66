"""The moving-node FEM's semi-discrete equations (``solvers.fem.moving_node`` derives them): the
constant banded matrices of xi-integrals, the O(n) banded assembly of the mass, damping and
stiffness and the load at a kinematic frame, the banded solve, and the frozen-joint matrices and
top frequency the stability verdict and the Floquet step count use."""

from __future__ import annotations

import functools

import numba
import numpy as np

from qrbench.solvers.jit import JIT
from qrbench.solvers.kinematics import (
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
)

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
        si = s if i % 2 else 1.0  # not 1 + (s - 1) di: at s = 1e-13 that kept 3 digits of s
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
def constrain(band, rhs, c):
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
    constrain(S, rhs, 0)
    constrain(S, rhs, 2 * n1)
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


def free_dofs(n1: int, n2: int) -> np.ndarray:
    """DOFs not held at zero (v at O and at the joint are)."""
    return np.setdiff1d(np.arange(2 * (n1 + n2 + 1)), [0, 2 * n1])
