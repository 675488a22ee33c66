"""Solve-time benchmarks (pytest-benchmark): the paper's CPU-time settings of section 5.1,
five revolutions of S0 after compilation. Run with ``make bench``; not part of ``make test``."""

from __future__ import annotations

import pytest

from benchmarks.cases import load_case
from solvers import base

PAPER = [
    # solver, grid, dt [s], the paper's CPU time for the same run [s]
    ("fdm-fixed", "36", 5e-6, 41.0),
    ("fdm-variable", "14,14", 5e-6, 406.0),
]


@pytest.mark.parametrize("solver, grid, dt, paper_s", PAPER, ids=[p[0] for p in PAPER])
def test_s0_five_revolutions(benchmark, solver, grid, dt, paper_s):
    mech = load_case("S0")
    s = base.get(solver)()
    t_end = 5 * mech.period
    s.solve(mech, grid, dt, t_end)  # compile or load from cache outside the timing
    sol = benchmark.pedantic(s.solve, args=(mech, grid, dt, t_end), rounds=15, iterations=1,
                             warmup_rounds=2)  # fmt: skip
    assert sol.completed
    benchmark.extra_info.update({"case": "S0", "grid": grid, "dt": dt, "paper_s": paper_s,
                                 "solve_cpu_s": sol.cpu_s})  # fmt: skip
