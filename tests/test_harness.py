"""The harness and its report: rows, resume after an interruption, the self-contained page,
and the timing-regression check failing on an injected slowdown."""

from __future__ import annotations

import re

import pandas as pd
import pytest

from benchmarks import check, harness, sweep
from benchmarks.matrix import Run
from reports.build import SECTIONS, build

SMALL = [
    Run("S0", "fdm-fixed", "36", 5e-6, "paper"),
    Run("S0", "fdm-fixed", "38", 5e-6, "paper"),  # predicted unstable, forced: diverges
    Run("S0", "fdm-variable", "14,14", 5e-6, "paper"),
    Run("S0", "fem", "3,3", 5e-5, "paper"),
    Run("S0", "galerkin", "2", 5e-5),
]


@pytest.fixture
def cheap_reference(monkeypatch):
    monkeypatch.setitem(harness.REFERENCE, "S0", (Run("S0", "fem", "4,3", 2e-5),
                                                  Run("S0", "fem", "6,4", 1e-5)))  # fmt: skip
    monkeypatch.setattr(harness, "MIN_TOTAL_S", 0.0)


def test_rows_resume_and_report(tmp_path, cheap_reference, monkeypatch):
    real = harness.measure

    def interrupted(run, out):
        if run.solver == "galerkin":
            raise RuntimeError("interrupted")
        return real(run, out)

    monkeypatch.setattr(harness, "measure", interrupted)
    with pytest.raises(RuntimeError, match="interrupted"):
        harness.run_matrix(tmp_path, workers=1, matrix=SMALL)
    first = pd.read_csv(tmp_path / "results.csv")
    assert 1 <= len(first) <= 4 and "galerkin" not in set(first["solver"])

    monkeypatch.setattr(harness, "measure", real)
    frame = harness.run_matrix(tmp_path, workers=1, matrix=SMALL)
    assert sorted(frame["key"]) == sorted(r.key for r in SMALL)  # each run exactly once
    again = frame.set_index("key").loc[first["key"]]
    assert (again["cpu_s_min"].to_numpy() == first["cpu_s_min"].to_numpy()).all()  # not rerun

    for col in ("case", "solver", "grid", "dt", "steps", "status", "t_diverged",
                "predicted_stable", "observed_stable", "cpu_s_min", "cpu_s_median", "cpu_s_max",
                "repeats", "compile_s", "err_max_rel", "err_rms_rel", "peak_rss_mb", "version",
                "numpy", "numba", "python"):  # fmt: skip
        assert col in frame, col
    div = frame[frame["grid"] == "38"].iloc[0]
    assert div["status"] == "diverged"
    assert not div["predicted_stable"] and not div["observed_stable"]
    ok = frame[frame["status"] == "completed"]
    assert (ok["err_max_rel"] > 0).all() and (ok["repeats"] >= harness.MIN_REPEATS).all()
    assert (ok["cpu_s_min"] <= ok["cpu_s_median"]).all()

    study = sweep.floquet_chart("S0", "galerkin", "2", ["theta_dot=100:300:100"])
    for i, (col, value) in enumerate((("case", "S0"), ("solver", "galerkin"), ("grid", "2"))):
        study.insert(i, col, value)
    study.to_csv(tmp_path / "floquet_S0_test.csv", index=False)
    page = build(tmp_path).read_text()
    for section in SECTIONS:
        assert f'id="{section}"' in page, section
    chunks = re.split(r'<h2 id="', page)[1:]
    for chunk in chunks:
        name = chunk.split('"')[0]
        if name != "peer":
            assert "<img" in chunk or "<table" in chunk, name
    assert page.count("<img") >= 5 and page.count("<table") >= 4
    assert not re.search(r'(src|href)\s*=\s*["\']?(https?:|//)', page)
    assert "<script" not in page and "@import" not in page


def test_regression_check_catches_an_injected_slowdown(tmp_path, monkeypatch, capsys):
    baseline = tmp_path / "baseline.json"
    args = ["--baseline", str(baseline), "--solver", "fdm-fixed"]
    assert check.main([*args, "--write"]) == 0
    assert check.main(args) == 0
    monkeypatch.setenv("QRBENCH_SLOWDOWN", "4")
    assert check.main(args) == 1
    assert "SLOWER" in capsys.readouterr().out
