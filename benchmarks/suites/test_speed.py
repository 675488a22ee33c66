"""Solve-time benchmarks (pytest-benchmark): the paper's CPU-time settings of section 5.1,
five revolutions of S0 after compilation, and the FEM's cost per step against its size.
Run with ``make bench``; not part of ``make test``."""

from __future__ import annotations

import numpy as np
import pytest

from qrbench.cases import load_case
from qrbench.core import base

PAPER = [
    # solver, grid, dt [s], the paper's CPU time for the same run [s]
    ("fdm-fixed", "36", 5e-6, 41.0),
    ("fdm-variable", "14,14", 5e-6, 406.0),
    ("fem", "3,3", 5e-5, 569.0),
    # the fewest modes within 1 % of the converged response (0.85 %, tests/test_galerkin.py)
    ("galerkin", "2", 5e-5, None),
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
                                 "solve_cpu_s": sol.cpu_s, "setup_s": sol.setup_s})  # fmt: skip
    fresh = base.get(solver)().solve(mech, grid, dt, t_end)  # a new solver sets up anew
    print(f"\n{solver} {grid}: one-off setup {fresh.setup_s:.3f} s cpu (galerkin: its tables)")


def test_fem_cost_per_step_scaling(benchmark):
    """CPU seconds per step (minimum of 5) for n,n elements; the fitted exponent in n goes
    to extra_info and is printed."""
    mech = load_case("S0")
    s = base.get("fem")()
    sizes = (4, 8, 16, 32, 64)
    per_step = []
    for n in sizes:
        s.solve(mech, f"{n},{n}", 5e-5, 0.1 * mech.period)
        runs = [s.solve(mech, f"{n},{n}", 5e-5, mech.period) for _ in range(5)]
        per_step.append(min(r.cpu_s for r in runs) / runs[0].steps)
    exponent = float(np.polyfit(np.log(sizes), np.log(per_step), 1)[0])
    benchmark.pedantic(s.solve, args=(mech, "64,64", 5e-5, mech.period), rounds=5)
    benchmark.extra_info.update({"elements_per_region": list(sizes),
                                 "cpu_s_per_step": per_step, "exponent": exponent})  # fmt: skip
    table = ", ".join(f"{n}: {t * 1e6:.2f}" for n, t in zip(sizes, per_step, strict=True))
    print(f"\nfem cost per step [us] by elements per region: {table}; exponent {exponent:.2f}")
