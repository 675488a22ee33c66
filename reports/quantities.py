"""The bench per quantity: a time-to-accuracy table, the work-precision points and the
conclusions drawn for the joint moment M_J or the joint force R_J (docs/MODEL.md, section 10)
as for the tip. Each row of the bench carries every quantity's error (``references.judge``),
and the bench searches each method's cheapest run for each quantity's error (a search per
quantity, ``frontier.search_task``: one that reports no loads ends at its first run, not
searched, with that reason), so a table for the moment is as fair as the tip's."""

from __future__ import annotations

import numpy as np
import pandas as pd

from qrbench.harness.references import METRICS
from qrbench.reports.analysis import time_to_accuracy

# each quantity as the report and --metric name it
QUANTITIES = {"tip": "tip deflection v_tip", "moment": "joint moment M_J",
              "joint_force": "joint force R_J"}  # fmt: skip
# the y-axis of a work-precision figure per quantity
ERROR_LABELS = {"tip": "max |v_tip - v_ref| / max |v_ref|",
                "moment": "max |M_J - M_J,ref| / max |M_J,ref|",
                "joint_force": "max |R_J - R_J,ref| / max |R_J,ref|"}  # fmt: skip


def as_metric(frame: pd.DataFrame, metric: str) -> pd.DataFrame:
    """``frame`` with ``err_claim`` and ``ref_err`` those of ``metric`` (``METRICS``: as
    they are for the tip)."""
    if metric == "tip":
        return frame
    claim = METRICS[metric]
    name = claim.removeprefix("err_claim_")
    if claim not in frame:  # a bench folder from before the loads were judged
        frame = frame.assign(**{claim: np.nan, f"ref_err_{name}": np.nan})
    return frame.assign(err_claim=frame[claim], ref_err=frame[f"ref_err_{name}"])


def time_to_accuracy_of(frame: pd.DataFrame, searched: pd.DataFrame,
                        metric: str) -> pd.DataFrame:  # fmt: skip
    """``analysis.time_to_accuracy`` of the searches for ``metric``'s error (a method that
    reports no loads: not searched, with that reason)."""
    return time_to_accuracy(as_metric(frame, metric), searched, metric)


def searched_metrics(searched: pd.DataFrame) -> list[str]:
    """The quantities a folder's searches are for, in ``QUANTITIES`` order (a folder from
    before the searches per quantity: the tip's)."""
    held = set(searched["metric"].fillna("tip")) if "metric" in searched else {"tip"}
    return [m for m in QUANTITIES if m in held]


def winners(by_metric: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """Per case and target, the cheapest method found for each quantity of ``by_metric``
    (its time-to-accuracy table, ``time_to_accuracy_of``; the tip's among them), with its cost, and
    whether the winner changes from the tip's."""
    rows = []
    tip = by_metric["tip"].sort_values(["case", "target"])
    for case, target in tip[["case", "target"]].drop_duplicates().itertuples(index=False):
        row: dict = {"case": case, "target error": f"{target:.2%}"}
        first = {}
        for metric, table in by_metric.items():
            g = table[(table["case"] == case) & (table["target"] == target)]
            ok = g.dropna(subset=["cost_s"]).sort_values("cost_s")
            first[metric] = ok["solver"].iloc[0] if not ok.empty else None
            row[QUANTITIES[metric]] = (f"{first[metric]} ({ok['cost_s'].iloc[0] * 1e3:.3g} ms)"
                                       if first[metric] else "none reached")  # fmt: skip
        others = [QUANTITIES[m] for m in by_metric
                  if m != "tip" and first[m] and first["tip"] and first[m] != first["tip"]]
        row["winner changes"] = ", ".join(others) or "no"
        rows.append(row)
    return pd.DataFrame(rows)
