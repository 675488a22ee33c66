"""The loads (docs/MODEL.md, section 10) against what can be known without the methods:
the static overhanging beam derived here with sympy, where the crank turns so slowly that
the rod follows it quasi-statically, and the methods against each other on a damped case;
a method without the hook reports none, never zeros."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
import sympy as sp

from qrbench import run
from qrbench.cases import load_case
from qrbench.cli.run import LOADS_TRACE
from qrbench.solvers.fem.moving_node import MovingNodeFEM
from qrbench.solvers.galerkin.modal import ModalGalerkin
from qrbench.solvers.kinematics import TIP_P, frame, kin_params, kinematics
from qrbench.solvers.loads import NOT_REPORTED
from qrbench.solvers.overhang import first_frequency, loss_factor_eta

NAMES = ("M_J", "R_J", "R_O", "F_B")


@pytest.fixture(scope="module")
def static_loads():
    """(M_J, R_J, R_O, F_B) of the rod at rest with the joint at x1 under the inertial load
    -rhoA x phi_tt and the tip load P (EI v'''(L) = P, the static part of (13h)), as
    functions of (x1, phi_tt, P, L, EI, rhoA): each region's quintic solved here."""
    x, x1, L, EI, rhoA, phi_tt, P = sp.symbols("x x1 L EI rhoA phi_tt P", real=True)
    a, b = sp.symbols("a0:4"), sp.symbols("b0:4")
    particular = -rhoA * phi_tt * x**5 / (120 * EI)  # EI v'''' = -rhoA x phi_tt
    v1 = sum(a[k] * x**k for k in range(4)) + particular
    v2 = sum(b[k] * x**k for k in range(4)) + particular

    def d(f, k, at):
        return sp.diff(f, x, k).subs(x, at)

    conditions = [d(v1, 0, 0), d(v1, 2, 0), d(v1, 0, x1), d(v2, 0, x1),
                  d(v1, 1, x1) - d(v2, 1, x1), d(v1, 2, x1) - d(v2, 2, x1), d(v2, 2, L),
                  EI * d(v2, 3, L) - P]  # fmt: skip
    coefficients = sp.solve(conditions, a + b, dict=True)[0]
    loads = [EI * d(v1, 2, x1), EI * (d(v2, 3, x1) - d(v1, 3, x1)), EI * d(v1, 3, 0),
             -EI * d(v2, 3, L)]  # fmt: skip
    return sp.lambdify((x1, phi_tt, P, L, EI, rhoA),
                       [sp.simplify(q.subs(coefficients)) for q in loads])  # fmt: skip


@pytest.mark.parametrize("method, grid", [(ModalGalerkin, (12,)), (MovingNodeFEM, (8, 6))])
@pytest.mark.parametrize("F", [0.0, 200.0])
def test_a_slow_crank_gives_the_static_overhangs_loads(static_loads, method, grid, F):
    """S1 at 1 rad/s, with and without the slider load: once the start's vibration has
    died out (viscous damping of one critical at the first mode), the loads of every
    sample near theta = pi/2 (where the load changes slowest, so the damping's lag is
    least) are the static beam's under that instant's inertial and tip loads, to 1e-3 of
    their peaks."""
    s1 = load_case("S1")
    mech = s1.with_(theta_dot=1.0, F=F, c=2.0 * s1.rhoA * first_frequency(s1))
    loads = method().solve(mech, grid, 2e-5, 1.8, samples=181, loads=True).loads
    late = loads.t > 1.35
    kin = kinematics(mech, loads.t[late])
    P = np.array([frame(t, kin_params(mech))[TIP_P] for t in loads.t[late]])
    expected = static_loads(kin.x1, kin.phi_tt, P, mech.L, mech.EI, mech.rhoA)
    for name, want in zip(NAMES, expected, strict=True):
        got = getattr(loads, name)[late]
        assert np.max(np.abs(got - want)) < 1e-3 * np.max(np.abs(want)), name


@pytest.fixture(scope="module")
def damped_loads():
    """The loads over a revolution of S1 with a 2 % loss factor (Kelvin-Voigt), from
    galerkin 8 and 12 and fem 16,12."""
    s1 = load_case("S1")
    mech = s1.with_(eta=loss_factor_eta(s1, 0.02))
    runs = {(ModalGalerkin, (8,)), (ModalGalerkin, (12,)), (MovingNodeFEM, (16, 12))}
    return {(method.name, grid): method().solve(mech, grid, 1e-5, mech.period, samples=101,
                                                 loads=True).loads
            for method, grid in runs}  # fmt: skip


def departure(loads, reference, name: str) -> float:
    """max |loads - reference| of one load over the reference's peak."""
    got, want = getattr(loads, name), getattr(reference, name)
    return float(np.max(np.abs(got - want)) / np.max(np.abs(want)))


def test_galerkin_and_fem_agree_on_the_damped_loads(damped_loads):
    """Over a revolution, to a fraction of each load's peak: the moments and the forces of
    the pin and the joint (galerkin's from its balances, fem's its constraint forces) to
    1e-3, nearer with more modes; the link's force, one tip balance with each method's tip
    motion, to 1e-6."""
    fem, coarse, fine = (damped_loads[k] for k in (("fem", (16, 12)), ("galerkin", (8,)),
                                                   ("galerkin", (12,))))  # fmt: skip
    np.testing.assert_array_equal(fine.t, fem.t)
    assert departure(fine, fem, "M_max") < 1e-3
    assert departure(fine, fem, "F_B") < 1e-6
    for name in ("M_J", "R_J", "R_O"):
        assert departure(fine, fem, name) < min(1e-3, departure(coarse, fem, name)), name


def test_the_largest_moment_is_at_least_the_joints(damped_loads):
    """max |M| over the rod, read off the profile that holds the joint, is never below |M_J|,
    and the profile's peak is where it says."""
    for loads in damped_loads.values():
        assert np.all(loads.M_max >= np.abs(loads.M_J))
        rows = np.arange(loads.t.size)
        at = np.argmax(np.abs(loads.M), axis=1)
        np.testing.assert_array_equal(loads.x_M_max, loads.x[rows, at])


def test_a_method_without_the_hook_reports_no_loads():
    """The fixed grid has no loads hook: None, not zeros; the run itself is unchanged."""
    from qrbench.solvers.fd.fixed import FixedGrid

    mech = load_case("S0")
    asked = FixedGrid().solve(mech, (20,), 1e-5, 0.01, loads=True)
    plain = FixedGrid().solve(mech, (20,), 1e-5, 0.01)
    assert asked.loads is None
    np.testing.assert_array_equal(asked.v_tip, plain.v_tip)


def qrbench_run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "qrbench.cli.main", "run", "--case", "S1",
                           "--revolutions", "0.2", "--samples", "41", *args],
                          capture_output=True, text=True, timeout=300)  # fmt: skip


