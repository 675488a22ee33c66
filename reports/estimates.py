"""The error-estimate study's report (``qrbench.studies.estimates``): which runs it judges, the
factor distribution per method, and the figure of estimated against true error."""

from __future__ import annotations

import numpy as np
import pandas as pd

from qrbench.harness.references import FLOOR
from qrbench.pictures import legend_off_data, pyplot

JUDGED = (1e-5, 1e-2)  # the range of true errors
WITHIN = 3.0  # an estimate within this factor of the true error counts as right


def judged(frame: pd.DataFrame) -> pd.DataFrame:
    """Completed runs predicted stable (the runs ``qrbench run`` makes without --force)
    whose true error lies in JUDGED and at least FLOOR times the reference's own estimated
    error (below that the reference cannot tell)."""
    err = frame["err_true"]
    stable = frame["predicted_stable"].astype(bool) if "predicted_stable" in frame else True
    keep = ((frame["status"] == "completed") & stable & (err >= JUDGED[0])
            & (err <= JUDGED[1]) & (err >= FLOOR * frame["ref_err"]))  # fmt: skip
    out = frame[keep].copy()
    out["factor"] = out["error_estimate"] / out["err_true"]
    return out


def estimate_summary(frame: pd.DataFrame) -> pd.DataFrame:
    """Per method and over all: judged runs, how many got a number, how many of those lie
    within WITHIN of the true error and how many below 1/WITHIN, the median factor."""
    runs = judged(frame)
    rows = []
    for name, part in [*runs.groupby("solver", sort=True), ("all", runs)]:
        ok = part[part["estimate_status"] == "ok"]
        f = ok["factor"]
        rows.append({"method": name, "judged runs": len(part), "with a number": len(ok),
                     "unreliable": int((part["estimate_status"] == "unreliable").sum()),
                     f"within x{WITHIN:g}": f"{(f.between(1 / WITHIN, WITHIN)).mean():.0%}"
                     if len(ok) else "-",
                     f"below 1/{WITHIN:g}": int((f < 1 / WITHIN).sum()),
                     "median factor": f"{f.median():.2f}" if len(ok) else "-",
                     "factor range": f"{f.min():.2f} .. {f.max():.2f}" if len(ok) else "-",
                     "cases": runs["case"].nunique()})  # fmt: skip
    return pd.DataFrame(rows)


def estimate_figure(frame: pd.DataFrame):
    """Estimated against true error per method (log axes), the factor-3 band shaded; the
    runs the estimate calls unreliable marked on the bottom edge."""
    runs = judged(frame)
    names = sorted(runs["solver"].unique()) or ["(no runs)"]
    rows = (len(names) + 1) // 2
    fig, axes = pyplot().subplots(rows, 2, figsize=(10, 5.2 * rows), squeeze=False)
    for ax in axes.flat[len(names):]:
        ax.set_visible(False)
    x = np.geomspace(*JUDGED, 50)
    for ax, name in zip(axes.flat, names, strict=False):
        part = runs[runs["solver"] == name]
        ok = part[part["estimate_status"] == "ok"]
        ax.fill_between(x, x / WITHIN, x * WITHIN, color="0.9", label=f"within x{WITHIN:g}")
        ax.plot(x, x, "k-", lw=0.6)
        for case, rows in ok.groupby("case"):
            ax.loglog(rows["err_true"], rows["error_estimate"], "o", ms=4, label=str(case))
        bad = part[part["estimate_status"] != "ok"]
        if len(bad):
            ax.plot(bad["err_true"], np.full(len(bad), JUDGED[0] / WITHIN), "x", color="C3",
                    label=f"unreliable ({len(bad)})")  # fmt: skip
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlim(JUDGED[0] / 2, JUDGED[1] * 2)
        ax.set_ylim(JUDGED[0] / (2 * WITHIN), JUDGED[1] * 2 * WITHIN)
        ax.set_title(f"{name}: {len(ok)} of {len(part)} with a number")
        ax.set_xlabel("true error (against the reference)")
        ax.set_ylabel("estimated error")
        ax.grid(alpha=0.3, which="both")
        legend_off_data(ax, below=True, fontsize=7)
    fig.tight_layout()
    return fig
