"""The implicit methods' time integrators (``solvers.newmark``): average acceleration
(time_order 2) and its five-substep symmetric composition (time_order 4), for galerkin and
fem alike.

Frozen joint: the exact solution of M q'' + K q = 0 from the method's own M and K, the
energy, and the Floquet multipliers against the closed-form rotation of each substep.
Moving joint: the observed order against a fine run of the same grid. Orders are fitted
with the pattern of ``tests/orders.py``; the step ladders keep omega dt below about 0.3 for
every mode the initial state or the crank excites, where the asymptotic order shows."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sl
from orders import observed_order

from qrbench.registry import get
from qrbench.solvers import floquet, newmark
from qrbench.solvers.base import SolverError
from qrbench.solvers.fem import frozen as fem_frozen
from qrbench.solvers.fem import moving_node as fem

ORDERS = (2, 4)


def frozen_system(name, mech, grid, x1):
    """M and K of the frozen semi-discrete system over the state's coordinates."""
    if name == "fem":
        return fem_frozen.frozen_matrices(mech, fem.MovingNodeFEM.parse_grid(grid), x1)
    (n,) = get("galerkin").parse_grid(grid)
    table = get("galerkin")().table(mech, n)
    return np.eye(n), np.diag(table.at(x1)["Omega2"])


def two_mode_state(M, K):
    """Unit amplitude of the two lowest modes, at rest; with the modes and frequencies."""
    w2, V = sl.eigh(K, M)
    q0 = 1e-4 * (V[:, 0] / np.abs(V[:, 0]).max() + V[:, 1] / np.abs(V[:, 1]).max())
    return q0, V, np.sqrt(w2)


class TemporalOrder:
    """Frozen joint: error of the state at T against the exact modal solution."""

    solver: str
    grid: str
    dts = (1e-4, 5e-5, 2.5e-5, 1.25e-5)
    T = 0.02
    tolerance = 0.3

    @pytest.mark.parametrize("time_order", ORDERS)
    def test_frozen_order(self, S0, time_order):
        M, K = frozen_system(self.solver, S0, self.grid, S0.H)
        q0, V, w = two_mode_state(M, K)
        exact = V @ (np.cos(w * self.T) * (V.T @ M @ q0))
        s = get(self.solver)(time_order=time_order)
        errs = []
        for dt in self.dts:
            state, _, _ = s.advance(S0, self.grid, dt, round(self.T / dt),
                                    np.r_[q0, np.zeros_like(q0)], frozen_x1=S0.H)  # fmt: skip
            errs.append(np.abs(state[: q0.size] - exact).max() / np.abs(exact).max())
        order = observed_order(self.dts, errs)
        print(f"{self.solver} time_order {time_order}: frozen order {order:.2f}, {errs}")
        assert abs(order - time_order) < self.tolerance

    @pytest.mark.parametrize("time_order", ORDERS)
    def test_moving_joint_order(self, S0, time_order):
        s = get(self.solver)(time_order=time_order)
        ref = get(self.solver)(time_order=4).solve(S0, self.grid, self.moving_dts[-1] / 8,
                                                   S0.period, sample_dt=5e-4)  # fmt: skip
        errs = []
        for dt in self.moving_dts:
            sol = s.solve(S0, self.grid, dt, S0.period, sample_dt=5e-4)
            errs.append(np.abs(sol.v_tip - ref.v_tip).max() / np.abs(ref.v_tip).max())
        order = observed_order(self.moving_dts, errs)
        print(f"{self.solver} time_order {time_order}: moving-joint order {order:.2f}, {errs}")
        assert abs(order - time_order) < self.tolerance

    @pytest.mark.parametrize("time_order", ORDERS)
    def test_energy_is_conserved_with_the_joint_frozen(self, S0, time_order):
        M, K = frozen_system(self.solver, S0, self.grid, S0.H)
        q0, _, _ = two_mode_state(M, K)
        s = get(self.solver)(time_order=time_order)
        state, _, diverged = s.advance(S0, self.grid, 1e-5, 100_000,
                                       np.r_[q0, np.zeros_like(q0)], frozen_x1=S0.H)  # fmt: skip
        q, qd = state[: q0.size], state[q0.size :]
        e0 = 0.5 * q0 @ K @ q0
        drift = abs((0.5 * qd @ M @ qd + 0.5 * q @ K @ q) / e0 - 1.0)
        print(f"{self.solver} time_order {time_order}: energy drift over 1e5 steps {drift:.1e}")
        assert not diverged and drift < 1e-10

    @pytest.mark.parametrize("time_order", ORDERS)
    def test_frozen_multipliers_are_the_discrete_rotations(self, S0, time_order):
        """Each mode turns by sum 2 arctan(omega h / 2) over the substeps of every step."""
        steps = 400
        s = get(self.solver)(time_order=time_order)
        pm = floquet.period_map(s, S0, self.grid, steps, frozen_x1=S0.H)
        _, _, w = two_mode_state(*frozen_system(self.solver, S0, self.grid, S0.H))
        assert np.allclose(np.abs(pm.multipliers), 1.0, atol=1e-9)  # conservative
        angles = np.sort(np.abs(np.angle(pm.multipliers)))[::2]  # one of each conjugate pair
        turn = steps * newmark.rotation(w, pm.dt, time_order)
        np.testing.assert_allclose(angles, np.sort(np.abs(np.angle(np.exp(1j * turn)))),
                                   atol=1e-7)  # fmt: skip


