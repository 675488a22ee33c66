"""Structural damping (Mechanism eta, c: Kelvin-Voigt EI (v_xxxx + eta v_txxxx) and external
c v_t): the free decay of each mode of every method against
zeta_k = eta omega_k / 2 + c / (2 rhoA omega_k), the explicit grids' damped step limit, the
four methods against each other with damping, the Floquet map with damping, and one line
for a plug-in that does not model it."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sl
from orders import RunOrder
from test_fdm import variable_operator

from qrbench.cli.main import main
from qrbench.registry import get
from qrbench.solvers import floquet, kinematics, overhang
from qrbench.solvers.base import SolverError
from qrbench.solvers.fd import common as fd
from qrbench.solvers.fd import fixed as ff
from qrbench.solvers.fd import variable as fv
from qrbench.solvers.fem import frozen as fem_frozen
from qrbench.solvers.fem import moving_node as fem
from qrbench.solvers.planner import largest_dt
from qrbench.solvers.signal import relative_errors

ETA, C = 1e-5, 60.0  # about 1 % of critical on S0's first two modes


def decay_ratio(t, q, omega):
    """zeta from the envelope of a free decay: the fitted log slope of its peaks / omega."""
    peaks = np.nonzero((q[1:-1] > q[:-2]) & (q[1:-1] >= q[2:]))[0] + 1
    slope = np.polyfit(t[peaks], np.log(q[peaks]), 1)[0]
    return -slope / omega


def frozen_modes(name, mech, n):
    """(omega, mode shapes as states) of the frozen semi-discrete system, lowest first."""
    if name == "galerkin":
        omega = np.sqrt(get("galerkin")().table(mech, int(n)).at(mech.H)["Omega2"])
        return omega, np.eye(int(n))
    M, K = fem_frozen.frozen_matrices(mech, fem.MovingNodeFEM.parse_grid(n), mech.H)
    w2, V = sl.eigh(K, M)
    return np.sqrt(w2), V


def implicit_decay(name, mech, grid, mode, periods):
    """(t, tip, omega, diverged) of a free decay from mode ``mode`` with the joint frozen."""
    omega, shapes = frozen_modes(name, mech, grid)
    omega = omega[mode]
    dt = 2 * np.pi / omega / 200
    steps = round(periods * 2 * np.pi / omega / dt)
    state = np.r_[1e-4 * shapes[:, mode], np.zeros(shapes.shape[0])]
    samples = np.arange(steps + 1, dtype=np.int64)
    s = get(name)(time_order=4)
    _, tip, diverged = s.advance(mech, grid, dt, steps, state, samples, frozen_x1=mech.H)
    return samples * dt, tip, omega, diverged


def explicit_decay(name, mech, grid, mode, periods):
    """The same for a finite-difference grid: its compiled step, run from the frozen
    operator's mode at half the damped step limit (the loop in Python: one call per step)."""
    x1 = mech.H
    if name == "fdm-fixed":
        N = int(grid)
        s = math.floor(x1 * N / mech.L)
        p = x1 * N / mech.L - s
        module, size, tip_index, terms = ff, ff.state_size(N, True), N + 1, ff.scratch(N)
        unknowns = np.array([i + 1 for i in range(1, N + 1) if i not in (s, s + 1)])
        ipar = np.array([N, s, 0, s, s], np.int64)

        def prepare(v):
            ff.set_slaves(v, s, p, True)
    else:
        n, m = map(int, grid.split(","))
        module = fv
        size, tip_index, unknowns = fv.layout(n, m, damped=True)
        terms = fv.scratch(n, m)
        ipar = np.array([n, m], np.int64)
        prepare = None
    lam, V = np.linalg.eig(fd.frozen_operator(module.step, size, unknowns, ipar, mech, x1,
                                              prepare))  # fmt: skip
    step = module.damped_step
    order = np.argsort(-lam.real)
    omega = math.sqrt(-lam[order[mode]].real)
    v = np.zeros(size)
    v[unknowns] = 1e-4 * V[:, order[mode]].real / np.abs(V[:, order[mode]].real).max()
    if prepare:
        prepare(v)
    solver = get(name)()
    k = 0.5 * largest_dt(solver, mech, solver.parse_grid(grid))
    kin = kinematics.kin_params(mech)
    frozen = kinematics.frozen_frame(x1)
    at_rest = np.zeros(size)  # level 0's stiffness terms stand for level -1's: v_t = 0
    step(v, v.copy(), at_rest, ipar.copy(), kin, k, frozen, frozen)
    v[terms] = at_rest[terms]
    vp, vn = v.copy(), np.zeros(size)
    tip = np.empty(round(periods * 2 * np.pi / omega / k))
    for j in range(tip.size):
        step(v, vp, vn, ipar, kin, k, frozen, frozen)
        vp, v, vn = v, vn, vp
        tip[j] = v[tip_index]
    return k * np.arange(1, tip.size + 1), tip, omega, not np.isfinite(tip).all()


