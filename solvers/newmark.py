"""Newmark's average-acceleration step (beta = 1/4, gamma = 1/2), shared by the implicit
methods: predict, solve the method's own (M + h/2 D + h^2/4 K) a = f - D v~ - K d~, correct.
Unconditionally stable and energy-conserving for constant coefficients.

The step is the trapezoidal rule on (d, v) with the acceleration from equilibrium at both
ends, a symmetric one-step method of order 2 (``time_order=2``). A symmetric composition of
it is of order 4 (``time_order=4``): Suzuki's five substeps s, s, 1 - 4 s, s, s of the step
with s = 1 / (4 - 4^(1/3)) (Phys. Lett. A 146 (1990) 319), where 4 s^3 + (1 - 4 s)^3 = 0
cancels the third-order error. Each substep is the same average-acceleration step, so the
composition keeps its properties with frozen coefficients (every substep is a Cayley
transform: undamped modes keep |multiplier| = 1 whatever the substep's sign, and the energy
is conserved), and the map over a step stays affine in the state, which ``solvers.floquet``
and shooting rely on. A frozen mode of frequency omega turns by 2 arctan(omega h / 2) per
substep of length h.

Why five substeps and not Yoshida's three (g, 1 - 2 g, g, g = 1 / (2 - 2^(1/3))): per unit
of work Suzuki's phase error is about 9 times smaller (error constants 9.2e-4 against
0.063 per step in (omega h)^5, at 5/3 the work), the triple jump being no better than three
plain substeps once omega h > 0.35; the cost frontier (``qrbench bench``) found the five
substeps cheaper at the same error.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from qrbench.solvers.jit import JIT
from qrbench.solvers.mechanism import Mechanism
from qrbench.solvers.results import SolverError, Verdict

SUZUKI = 1.0 / (4.0 - 4.0 ** (1.0 / 3.0))  # s of the composition; the middle 1 - 4 s < 0


def substeps(time_order: int) -> np.ndarray:
    """Ends of one step's substeps as fractions of the step: (1,) for order 2, the partial
    sums of (s, s, 1 - 4 s, s, s) for order 4 (the last exactly 1, so steps end on the
    sample times)."""
    if time_order == 2:
        return np.array([1.0])
    if time_order == 4:
        ends = np.cumsum([SUZUKI, SUZUKI, 1.0 - 4.0 * SUZUKI, SUZUKI, SUZUKI])
        ends[-1] = 1.0
        return ends
    raise SolverError(f"time_order: must be 2 or 4, got {time_order!r}")


def rotation(omega: np.ndarray, dt: float, time_order: int) -> np.ndarray:
    """The angle [rad] a frozen undamped mode of frequency omega [rad/s] turns over one step
    dt [s]: the sum of 2 arctan(omega h / 2) over the substeps h."""
    ends = substeps(time_order)
    lengths = np.diff(np.r_[0.0, ends]) * dt
    return np.sum([2.0 * np.arctan(np.asarray(omega) * h / 2.0) for h in lengths], axis=0)


def backward_substep(mech: Mechanism, w_max: float, dt: float, time_order: int):
    """The fourth-order composition's stability condition with damping: (criteria,
    violated lines), both empty for time_order=2 or an undamped rod.

    The middle substep h = (1 - 4 s) dt is negative, and with damping its matrix
    M + h/2 D + h^2/4 K is no longer definite: for a mode of lam = omega^2 with
    D = c / rhoA + eta lam it is f(lam) = 1 - |h| (c / rhoA + eta lam) / 2 + h^2 lam / 4,
    linear in lam, so every mode's is positive iff f(0) and f(w_max^2) are. Where f
    changes sign over the spectrum some mode's substep matrix is near singular; the exact
    composition would still be bounded, but with the joint moving the near-cancelling
    substeps amplify its rounding and the run can blow up at any step (docs/MODEL.md,
    section 5). ``backward_definite`` is the smaller of the two values; stable iff > 0."""
    if time_order != 4 or not mech.damped:
        return {}, []
    q = (4.0 * SUZUKI - 1.0) * dt  # |h|
    lam, c_m = w_max * w_max, mech.c / mech.rhoA
    f_min = min(1.0 - q * c_m / 2.0, 1.0 - q * (c_m + mech.eta * lam) / 2.0 + q * q * lam / 4.0)
    criteria = {"backward_definite": f_min}
    if f_min > 0.0:
        return criteria, []
    # f(w_max^2) < 0 for |h| in (b - r, b + r) / (lam / 2), b = (c_m + eta lam) / 2,
    # r = sqrt(b^2 - lam); f(0) < 0 for |h| > 2 / c_m
    b = (c_m + mech.eta * lam) / 2.0
    scale = 1.0 / (4.0 * SUZUKI - 1.0)  # |h| -> dt
    top = 2.0 / c_m * scale if c_m > 0.0 else math.inf
    lo, hi = top, math.inf  # b^2 <= lam: f(w_max^2) > 0 at every step
    if b * b > lam:
        r = math.sqrt(b * b - lam)
        lo, hi = min((b - r) / (lam / 2.0) * scale, top), (b + r) / (lam / 2.0) * scale
    where = f"dt < {lo:.4g} s"
    if hi < top:
        where += f" or dt > {hi:.4g} s" if top == math.inf else f" or {hi:.4g} s < dt < {top:.4g} s"
    return criteria, [f"backward_definite = {f_min:.4g} <= 0: time_order=4's backward substep "
                      f"(h = {1.0 - 4.0 * SUZUKI:.3f} dt) has an indefinite Newmark matrix "
                      f"with damping at omega_max = {w_max:.4g} rad/s; stable for {where}, or "
                      f"with time_order=2 (docs/MODEL.md section 5)"]  # fmt: skip



def verdict(mech: Mechanism, w_max: float, dt: float, time_order: int) -> Verdict:
    """The implicit methods' verdict: average acceleration is unconditionally stable for
    frozen coefficients, so dt is an accuracy choice (``omega_max_dt`` says how coarsely
    the highest mode, w_max [rad/s], is resolved), but for the damped fourth-order
    composition's ``backward_substep``. dt_max stays inf: every large enough step is
    stable again."""
    criteria, violated = backward_substep(mech, w_max, dt, time_order)
    return Verdict(stable=not violated, criteria={"omega_max_dt": w_max * dt, **criteria},
                   violated=tuple(violated), dt_max=math.inf)  # fmt: skip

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
