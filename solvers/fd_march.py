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

from .base import NODE_CHECK_EVERY, STOP, STOP_EVERY, Raw
from .fd import X1, frame, frame_sc, kin_params, out_of_bounds
from .jit import JIT

RESYNC = 256


# not cached: numba's cache cannot key function-typed arguments across processes (its index
# then holds entries whose dispatchers are gone, and saving the next one fails)
@numba.njit(**{**JIT, "cache": False})
def march(
    step, snapshot, size, tip, ipar, kin, k, n_steps, sample_steps, snap_steps, v_bound,
    out_tip, out_x, out_v, peak, stop, three_level,
):  # fmt: skip
    """Run ``n_steps`` steps from rest at t = 0; returns (steps done, diverged). A nonzero
    ``stop[0]`` (``base.STOP``) ends the run early, seen every ``STOP_EVERY`` steps; ``peak[0]``
is raised to the largest |v(L)| of every step.

    ``step(v, vp, vn, ipar, kin, k, frame_j, frame_j1)`` writes level j+1 into vn from
    levels j (v) and j-1 (vp) (a one-step scheme, ``three_level`` False, may use vp as its
    scratch); ``snapshot(v, x1, ipar, kin, x_row, v_row)`` writes the nodes' physical
    positions and values; ``tip`` is the index of v(L)."""
    v, vp, vn = np.zeros(size), np.zeros(size), np.zeros(size)
    f0 = frame(0.0, kin)
    # the crank angle advances by a fixed rotation, re-anchored to sin/cos every RESYNC
    # steps, so rounding drifts by less than RESYNC ulps
    rot_s, rot_c = np.sin(kin[0] * k), np.cos(kin[0] * k)
    s_th, c_th = 0.0, 1.0
    s_i, p_i = 0, 0
    if sample_steps.size and sample_steps[0] == 0:
        out_tip[0] = 0.0
        s_i = 1
    for j in range(n_steps):
        if j % STOP_EVERY == 0:
            stop[1] = j
            if stop[0] != 0:
                return j, False
        if (j + 1) % RESYNC == 0:
            s_th, c_th = np.sin(kin[0] * (j + 1) * k), np.cos(kin[0] * (j + 1) * k)
        else:
            s_th, c_th = s_th * rot_c + c_th * rot_s, c_th * rot_c - s_th * rot_s
        f1 = frame_sc(s_th, c_th, kin)
        if p_i < snap_steps.size and snap_steps[p_i] == j:
            snapshot(v, f0[X1], ipar, kin, out_x[p_i], out_v[p_i])
            p_i += 1
        step(v, vp, vn, ipar, kin, k, f0, f1)
        if j == 0 and three_level:
            # from rest, v^1 = v^0 + k^2/2 v_tt(0): half the step taken with v^{-1} = v^0
            for q in range(size):
                vn[q] *= 0.5
        vp, v, vn = v, vn, vp
        f0 = f1
        if out_of_bounds(v[tip], v_bound):
            return j + 1, True
        peak[0] = max(peak[0], abs(v[tip]))
        if (j + 1) % NODE_CHECK_EVERY == 0 or j + 1 == n_steps:
            for q in range(size):
                if out_of_bounds(v[q], v_bound):
                    return j + 1, True
        if s_i < sample_steps.size and sample_steps[s_i] == j + 1:
            out_tip[s_i] = v[tip]
            s_i += 1
    if p_i < snap_steps.size and snap_steps[p_i] == n_steps:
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
