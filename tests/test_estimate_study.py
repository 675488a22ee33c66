"""The bench's error-estimate study (``qrbench.studies.estimates``): rows keyed by what determines
them and reused, the judged set and its summary, the figure."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from qrbench.harness.matrix import Run
from qrbench.reports.estimates import estimate_figure, estimate_summary, judged
from qrbench.studies import estimates


def test_a_row_is_made_once_and_a_changed_run_is_made_again(tmp_path, monkeypatch):
    case = estimates.study_case("S0")
    run = Run("S0", "fem", "3,3", case.sample_dt / 4, (), ("estimate",))
    first = estimates.estimate_row(case, run, tmp_path)
    assert first["estimate_status"] == "ok" and first["err_true"] > 0
    assert 1 / 3 < first["error_estimate"] / first["err_true"] < 3

    def refuse(*args, **kwargs):
        raise AssertionError("a stored row was made again")

    monkeypatch.setattr(estimates, "estimate_error", refuse)
    again = estimates.estimate_row(case, run, tmp_path)
    assert again["key"] == first["key"] and again["error_estimate"] == first["error_estimate"]
    changed = Run("S0", "fem", "3,3", case.sample_dt / 8, (), ("estimate",))
    with pytest.raises(AssertionError, match="made again"):  # a new identity: made
        estimates.estimate_row(case, changed, tmp_path)


def test_the_study_declares_cases_of_every_kind_and_each_methods_settings():
    names = estimates.study_cases(quick=False)
    assert {"S0", "S1", "L0"} <= set(names) and any(n.startswith("study/") for n in names)
    for name in names:
        assert estimates.study_case(name).mech.theta_dot > 0
    runs = estimates.study_runs(estimates.study_case("S0"), quick=True)
    assert {r.solver for r in runs} == {"fem", "galerkin", "fdm-fixed", "fdm-variable"}


def test_the_summary_judges_only_runs_the_reference_resolves():
    rows = pd.DataFrame({
        "case": ["S0"] * 6, "solver": ["fem"] * 3 + ["galerkin"] * 3,
        "status": ["completed"] * 5 + ["diverged"], "predicted_stable": [True] * 6,
        "err_true": [1e-3, 1e-4, 1e-7, 1e-3, 2e-3, np.nan],  # 1e-7: below the range
        "ref_err": [1e-6] * 4 + [1e-3, 1e-6],  # the 5th: the reference cannot tell
        "error_estimate": [1.5e-3, 5e-4, 1e-7, np.nan, 2e-3, np.nan],
        "estimate_status": ["ok", "ok", "ok", "unreliable", "ok", "unreliable"]})
    assert list(judged(rows).index) == [0, 1, 3]
    assert list(judged(rows.assign(predicted_stable=[False] + [True] * 5)).index) == [1, 3]
    table = estimate_summary(rows).set_index("method")
    assert table.loc["fem", "judged runs"] == 2 and table.loc["fem", "within x3"] == "50%"
    assert table.loc["galerkin", "unreliable"] == 1 and table.loc["all", "judged runs"] == 3
    fig = estimate_figure(rows)
    assert len([ax for ax in fig.axes if ax.get_visible()]) == 2