class TestGalerkin(TemporalOrder):
    solver, grid = "galerkin", "2"  # omega_2 = 2630 rad/s
    moving_dts = (1e-4, 5e-5, 2.5e-5, 1.25e-5)


class TestFEM(TemporalOrder):
    solver, grid = "fem", "1,1"  # omega_2 = 3136, omega_max = 19844 rad/s
    dts = (5e-5, 2.5e-5, 1.25e-5, 6.25e-6)
    moving_dts = (2e-5, 1e-5, 5e-6, 2.5e-6)


@pytest.mark.parametrize("name", ["galerkin", "fem"])
def test_only_orders_2_and_4(name):
    with pytest.raises(SolverError, match="time_order: must be 2 or 4"):
        get(name)(time_order=3)


def test_the_composition_is_symmetric_and_fourth_order():
    """s, s, 1 - 4 s, s, s with 4 s^3 + (1 - 4 s)^3 = 0 (Suzuki): the order-3 error cancels."""
    s = newmark.SUZUKI
    assert 4 * s**3 + (1 - 4 * s) ** 3 == pytest.approx(0.0, abs=1e-15)
    ends = newmark.substeps(4)
    lengths = np.diff(np.r_[0.0, ends])
    np.testing.assert_allclose(lengths, lengths[::-1], atol=1e-15)  # symmetric
    assert ends[-1] == 1.0 and lengths[2] < 0.0



def test_the_damped_composition_is_predicted_stable_where_its_backward_substep_is_definite(S0):
    """With Kelvin-Voigt damping the middle substep h = (1 - 4 s) dt < 0 of time_order=4
    has the Newmark matrix M + h/2 D + h^2/4 K of the method's own frozen M, D, K: the
    verdict says unstable where that matrix is indefinite (a gap of steps, stable steps on
    both sides), runs there blow up, and runs either side of it, or at time_order=2, do
    not. (On this case a run once reached 67 % of L flagged as predicted stable.)"""
    from qrbench.solvers.kinematics import frozen_frame, kin_params
    from qrbench.solvers.tip import reference_mass

    mech, grid = S0.with_(m_BC=8.58, eta=3.8e-5), "16,12"
    s4, s2 = get("fem")(time_order=4), get("fem")(time_order=2)
    g = fem.MovingNodeFEM.parse_grid(grid)
    M, D, K = fem_frozen.matrices(g, kin_params(mech),
                                  frozen_frame(mech.H, reference_mass(mech)))  # fmt: skip
    Mi = np.linalg.inv(sl.cholesky(M, lower=True))

    def definite(dt):
        h = (1.0 - 4.0 * newmark.SUZUKI) * dt
        A = Mi @ (M + h / 2 * D + h * h / 4 * K) @ Mi.T
        return np.linalg.eigvalsh((A + A.T) / 2).min() > 0.0

    gap = [4.9e-6, 4.95e-6, 4.99e-6, 5e-6]
    beside = [3e-9, 1.5e-4, 2.5e-4]
    for dt in gap + beside + [5e-8, 1e-6, 9e-5]:
        assert s4.stability(mech, g, dt).stable == definite(dt), dt
    assert not any(s4.stability(mech, g, dt).stable for dt in gap)
    assert "time_order=2" in s4.stability(mech, g, 5e-6).violated[0]
    assert s2.stability(mech, g, 5e-6).stable
    assert s4.stability(S0, g, 5e-6).stable  # undamped: no condition

    T = mech.period
    statuses = [s4.solve(mech, grid, dt, T, samples=200).status for dt in gap]
    assert "diverged" in statuses, statuses
    assert s2.solve(mech, grid, 5e-6, T, samples=200).completed
    for dt in beside[1:]:
        assert s4.solve(mech, grid, dt, T, samples=200).completed, dt


@pytest.mark.parametrize("name", ["fdm-fixed", "fem", "galerkin"])
def test_a_raised_stop_flag_ends_its_own_run_and_no_other(S0, name):
    """The stop flag was one array for the whole process: a Ctrl-C of one run stopped every
    run of the process. Each run polls its own (``loop.stop_flag``): two runs in two
    threads, one with its flag raised, which stops at its first look, the other whole."""
    import threading

    from qrbench.solvers.loop import STOP_EVERY, running

    solver = get(name)()
    grid = {"fdm-fixed": "24", "fem": "3,3", "galerkin": "3"}[name]
    dt = 0.5 * solver.stability(S0, solver.parse_grid(grid), 1e-4).dt_max
    dt = min(dt, S0.period / 400)
    n = 4 * STOP_EVERY
    args = (S0, solver.parse_grid(grid), dt, n, np.arange(0, n + 1, 64), np.zeros(0, np.int64),
            S0.L)
    solver.solve(S0, grid, dt, dt * 8)  # compiled before the two runs
    raw = {}

    def run(key, raised):
        flag = np.array([1 if raised else 0, 0], np.int64)
        with running(flag):
            raw[key] = solver.integrate(*args)

    threads = [threading.Thread(target=run, args=(k, k == "stopped")) for k in ("stopped", "whole")]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert raw["whole"].steps_done == n and not raw["whole"].diverged
    assert raw["stopped"].steps_done < n and not raw["stopped"].diverged
