"""The convergence-order pattern shared by every method's tests (after scikit-fem): a class
per method with its expected rate as data, errors on a ladder of h, and a log-log fit."""

from __future__ import annotations

import numpy as np

from qrbench.core import overhang


def observed_order(hs, errs):
    return np.polyfit(np.log(hs), np.log(errs), 1)[0]


class FrozenJointOrder:
    """Lowest frequencies of the discrete operator with the joint frozen, against the
    closed-form overhanging beam; the fitted order of the error in h is asserted. A method
    gives its ladder of grid sizes and, per rung, (h, x1, the operator's frequencies)."""

    expected_order: float
    tolerance = 0.25
    modes = 3
    ladder: tuple[int, ...]

    def rung(self, mech, n):  # (h, x1, the lowest self.modes frequencies found)
        raise NotImplementedError

    def errors(self, mech):  # (h, max relative error over the modes) per rung
        hs, errs = [], []
        for n in self.ladder:
            h, x1, found = self.rung(mech, n)
            w = overhang.frequencies(mech, x1, self.modes)
            hs.append(h)
            errs.append(np.max(np.abs(found - w) / w))
        return hs, errs

    def test_order(self, S0):
        hs, errs = self.errors(S0)
        order = observed_order(hs, errs)
        print(f"{type(self).__name__}: observed order {order:.3f}, errors {errs}")
        assert abs(order - self.expected_order) < self.tolerance