@pytest.mark.parametrize("mode", [0, 1])
@pytest.mark.parametrize("name, grid, damping", [
    ("galerkin", "3", {"eta": ETA, "c": C}), ("galerkin", "3", {"eta": ETA}),
    ("fem", "6,4", {"c": C}), ("fem", "6,4", {"eta": ETA}), ("fem", "6,4", {"eta": ETA, "c": C}),
    ("fdm-fixed", "36", {"eta": ETA}), ("fdm-fixed", "36", {"c": C}),
    ("fdm-fixed", "36", {"eta": ETA, "c": C}),
    ("fdm-variable", "14,14", {"eta": ETA}), ("fdm-variable", "14,14", {"c": C}),
    ("fdm-variable", "14,14", {"eta": ETA, "c": C}),
])  # fmt: skip
def test_free_decay_is_the_closed_form(S0, name, grid, damping, mode):
    """Over 30 periods of the mode, the envelope's decay rate against the closed form at the
    method's own frequency, within 1 %."""
    mech = S0.with_(**damping)
    decay = explicit_decay if name.startswith("fdm") else implicit_decay
    t, tip, omega, diverged = decay(name, mech, grid, mode, periods=30)
    zeta = mech.eta * omega / 2 + mech.c / (2 * mech.rhoA * omega)
    found = decay_ratio(t, np.abs(tip), omega)
    print(f"{name} {damping} mode {mode + 1}: zeta {found:.6f} against {zeta:.6f}")
    assert not diverged and abs(found / zeta - 1.0) < 0.01


def exact_step_limit(mech, lam):
    """The damped recurrence's limit for the largest eigenvalue lam [1/s^2] of a stencil:
    k^2 lam + 2 k (lam eta + c / rhoA) = 4 (docs/MODEL.md, section 5)."""
    lin = 2.0 * (lam * mech.eta + mech.c / mech.rhoA)
    return 8.0 / (lin + math.sqrt(lin * lin + 16.0 * lam))


@pytest.mark.parametrize("case", ["S0", "S1"])
def test_the_damped_step_limit_is_where_the_grids_diverge(request, case):
    """Just below the damped limit a run stays bounded, 1 % above it diverges. The fixed
    grid's planner limit is sharp (its stencils' spectrum reaches 16 a^2/h^4 at N_f = 100
    to 0.13 %); the variable grid's criterion is sufficient (its joint coupling keeps the
    spectrum 13 % below), so there the limit of the same recurrence is taken with the
    operator's own largest eigenvalue, at the joint position where region 2 is shortest."""
    mech = request.getfixturevalue(case).with_(eta=2e-6, c=C)
    fixed, variable = get("fdm-fixed")(), get("fdm-variable")()
    lam = (-np.linalg.eigvals(variable_operator(mech, 14, 14, mech.H + mech.r)).real).max()
    k_var = exact_step_limit(mech, lam)
    assert largest_dt(variable, mech, (14, 14)) <= k_var  # sufficient
    assert largest_dt(fixed, mech, (100,)) < 0.5 * (0.5 * (mech.L / 100) ** 2 / mech.a)
    for solver, grid, k in ((fixed, "100", largest_dt(fixed, mech, (100,))),
                            (variable, "14,14", k_var)):  # fmt: skip
        below = solver.solve(mech, grid, 0.99 * k, 0.25 * mech.period, samples=101)
        above = solver.solve(mech, grid, 1.01 * k, 0.25 * mech.period, samples=101)
        assert below.completed and below.max_abs_v_tip < 0.01 * mech.L, grid
        assert not above.completed and above.t_diverged < 0.25 * mech.period, grid


