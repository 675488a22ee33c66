"""``qrbench compare OLD NEW``: two sets of benchmark rows side by side, in the manner of
``asv compare``: per run the CPU-time ratio, the error change and any status change, and
a summary line.

OLD and NEW are each an output folder (its ``results.csv``), a results file (CSV or
Parquet), or a commit (anything git resolves, such as ``HEAD~1``, or a label of the
history such as ``abc1234567+dirty``) in a history table (``--history``, default
``reports/out/history.parquet``). Runs are matched by what a reader calls them (case,
solver, grid, step, options), not by their identity digest, which changes with the code:
that is the point of comparing.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from qrbench import store


class CompareError(ValueError):
    """OLD or NEW names nothing readable; one line for the user."""


def load_side(spec: str, history: Path) -> tuple[pd.DataFrame, str]:
    """The rows ``spec`` names, and a short label for the column header."""
    path = Path(spec)
    if path.is_dir():
        if not (path / "results.csv").exists():
            raise CompareError(f"{spec}: no results.csv in this folder (run qrbench bench)")
        rows = store.load_results(path)
        return rows, _commit_label(rows) or spec
    if path.is_file():
        if path.suffix not in (".csv", ".parquet"):
            raise CompareError(f"{spec}: not a results file (.csv or .parquet)")
        rows = store.read_results(path)
        return rows, _commit_label(rows) or path.name
    if not history.exists():
        raise CompareError(f"{spec}: neither a folder, a file nor a commit in {history} "
                           "(no such history)")  # fmt: skip
    hist = store.read_results(history)
    labels = hist["bench_label"].unique().tolist()
    rev = _git_rev(spec)  # HEAD, a branch, a tag or a short hash, where git knows it
    prefix = rev[:10] if rev else spec
    match = [lab for lab in labels if lab == spec] or [lab for lab in labels
                                                       if lab.startswith(prefix)]  # fmt: skip
    if len(match) != 1:
        known = ", ".join(labels[-8:]) or "none"
        what = "no" if not match else "more than one"
        raise CompareError(f"{spec}: {what} commit in {history} matches (recent: {known})")
    rows = hist[hist["bench_label"] == match[0]].sort_values("bench_time", kind="stable")
    return rows.drop_duplicates("run", keep="last"), match[0]


def _commit_label(rows: pd.DataFrame) -> str | None:
    """The commit most of the rows were measured at, short, or None when not recorded."""
    if "commit" not in rows or rows.empty:
        return None
    top = rows["commit"].mode().iloc[0]
    dirty = "dirty" in rows and bool(rows.loc[rows["commit"] == top, "dirty"].any())
    return str(top)[:10] + ("+dirty" if dirty else "")


def _git_rev(spec: str) -> str | None:
    from qrbench.identity import git

    return git("rev-parse", "--verify", "--quiet", f"{spec}^{{commit}}")


def with_run_names(frame: pd.DataFrame) -> pd.DataFrame:
    """Results written before runs had a ``run`` column get it from their settings."""
    if "run" in frame or frame.empty or not {"case", "solver", "grid", "dt"} <= set(frame):
        return frame
    opts = frame.get("options", pd.Series("", index=frame.index)).fillna("").astype(str)
    names = [f"{c} {s} {g} {float(d):.6g}" + "".join(f" {o}" for o in op.split(",") if o)
             for c, s, g, d, op in zip(frame["case"], frame["solver"], frame["grid"],
                                       frame["dt"], opts, strict=True)]  # fmt: skip
    return frame.assign(run=names)


def compare(old: pd.DataFrame, new: pd.DataFrame, factor: float = 1.1) -> pd.DataFrame:
    """Runs present on both sides: CPU before and after, their ratio, errors and status,
    and a mark: '+' slower than ``factor``, '-' faster, 'x' status changed."""
    cols = ["run", "status", "cpu_s_min", "err_max_rel"]
    a = old[cols].drop_duplicates("run").set_index("run")
    b = new[cols].drop_duplicates("run").set_index("run")
    both = a.merge(b, left_index=True, right_index=True, how="inner",
                   suffixes=("_old", "_new"))  # fmt: skip
    both["ratio"] = both["cpu_s_min_new"] / both["cpu_s_min_old"]
    mark = np.where(both["status_old"] != both["status_new"], "x",
                    np.where(both["ratio"] > factor, "+",
                             np.where(both["ratio"] < 1.0 / factor, "-", " ")))  # fmt: skip
    both.insert(0, "mark", mark)
    return both.reset_index().sort_values(["mark", "ratio"], ascending=[False, False])


def _ms(x: float) -> str:
    return "failed" if not math.isfinite(x) else f"{x * 1e3:.3g}ms"


def _err(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{x:.2e}"


def render(table: pd.DataFrame, old_label: str, new_label: str, only_changed: bool,
           n_old: int, n_new: int, factor: float) -> str:  # fmt: skip
    w = max(12, len(old_label) + 3, len(new_label) + 3)
    lines = [f"{'':2}{'before':>{w}}{'after':>{w}}{'ratio':>8}  {'error before -> after':24} run",
             f"{'':2}{'[' + old_label + ']':>{w}}{'[' + new_label + ']':>{w}}"]
    shown = table[table["mark"] != " "] if only_changed else table
    for r in shown.itertuples():
        status = "" if r.status_old == r.status_new else f"  {r.status_old} -> {r.status_new}"
        ratio = f"{r.ratio:8.2f}" if math.isfinite(r.ratio) else f"{'n/a':>8}"
        lines.append(f"{r.mark:2}{_ms(r.cpu_s_min_old):>{w}}{_ms(r.cpu_s_min_new):>{w}}{ratio}  "
                     f"{_err(r.err_max_rel_old) + ' -> ' + _err(r.err_max_rel_new):24} "
                     f"{r.run}{status}")  # fmt: skip
    ratios = table["ratio"][np.isfinite(table["ratio"])]
    gmean = float(np.exp(np.mean(np.log(ratios)))) if len(ratios) else math.nan
    counts = table["mark"].value_counts()
    lines.append(
        f"{len(table)} runs in both: {counts.get('+', 0)} slower and {counts.get('-', 0)} "
        f"faster by more than x{factor:g}, {counts.get('x', 0)} changed status; geometric-mean "
        f"CPU ratio {gmean:.3f}; {n_old - len(table)} only before, {n_new - len(table)} only "
        "after")  # fmt: skip
    return "\n".join(lines)


def _what(spec: str, frame: pd.DataFrame) -> str:
    """What a side holds, to say why nothing matched."""
    return (f"{spec} holds cases {', '.join(sorted(set(frame['case'])))} and solvers "
            f"{', '.join(sorted(set(frame['solver'])))} ({frame['run'].nunique()} runs); compare "
            "benches of the same cases and solvers")  # fmt: skip


def main(old_spec: str, new_spec: str, history: Path, factor: float = 1.1,
         only_changed: bool = False) -> str:  # fmt: skip
    old, old_label = load_side(old_spec, history)
    new, new_label = load_side(new_spec, history)
    old, new = with_run_names(old), with_run_names(new)
    for side, frame in ((old_spec, old), (new_spec, new)):
        if frame.empty or "run" not in frame:
            raise CompareError(f"{side}: no benchmark rows")
        store.require_columns(frame, side)
    table = compare(old, new, factor)
    if table.empty:
        return f"0 runs in both: {_what(old_spec, old)}; {_what(new_spec, new)}"
    n_old, n_new = old["run"].nunique(), new["run"].nunique()
    return render(table, old_label, new_label, only_changed, n_old, n_new, factor)
