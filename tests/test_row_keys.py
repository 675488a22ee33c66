"""A stored row is reused only when everything that determined it is the same: the run, the
code and the conditions it was measured under (``timing.Conditions``: the run limit and an
injected slowdown), which its bench reads once and hands to every task."""

from __future__ import annotations

import subprocess
import sys

import pytest

from qrbench.harness.matrix import Run, bench_case
from qrbench.harness.runs import evaluate
from qrbench.timing import protocol as timing
from qrbench.timing.protocol import Conditions, under

RUN = Run("S0", "galerkin", "2", 5e-5)


@pytest.fixture(scope="module")
def case():
    return bench_case("S0")


def row_under(handed: Conditions, case, out):
    return under(handed, evaluate, case, RUN, out)


def test_a_row_failed_under_a_run_limit_is_measured_again_without_it(case, tmp_path):
    failed = row_under(Conditions(run_limit_s=1e-6), case, tmp_path)
    assert failed["status"] == "failed" and "QRBENCH_RUN_LIMIT_S" in failed["reason"]
    again = row_under(Conditions(), case, tmp_path)
    assert again["measured"] and again["status"] == "completed" and again["key"] != failed["key"]
    assert not row_under(Conditions(), case, tmp_path)["measured"]  # the same: reused
    assert not row_under(Conditions(run_limit_s=1e-6), case, tmp_path)["measured"]


def test_a_row_timed_under_an_injected_slowdown_is_not_reused_by_a_plain_bench(case, tmp_path):
    slowed = row_under(Conditions(slowdown="galerkin=3"), case, tmp_path)
    plain = row_under(Conditions(), case, tmp_path)
    assert plain["measured"] and plain["key"] != slowed["key"]
    # another solver's slowdown is no condition of galerkin's rows
    assert not row_under(Conditions(slowdown="fem=3"), case, tmp_path)["measured"]


def test_the_handed_conditions_decide_not_the_workers_environment(case, tmp_path, monkeypatch):
    """A plug-in that sets os.environ in a worker changes no later row of the bench."""
    monkeypatch.setenv("QRBENCH_RUN_LIMIT_S", "1e-6")
    monkeypatch.setenv("QRBENCH_SLOWDOWN", "7")
    row = row_under(Conditions(), case, tmp_path)
    assert row["status"] == "completed" and row["measured"]
    monkeypatch.delenv("QRBENCH_RUN_LIMIT_S")
    monkeypatch.delenv("QRBENCH_SLOWDOWN")
    assert timing.conditions() == Conditions()
    assert not evaluate(case, RUN, tmp_path)["measured"]  # the same conditions: the same row


@pytest.mark.parametrize(("name", "value"), [
    ("QRBENCH_RUN_LIMIT_S", "0"), ("QRBENCH_RUN_LIMIT_S", "soon"), ("QRBENCH_RUN_LIMIT_S", "nan"),
    ("QRBENCH_SLOWDOWN", "fem=x"), ("QRBENCH_SLOWDOWN", "0"), ("QRBENCH_SLOWDOWN", "fem=2,3"),
])  # fmt: skip
def test_a_malformed_setting_is_one_line_before_any_work(tmp_path, name, value):
    import os

    done = subprocess.run([sys.executable, "-m", "qrbench.cli.main", "bench", "--quick", "--case",
                           "S0", "--solver", "galerkin", "--out", str(tmp_path / "b")],
                          env={**os.environ, name: value}, capture_output=True, text=True,
                          timeout=120)  # fmt: skip
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and name in done.stderr
    assert not (tmp_path / "b" / "rows").exists()


def _edit(path, change) -> None:
    import json

    row = json.loads(path.read_text())
    change(row)
    path.write_text(json.dumps(row))


def _resealed(change):
    """An edit that also writes the checksum of the edited fields (a row as a writer that
    forgot a field would store it)."""
    from qrbench.records.store import _checksum

    def edit(row):
        change(row)
        row["checksum"] = _checksum(row)

    return edit


@pytest.mark.parametrize(("change", "said"), [
    (lambda r: r.update(cost_s=1e-6), "do not match its checksum"),
    (lambda r: r.update(err_max_rel=1e-5), "do not match its checksum"),
    (lambda r: r.pop("checksum"), "do not match its checksum"),
    (_resealed(lambda r: r.pop("status")), "lacks status"),
    (_resealed(lambda r: r.pop("err_claim")), "lacks err_claim"),
    (_resealed(lambda r: r.pop("grid")), "lacks grid"),
    (_resealed(lambda r: r.update(cost_s=None)), "lacks cost_s"),
    (_resealed(lambda r: r.update(err_max_rel="0.1")), "lacks err_max_rel"),
])  # fmt: skip
def test_a_stored_row_that_is_not_as_measured_is_measured_again_and_said(case, tmp_path,
                                                                         capsys, change, said):
    from qrbench.records.store import row_path

    first = evaluate(case, RUN, tmp_path)
    _edit(row_path(tmp_path, first["key"]), change)
    capsys.readouterr()
    again = evaluate(case, RUN, tmp_path)
    err = capsys.readouterr().err
    assert again["measured"] and said in err and str(row_path(tmp_path, first["key"])) in err
    assert again["cost_s"] > 1e-5 and again["err_max_rel"] == pytest.approx(
        first["err_max_rel"], rel=1e-6)
    assert not evaluate(case, RUN, tmp_path)["measured"]  # stored anew, whole: reused