def test_the_planner_names_the_damped_limit(S0):
    mech = S0.with_(eta=ETA)
    s = get("fdm-fixed")()
    dt = 2e-6
    verdict = s.stability(mech, (36,), dt)
    assert not verdict.stable and verdict.criteria["mu_f"] < 0.5
    assert "damped" in verdict.violated[0]
    assert largest_dt(s, mech, (36,)) == pytest.approx(
        exact_step_limit(mech, 16 * mech.a**2 / (mech.L / 36) ** 4), rel=1e-12)
    assert largest_dt(s, S0, (36,)) == pytest.approx(0.5 * (S0.L / 36) ** 2 / S0.a, rel=1e-12)


def test_all_four_methods_agree_with_damping(S0):
    """With a loss factor of 2 % at the first mode (Kelvin-Voigt) and external damping of
    0.5 % of critical there, each method's tip history is as close to the Galerkin reference as
    without damping (closer: the start-up's higher modes decay instead of dephasing), while
    damping moves the response by several per cent."""
    omega_1 = overhang.frequencies(S0, S0.H, 1)[0]
    damped = S0.with_(eta=0.02 / omega_1, c=2 * 0.005 * omega_1 * S0.rhoA)
    runs = {"galerkin": ("8", 5e-6, {"time_order": 4}), "fem": ("12,8", 5e-6, {"time_order": 4}),
            "fdm-variable": ("24,16", None, {}), "fdm-fixed": ("60", None, {})}  # fmt: skip
    T = 5 * S0.period
    sols = {}
    for label, mech in (("plain", S0), ("damped", damped)):
        for name, (grid, dt, opts) in runs.items():
            s = get(name)(**opts)
            dt = dt or 0.9 * largest_dt(s, mech, s.parse_grid(grid))
            sols[label, name] = s.solve(mech, grid, dt, T, samples=2001)
            assert sols[label, name].completed, name

    def err(a, b):
        return relative_errors(a.t, a.v_tip, b.t, b.v_tip)[0]
    found = {(label, name): err(sols[label, "galerkin"], sols[label, name])
             for label, name in sols if name != "galerkin"}  # fmt: skip
    moved = err(sols["plain", "galerkin"], sols["damped", "galerkin"])
    print({k: f"{v:.2e}" for k, v in found.items()}, f"damping moves {moved:.3f}")
    for name in ("fem", "fdm-variable", "fdm-fixed"):
        assert found["damped", name] < 1.2 * found["plain", name], name
    assert moved > 0.03


def test_galerkin_and_fem_agree_with_external_damping(S0):
    """The moving basis' and the moving nodes' damping terms, against each other: as close
    as without damping (about 1e-4 for these grids), while damping moves the response by
    about 7 %."""
    mech = S0.with_(c=C)
    T = 5 * S0.period
    runs = {(name, m.c): get(name)(time_order=4).solve(m, grid, 5e-6, T, samples=2001)
            for name, grid in (("galerkin", "6"), ("fem", "8,6")) for m in (mech, S0)}

    def err(a, b):
        return relative_errors(a.t, a.v_tip, b.t, b.v_tip)[0]
    damped = err(runs["galerkin", C], runs["fem", C])
    plain = err(runs["galerkin", 0.0], runs["fem", 0.0])
    moved = err(runs["galerkin", C], runs["galerkin", 0.0])
    print(f"galerkin vs fem: {damped:.2e} damped, {plain:.2e} undamped; damping moves {moved:.3f}")
    assert damped < 2 * plain and moved > 0.02


def test_damping_makes_every_floquet_multiplier_decay_and_the_run_settle(S0):
    """With damping the period map contracts (spectral radius < 1 by the damping of the
    slowest mode over a period), and a long run settles on the periodic response that
    shooting gives."""
    mech = S0.with_(eta=ETA, c=C)
    g = get("galerkin")()
    pm = floquet.period_map(g, mech, "2", 400)
    undamped = floquet.period_map(g, S0, "2", 400).spectral_radius
    assert undamped == pytest.approx(1.0, abs=1e-9)
    assert pm.spectral_radius < 0.9  # zeta 0.9 % at omega_1 = 858 rad/s over 62.8 ms: 0.61
    _, periodic = floquet.periodic_tip(g, mech, "2", pm)
    revs = 30
    samples = np.arange(revs * 400 - 400, revs * 400 + 1, dtype=np.int64)
    _, tip, _ = g.advance(mech, "2", pm.dt, revs * 400, np.zeros(4), samples)
    assert np.abs(tip - periodic).max() < 1e-3 * np.abs(periodic).max()


