"""``qrbench compare OLD NEW``: two sets of benchmark rows side by side, in the manner of
``asv compare``: per run the CPU-time ratio, the error change and any status change, and
a summary line that counts only significant changes (``compare``).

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

from qrbench.records import store
from qrbench.timing.protocol import NOISE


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
    from qrbench.records.identity import git

    return git("rev-parse", "--verify", "--quiet", f"{spec}^{{commit}}")


def with_run_names(frame: pd.DataFrame) -> pd.DataFrame:
    """Results written before runs had a ``run`` column get it from their settings."""
    if "run" in frame or frame.empty or not {"case", "solver", "grid", "dt"} <= set(frame):
        return frame
    opts = _options(frame)
    names = [f"{c} {s} {g} {float(d):.6g}" + "".join(f" {o}" for o in op.split(",") if o)
             for c, s, g, d, op in zip(frame["case"], frame["solver"], frame["grid"],
                                       frame["dt"], opts, strict=True)]  # fmt: skip
    return frame.assign(run=names)


def _unit(frame: pd.DataFrame) -> tuple[pd.Series, pd.Series, pd.Series]:
    """A side's (value, lower, upper) per run: the calibrated ratio's median and quartiles
    where the row has them, else the raw minimum (no spread)."""
    if {"cpu_ratio", "cpu_ratio_q1", "cpu_ratio_q3"} <= set(frame):
        return frame["cpu_ratio"], frame["cpu_ratio_q1"], frame["cpu_ratio_q3"]
    nan = pd.Series(np.nan, index=frame.index)
    return nan, nan, nan


def _options(frame: pd.DataFrame) -> pd.Series:
    """Each run's options as text ("" for none, or for results from before options)."""
    return frame.get("options", pd.Series("", index=frame.index)).fillna("").astype(str)


def _chain(frame: pd.DataFrame) -> pd.Series:
    """Each run's chain: its case, solver and options."""
    return frame["case"].astype(str) + " " + frame["solver"].astype(str) + " " + _options(frame)


