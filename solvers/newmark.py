"""Newmark's average-acceleration step (beta = 1/4, gamma = 1/2), shared by the implicit
methods: predict, solve the method's own (M + dt/2 D + dt^2/4 K) a = f - D v~ - K d~, correct.
Unconditionally stable and energy-conserving for constant coefficients."""

from __future__ import annotations

import numba

from .jit import JIT


@numba.njit(**JIT)
def predict(d, v, acc, dt, dp, vp):
    """d~ = d + dt v + dt^2/4 a and v~ = v + dt/2 a, into dp and vp."""
    h2 = 0.25 * dt * dt
    h1 = 0.5 * dt
    for i in range(d.size):
        dp[i] = d[i] + dt * v[i] + h2 * acc[i]
        vp[i] = v[i] + h1 * acc[i]


@numba.njit(**JIT)
def correct(dp, vp, acc, dt, d, v):
    """d = d~ + dt^2/4 a and v = v~ + dt/2 a with the new acceleration a."""
    h2 = 0.25 * dt * dt
    h1 = 0.5 * dt
    for i in range(d.size):
        d[i] = dp[i] + h2 * acc[i]
        v[i] = vp[i] + h1 * acc[i]