@pytest.mark.parametrize("field", ["eta", "c"])
def test_a_plugin_refuses_the_damping_it_does_not_model(S0, capsys, plugin_solver, field):
    """Every built-in method models both fields; a plug-in that declares neither refuses."""
    assert all(set(get(n).models_damping) == {"eta", "c"}
               for n in ("fdm-fixed", "fdm-variable", "fem", "galerkin"))  # fmt: skip
    with pytest.raises(SolverError, match=f"does not model structural damping {field}"):
        get(plugin_solver)().solve(S0.with_(**{field: 1e-5}), "1", 5e-6, 0.01)
    assert main(["run", "--case", "S0", "--solver", plugin_solver, "--grid", "1", "--dt",
                 "5e-6", "--set", f"{field}=1e-5", "--revolutions", "0.1"]) == 2  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "does not model structural damping" in err


def test_negative_damping_is_refused(S0):
    with pytest.raises(ValueError, match="eta: must be >= 0"):
        S0.with_(eta=-1e-6)


def test_the_curvature_rate_table_is_consistent(S0):
    """Gamma_ij = int EI Y_i'' dY_j''/dx1: since int EI Y_i'' Y_j'' = omega_i^2 delta_ij for
    every x1, Gamma + Gamma^T is diagonal, d(omega^2)/dx1; and int EI Y''^2 is omega^2."""
    from qrbench.solvers.galerkin import table as galerkin_table

    d = 1e-4 * S0.L
    q = galerkin_table.modal_quantities(S0, S0.H, 4)
    rate = (galerkin_table.modal_quantities(S0, S0.H + d, 4)["Omega2"]
            - galerkin_table.modal_quantities(S0, S0.H - d, 4)["Omega2"]) / (2 * d)  # fmt: skip
    sym = q["Gamma"] + q["Gamma"].T
    np.testing.assert_allclose(sym, np.diag(rate), atol=1e-4 * np.abs(rate).max())


@pytest.mark.parametrize("case", ["S0", "S1"])
def test_a_loss_factor_is_twice_the_first_modes_damping_ratio(request, case):
    """loss_factor_eta gives eta = loss / omega_1 of the rod with its tip mass (S1: the
    link and slider, 9.08 kg): omega_1 as the Galerkin tables find it, and so zeta_1 =
    eta omega_1 / 2 = loss / 2 (the decay itself: test_free_decay_is_the_closed_form)."""
    mech = request.getfixturevalue(case)
    eta = overhang.loss_factor_eta(mech, 0.02)
    omega_1 = math.sqrt(get("galerkin")().table(mech, 3).at(mech.H)["Omega2"][0])
    assert eta * omega_1 == pytest.approx(0.02, rel=1e-4)


def test_damping_bounds_the_resonance_and_closes_the_parametric_zone(S0):
    """The designer's curves: at the first resonance (theta_dot = omega_1) the periodic tip
    amplitude falls with the loss factor, and by far more than beside it (at 0.7 omega_1);
    the principal parametric zone near 2 omega_1 (spectral radius 1.026 undamped) closes at
    a loss factor of 2 %, while 0.5 % only narrows it."""
    from qrbench.studies.floquet import floquet_point

    omega_1 = overhang.frequencies(S0, S0.H, 1)[0]
    out = {}
    for loss in (0.0, 0.005, 0.02):
        eta = overhang.loss_factor_eta(S0, loss)
        for speed in (omega_1, 0.7 * omega_1, 1712.0):
            row = floquet_point("S0", S0, "galerkin", "4", None, {"theta_dot": speed, "eta": eta},
                                {})  # fmt: skip
            assert row["status"] == "completed", row["reason"]
            out[loss, speed] = row
    peak = [out[loss, omega_1]["periodic_max_abs_v_tip"] for loss in (0.0, 0.005, 0.02)]
    side = [out[loss, 0.7 * omega_1]["periodic_max_abs_v_tip"] for loss in (0.0, 0.005, 0.02)]
    print("at omega_1", peak, "at 0.7 omega_1", side)
    assert peak[0] > peak[1] > peak[2] and peak[0] / peak[2] > 10
    assert side[0] / side[2] < 1.1
    radius = [out[loss, 1712.0]["spectral_radius"] for loss in (0.0, 0.005, 0.02)]
    assert radius[0] > radius[1] > 1.0 > radius[2]


