"""``qrbench compare``'s significance: a change counts only beyond ``timing.NOISE`` (or
its square root, when the run's whole chain moved beyond it) and outside both sides'
spreads, in calibrated times where both rows have them. What two benches of one machine
show (none between the same code, exactly the slowed solver's rows after a 2x slowdown) is
a claim about that machine's timing, checked by ``make timing-check``
(``qrbench.checks.claims``), not here."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from qrbench.checks.compare import compare


def side(ratios, spread=0.02, chains=None, raw=None) -> pd.DataFrame:
    """Rows of S0 runs with calibrated ratios ``ratios``, relative spread ``spread``, each
    in its own chain (solver) unless ``chains`` names them."""
    r, spread = np.asarray(ratios, float), np.asarray(spread, float)
    solver = chains or [f"m{i}" for i in range(len(r))]
    return pd.DataFrame({"run": [f"S0 {s} {i}" for i, s in enumerate(solver)], "case": "S0",
                         "solver": solver, "options": "", "status": "completed",
                         "cpu_s_min": r * 1e-3 if raw is None else raw, "err_max_rel": 1e-3,
                         "cpu_ratio": r, "cpu_ratio_q1": r * (1 - spread),
                         "cpu_ratio_q3": r * (1 + spread), "machine": "m"})  # fmt: skip


def test_only_a_change_beyond_the_noise_and_outside_both_spreads_is_significant():
    old = side([1.0, 1.0, 1.0, 1.0])
    new = side([1.4, 2.0, 2.0, 0.5], spread=[0.02, 0.02, 0.6, 0.02])
    table = compare(old, new)
    # x1.4 is within the noise; x2 with a spread reaching back to 0.8 is not told apart
    assert dict(zip(table["run"], table["mark"], strict=True)) == {
        "S0 m0 0": " ", "S0 m1 1": "+", "S0 m2 2": " ", "S0 m3 3": "-"}


def test_a_chain_that_moved_as_a_whole_counts_its_runs_from_the_square_root():
    chains = ["fem"] * 5 + ["galerkin"] * 5
    old = side([1.0] * 10, chains=chains)
    new = side([1.4, 1.6, 2.0, 1.9, 1.15] + [1.4, 1.1, 1.0, 0.95, 1.05], chains=chains)
    marks = compare(old, new).set_index("run")["mark"]
    # fem's median is x1.6: its runs beyond x1.22 count; x1.15 does not
    assert [marks[f"S0 fem {i}"] for i in range(5)] == ["+", "+", "+", "+", " "]
    # galerkin's median is x1.05: its x1.4 is a single run's noise
    assert (marks[[f"S0 galerkin {i}" for i in range(5, 10)]] == " ").all()


def test_calibrated_times_decide_where_both_sides_have_them():
    # the machine ran twice as slow for the second bench: raw times double, ratios do not
    old, new = side([1.0, 1.0]), side([1.05, 0.97], raw=np.array([2e-3, 2e-3]))
    table = compare(old, new)
    assert (table["mark"] == " ").all() and table["calibrated"].all()
    bare = new.drop(columns=["cpu_ratio", "cpu_ratio_q1", "cpu_ratio_q3"])
    assert (compare(old, bare)["mark"] == "+").all()  # raw minimums, no spread: x2


def run_bench(out):
    done = subprocess.run([sys.executable, "-m", "qrbench.cli.main", "bench", "--quick", "--case",
                           "S0", "--solver", "fem", "--out", str(out), "--no-report"],
                          capture_output=True, text=True, timeout=600)  # fmt: skip
    assert done.returncode == 0, done.stderr


@pytest.fixture(scope="module")
def benches(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("benches")
    run_bench(tmp / "a")
    return tmp


def test_nothing_in_common_says_why(benches, tmp_path):
    from qrbench.checks.compare import main

    frame = pd.read_csv(benches / "a" / "results.csv")
    frame["case"] = "L0"
    frame["run"] = frame["run"].str.replace("S0 ", "L0 ", regex=False)
    frame.to_csv(tmp_path / "other.csv", index=False)
    text = main(str(benches / "a"), str(tmp_path / "other.csv"), tmp_path / "none.parquet")
    assert text.startswith("0 runs in both:") and "cases S0" in text and "cases L0" in text
    assert "bench the same cases and solvers" in text
