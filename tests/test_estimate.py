"""The a-posteriori error estimate of one run (``solvers.estimate``): Richardson on
synthetic power laws (exact), then on real runs against a converged reference of another
method, a run outside its asymptotic range, a wrong order, and plug-ins."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from qrbench import api
from qrbench.cli.main import main
from qrbench.registry import get
from qrbench.solvers.estimate import estimate_error, richardson
from qrbench.solvers.hints import refined_grid
from qrbench.solvers.planner import largest_dt
from qrbench.solvers.signal import relative_errors


@pytest.mark.parametrize("p", [1.5, 2.0, 4.0])
@pytest.mark.parametrize("r", [(2.0, 1.0, 0.5), (1.0, 0.5, 0.25), (2.1, 1.0, 0.52)])
def test_richardson_recovers_a_power_law(p, r):
    """v_i = v* + E r_i^p w: E and p come back exactly, with the order known or not."""
    E = 3e-3
    d = (E * abs(r[0] ** p - r[1] ** p), E * abs(r[1] ** p - r[2] ** p))
    for known in (p, None):
        fam = richardson(r, d, known)
        assert not fam.why
        assert fam.error == pytest.approx(E, rel=1e-9) and fam.order == pytest.approx(p)


def test_richardson_refuses_a_wrong_order_and_a_stalled_family():
    r = (2.0, 1.0, 0.5)
    d2 = (3e-3 * 3.0, 3e-3 * 0.75)  # second order
    assert "not the method's 4" in richardson(r, d2, 4.0).why
    assert "not converging" in richardson(r, (1e-3, 0.9e-3), None).why
    assert "fits no order" in richardson(r, (1e-3, 2e-3), 2.0).why  # diverging differences
    assert richardson(r, (1e-13, 1e-13), 2.0).error < 1e-11  # rounding: no order needed


# per case: its fine fem reference (grid, dt at time_order=4) and the settings (solver,
# grid, dt or None for 0.9 of the largest stable step, options), two per built-in solver
REFERENCES = {"S0": ("16,12", 5e-6), "S1": ("16,12", 5e-6), "L0": ("24,24", 2.5e-6)}
SETTINGS = {
    "S0": [("fem", "3,3", 1e-4, {}), ("fem", "6,4", 5e-5, {}),
           ("galerkin", "5", 5e-5, {"time_order": 4}), ("galerkin", "2", 2.5e-4, {}),
           ("galerkin", "4", 5e-5, {"time_order": 4}),
           ("fdm-fixed", "24", None, {}), ("fdm-fixed", "48", None, {}),
           ("fdm-variable", "8,8", None, {}), ("fdm-variable", "14,14", None, {}),
           ("fdm-variable-4", "12,12", None, {}), ("fdm-variable-4", "16,16", None, {}),
           ("fdm-variable-4", "14,14", None, {})],
    "S1": [("fem", "3,3", 1e-4, {}), ("fem", "6,4", 1e-4, {"time_order": 4}),
           ("galerkin", "4", 1e-4, {}), ("galerkin", "6", 1e-4, {"time_order": 4}),
           ("galerkin", "3", 5e-5, {}),
           ("fdm-fixed", "36", None, {}), ("fdm-fixed", "24", None, {}),
           ("fdm-variable", "10,10", None, {}), ("fdm-variable", "6,6", None, {}),
           ("fdm-variable-4", "12,12", None, {}), ("fdm-variable-4", "16,16", None, {}),
           ("fdm-variable-4", "14,14", None, {})],
    "L0": [("fem", "8,6", 5e-5, {"time_order": 4}), ("fem", "6,4", 5e-5, {"time_order": 4}),
           ("fdm-fixed", "36", None, {}), ("fdm-fixed", "60", None, {}),
           ("fdm-variable", "8,12", None, {}), ("fdm-variable", "12,19", None, {})],
}


@pytest.mark.parametrize("case", sorted(SETTINGS))
def test_the_estimate_is_within_a_factor_3_of_the_true_error(request, case):
    """Each setting's estimate against its error relative to fine fem (time_order=4), over
    one revolution: six settings per built-in solver over the three cases (galerkin's and
    the fourth-order grid's on S0 and S1: on L0 a refined table costs tens of seconds, and
    the fourth-order grid's steps are a hundred times shorter). The cost of the refinement runs
    is reported (a benchmark's business, not asserted here)."""
    mech = request.getfixturevalue(case)
    T = mech.period
    ref = get("fem")(time_order=4).solve(mech, *REFERENCES[case], T, samples=4001)
    factors = {}
    for name, grid, dt, opts in SETTINGS[case]:
        s = get(name)(**opts)
        g = s.parse_grid(grid)
        dt = dt or 0.9 * largest_dt(s, mech, g)
        sol = s.solve(mech, g, dt, T, samples=4001)
        true = relative_errors(sol.t, sol.v_tip, ref.t, ref.v_tip)[0]
        est = estimate_error(s, mech, g, dt, sol)
        assert est.status == "ok", (name, grid, est.why)
        assert est.total <= est.temporal + est.spatial * (1 + 1e-12)
        assert est.cost_s > 0.0 and math.isfinite(est.cost_ratio)  # measured, not bounded
        factors[name, grid] = est.total / true
    print(case, {k: f"{v:.2f}" for k, v in factors.items()})
    assert all(1 / 3 < f < 3 for f in factors.values()), factors


def test_a_run_outside_its_asymptotic_range_is_unreliable(S0, L0):
    """fem 6,4 on L0 at 1e-4 s: the large crank excites modes this step does not resolve,
    so its step differences shrink far slower than second order, at 2 dt, dt, dt / 2 and at
    dt, dt / 2, dt / 4 alike (observed order about 0.3): no number. A run that did not
    complete has none either."""
    res = api.run(L0, "fem", "6,4", 1e-4, revolutions=1.0, estimate_error=True)
    est = res.error_estimate
    assert est.status == "unreliable" and est.total is None
    assert "temporal: observed order" in est.why and "not the method's 2" in est.why
    s = get("fdm-fixed")()
    diverged = s.solve(S0, "36", 2.0 * largest_dt(s, S0, (36,)), S0.period)
    assert estimate_error(s, S0, (36,), 1e-5, diverged).status == "unreliable"


def test_a_wrong_declared_order_is_caught(S0, monkeypatch):
    """fdm-variable claiming fourth order in space: the observed second order betrays it."""
    s = get("fdm-variable")()
    g = (8, 8)
    dt = 0.9 * largest_dt(s, S0, g)
    sol = s.solve(S0, g, dt, S0.period, samples=2001)
    assert estimate_error(s, S0, g, dt, sol).status == "ok"
    monkeypatch.setattr(type(s), "hints", replace(s.hints, error_orders=lambda opts: (2.0, 4.0)))
    est = estimate_error(s, S0, g, dt, sol)
    assert est.status == "unreliable" and "not the method's 4" in est.why


def test_a_plugin_gets_the_default_rule_or_says_it_has_none(S0, plugin_solver, monkeypatch):
    cls = get(plugin_solver)
    res = api.run(S0, plugin_solver, "4", 1e-4, revolutions=0.5, estimate_error=True)
    assert res.error_estimate.status == "ok"  # grid x2 and dt / 2 by the default rule
    monkeypatch.setattr(cls, "hints", replace(cls.hints, refined_grid=lambda grid, factor: None))
    res = api.run(S0, plugin_solver, "4", 1e-4, revolutions=0.5, estimate_error=True)
    assert res.error_estimate.status == "none" and "no estimate" in res.error_estimate.why


def test_the_cli_prints_and_writes_the_estimate(capsys):
    import json

    assert main(["run", "--case", "S0", "--solver", "fem", "--grid", "6,4", "--dt", "5e-5",
                 "--revolutions", "1", "--estimate-error", "--json"]) == 0  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    assert out["estimate_status"] == "ok"
    assert out["error_estimate"] <= out["error_temporal"] + out["error_spatial"]
    assert out["order_temporal"] == pytest.approx(2.0, abs=0.5)
    assert main(["run", "--case", "L0", "--solver", "fem", "--grid", "6,4", "--dt", "1e-4",
                 "--revolutions", "1", "--estimate-error", "--json"]) == 0  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    assert out["error_estimate"] is None and out["estimate_status"] == "unreliable"
    assert main(["run", "--case", "S0", "--solver", "fem", "--grid", "6,4", "--dt", "5e-5",
                 "--revolutions", "1", "--estimate-error"]) == 0  # fmt: skip
    said = [line for line in capsys.readouterr().out.splitlines() if "error estimate" in line]
    assert len(said) == 1 and "of the discretisation only" in said[0]
    assert "NaN" not in json.dumps(out)
    assert np.isfinite(out["estimate_cost_ratio"])


@pytest.mark.parametrize("grid", [(6, 9), (10, 13)])
def test_a_coarse_grid_rounded_up_past_its_limit_is_taken_rounded_down(S0, grid):
    """At 0.99 of its largest step, halving 9 nodes to 5 (13 to 7) gives a coarser grid whose
    limit lies below 4 dt: the diagonal's coarse level is the count rounded down, and the
    estimate has a number within a factor 3 of the true error (it once gave up: "not
    admissible")."""
    s = get("fdm-variable")()
    dt = 0.99 * largest_dt(s, S0, grid)
    assert not s.stability(S0, refined_grid(s, grid, 0.5), 4.0 * dt).stable  # the case in point
    sol = s.solve(S0, grid, dt, S0.period, samples=2001)
    est = estimate_error(s, S0, grid, dt, sol)
    ref = get("fem")(time_order=4).solve(S0, *REFERENCES["S0"], S0.period, samples=2001)
    true = relative_errors(sol.t, sol.v_tip, ref.t, ref.v_tip)[0]
    assert est.status == "ok", est.why
    assert 1 / 3 < est.total / true < 3, (est.total, true)


def test_an_unusable_refinement_run_is_named_with_its_one_reason(S0, monkeypatch):
    from qrbench.solvers import estimate

    s = get("fdm-variable")()
    dt = 0.9 * largest_dt(s, S0, (2, 2))
    sol = s.solve(S0, (2, 2), dt, S0.period, samples=201)
    why = estimate_error(s, S0, (2, 2), dt, sol).why  # no grid coarser than the smallest
    assert "spatial: the refinement run - at dt" in why
    assert why.endswith(": no such grid (below the smallest, or beyond the largest)")
    monkeypatch.setattr(estimate, "MAX_WORK", 1.0)  # every finer level is over it
    g = (8, 8)
    dt = 0.9 * largest_dt(s, S0, g)
    sol = s.solve(S0, g, dt, S0.period, samples=201)
    why = estimate_error(s, S0, g, dt, sol).why
    assert "over 1 times the run's work" in why
    assert "predicted unstable" not in why and "did not complete" not in why
