"""The report's generated sentences say what the rows say."""

from __future__ import annotations

import math

import pandas as pd

from qrbench.reports.build import higher_order_verdict


def test_the_fourth_order_verdict_reads_the_cheapest_runs():
    nan = math.nan
    rows = [  # case, target, solver, grid, dt, cpu
        ("S0", 1e-3, "fdm-variable-4", "8,8", 1e-5, 2e-3),
        ("S0", 1e-3, "fem", "3,2", 5e-5, 1e-3),
        ("S0", 1e-3, "galerkin", "4", 2.5e-4, 4e-3),
        ("S0", 1e-4, "fdm-variable-4", "not reached", nan, nan),
        ("S0", 1e-4, "fem", "9,6", 1.25e-4, 1.3e-2),
        ("S0", 1e-2, "fdm-variable-4", "6,6", 2e-5, 1e-6),  # not a target asked about
        ("S0", 1e-2, "fem", "1,1", 5e-4, 1e-3),
        ("S1", 1e-3, "fdm-variable-4", "9,6", 3e-5, 5e-3),
        ("S1", 1e-3, "fem", "not reached", nan, nan),
        ("S1", 1e-3, "galerkin", "1", 5e-4, 1e-3),
    ]
    table = pd.DataFrame(rows, columns=["case", "target", "solver", "grid", "dt", "cpu_s_min"])
    text = higher_order_verdict(table)
    assert "* S0, 0.10%: fdm-variable-4 8,8 at dt = 1e-05 s, 2 ms: x2.00 fem's 1 ms, x0.50 " \
           "galerkin's 4 ms." in text
    assert "* S0, 0.01%: fdm-variable-4 did not reach it." in text
    assert "1.00%" not in text
    assert text.rstrip().endswith("At 0.10% and 0.01%, fdm-variable-4 beats fem on S1 0.10%; "
                                  "beats galerkin on S0 0.10%.")  # fmt: skip
