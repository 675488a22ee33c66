"""The fourth-order variable grid's stencils: exact finite-difference weights from integer
offsets (Fornberg's recurrence in rationals), the central, one-sided, joint and tip
stencils ``solvers.fd.variable4`` builds its rows from, and the joint's closure from them
(``joint_ghosts``, compiled into the grid's step)."""

from __future__ import annotations

from fractions import Fraction

import numba
import numpy as np

from qrbench.solvers.jit import JIT


def weights(offsets, order: int) -> np.ndarray:
    """Exact weights of the ``order``-th derivative at 0 from the interpolant through the
    integer ``offsets`` (unit spacing): Fornberg's recurrence in rationals."""
    x = [Fraction(o) for o in offsets]
    c = [[Fraction(0)] * (order + 1) for _ in x]
    c[0][0] = Fraction(1)
    c1, c4 = Fraction(1), x[0]
    for i in range(1, len(x)):
        c2, c5, c4 = Fraction(1), c4, x[i]
        for j in range(i):
            c3 = x[i] - x[j]
            c2 *= c3
            if j == i - 1:
                for d in range(min(i, order), 0, -1):
                    c[i][d] = c1 * (d * c[i - 1][d - 1] - c5 * c[i - 1][d]) / c2
                c[i][0] = -c1 * c5 * c[i - 1][0] / c2
            for d in range(min(i, order), 0, -1):
                c[j][d] = (c4 * c[j][d] - d * c[j][d - 1]) / c3
            c[j][0] = c4 * c[j][0] / c3
        c1 = c2
    return np.array([float(row[order]) for row in c])


# stencils by their offsets from the row's node: C central; R one-sided within the nodes
# (the rows beside the joint and the tip), L its mirror (region 2's first row); the
# mirror of an odd derivative changes sign. v_zzzz is central everywhere (the ghosts reach
# it); v_zz and v_z of the convective terms stay within the nodes, since the rates have no
# ghosts.
D4C = weights(range(-3, 4), 4)


D2C, D2R = weights(range(-2, 3), 2), weights(range(-4, 2), 2)


D1C, D1R = weights(range(-2, 3), 1), weights(range(-3, 2), 1)


D2L, D1L = D2R[::-1].copy(), -D1R[::-1]


# the joint: derivatives 1..5 at region 1's node n from nodes n-5..n and ghosts n+1, n+2
# (row d - 1); region 2's at its node 0 are the mirror
JOINT = np.array([weights(range(-5, 3), d) for d in range(1, 6)])


# the tip: derivatives 2, 3 and 6 at node m from nodes m-5..m and ghosts m+1..m+3; the
# ghosts that make all three zero, and their response to a unit H^3 v'''(L)
TIP = np.array([weights(range(-5, 4), d) for d in (2, 3, 6)])


_TIP_INV = np.linalg.inv(TIP[:, 6:])


TIP_FREE = -_TIP_INV @ TIP[:, :6]  # (3, 6): ghosts from nodes m-5..m


TIP_SHEAR = _TIP_INV[:, 1].copy()


TIP_GAIN = float(D4C[4:] @ TIP_SHEAR)  # the tip row's D4 per unit H^3 v'''(L)


@numba.njit(**JIT)
def _solve4(ws):
    """ws[16:20] := A^-1 ws[16:20] for the 4 x 4 matrix A row-major in ws[:16]
    (overwritten): Gaussian elimination with partial pivoting, on the flat array (views
    and small arrays cost the step more than the arithmetic)."""
    for c in range(4):
        p = c
        for r in range(c + 1, 4):
            if abs(ws[4 * r + c]) > abs(ws[4 * p + c]):
                p = r
        if p != c:
            for q in range(c, 4):
                ws[4 * c + q], ws[4 * p + q] = ws[4 * p + q], ws[4 * c + q]
            ws[16 + c], ws[16 + p] = ws[16 + p], ws[16 + c]
        inv = 1.0 / ws[4 * c + c]
        for r in range(c + 1, 4):
            f = ws[4 * r + c] * inv
            for q in range(c + 1, 4):
                ws[4 * r + q] -= f * ws[4 * c + q]
            ws[16 + r] -= f * ws[16 + c]
    for c in range(3, -1, -1):
        for q in range(c + 1, 4):
            ws[16 + c] -= ws[4 * c + q] * ws[16 + q]
        ws[16 + c] /= ws[4 * c + c]


@numba.njit(**JIT)
def joint_ghosts(y, ws, o1, o2, n, rho, sigma):
    """u_{n+1}, u_{n+2} (region 1) and w_{-1}, w_{-2} (region 2) from the joint's
    conditions: v', v'' and v'''' continuous (13e, f and, as v = 0 there at every instant,
    v_tt and so v'''' of (12) from both sides agree), and the jump of v^(5) that (12)
    differentiated in x gives, EI [v^(5)] + rhoA x1_t^2 [v'''] = 0. In units of each side's
    spacing (rho = H1 / H2, sigma = rhoA x1_t^2 H1^2 / EI)."""
    # ws (30 entries): the matrix (16, row-major), the right side (4), and each region's
    # derivatives d = 1..5 from its nodes alone (5 + 5)
    for d in range(5):
        sign = -1.0 if d % 2 == 0 else 1.0  # (-1)^(d+1): the mirror of derivative d+1
        a1, a2 = 0.0, 0.0
        for q in range(6):
            a1 += JOINT[d, q] * y[o1 + n - 5 + q]
            a2 += JOINT[d, 5 - q] * y[o2 + q]
        ws[20 + d], ws[25 + d] = a1, sign * a2
    r = 0
    for d in (0, 1, 3):  # the continuous derivatives 1, 2 and 4
        rd = rho ** (d + 1)
        rs = rd * (-1.0 if d % 2 == 0 else 1.0)
        ws[4 * r], ws[4 * r + 1] = JOINT[d, 6], JOINT[d, 7]
        ws[4 * r + 2], ws[4 * r + 3] = -rs * JOINT[d, 6], -rs * JOINT[d, 7]
        ws[16 + r] = rd * ws[25 + d] - ws[20 + d]
        r += 1
    r5, r3 = rho**5, rho**3
    ws[12] = -(JOINT[4, 6] + sigma * JOINT[2, 6])
    ws[13] = -(JOINT[4, 7] + sigma * JOINT[2, 7])
    ws[14] = -(r5 * JOINT[4, 6] + sigma * r3 * JOINT[2, 6])
    ws[15] = -(r5 * JOINT[4, 7] + sigma * r3 * JOINT[2, 7])
    ws[19] = ws[24] - r5 * ws[29] + sigma * (ws[22] - r3 * ws[27])
    _solve4(ws)
    y[o1 + n + 1], y[o1 + n + 2] = ws[16], ws[17]
    y[o2 - 1], y[o2 - 2] = ws[18], ws[19]
