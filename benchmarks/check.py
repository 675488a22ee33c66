"""Timing regression check: each solver's representative run, timed against a small fixed
calibration workload in turn, as a ratio, the lowest of three fresh processes; the ratios are
compared with the committed
baseline (``benchmarks/baseline.json``) and any solver more than 1.5 times slower than its
baseline ratio fails the check. Ratios, not seconds, so a busier or slower machine moves both
sides alike. ``QRBENCH_SLOWDOWN=k`` repeats each timed solve k times (to show a failure)."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numba
import numpy as np

from .cases import load_case
from .core import base
from .io import atomic_write
from .matrix import representative

BASELINE = Path(__file__).with_name("baseline.json")
THRESHOLD = 1.5
PROCESSES = 3  # fresh interpreters per check (``measure_fresh``)


@numba.njit(cache=True)
def _calibration_loop(n):
    """A compiled stencil sweep of the same kind as the solvers' loops."""
    v = np.zeros(64)
    w = np.zeros(64)
    v[10] = 1.0
    for _ in range(n):
        for i in range(2, 62):
            w[i] = 0.5 * v[i] + 0.1 * (v[i - 2] - 4.0 * (v[i - 1] + v[i + 1]) + v[i + 2])
        v, w = w, v
    return v[10]


def _cpu(fn) -> float:
    t0 = time.process_time()
    fn()
    return time.process_time() - t0


def _min_ratio(fn, repeats: int) -> float:
    """The minimum CPU time of ``fn`` over that of the calibration, the two timed in turn:
    a change of the machine's speed during the measurement (a neighbour's load, the clock)
    then moves both minima alike, where timing the calibration once first let it move one
    (the check failed on a clean clone with a solver 1.56 times its baseline whose code had
    not changed, while an unchanged one moved 1.48 times)."""
    best, calib = np.inf, np.inf
    for _ in range(repeats):
        calib = min(calib, _cpu(lambda: _calibration_loop(200_000)))
        best = min(best, _cpu(fn))
    return best / calib


def measure(repeats: int = 9, solvers: tuple[str, ...] | None = None) -> dict[str, float]:
    """CPU-time ratio solver / calibration for each representative run."""
    _calibration_loop(10)
    slow = int(os.environ.get("QRBENCH_SLOWDOWN", "1"))
    ratios = {}
    for name, run in representative().items():
        if solvers is not None and name not in solvers:
            continue
        mech, grid, dt = load_case(run.case), run.grid, run.dt
        solver = base.get(name)()
        t_end = 5 * mech.period
        solver.solve(mech, grid, dt, t_end)  # compile, tables

        def run(solver=solver, mech=mech, grid=grid, dt=dt, t_end=t_end):
            for _ in range(slow):
                solver.solve(mech, grid, dt, t_end)

        ratios[name] = _min_ratio(run, repeats)
    return ratios


def measure_fresh(solvers: tuple[str, ...] | None = None, processes: int = PROCESSES
                  ) -> dict[str, float]:  # fmt: skip
    """``measure`` in ``processes`` fresh interpreters, one after another, and each solver's
    lowest ratio: a process's own memory layout moves a compiled loop's speed by up to a
    third (fdm-variable 1.23 to 1.73 in four runs of one commit), and the best of several is
    what the code can do."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=1, mp_context=spawn, max_tasks_per_child=1) as pool:
        runs = [pool.submit(measure, solvers=solvers).result() for _ in range(processes)]
    return {name: min(r[name] for r in runs) for name in runs[0]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help="rewrite the baseline")
    parser.add_argument("--baseline", default=str(BASELINE))
    parser.add_argument("--solver", action="append", help="check only these (repeatable)")
    args = parser.parse_args(argv)
    ratios = measure_fresh(solvers=tuple(args.solver) if args.solver else None)
    path = Path(args.baseline)
    if args.write:
        text = json.dumps({"threshold": THRESHOLD, "ratios": ratios}, indent=1) + "\n"
        atomic_write(path, lambda tmp: tmp.write_text(text))
        print(f"wrote {path}: " + ", ".join(f"{k} {v:.3g}" for k, v in ratios.items()))
        return 0
    if not path.exists():
        print(f"bench-check: no baseline at {path} (make bench-baseline)", file=sys.stderr)
        return 2
    baseline = json.loads(path.read_text())["ratios"]
    failed = []
    for name, ratio in ratios.items():
        if name not in baseline:
            print(f"{name:13} ratio {ratio:8.3g}  (no baseline)")
            continue
        change = ratio / baseline[name]
        verdict = "ok" if change <= THRESHOLD else "SLOWER"
        print(f"{name:13} ratio {ratio:8.3g}  baseline {baseline[name]:8.3g}  "
              f"x{change:5.2f}  {verdict}")  # fmt: skip
        if change > THRESHOLD:
            failed.append(name)
    if failed:
        print(f"bench-check: {', '.join(failed)} more than {THRESHOLD}x slower than the baseline",
              file=sys.stderr)  # fmt: skip
        return 1
    print("bench-check: all solvers within the baseline")
    return 0


if __name__ == "__main__":
    sys.exit(main())
