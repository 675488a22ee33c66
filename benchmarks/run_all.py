"""Every registered solver on every built-in case at one representative stable setting:
the main job of ``make bench`` until the benchmark harness lands. Writes one CSV of t, v_tip,
x1 per run and ``summary.csv`` under the output folder, each atomically."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from solvers import base

from .cases import BUILTIN, load_case
from .io import atomic_write_csv

# (grid, dt [s]) per solver and case: the paper's settings where it gives them (Tables 1-2,
# section 5.2); the fixed grid on L0 relies on the crossing-capable default scheme
SETTINGS = {
    "fdm-fixed": {"S0": ("36", 5e-6), "S1": ("36", 5e-6), "L0": ("30", 2e-7)},
    "fdm-variable": {"S0": ("14,14", 5e-6), "S1": ("14,14", 5e-6), "L0": ("12,19", 2e-7)},
    "fem": {"S0": ("3,3", 5e-5), "S1": ("3,3", 5e-5), "L0": ("6,8", 1e-6)},
    "galerkin": {"S0": ("4", 2e-5), "S1": ("10", 2e-5), "L0": ("4", 2e-6)},
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="reports/out", help="output folder")
    parser.add_argument("--revolutions", type=float, default=5.0)
    args = parser.parse_args(argv)
    out = Path(args.out)
    rows = []
    for name in sorted(base.available()):
        solver = base.get(name)()
        for case in BUILTIN:
            if case not in SETTINGS.get(name, {}):
                print(f"{name} {case}: no representative setting, skipped")
                continue
            grid, dt = SETTINGS[name][case]
            mech = load_case(case)
            sol = solver.solve(mech, grid, dt, args.revolutions * mech.period, samples=4001)
            atomic_write_csv(out / f"{case}_{name}.csv",
                             {"t": sol.t, "v_tip": sol.v_tip, "x1": sol.x1})  # fmt: skip
            peak = float(np.max(np.abs(sol.v_tip)))
            rows.append({"case": case, "solver": name, "grid": grid, "dt": dt,
                         "status": sol.status, "steps": sol.steps, "max_abs_v_tip": peak,
                         "units": mech.length_unit, "cpu_s": sol.cpu_s})  # fmt: skip
            print(f"{case:3} {name:13} grid {grid:>6} dt {dt:g} s: {sol.status}, "
                  f"max |v_tip| {peak:.4g} {mech.length_unit}, solve {sol.cpu_s * 1e3:.1f} ms")
    atomic_write_csv(out / "summary.csv", {k: [r[k] for r in rows] for k in rows[0]})
    print(f"wrote {out / 'summary.csv'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
