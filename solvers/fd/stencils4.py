"""The fourth-order variable grid's stencils: exact finite-difference weights from integer
offsets (Fornberg's recurrence in rationals), and the central, one-sided, joint and tip
stencils ``solvers.fd.variable4`` builds its rows from."""

from __future__ import annotations

from fractions import Fraction

import numpy as np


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
