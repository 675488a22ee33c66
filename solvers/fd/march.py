"""The time loop the finite-difference grids share, compiled whole.

Each grid supplies a compiled ``step`` (one explicit central-difference step, eq. 21a and
its transformed or interpolated variants; for fdm-variable-4 one Runge-Kutta step) and a
``snapshot`` (its nodes in physical x);
``march_of`` compiles the loop ``_march`` for one such pair: it runs them from rest, samples
the tip, and stops at the first divergence. The pair is bound as the loop's globals, which
numba takes for compile-time constants, so the step is a direct call and the whole loop
loads from the disk cache. Passed as arguments instead, they would keep the loop out of the
cache: numba lowers a function-typed argument as the address of a Python object, which is
valid in one process only, and the loop would compile anew in each.

A process that compiles a loop runs it calling the functions it compiled on the way; one
that loads it calls the loop's own copies of them. Without fast-math (``solvers/jit.py``)
the copies compute the same bits, so the tip history does not depend on which process ran
it (``tests/test_fd_march.py``).
"""

from __future__ import annotations

import functools
import types

import numba
import numpy as np

from qrbench.solvers.base import Raw
from qrbench.solvers.jit import JIT
from qrbench.solvers.kinematics import K_THETA_DOT, X1, frame, frame_sc, kin_params
from qrbench.solvers.loop import (
    any_beyond,
    node_check_due,
    record,
    snapshot_due,
    stop_asked,
    stop_flag,
    tip_diverged,
)

RESYNC = 256


def _march(
    size, tip, ipar, kin, k, n_steps, sample_steps, snap_steps, v_bound, out_tip, out_x, out_v,
    peak, stop, three_level,
):  # fmt: skip
    """Run ``n_steps`` steps from rest at t = 0 to the contract of ``solvers.loop`` (the stop
    flag ``stop``, the divergence rule, samples and snapshots); returns (steps done,
    diverged), ``peak[0]`` raised to the largest |v(L)| of every step.

    ``step`` and ``snapshot`` are the globals ``march_of`` binds:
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
            snapshot(v, f0[X1], ipar, kin, out_x[p_i], out_v[p_i])  # noqa: F821 - bound
            p_i += 1
        step(v, vp, vn, ipar, kin, k, f0, f1)  # noqa: F821 - bound by march_of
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
        snapshot(v, f0[X1], ipar, kin, out_x[p_i], out_v[p_i])  # noqa: F821 - bound
    return n_steps, False


@functools.cache
def march_of(step, snapshot):
    """``_march`` compiled with ``step`` and ``snapshot`` (compiled functions) as its globals.
    Each copy is named after its pair: numba files a function's cache under its name, and
    the copies share their code, so one name would load one pair's machine code for all.
    Only pairs of this package are cached: the cache is dropped when this package's sources
    change (``solvers.jit``), not when a plug-in's step does, which would then run stale."""
    pair = [(f.py_func.__module__, f.__name__) for f in (step, snapshot)]
    name = "march__" + "__".join(f"{m.replace('.', '_')}_{n}" for m, n in pair)
    loop = types.FunctionType(_march.__code__,
                              {**_march.__globals__, "step": step, "snapshot": snapshot}, name)
    loop.__qualname__ = name
    ours = all(m.startswith(f"{__package__}.") for m, _ in pair)
    return numba.njit(**{**JIT, "cache": ours})(loop)


def run_march(step, snapshot, size, tip, n_nodes, ipar, mech, dt, n_steps, sample_steps, snap_steps,
              v_bound, three_level=True) -> Raw:  # fmt: skip
    """Allocate the outputs, run the pair's loop and wrap the result for ``Solver.solve``."""
    out_tip = np.full(sample_steps.size, np.nan)
    out_x = np.full((snap_steps.size, n_nodes), np.nan)
    out_v = np.full((snap_steps.size, n_nodes), np.nan)
    peak = np.zeros(1)
    done, diverged = march_of(step, snapshot)(
        size, tip, ipar, kin_params(mech), dt, n_steps, sample_steps, snap_steps, v_bound,
        out_tip, out_x, out_v, peak, stop_flag(), three_level,
    )  # fmt: skip
    return Raw(out_tip, done, diverged, out_x, out_v, float(peak[0]))
