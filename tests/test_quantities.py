"""The bench per quantity (docs/MODEL.md, section 10): every row carries the errors of the
joint moment and the joint force beside the tip's, each quantity has searches of its own,
and the report and ``--metric`` draw the time to accuracy per quantity."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from qrbench.harness.references import FLOOR, JUDGED_LOADS, METRICS, judge
from qrbench.records.store import load_results, load_search
from qrbench.reports.quantities import (
    QUANTITIES,
    searched_metrics,
    time_to_accuracy_of,
    winners,
)


def _reference() -> dict:
    t = np.array([0.0, 0.1, 0.2, 0.3])
    return {"t": t, "v": np.array([0.0, 1.0, -2.0, 1.0]), "err": 1e-6, "peak": 2.0,
            "error_key": "k", "load_t": t,
            "M_J": np.array([0.0, 2.0, -4.0, 1.0]), "M_max": np.array([0.0, 2.0, 4.0, 1.0]),
            "R_J": np.array([0.0, 10.0, -20.0, 5.0]),
            **{f"err_{name}": 1e-5 for name in JUDGED_LOADS}}  # fmt: skip


def test_a_rows_load_errors_are_the_largest_difference_over_the_largest_magnitude():
    """err_<load> is max |q - q_ref| over the load times / max |q_ref|, its claim floored
    at FLOOR times the reference's own error; a run whose times are the same sample times
    made as steps x another dt matches them; one that reports no loads has NaN errors and
    says "not reported"; a run whose loads stop short is not judged on them."""
    ref = _reference()
    t = np.array([0.0, 1, 2, 3]) * (0.1 / 3.0) * 3.0  # the same times, rounded otherwise
    loads = {"load_t": t, "M_J": np.array([0.0, 2.2, -4.0, 1.0]),
             "M_max": np.array([0.0, 2.0, 4.1, 1.0]),
             "R_J": np.array([0.0, 10.0, -20.0, 5.0 + 1e-5])}  # fmt: skip
    row = judge(ref["t"], ref["v"], True, ref, loads)
    assert row["loads"] == "reported"
    assert row["err_M_J"] == pytest.approx(0.2 / 4.0)
    assert row["err_M_max"] == pytest.approx(0.1 / 4.0)
    assert row["err_R_J"] == pytest.approx(1e-5 / 20.0)
    assert row["err_claim_M_J"] == row["err_M_J"]
    assert row["err_claim_R_J"] == pytest.approx(FLOOR * 1e-5)  # below the floor: the floor
    none = {"load_t": np.zeros(0), **{name: np.zeros(0) for name in JUDGED_LOADS}}
    silent = judge(ref["t"], ref["v"], True, ref, none)
    assert silent["loads"] == "not reported"
    assert all(math.isnan(silent[f"err_{n}"]) and math.isnan(silent[f"err_claim_{n}"])
               for n in JUDGED_LOADS)  # fmt: skip
    short = {name: values[:3] for name, values in loads.items()}
    assert math.isnan(judge(ref["t"], ref["v"], True, ref, short)["err_M_J"])


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    """A quick bench of S1 by galerkin, which reports loads, and fdm-fixed, which does not."""
    out = tmp_path_factory.mktemp("quantities")
    done = subprocess.run([sys.executable, "-m", "qrbench.cli.main", "bench", "--quick",
                           "--case", "S1", "--solver", "galerkin", "--solver", "fdm-fixed",
                           "--targets", "1e-2", "--out", str(out), "--metric", "moment",
                           "--metric", "joint_force"],
                          capture_output=True, text=True, timeout=900)  # fmt: skip
    assert done.returncode == 0, done.stderr
    return out, done.stdout


def test_every_row_carries_the_loads_errors_and_each_quantity_is_searched(bench):
    """galerkin's completed rows have finite load errors; fdm-fixed's say "not reported".
    Each method has a search per quantity: galerkin's moment search found a run meeting
    the target in its moment error, fdm-fixed's load searches end with the reason."""
    out, _ = bench
    frame, searched = load_results(out), load_search(out)
    done = frame[frame["status"] == "completed"]
    gal, fixed = done[done["solver"] == "galerkin"], done[done["solver"] == "fdm-fixed"]
    assert not gal.empty and not fixed.empty
    for name in JUDGED_LOADS:
        assert np.isfinite(gal[f"err_{name}"]).all() and (gal["loads"] == "reported").all()
        assert fixed[f"err_{name}"].isna().all() and (fixed["loads"] == "not reported").all()
    assert set(searched["metric"]) == set(METRICS)
    for metric, claim in METRICS.items():  # a search per option combination
        mine = searched[(searched["solver"] == "galerkin") & (searched["metric"] == metric)]
        assert mine["found"].all() and len(mine) >= 1
        for found in mine.itertuples():
            run = gal[(gal["grid"] == found.grid) & (gal["options"] == found.options)
                      & np.isclose(gal["dt"], found.dt, rtol=1e-9)]  # fmt: skip
            assert len(run) == 1 and run[claim].iloc[0] <= 1e-2
    silent = searched[(searched["solver"] == "fdm-fixed") & (searched["metric"] != "tip")]
    assert len(silent) == 2 and not silent["found"].any()
    assert silent["reason"].str.startswith("fdm-fixed reports no loads at S1 fdm-fixed").all()


