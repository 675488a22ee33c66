"""The skeleton every compiled time loop shares: the stop flag it polls, the divergence
rule it applies, and the recording of tip samples and snapshots. Each helper is compiled
into the loop that calls it (``inline="always"``), so the rule lives here once at no cost.

The contract the loops keep is ``Solver``'s (``solvers.base``). Here, in its terms: the
tip value after step j is the sample of step index j + 1 when that index is in
``sample_steps``, and the skeleton returns (steps done, diverged).
"""

from __future__ import annotations

from contextlib import contextmanager
from contextvars import ContextVar

import numba
import numpy as np

from qrbench.solvers.jit import JIT

# the compiled loops end early when their run's stop flag [0] is nonzero, looking every
# STOP_EVERY steps: how an interrupted run (Ctrl-C) stops within a moment and keeps what it
# computed; they also write the step they are at into [1], for the progress of a long run
STOP_EVERY = 1024
_RUN_STOP: ContextVar[np.ndarray | None] = ContextVar("qrbench_run_stop", default=None)
# the loops check every unknown against the divergence bound this often and at the last
# step, on the step count alone: checked at the sample steps, a run's verdict depended on
# how many samples it was asked for (fdm-variable-4 at 1.01 of its limit "completed" with 11
# and diverged with 101)
NODE_CHECK_EVERY = 64

INLINE = {**JIT, "inline": "always"}


def stop_flag() -> np.ndarray:
    """The stop flag of the run under way in this thread (``Solver``'s contract), which a
    time loop polls; outside a driver's interruptible run, a fresh flag nothing raises."""
    flag = _RUN_STOP.get()
    return flag if flag is not None else np.zeros(2, np.int64)


@contextmanager
def running(flag: np.ndarray):
    """``flag`` is the stop flag of the run made inside this block (in this thread)."""
    token = _RUN_STOP.set(flag)
    try:
        yield flag
    finally:
        _RUN_STOP.reset(token)


@numba.njit(**INLINE)
def stop_asked(j, stop):
    """Before step j: record the step for the progress display and say whether the run is
    asked to end (looked at every STOP_EVERY steps)."""
    if j % STOP_EVERY == 0:
        stop[1] = j
        return stop[0] != 0
    return False


@numba.njit(**INLINE)
def beyond(value, bound):
    """True for NaN, infinity or |value| > bound (the divergence rule of one value)."""
    return not (abs(value) <= bound)


@numba.njit(**INLINE)
def tip_diverged(tip, bound, peak):
    """The divergence rule on the tip value after a step; ``peak[0]`` is raised to |tip|."""
    if beyond(tip, bound):
        return True
    peak[0] = max(peak[0], abs(tip))
    return False


@numba.njit(**INLINE)
def node_check_due(done, n_steps):
    """Whether the unknowns are checked after ``done`` steps."""
    return done % NODE_CHECK_EVERY == 0 or done == n_steps


@numba.njit(**INLINE)
def any_beyond(values, start, stride, bound):
    """The divergence rule on ``values[start::stride]``."""
    for i in range(start, values.size, stride):
        if beyond(values[i], bound):
            return True
    return False


@numba.njit(**INLINE)
def record(index, steps, step, value, out):
    """Store ``value`` as the sample of step index ``step`` if it is the next one asked for
    (``steps[index]``); returns the index of the next sample."""
    if index < steps.size and steps[index] == step:
        out[index] = value
        return index + 1
    return index


@numba.njit(**INLINE)
def snapshot_due(index, steps, step):
    """Whether step index ``step`` is the next snapshot asked for (``steps[index]``)."""
    return index < steps.size and steps[index] == step
