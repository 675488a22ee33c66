"""The convergence-order pattern shared by every method's tests (after scikit-fem): a class
per method with its expected rate as data, errors on a ladder of h, and a log-log fit."""

from __future__ import annotations

import functools

import numpy as np

from qrbench.solvers import overhang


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


class RunOrder:
    """A method's tip history against a converged reference run of another method, on a
    ladder of grids each run at ``step_fraction`` of its own largest stable step; the order
    fitted to the maximum errors in h (region 1's spacing) is asserted to reach
    ``min_order``. A subclass names the case (a fixture), the fields it changes, the
    solver and the ladder."""

    min_order: float
    case: str
    fields: dict
    solver: str
    ladder: tuple[str, ...]
    # time_order=2: a forward Newmark step, whose matrix damping only stiffens (the backward
    # substep of time_order=4 can make it singular where tau < 2 eta)
    reference = ("fem", "16,12", 1e-6, {"time_order": 2})
    revolutions = 1.0
    step_fraction = 0.9
    samples = 4001

    def errors(self, mech):  # (h, max relative error of v(L, t)) per rung
        from qrbench.registry import get
        from qrbench.solvers.planner import largest_dt
        from qrbench.solvers.signal import relative_errors

        T = self.revolutions * mech.period
        name, grid, dt, options = self.reference
        ref = get(name)(**options).solve(mech, grid, dt, T, samples=self.samples)
        s = get(self.solver)()
        hs, errs = [], []
        for spec in self.ladder:
            grid = s.parse_grid(spec)
            dt = self.step_fraction * largest_dt(s, mech, grid)
            sol = s.solve(mech, spec, dt, T, samples=self.samples)
            assert sol.completed, spec
            hs.append(1.0 / grid[0])
            errs.append(relative_errors(sol.t, sol.v_tip, ref.t, ref.v_tip)[0])
        return hs, errs

    def test_order(self, request):
        mech = request.getfixturevalue(self.case).with_(**self.fields)
        hs, errs = self.errors(mech)
        order = observed_order(hs, errs)
        print(f"{type(self).__name__}: observed order {order:.3f}, errors {errs}")
        assert order >= self.min_order


class LoadOrder:
    """Each load's convergence (docs/MODEL.md, section 10): a method's loads, and its tip,
    at LOAD_TIMES over half a revolution of S1 against a converged fem run, on a ladder of
    grids whose steps leave the spatial error dominant; the order fitted to each quantity's
    maximum error in h (region 1's spacing, or 1 / modes) is asserted to lie within
    ``orders[quantity]`` (low, high). A subclass names the solver, the ladder and its step
    (``dt``: a fraction of the grid's largest stable step, or a fixed count a half turn)."""

    solver: str
    ladder: tuple[str, ...]
    orders: dict[str, tuple[float, float]]
    steps: int | None = None  # steps a half revolution; None: 1/4 of the largest stable step
    reference = ("fem", "48,36", 40000)

    @staticmethod
    @functools.cache  # the reference, once for every method's class
    def run(mech, solver: str, grid: str, steps: int):
        """(tip values, loads) of a run of ``steps`` steps (rounded to a multiple of the
        count of load times) over half a revolution, at the load times."""
        from qrbench.registry import get

        t_end, count = 0.5 * mech.period, 50
        times = np.arange(1, count + 1) * (t_end / count)
        steps = count * max(1, round(steps / count))
        sol = get(solver)().solve(mech, grid, t_end / steps, t_end, t_eval=times, loads=times)
        assert sol.completed and sol.loads is not None, grid
        return sol.v_tip, sol.loads

    def errors(self, mech) -> tuple[list[float], dict[str, list[float]]]:
        from qrbench.registry import get
        from qrbench.solvers.planner import largest_dt

        v_ref, ref = self.run(mech, *self.reference)
        s = get(self.solver)()
        hs, errs = [], {name: [] for name in self.orders}
        for spec in self.ladder:
            grid = s.parse_grid(spec)
            steps = self.steps or round(0.5 * mech.period / (0.25 * largest_dt(s, mech, grid)))
            v_tip, loads = self.run(mech, self.solver, spec, steps)
            hs.append(1.0 / grid[0])
            for name in errs:
                mine, theirs = (v_tip, v_ref) if name == "v_tip" else \
                    (getattr(loads, name), getattr(ref, name))  # fmt: skip
                errs[name].append(float(np.max(np.abs(mine - theirs)) / np.max(np.abs(theirs))))
        return hs, errs

    def test_orders(self):
        from qrbench.cases import load_case

        hs, errs = self.errors(load_case("S1"))
        found = {name: observed_order(hs, e) for name, e in errs.items()}
        print(f"{type(self).__name__}: observed orders {found}, errors {errs}")
        for name, (low, high) in self.orders.items():
            assert low <= found[name] <= high, (name, found[name], errs[name])