def test_run_writes_the_loads_as_columns_and_none_where_not_reported(tmp_path):
    """``run --loads --out``: fem's loads are the API's, sample by sample; the fixed grid's
    columns say "not reported"; a table written without the loads is replaced by one with
    them (both are qrbench's), and the JSON summary carries the peaks."""
    fem, grid = tmp_path / "fem.csv", tmp_path / "grid.csv"
    done = qrbench_run("--solver", "fem", "--grid", "6,4", "--dt", "1e-5", "--out", str(fem))
    assert done.returncode == 0, done.stderr
    done = qrbench_run("--solver", "fem", "--grid", "6,4", "--dt", "1e-5", "--out", str(fem),
                       "--loads", "--json")  # fmt: skip
    assert done.returncode == 0, done.stderr
    table = pd.read_csv(fem)
    assert list(table.columns) == list(LOADS_TRACE)
    api = run("S1", "fem", "6,4", 1e-5, revolutions=0.2, samples=41, loads=True).to_pandas()
    pd.testing.assert_frame_equal(table, api.reset_index(drop=True), check_exact=False,
                                  rtol=1e-9, atol=0.0)  # fmt: skip
    summary = json.loads(done.stdout)
    assert summary["max_abs_M_J"] == pytest.approx(np.abs(table["M_J"]).max(), rel=1e-9)
    done = qrbench_run("--solver", "fdm-fixed", "--grid", "36", "--dt", "1e-6", "--out",
                       str(grid), "--loads")  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "loads: not reported by fdm-fixed" in done.stdout
    table = pd.read_csv(grid)
    assert (table[list(LOADS_TRACE[3:])] == NOT_REPORTED).all().all()


