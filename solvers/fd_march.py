"""The time loop the finite-difference grids share, compiled whole.

Each grid supplies a compiled ``step`` (one explicit central-difference step, eq. 21a and
its transformed or interpolated variants; for fdm-variable-4 one Runge-Kutta step) and a
``snapshot`` (its nodes in physical x);
``march`` takes both as arguments, runs them from rest, samples the tip, and stops at the
first divergence. Numba specializes ``march`` on the functions it is given, so the step is a
direct call; its disk cache cannot key function-typed arguments, so ``march`` itself compiles
once per process (about 1 s), while everything it calls loads from the cache.
"""

from __future__ import annotations

import numba
import numpy as np

from .base import Raw
from .jit import JIT
from .kinematics import K_THETA_DOT, X1, frame, frame_sc, kin_params
from .loop import (
    STOP,
    any_beyond,
    node_check_due,
    record,
    snapshot_due,
    stop_asked,
    tip_diverged,
)

RESYNC = 256


# not cached: numba's cache cannot key function-typed arguments across processes (its index
# then holds entries whose dispatchers are gone, and saving the next one fails)
@numba.njit(**{**JIT, "cache": False})
def march(
    step, snapshot, size, tip, ipar, kin, k, n_steps, sample_steps, snap_steps, v_bound,
    out_tip, out_x, out_v, peak, stop, three_level,
):  # fmt: skip
    """Run ``n_steps`` steps from rest at t = 0 to the contract of ``solvers.loop`` (the stop
    flag ``stop``, the divergence rule, samples and snapshots); returns (steps done,
    diverged), ``peak[0]`` raised to the largest |v(L)| of every step.

    ``step(v, vp, vn, ipar, kin, k, frame_j, frame_j1)`` writes level j+1 into vn from
    levels j (v) and j-1 (vp) (a one-step scheme, ``three_level`` False, may use vp as its
    scratch); ``snapshot(v, x1, ipar, kin, x_row, v_row)`` writes the nodes' physical
    positions and values; ``tip`` is the index of v(L)."""
    v, vp, vn = np.zeros(size), np.zeros(size), np.zeros(size)
    f0 = frame(0.0, kin)
    # the crank angle advances by a fixed rotation, re-anchored to sin/cos every RESYNC
    # steps, so rounding drifts by less than RESYNC ulps
    rot_s, rot_c = np.sin(kin[K_THETA_DOT] * k), np.cos(kin[K_THETA_DOT] * k)
    s_th, c_th = 0.0, 1.0
    s_i, p_i = record(0, sample_steps, 0, 0.0, out_tip), 0
    for j in range(n_steps):
        if stop_asked(j, stop):
            return j, False
        if (j + 1) % RESYNC == 0:
            theta = kin[K_THETA_DOT] * (j + 1) * k
            s_th, c_th = np.sin(theta), np.cos(theta)
        else:
            s_th, c_th = s_th * rot_c + c_th * rot_s, c_th * rot_c - s_th * rot_s
        f1 = frame_sc(s_th, c_th, kin)
        if snapshot_due(p_i, snap_steps, j):
            snapshot(v, f0[X1], ipar, kin, out_x[p_i], out_v[p_i])
            p_i += 1
        step(v, vp, vn, ipar, kin, k, f0, f1)
        if j == 0 and three_level:
            # from rest, v^1 = v^0 + k^2/2 v_tt(0): half the step taken with v^{-1} = v^0
            for q in range(size):
                vn[q] *= 0.5
        vp, v, vn = v, vn, vp
        f0 = f1
        if tip_diverged(v[tip], v_bound, peak):
            return j + 1, True
        if node_check_due(j + 1, n_steps) and any_beyond(v, 0, 1, v_bound):
            return j + 1, True
        s_i = record(s_i, sample_steps, j + 1, v[tip], out_tip)
    if snapshot_due(p_i, snap_steps, n_steps):
        snapshot(v, f0[X1], ipar, kin, out_x[p_i], out_v[p_i])
    return n_steps, False


def run_march(step, snapshot, size, tip, n_nodes, ipar, mech, dt, n_steps, sample_steps, snap_steps,
              v_bound, three_level=True) -> Raw:  # fmt: skip
    """Allocate the outputs, run ``march`` and wrap the result for ``Solver.solve``."""
    out_tip = np.full(sample_steps.size, np.nan)
    out_x = np.full((snap_steps.size, n_nodes), np.nan)
    out_v = np.full((snap_steps.size, n_nodes), np.nan)
    peak = np.zeros(1)
    done, diverged = march(
        step, snapshot, size, tip, ipar, kin_params(mech), dt, n_steps, sample_steps, snap_steps,
        v_bound, out_tip, out_x, out_v, peak, STOP, three_level,
    )  # fmt: skip
    return Raw(out_tip, out_x, out_v, done, diverged, float(peak[0]))