def test_the_time_to_accuracy_and_its_winner_per_quantity(bench):
    """``bench --metric moment`` prints the moment's conclusions; the report's table of
    winners names, per quantity, the cheapest method of that quantity's own table, and
    says where the winner differs from the tip's. A bench that searched the tip alone has
    no such section, and ``report --metric moment`` of it is refused in one line."""
    out, stdout = bench
    frame, searched = load_results(out), load_search(out)
    assert f"by the error of the {QUANTITIES['moment']}" in stdout
    assert "not searched: fdm-fixed (fdm-fixed reports no loads" in stdout
    table = winners({m: time_to_accuracy_of(frame, searched, m)
                     for m in searched_metrics(searched)})
    assert len(table) == 1  # one case, one target
    cheapest = {}
    for metric, name in QUANTITIES.items():
        tta = time_to_accuracy_of(frame, searched, metric).dropna(subset=["cost_s"])
        best = tta.sort_values("cost_s").iloc[0]
        cheapest[metric] = best["solver"]
        assert table[name].iloc[0] == f"{best['solver']} ({best['cost_s'] * 1e3:.3g} ms)"
    changed = [QUANTITIES[m] for m in ("moment", "joint_force") if cheapest[m] != cheapest["tip"]]
    assert table["winner changes"].iloc[0] == (", ".join(changed) or "no")
    page = (out / "index.html").read_text()
    assert "Per quantity: the tip, the joint moment and the joint force" in page


def test_a_tip_only_bench_judges_no_loads_and_says_so(tmp_path, capsys):
    """``bench --quick`` searches the tip alone: its runs make no loads (their rows have no
    load errors), the report names the per-quantity section as absent, and
    ``report --metric moment`` is one line and exit 2."""
    from qrbench.cli.main import main

    out = tmp_path / "tip"
    assert main(["bench", "--quick", "--case", "S0", "--solver", "fem", "--targets", "1e-2",
                 "--out", str(out)]) == 0  # fmt: skip
    frame = load_results(out)
    assert "err_M_J" not in frame or frame["err_M_J"].isna().all()
    assert set(load_search(out)["metric"]) == {"tip"}
    assert "bench --metric adds a load" in (out / "index.html").read_text()
    capsys.readouterr()
    assert main(["report", "--out", str(out), "--metric", "moment"]) == 2
    assert capsys.readouterr().err.strip().endswith(
        "--metric moment: the bench in " + str(out) + " searched no run for it "
        "(qrbench bench --metric moment adds it)")