def test_the_run_figure_draws_the_loads_when_there_are_some():
    """Three more panels with the loads, their units on the axes (the joint's moment and the
    crank's torque share one); none without them."""
    from qrbench import pictures

    mech = load_case("S1")
    sol = MovingNodeFEM().solve(mech, (6, 4), 1e-5, 0.2 * mech.period, samples=41, loads=True)
    axes = pictures.run_figure(mech, sol, "S1").axes
    assert [ax.get_ylabel() for ax in axes][3:] == ["moment [N m]", "force on the rod [N]",
                                                    "M(x) [N m]"]  # fmt: skip
    drawn = {line.get_label(): line.get_ydata() for line in axes[3].get_lines()}
    assert list(drawn["T_A (crank's drive torque)"]) == list(sol.loads.T_A)
    sol.loads = None
    assert len(pictures.run_figure(mech, sol, "S1").axes) == 3


@pytest.fixture(scope="module")
def undamped_loads():
    """The loads over a revolution of S1 at common times, from fem 16,12 and the variable
    grids, each at a step a quarter of the coarser's for the finer grid."""
    from qrbench.solvers.fd.variable import VariableGrid
    from qrbench.solvers.fd.variable4 import VariableGrid4

    mech = load_case("S1")
    times = np.arange(100) * 6e-4  # whole numbers of every step below
    runs = {"fem": (MovingNodeFEM, (16, 12), 1e-6), "coarse": (VariableGrid, (12, 12), 1e-6),
            "fine": (VariableGrid, (24, 24), 2.5e-7), "fourth": (VariableGrid4, (24, 24), 2.5e-7)}
    return {key: method().solve(mech, grid, dt, mech.period, t_eval=times, loads=True).loads
            for key, (method, grid, dt) in runs.items()}  # fmt: skip


def test_the_variable_grids_stencils_converge_to_fems_loads(undamped_loads):
    """One-sided stencils on the variable grids' nodes: every load nearer fem's on the finer
    grid, and within 2e-3 of its peak there, at second order and at fourth."""
    fem = undamped_loads["fem"]
    for name in ("M_J", "M_max", "R_J", "R_O", "F_B"):
        fine = departure(undamped_loads["fine"], fem, name)
        assert fine < min(2e-3, departure(undamped_loads["coarse"], fem, name)), name
        assert departure(undamped_loads["fourth"], fem, name) < 2e-3, name


def test_the_grids_report_no_loads_with_kelvin_voigt_damping():
    """The moment's eta EI v_txx needs a rate the grids do not keep: none, not a wrong one."""
    from qrbench.solvers.fd.variable import VariableGrid

    mech = load_case("S1").with_(eta=1e-5)
    assert VariableGrid().solve(mech, (12, 12), 1e-7, 0.002, loads=True).loads is None


def test_the_fixed_grids_third_differences_diverge_so_it_reports_none():
    """The refusal's evidence: the variable grids' stencils on the fixed grid's nodes give
    a pin force further from fem's on the finer grid (the joint crossing nodes leaves
    content at the grid's scale), so fdm-fixed has no loads hook."""
    from qrbench.solvers.base import Solver
    from qrbench.solvers.fd.fixed import FixedGrid
    from qrbench.solvers.fd.loads import nodal_loads

    mech, dt = load_case("S1"), 2.5e-7
    fem = MovingNodeFEM().solve(mech, (16, 12), dt, mech.period, samples=41, loads=True).loads
    off = []
    for N in (36, 72):
        sol = FixedGrid().solve(mech, (N,), dt, mech.period, samples=41, snapshots=41)
        np.testing.assert_array_equal(sol.t_snap, fem.t)
        off.append(departure(nodal_loads(mech, sol.t_snap, sol.x_snap, sol.v_snap), fem, "R_O"))
    assert off[1] > 10 * off[0] and off[1] > 1e-2, off
    assert FixedGrid.loads is Solver.loads


def test_a_run_from_rest_starts_with_zero_loads_not_negative_zero():
    """The first sample is the rest state: every load 0, and no "-0" in a table."""
    from qrbench.solvers.fd.variable import VariableGrid

    mech = load_case("S1")
    for method, grid, dt in ((MovingNodeFEM, (6, 4), 1e-5), (VariableGrid, (12, 12), 1e-6)):
        loads = method().solve(mech, grid, dt, 0.002, samples=5, loads=True).loads
        first = [getattr(loads, name)[0] for name in ("M_J", "M_max", "R_J", "R_O", "F_B")]
        assert all(value == 0.0 and not np.signbit(value) for value in first), first
