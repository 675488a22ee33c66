"""The calibration loop every timed run is paired with: the fixed grid's interior stencil
(eq. (21a) of docs/MODEL.md with the rotating-frame terms, no joint or tip), the loop of the
C yardstick (``benchmarks/suites/yardstick.c``), compiled by numba, a fixed amount of work.

A run's CPU time divided by the calibration's, the two timed in turn on the same worker, is
a time in units of this loop: rows timed on a fast and a slow machine (or the same machine
busy and quiet) become comparable, to the extent that the solver's loop and this one speed
up alike. ``QRBENCH_MACHINE_SLOWDOWN=k`` emulates a machine k times slower: every solve and
every calibration is done k times and their times summed (the harness's test of mixed
machines); ``QRBENCH_SLOWDOWN`` slows the solves alone (a regression of the code)."""

from __future__ import annotations

import os
import time

import numba
import numpy as np

from qrbench.solvers.jit import JIT

NODES = 36  # S0's fixed grid
STEPS = 20_000  # long enough to time, short enough to pair with every sample


@numba.njit(**JIT)
def _stencil_loop(nodes: int, steps: int, k: float) -> float:
    h = 1.0 / nodes
    c = 0.7e11 * 0.5208e-6 / 7.15 * k * k / h**4
    vm, v, vp = np.zeros(nodes + 5), np.zeros(nodes + 5), np.zeros(nodes + 5)
    for j in range(steps):
        th, big = 100.0 * j * k, 0.59997
        r = 0.01 * big
        x1 = np.sqrt(r * r + big * big + 2.0 * r * big * np.cos(th))
        pd = r * 100.0 * (big * np.cos(th) + r) / (x1 * x1)
        pdd = r * big * 1e4 * (r * r - big * big) * np.sin(th) / x1**4
        for i in range(2, nodes + 1):
            x = (i - 2) * h
            vp[i] = (2.0 * v[i] - vm[i] - k * k * x * pdd + k * k * v[i] * pd * pd
                     - c * (v[i + 2] - 4.0 * v[i + 1] + 6.0 * v[i] - 4.0 * v[i - 1]
                            + v[i - 2]))  # fmt: skip
        vm, v, vp = v, vp, vm
    return v[nodes // 2]


def machine_slowdown() -> int:
    """The emulated machine's slowness factor (QRBENCH_MACHINE_SLOWDOWN, default 1);
    ValueError, one line, for anything but a whole number >= 1."""
    text = os.environ.get("QRBENCH_MACHINE_SLOWDOWN", "1").strip() or "1"
    if not (text.isdigit() and int(text) >= 1):
        raise ValueError(f"QRBENCH_MACHINE_SLOWDOWN must be a whole factor >= 1, got {text!r}")
    return int(text)


def calibration_s() -> float:
    """CPU seconds of one calibration loop (times the emulated slowdown)."""
    spent = 0.0
    for _ in range(machine_slowdown()):
        c0 = time.process_time()
        _stencil_loop(NODES, STEPS, 5e-6)
        spent += time.process_time() - c0
    return spent


def warm() -> None:
    """Compile (or load) the loop outside any timing."""
    _stencil_loop(NODES, 2, 5e-6)