def compare(old: pd.DataFrame, new: pd.DataFrame, factor: float = NOISE) -> pd.DataFrame:
    """Runs present on both sides: CPU before and after, their ratio, errors and status,
    and a mark: '+' significantly slower, '-' significantly faster, 'x' status changed.
    A change of a completed run is significant (asv's rule) when its ratio is beyond
    ``factor`` and the two sides' spreads (the quartiles of their samples) do not overlap;
    or, with spreads apart too, beyond sqrt(``factor``) when the median change of its
    chain (the runs of one case, solver and options: one code path) is beyond ``factor``
    the same way: a loaded machine scatters single runs of a slowed chain below the factor
    while the chain as a whole moved. The ratio is of the calibrated times (``cpu_ratio``:
    each run in calibration loops timed beside it) where both rows carry one, so a machine
    that is slower, or slower today, changes nothing; of the raw minimums otherwise
    (``calibrated`` says which)."""
    sides = []
    for frame in (old, new):
        f = frame.drop_duplicates("run").set_index("run")
        value, lo, hi = _unit(f)
        sides.append(pd.DataFrame({"status": f["status"], "cpu_s_min": f["cpu_s_min"],
                                   "err_max_rel": f["err_max_rel"], "value": value,
                                   "lo": lo, "hi": hi, "chain": _chain(f),
                                   "machine": f.get("machine", pd.Series("", index=f.index))}))
    both = sides[0].merge(sides[1], left_index=True, right_index=True, how="inner",
                          suffixes=("_old", "_new"))  # fmt: skip
    calibrated = both["value_old"].notna() & both["value_new"].notna()
    raw = both["cpu_s_min_new"] / both["cpu_s_min_old"]
    both["ratio"] = np.where(calibrated, both["value_new"] / both["value_old"], raw)
    both["calibrated"] = calibrated
    lo_old = both["lo_old"].where(calibrated, both["cpu_s_min_old"])
    hi_old = both["hi_old"].where(calibrated, both["cpu_s_min_old"])
    lo_new = both["lo_new"].where(calibrated, both["cpu_s_min_new"])
    hi_new = both["hi_new"].where(calibrated, both["cpu_s_min_new"])
    # a diverged run's time is how soon it blew up (a few steps, dominated by what the
    # calibration does not see); its status is what a change alters
    timed = (both["status_old"] == "completed") & (both["status_new"] == "completed")
    log_ratio = np.log(both["ratio"].where(timed))
    chain = log_ratio.groupby(both["chain_new"]).transform("median")
    beyond = math.log(factor)
    up = (log_ratio > beyond) | ((chain > beyond) & (log_ratio > beyond / 2))
    down = (log_ratio < -beyond) | ((chain < -beyond) & (log_ratio < -beyond / 2))
    slower = timed & up & (lo_new > hi_old)
    faster = timed & down & (hi_new < lo_old)
    mark = np.where(both["status_old"] != both["status_new"], "x",
                    np.where(slower, "+", np.where(faster, "-", " ")))  # fmt: skip
    both.insert(0, "mark", mark)
    both = both.drop(columns=["value_old", "value_new", "lo_old", "lo_new", "hi_old", "hi_new",
                              "chain_old"]).rename(columns={"chain_new": "chain"})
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
    n_cal = int(table["calibrated"].sum())
    unit = ("calibrated times (each run over the calibration loop timed beside it)"
            if n_cal == len(table) else "raw CPU minimums" if n_cal == 0 else
            f"calibrated times ({n_cal}) and raw CPU minimums ({len(table) - n_cal})")
    machines = set(table["machine_old"]) | set(table["machine_new"])
    lines.append(
        f"{len(table)} runs in both, compared by {unit}"
        + (f" timed on {len(machines)} machines" if len(machines) > 1 else "")
        + f": {counts.get('+', 0) + counts.get('-', 0)} significant changes "
        f"({counts.get('+', 0)} slower, {counts.get('-', 0)} faster: beyond x{factor:g} and "
        f"outside both spreads), {counts.get('x', 0)} changed status; geometric-mean "
        f"ratio {gmean:.3f}; {n_old - len(table)} only before, {n_new - len(table)} only "
        "after")  # fmt: skip
    return "\n".join(lines)


def _what(spec: str, frame: pd.DataFrame) -> str:
    """What a side holds, to say why nothing matched."""
    commits = sorted(set(frame["commit"].astype(str).str[:10])) if "commit" in frame else []
    return (f"{spec} holds cases {', '.join(sorted(set(frame['case'])))} and solvers "
            f"{', '.join(sorted(set(frame['solver'])))} ({frame['run'].nunique()} runs"
            + (f", commit {', '.join(commits)}" if commits else "") + ")")


def main(old_spec: str, new_spec: str, history: Path, factor: float | None = None,
         only_changed: bool = False) -> str:  # fmt: skip
    factor = factor or NOISE
    old, old_label = load_side(old_spec, history)
    new, new_label = load_side(new_spec, history)
    old, new = with_run_names(old), with_run_names(new)
    if old_label == new_label:  # two benches of one commit: the column heads say which side
        old_label, new_label = old_spec, new_spec
    for side, frame in ((old_spec, old), (new_spec, new)):
        if frame.empty or "run" not in frame:
            raise CompareError(f"{side}: no benchmark rows")
        store.require_columns(frame, side)
        twice = frame["run"][frame["run"].duplicated()]
        if len(twice):  # which of two rows of a run to compare is no choice to make silently
            raise CompareError(f"{side}: {twice.nunique()} runs appear in more than one row "
                               f"(first: {twice.iloc[0]!r}); a results table has one row per "
                               "run")  # fmt: skip
    table = compare(old, new, factor)
    if table.empty:
        return (f"0 runs in both: {_what(old_spec, old)}; {_what(new_spec, new)}. Runs match "
                "by case, solver, grid, step and options: bench the same cases and solvers "
                "(--case, --solver) with the same matrix (--quick or not) on both sides")
    n_old, n_new = old["run"].nunique(), new["run"].nunique()
    return render(table, old_label, new_label, only_changed, n_old, n_new, factor)