def test_the_designer_table_reads_the_studies():
    """Peaks, zones of radius > 1 and of amplitude > L, per case and loss factor, from
    the rows of the report's Floquet studies (a failed point is left out)."""
    import pandas as pd

    from qrbench.reports.markdown import pipe_table
    from qrbench.reports.studies import damped_frame

    speed = np.arange(10.0, 110.0, 10.0)
    radius = np.array([0.9, 1.01, 1.02, 0.9, 0.9, 0.9, 1.1, 0.9, 0.9, 1.2])
    amp = np.array([1e-3, 2e-3, 5e-3, 2.0, 1e-2, 1e-3, 1e-3, 1e-3, 1e-3, np.nan])
    status = ["completed"] * 9 + ["failed"]

    def study(scale, eta):
        return pd.DataFrame({"theta_dot": speed, "spectral_radius": radius * scale,
                             "periodic_max_abs_v_tip": amp * scale, "eta": eta,
                             "periodic_beyond_bound": amp * scale > 1.0, "status": status,
                             "length_unit": "m"})  # fmt: skip
    table = damped_frame({"S0": {0.02: study(0.5, 2e-5), 0.0: study(1.0, 0.0)}})
    assert table["loss factor"].tolist() == ["0.0%", "2.0%"]
    undamped, damped = table.to_dict("records")
    assert undamped["largest periodic max abs v_tip"] == "2 m"
    assert undamped["amplitude peak at theta_dot [rad/s]"] == "40"
    assert undamped["crank speeds with radius > 1 [rad/s]"] == "20-30, 70"
    assert undamped["crank speeds with amplitude > L [rad/s]"] == "40"
    assert undamped["largest spectral radius"] == "1.1000"  # the failed point's 1.2 left out
    assert damped["crank speeds with radius > 1 [rad/s]"] == "none"
    assert damped["eta [s]"] == "2e-05"
    assert pipe_table(table).count("\n") == 4


class TestKelvinVoigtOnTheVariableGrid(RunOrder):
    """fdm-variable with a loss factor of 2 % at S1's first mode (its heavy link makes the
    tip shear large) against fine fem: second order. The tip's Kelvin-Voigt rate once took
    the free part of the tip stencil, about -2 v'''(L) / hp, across levels whose spacing hp
    moves with the joint, a tip force eta EI v'''(L) x1_t / (L - x1) that no grid refines
    away: the fitted order fell to about 0.7 on this ladder."""

    min_order = 1.8
    case = "S1"
    fields = {"eta": 7.64171e-5}
    solver = "fdm-variable"
    ladder = ("18,12", "24,16", "36,24")


class TestKelvinVoigtOnTheVariableGridUnderLoad(TestKelvinVoigtOnTheVariableGrid):
    """The same with a slider load and twice the crank speed (the joint twice as fast)."""

    fields = {"eta": 7.64171e-5, "F": 100.0, "theta_dot": 200.0}


class TestKelvinVoigtOnTheFixedGrid(TestKelvinVoigtOnTheVariableGrid):
    """fdm-fixed with the same loss factor and a small crank (r = 0.05 m, where its
    discretization error no longer hides the joint's): its slaves meet the moment condition.
    With the elastic curvature continuity (13f) there the error stalled near 3e-3 on this
    ladder (fitted order about 0.6)."""

    fields = {"eta": 7.64171e-5, "r": 0.05}
    solver = "fdm-fixed"
    ladder = ("36", "48", "72")


def test_the_printed_fixed_grid_refuses_kelvin_voigt_damping(S0, capsys):
    """Its three-point slaves could only keep the elastic joint condition: one line, exit 2
    (external damping it models)."""
    strict = get("fdm-fixed")(strict_geometry=True)
    with pytest.raises(SolverError, match="does not model Kelvin-Voigt damping"):
        strict.solve(S0.with_(eta=1e-5), "36", 5e-6, 0.01)
    assert strict.solve(S0.with_(c=1.0), "36", 5e-6, 0.01).completed
    assert main(["run", "--case", "S0", "--solver", "fdm-fixed", "--grid", "24", "--dt", "2e-6",
                 "--set", "eta=1e-5", "--set", "strict_geometry=true", "--revolutions",
                 "0.1"]) == 2  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "strict_geometry=true" in err
