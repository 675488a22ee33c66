"""galerkin: assumed modes that move with the joint (Beale and Scott's pinned-pinned
overhanging-beam modes, the paper's refs [2, 3]).

v(x, t) = sum_i q_i(t) Y_i(x; x1(t)), with Y_i the modes of the rod pinned at O and at x1
carrying at L the reference tip mass M_0 = m_BC + m_C (the tip's inertia at phi = 0; zero
for a free tip), normalized with it (int rhoA Y_i Y_j dx + M_0 y_i y_j = delta_ij,
int EI Y_i'' Y_j'' dx = omega_i^2 delta_ij). With a mass each mode carries the tip shear
EI Y_xxx(L) = -omega^2 M_0 Y(L), which the tip balance needs; free-tip modes (Y_xxx(L) = 0)
converged only as N^-2.3 on S1. The material velocity carries the modes' own rate,
v_t = Y q_t + x1_t Y_x1 q, so with T of eq. (4), U of eq. (9) and the tip's T_BC, T_C,
delta W, Lagrange's equations give

    M q_tt + D q_t + K q = f,
    M = I + (M_tip - M_0) y y^T,
    D = 2 x1_t G + y (2 M_tip x1_t y1 + C_tip y)^T,
    K = Omega^2 + x1_tt G + x1_t^2 (dG/dx1 - H) - phi_t^2 (I - M_0 y y^T)
        + y (M_tip (x1_tt y1 + x1_t^2 dy1/dx1) + C_tip x1_t y1 + K_tip y)^T,
    f = -phi_tt a - P_tip y,

with G_ij = int rhoA Y_i dY_j/dx1 (G + G^T = -M_0 (y y1^T + y1 y^T), since the modes stay
orthonormal; antisymmetric for a free tip), H_ij = int rhoA dY_i/dx1 dY_j/dx1,
a_i = int rhoA x Y_i, y = Y(L), y1 = dY(L)/dx1, and the tip coefficients of
``solvers.tip``. (The x1_t phi_t terms cancel: d a/d x1 equals the coefficient
int rhoA x dY/dx1 they carry.) Every x1-dependent quantity is tabulated once
per case over [H - r, H + r] and interpolated by cubic splines, whose derivatives give
dG/dx1 and dy1/dx1; dY/dx1 itself comes from central differences of the closed-form modes
at fixed x. Time integration: Newmark average acceleration, so the stiffness of the highest
retained mode costs accuracy, not stability.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from qrbench.solvers.base import PeriodicStepper, Raw, Solver, Verdict
from qrbench.solvers.galerkin.loads import modal_loads
from qrbench.solvers.galerkin.table import ModalTable, interpolate, offsets, quadrature
from qrbench.solvers.hints import Hints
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
    X1,
    X1_T,
    X1_TT,
    frame,
    frozen_frame,
    kin_params,
    kinematics,
)
from qrbench.solvers.loop import (
    any_beyond,
    node_check_due,
    record,
    snapshot_due,
    stop_asked,
    stop_flag,
    tip_diverged,
)
from qrbench.solvers.mechanism import Mechanism
from qrbench.solvers.newmark import correct, predict, substeps, verdict
from qrbench.solvers.overhang import modes
from qrbench.solvers.tip import reference_mass

FINITE = float(np.finfo(np.float64).max)  # |q| <= this: q is finite


@numba.njit(**JIT)
def _system(n, m0, damp, val, der, fr, h1, h2, qd, q, S, r):
    """S = M + h1 D + h2 K and r = f - D qd - K q at one frame, entry by entry (M, D, K and
    f of the module docstring, with the damping ``damp`` = (c / rhoA, eta); h1 = h/2,
    h2 = h^2/4 for a Newmark step h, 0 and 0 for the mass matrix and the equilibrium
    residual)."""
    cr, eta = damp
    x1_t, x1_tt, phi_t, phi_tt = fr[X1_T], fr[X1_TT], fr[PHI_T], fr[PHI_TT]
    Mt, Ct, Kt, Pt = fr[TIP_M], fr[TIP_C], fr[TIP_K], fr[TIP_P]
    oG, oy1, oOm, oH, oa, oy, oGam = offsets(n)
    damped = cr != 0.0 or eta != 0.0
    for i in range(n):
        yi = val[oy + i]
        ri = -phi_tt * val[oa + i] - Pt * yi
        for j in range(n):
            G = val[oG + i * n + j]
            dG = der[oG + i * n + j]
            H = val[oH + i * n + j]
            yj, y1j, dy1j = val[oy + j], val[oy1 + j], der[oy1 + j]
            m = (Mt - m0) * yi * yj
            d = 2.0 * x1_t * G + yi * (2.0 * Mt * x1_t * y1j + Ct * yj)
            k = (
                phi_t * phi_t * m0 * yi * yj
                + x1_tt * G
                + x1_t * x1_t * (dG - H)
                + yi * (Mt * (x1_tt * y1j + x1_t * x1_t * dy1j) + Ct * x1_t * y1j + Kt * yj)
            )
            if damped:  # external c v_t, and Kelvin-Voigt eta EI v_txx with the modes' rate
                d -= cr * m0 * yi * yj
                k += x1_t * (cr * G + eta * val[oGam + i * n + j])
                if i == j:
                    d += cr + eta * val[oOm + i]
            if i == j:
                m += 1.0
                k += val[oOm + i] - phi_t * phi_t
            S[i, j] = m + h1 * d + h2 * k
            ri -= d * qd[j] + k * q[j]
        r[i] = ri


@numba.njit(**JIT)
def lu_solve(A, b):
    """Solve A x = b for the small dense modal system by Gaussian elimination with partial
    pivoting: x into b, A overwritten, nothing allocated (a LAPACK call and its temporaries
    cost more than the arithmetic of a 16 x 16 system)."""
    n = b.size
    for k in range(n):
        p = k
        big = abs(A[k, k])
        for i in range(k + 1, n):
            if abs(A[i, k]) > big:
                big = abs(A[i, k])
                p = i
        if p != k:
            for j in range(k, n):
                A[k, j], A[p, j] = A[p, j], A[k, j]
            b[k], b[p] = b[p], b[k]
        inv = 1.0 / A[k, k]
        A[k, k] = inv  # kept for the back substitution: one division per row
        for i in range(k + 1, n):
            fac = A[i, k] * inv
            for j in range(k + 1, n):
                A[i, j] -= fac * A[k, j]
            b[i] -= fac * b[k]
    for i in range(n - 1, -1, -1):
        r = b[i]
        for j in range(i + 1, n):
            r -= A[i, j] * b[j]
        b[i] = r * A[i, i]


@numba.njit(**JIT)
def newmark(coef, lo, dx, n, m0, kin, dt, ends, n_steps, q, qd, sample_steps, out_tip,
            snap_steps, out_q, frozen_x1, v_bound, peak, stop):  # fmt: skip
    """Average-acceleration Newmark steps (``ends``: the substeps of ``solvers.newmark``)
    from the modal state (q, qd) at theta = 0, updated in place (``m0``: the modes'
    reference tip mass; the damping is read from ``kin``); tip samples at ``sample_steps``,
    modal states (q, q_t) at ``snap_steps``. ``frozen_x1`` > 0 freezes the joint there
    with every rate and the tip load zero (for frequency checks). The run diverges when
    |v(L)| exceeds ``v_bound`` or turns non-finite at a step, or any modal coordinate is
    non-finite at a node check (``solvers.loop``, whose contract the loop keeps); ``peak[0]``
    is raised to the largest |v(L)| of every step. Every work array is made once, before the
    loop. Returns (steps done, diverged)."""
    Q = coef.shape[2]
    val, der = np.zeros(Q), np.zeros(Q)
    S = np.zeros((n, n))
    acc, qp, qdp = np.zeros(n), np.zeros(n), np.zeros(n)
    oy, o_gamma = offsets(n)[5:]
    n_der = n * n + n  # G and y1
    damp = (kin[K_C] / kin[K_RHOA], kin[K_ETA])  # (c / rhoA, eta) as the modal equations use them
    n_val = Q if damp[0] != 0.0 or damp[1] != 0.0 else o_gamma  # Gamma only with damping

    def frame_at(t):
        if frozen_x1 > 0.0:
            return frozen_frame(frozen_x1)
        return frame(t, kin)

    fr = frame_at(0.0)
    interpolate(coef, lo, dx, fr[X1], n_val, n_der, val, der)
    _system(n, m0, damp, val, der, fr, 0.0, 0.0, qd, q, S, acc)
    lu_solve(S, acc)
    s_i = record(0, sample_steps, 0, np.dot(val[oy : oy + n], q), out_tip)
    p_i = 0
    if snapshot_due(0, snap_steps, 0):
        out_q[0, :n], out_q[0, n:] = q, qd
        p_i = 1
    for j in range(n_steps):
        if stop_asked(j, stop):
            return j, False
        prev = 0.0
        for end in ends:
            h = (end - prev) * dt
            prev = end
            fr = frame_at((j + end) * dt)
            interpolate(coef, lo, dx, fr[X1], n_val, n_der, val, der)
            predict(q, qd, acc, h, qp, qdp)
            _system(n, m0, damp, val, der, fr, 0.5 * h, 0.25 * h * h, qdp, qp, S, acc)
            lu_solve(S, acc)
            correct(qp, qdp, acc, h, q, qd)
        tip = 0.0
        for i in range(n):
            tip += val[oy + i] * q[i]
        if tip_diverged(tip, v_bound, peak):
            return j + 1, True
        # modal coordinates are no deflections: the rule holds them to finite values only
        if node_check_due(j + 1, n_steps) and any_beyond(q, 0, 1, FINITE):
            return j + 1, True
        s_i = record(s_i, sample_steps, j + 1, tip, out_tip)
        if snapshot_due(p_i, snap_steps, j + 1):
            out_q[p_i, :n], out_q[p_i, n:] = q, qd
            p_i += 1
    return n_steps, False


class ModalGalerkin(Solver, PeriodicStepper):
    """Time-dependent overhanging-beam modes; grid spec ``N`` (number of modes)."""

    name = "galerkin"
    grid_fields = ("modes",)
    grid_help = "'N' (number of modes, e.g. '6')"
    min_grid = (1,)
    plan_bound = 12
    snapshot_points = 101
    options = {"time_order": 2}
    models_damping = ("eta", "c")
    # the Newmark step's order in time; the modal truncation has no fixed order in the
    # mode count, so the estimate observes it
    hints = Hints(search_options={"time_order": (2, 4)}, step_cost=(4.5e-8, 5.5e-8),
                  step_cost_options={("time_order", 4): (2.6e-7, 2.1e-7)},
                  error_orders=lambda opts: (float(opts["time_order"]), None))

    def __init__(self, **options) -> None:
        super().__init__(**options)
        self.ends = substeps(self.opts["time_order"])
        self._tables: dict[tuple, ModalTable] = {}

    def table(self, mech: Mechanism, count: int) -> ModalTable:
        # the modes depend on the rod, the joint's range and the tip's inertia, not on the
        # crank speed
        key = (mech.L, mech.H, mech.r, mech.EI, mech.rhoA, reference_mass(mech), count)
        if key not in self._tables:
            self._tables[key] = ModalTable(mech, count)
        return self._tables[key]

    def setup(self, mech: Mechanism, grid) -> None:
        self.table(mech, grid[0])

    def size(self, grid) -> int:
        return grid[0]  # modal coordinates

    def stability(self, mech: Mechanism, grid, dt: float) -> Verdict:
        """``newmark.verdict`` with the top retained mode."""
        return verdict(mech, self.highest_frequency(mech, grid), dt, self.opts["time_order"])

    def highest_frequency(self, mech: Mechanism, grid) -> float:
        """The top retained mode's largest frequency over the joint's travel [rad/s]."""
        n = grid[0]
        return math.sqrt(self.table(mech, n).flat[:, offsets(n)[2] + n - 1].max())

    def advance(self, mech: Mechanism, grid, dt: float, n_steps: int, state: np.ndarray,
                sample_steps: np.ndarray | None = None, frozen_x1: float = 0.0):  # fmt: skip
        """From the modal state (q, q_t) at theta = 0, n_steps steps on: (state, tip samples,
        diverged). The map is affine in the state, which ``solvers.floquet`` relies on;
        ``frozen_x1`` > 0 freezes the joint there (every rate zero)."""
        (n,) = self.parse_grid(grid)
        tab = self.table(mech, n)
        q, qd = state[:n].copy(), state[n:].copy()
        steps = np.zeros(0, np.int64) if sample_steps is None else sample_steps
        tip = np.full(steps.size, np.nan)
        done, diverged = newmark(tab.coef, tab.lo, tab.dx, n, tab.tip_mass, kin_params(mech),
                                 dt, self.ends, n_steps, q, qd, steps, tip,
                                 np.zeros(0, np.int64),
                                 np.zeros((0, 2 * n)), frozen_x1, self.divergence_bound(mech),
                                 np.zeros(1), stop_flag())  # fmt: skip
        return np.r_[q, qd], tip, diverged

    def state_size(self, grid) -> int:
        return 2 * self.parse_grid(grid)[0]

    def integrate(self, mech, grid, dt, n_steps, sample_steps, snap_steps, v_bound) -> Raw:
        (n,) = grid
        tab = self.table(mech, n)
        out_tip = np.full(sample_steps.size, np.nan)
        out_q = np.full((snap_steps.size, 2 * n), np.nan)  # unreached snapshots stay NaN
        peak = np.zeros(1)
        done, diverged = newmark(tab.coef, tab.lo, tab.dx, n, tab.tip_mass, kin_params(mech),
                                 dt, self.ends, n_steps, np.zeros(n),
                                 np.zeros(n), sample_steps, out_tip,
                                 snap_steps, out_q, 0.0, v_bound, peak, stop_flag())  # fmt: skip
        return Raw(out_tip, done, diverged, peak=float(peak[0]), snap_state=out_q)

    def profiles(self, mech, grid, dt, snap_steps, raw):
        """v = sum q_k Y_k(x; x1) at each snapshot, with the modes of that snapshot's x1 (a
        root search each: outside the timed solve, which a hundred snapshots would
        otherwise outweigh many times)."""
        (n,) = grid
        tip_mass = self.table(mech, n).tip_mass
        x = np.linspace(0.0, mech.L, self.snapshot_points)
        out_v = np.full((snap_steps.size, x.size), np.nan)
        x1s = kinematics(mech, snap_steps * dt).x1
        for p in range(snap_steps.size):
            if snap_steps[p] <= raw.steps_done:
                xq, wq = quadrature(mech, x1s[p])
                _, Y = modes(mech, x1s[p], n, np.r_[xq, x], np.r_[wq, np.zeros(x.size)],
                             tip_mass)  # fmt: skip
                out_v[p] = raw.snap_state[p, :n] @ Y[:, xq.size :]
        return np.tile(x, (snap_steps.size, 1)), out_v

    def loads(self, mech, grid, dt, snap_steps, raw):
        """The moments as modal sums and the forces from the rod's balances at each
        snapshot (``galerkin.loads``), with the modes of that snapshot's x1."""
        (n,) = grid
        tab, t = self.table(mech, n), snap_steps * dt
        q_tt = np.array([accelerations(tab, mech, t[p], state[:n], state[n:])
                         for p, state in enumerate(raw.snap_state)]).reshape(t.size, n)
        return modal_loads(mech, n, tab.tip_mass, t, raw.snap_state, q_tt,
                           self.snapshot_points)  # fmt: skip


def accelerations(tab: ModalTable, mech: Mechanism, t: float, q: np.ndarray,
                  q_t: np.ndarray) -> np.ndarray:  # fmt: skip
    """q_tt at t [s] from the modal state (q, q_t) and the modal equations."""
    n = tab.count
    fr = frame(t, kin_params(mech))
    val, der = np.zeros(tab.coef.shape[2]), np.zeros(tab.coef.shape[2])
    interpolate(tab.coef, tab.lo, tab.dx, fr[X1], val.size, n * n + n, val, der)
    S, q_tt = np.zeros((n, n)), np.zeros(n)
    _system(n, tab.tip_mass, (mech.c / mech.rhoA, mech.eta), val, der, fr, 0.0, 0.0, q_t, q, S,
            q_tt)  # fmt: skip
    lu_solve(S, q_tt)
    return q_tt
