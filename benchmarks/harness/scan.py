"""The frontier search checked against a dense scan of the same region (docs/harness/index.md,
"Is the search right?")."""

from __future__ import annotations

from pathlib import Path

from qrbench import registry
from qrbench.harness.frontier import make_search, option_axes
from qrbench.harness.matrix import DIVISORS, bench_case
from qrbench.harness.references import reference
from qrbench.records import store
from qrbench.solvers import base

SCAN_MARGIN = 1.25  # the scan also covers runs predicted a little dearer (timing noise)


def dense_scan(out: Path, case_name: str, solver_name: str, target: float,
               max_run_s: float) -> dict:  # fmt: skip
    """The frontier search's cheapest run at ``target`` against a dense scan of the same
    region: every grid of the ladder x every candidate step predicted to cost less than
    ``SCAN_MARGIN`` times the search's answer (rows are shared with ``bench`` through the
    folder's store)."""
    case = bench_case(case_name)
    registry.get(solver_name)
    lines, ratios = [], []
    with store.exclusive(out):
        reference(case, out)
        for opts in option_axes(solver_name):
            fs = make_search(case, solver_name, opts, out, max_run_s)
            found = fs.cheapest(target)
            name = f"{case.label} {solver_name}" + "".join(f" {k}={v}" for k, v in opts)
            if found is None:
                lines.append(f"{name}: target {target:g} not reached within {max_run_s:g} s "
                             "per run; nothing to scan")  # fmt: skip
                continue
            searched = len(fs.memo)
            bound = SCAN_MARGIN * found.point.cost
            best = fs.scan(target, bound) or found  # the answer itself may fall outside
            ratio = found.point.cost / best.point.cost
            ratios.append(ratio)
            grids = sorted({g for g, _ in fs.memo}, key=fs.grids.index)
            dts = sorted(case.sample_dt / DIVISORS[i] for _, i in fs.memo)

            def what(f) -> str:
                return (f"{base.Solver.grid_str(f.grid)} @ {case.sample_dt / DIVISORS[f.index]:.4g}"
                        f" s, {f.point.cost * 1e3:.3g} ms, error {f.point.err:.2e}")

            lines.append(
                f"{name}, target {target:g}: search {what(found)} ({searched} runs); dense scan "
                f"of {len(fs.memo)} runs (grids {base.Solver.grid_str(grids[0])} .. "
                f"{base.Solver.grid_str(grids[-1])}, dt {dts[0]:.3g} .. {dts[-1]:.3g} s, every "
                f"run predicted under {bound * 1e3:.3g} ms): {what(best)}; "
                f"search / scan = {ratio:.2f}")  # fmt: skip
    return {"text": "\n".join(lines), "ratios": ratios}
