"""The convergence-order pattern shared by every method's tests (after scikit-fem): a class
per method with its expected rate as data, errors on a ladder of h, and a log-log fit."""

from __future__ import annotations

import numpy as np


def observed_order(hs, errs):
    return np.polyfit(np.log(hs), np.log(errs), 1)[0]


class FrozenJointOrder:
    """Lowest frequencies of the discrete operator with the joint frozen, against the
    closed-form overhanging beam; the fitted order of the error in h is asserted."""

    expected_order: float
    tolerance = 0.25
    modes = 3

    def errors(self, mech):  # (h, max relative error over the modes)
        raise NotImplementedError

    def test_order(self, S0):
        hs, errs = self.errors(S0)
        order = observed_order(hs, errs)
        print(f"{type(self).__name__}: observed order {order:.3f}, errors {errs}")
        assert abs(order - self.expected_order) < self.tolerance
