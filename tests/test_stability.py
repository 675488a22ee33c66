"""The paper's stability tables and limits, reproduced from the case files alone, through
the library and through ``qrbench plan --json``."""

from __future__ import annotations

import json

import pytest

from qrbench.cli.main import main
from qrbench.registry import get
from qrbench.solvers import stability
from qrbench.solvers.planner import largest_dt, nearest_stable

# Table 1: k, N_f, mu_f, geometry (29) satisfied, stable
TABLE_1 = [
    (5e-6, 12, 0.0514, True, True), (5e-6, 24, 0.2056, True, True),
    (5e-6, 36, 0.4627, True, True), (5e-6, 10, 0.0357, False, False),
    (5e-6, 37, 0.4888, False, False), (5e-6, 38, 0.5155, False, False),
    (2e-6, 12, 0.0206, True, True), (2e-6, 36, 0.1851, True, True),
    (2e-6, 59, 0.4971, True, True), (2e-6, 10, 0.0143, False, False),
    (2e-6, 60, 0.5141, False, False),
]  # fmt: skip

# Table 2: k, n, m, mu_v1, mu_v2, stable
TABLE_2 = [
    (5e-6, 3, 3, 0.0091, 0.0207, True), (5e-6, 6, 6, 0.0364, 0.0828, True),
    (5e-6, 14, 14, 0.1983, 0.4507, True), (5e-6, 22, 14, 0.4898, 0.4507, True),
    (5e-6, 23, 3, 0.5353, 0.0207, False), (5e-6, 3, 15, 0.0091, 0.5174, False),
    (5e-6, 23, 15, 0.5353, 0.5174, False),
    (2e-6, 3, 3, 0.0036, 0.0083, True), (2e-6, 6, 6, 0.0146, 0.0331, True),
    (2e-6, 23, 23, 0.2141, 0.4866, True), (2e-6, 35, 23, 0.4959, 0.4866, True),
    (2e-6, 36, 3, 0.5246, 0.0083, False), (2e-6, 3, 24, 0.0036, 0.5298, False),
    (2e-6, 36, 24, 0.5246, 0.5298, False),
]  # fmt: skip

# Section 5.1, plus 35 (docs/MODEL.md, slip 4); every N_f >= 67 violates too
VIOLATE_51 = {5, 10, 15, 20, 25, 30, 35, 37, 38, 40, 42, 43, 45, 47, 48, 50, 52, 53, 55, 57,
              58, 60, 62, 63, 65}  # fmt: skip


def plan_json(capsys, *args):
    assert main(["plan", "--json", *args]) == 0
    return {row["grid"]: row for row in json.loads(capsys.readouterr().out)}


@pytest.mark.parametrize("k", [5e-6, 2e-6])
def test_table_1_through_the_cli(capsys, k):
    strict = plan_json(capsys, "--case", "S0", "--solver", "fdm-fixed", "--dt", str(k),
                       "--set", "strict_geometry=true")  # fmt: skip
    default = plan_json(capsys, "--case", "S0", "--solver", "fdm-fixed", "--dt", str(k))
    for kk, N, mu, geo, stable in TABLE_1:
        if kk != k:
            continue
        row = strict[str(N)]
        assert round(row["mu_f"], 4) == mu and row["geometry_ok"] is geo
        assert row["stable"] is stable, f"N_f = {N}"
        # beyond the paper: the default scheme survives node crossings, only mu_f counts
        assert default[str(N)]["stable"] is (mu < 0.5)


@pytest.mark.parametrize("k", [5e-6, 2e-6])
def test_table_2_through_the_cli(capsys, k):
    rows = plan_json(capsys, "--case", "S0", "--solver", "fdm-variable", "--dt", str(k))
    for kk, n, m, mu1, mu2, stable in TABLE_2:
        if kk != k:
            continue
        row = rows[f"{n},{m}"]
        assert (round(row["mu_v1"], 4), round(row["mu_v2"], 4)) == (mu1, mu2)
        assert row["stable"] is stable, f"n,m = {n},{m}"


def test_section_5_1_geometry_list(S0, capsys):
    rows = plan_json(capsys, "--case", "S0", "--solver", "fdm-fixed", "--dt", "5e-6",
                     "--max-grid", "120")  # fmt: skip
    violating = {int(g) for g, r in rows.items() if not r["geometry_ok"]}
    assert violating == VIOLATE_51 | set(range(67, 121))
    assert 35 * (S0.H - S0.r) < 21 < 35 * (S0.H + S0.r)  # node 21 lies in the joint's range


def test_section_5_2_large_crank_limits(L0):
    for k, n_max, m_max in [(2e-6, 4, 6), (2e-7, 12, 19)]:
        assert stability.mu_v1(L0, n_max, k) < 0.5 <= stability.mu_v1(L0, n_max + 1, k)
        assert stability.mu_v2(L0, m_max, k) < 0.5 <= stability.mu_v2(L0, m_max + 1, k)


def test_largest_stable_step_and_nearest_grids(S0):
    fixed, variable = get("fdm-fixed")(), get("fdm-variable")()
    k36 = largest_dt(fixed, S0, (36,))
    assert stability.mu_f(S0, 36, k36) == pytest.approx(0.5)
    k = largest_dt(variable, S0, (14, 14))
    assert max(stability.mu_v1(S0, 14, k), stability.mu_v2(S0, 14, k)) == pytest.approx(0.5)
    assert nearest_stable(variable, S0, (23, 3), 5e-6)[0] == "22,3"
    strict = get("fdm-fixed")(strict_geometry=True)
    assert largest_dt(strict, S0, (37,)) == 0.0  # no step cures a geometry violation
    assert nearest_stable(strict, S0, (37,), 5e-6) == ["36", "34", "33"]


@pytest.mark.parametrize("case", ["S0", "S1"])
@pytest.mark.parametrize("solver, limit_grid", [("fdm-fixed", (200,)), ("fdm-variable", (40, 40))])
def test_the_planners_suggestions_run(request, case, solver, limit_grid):
    """At a step 1e-4 under the limit of ``limit_grid``, the grids the planner names as
    nearest admissible to the next finer one run a revolution bounded; the fixed grid's
    criterion is sharp (its joint stencils stay inside it), so that finer grid, forced,
    diverges within the revolution."""
    mech = request.getfixturevalue(case)
    s = get(solver)()
    dt = (1.0 - 1e-4) * largest_dt(s, mech, limit_grid)
    refused = tuple(g + 1 for g in limit_grid)
    assert not s.stability(mech, refused, dt).stable
    near = nearest_stable(s, mech, refused, dt)
    assert s.grid_str(limit_grid) in near
    for spec in near:
        sol = s.solve(mech, spec, dt, mech.period, samples=101)
        assert sol.completed and sol.max_abs_v_tip < 0.01 * mech.L, spec
    if solver == "fdm-fixed":
        sol = s.solve(mech, refused, dt, mech.period, samples=101)
        assert not sol.completed and sol.t_diverged < mech.period
