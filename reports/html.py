"""How the report's frames and figures become HTML: a figure as an embedded PNG or as
inline SVG with hover titles, and a frame as a table with readable headers and one number
format per column."""

from __future__ import annotations

import base64
import html
import io

import numpy as np
import pandas as pd

from qrbench.pictures import pyplot


def png(fig) -> str:
    """The figure as an embedded PNG, drawn at the page's full width."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    pyplot().close(fig)
    data = base64.b64encode(buf.getvalue()).decode()
    return f'<img class="fig" alt="figure" src="data:image/png;base64,{data}">'


def svg(fig, titles: dict[str, str]) -> str:
    """The figure as inline SVG; each artist whose gid is a key of ``titles`` gets that
    text as its SVG title, which a browser shows on hover."""
    buf = io.StringIO()
    fig.savefig(buf, format="svg", bbox_inches="tight")
    pyplot().close(fig)
    text = buf.getvalue()
    text = text[text.index("<svg"):]  # no XML declaration or DOCTYPE inside HTML
    for gid, title in titles.items():
        text = text.replace(f'<g id="{gid}">', f'<g id="{gid}"><title>{html.escape(title)}'
                            "</title>", 1)  # fmt: skip
    return f'<div class="fig">{text}</div>'


NAMES = {"cpu_s_min": "CPU [s] (min)", "cpu_s_median": "CPU [s] (median)",
         "cost_s": "CPU [s] (calibrated)", "cost_q1": "calibrated, 1st quartile",
         "cost_q3": "calibrated, 3rd quartile", "tie": "ties the fastest",
         "err_claim": "max error (rel.)", "err_max_rel": "max error (rel.)",
         "x_fastest": "x fastest", "searched_runs": "runs searched", "dt_range": "dt range [s]",
         "max_run_s": "budget per run [s]", "paper_cpu_s": "paper CPU [s]",
         "our_cpu_s": "our CPU [s]", "our_err_max_rel": "our max error (rel.)",
         "speedup": "speed-up", "predicted_stable": "predicted stable",
         "observed_stable": "observed stable", "paper_says_stable": "paper: stable",
         "t_diverged": "diverged at [s]", "estimated_error": "estimated error (rel.)",
         "sample_dt": "sample interval [s]", "dt": "dt [s]", "fitted_exponent": "exponent",
         "crit_mu_f": "mu_f", "crit_mu_v1": "mu_v1", "crit_mu_v2": "mu_v2",
         "check_geometry_ok": "geometry (29) ok", "floor": "error floor (rel.)"}  # fmt: skip


def _column_format(values: pd.Series):
    """One number format per column: thousands separators for large numbers, plain
    significant digits for values of one or two decades, scientific notation otherwise, so
    no column mixes notations."""
    nums = pd.to_numeric(values, errors="coerce")
    finite = nums[np.isfinite(nums)].abs()
    finite = finite[finite > 0]
    wide = finite.size and (finite.min() < 1e-3 or finite.max() / finite.min() > 1e3)
    big = finite.size and finite.min() >= 1e3

    def fmt(x) -> str:
        if x is None or (isinstance(x, float) and not np.isfinite(x)):
            return ""
        if isinstance(x, str):
            return x
        if isinstance(x, (bool, np.bool_)):
            return "yes" if x else "no"
        if isinstance(x, (int, np.integer)) or big:
            return f"{x:,.0f}"
        return f"{x:.3e}" if wide else f"{x:.4g}"

    return fmt


def html_table(frame: pd.DataFrame, highlight: pd.Series | None = None) -> str:
    """A pandas Styler table with readable headers and formatted numbers; rows flagged in
    ``highlight`` are shaded."""
    if frame.empty:
        return ""  # nothing to show: the report leaves the section out
    frame = frame.reset_index(drop=True)
    formats = {c: _column_format(frame[c]) for c in frame.columns}
    if "target" in frame:  # relative errors the search aims at, as the findings say them
        formats["target"] = "{:.2%}".format
    styler = frame.style.format(formats, escape="html").hide(axis="index")
    if highlight is not None:
        flags = highlight.reset_index(drop=True).tolist()
        styler = styler.apply(lambda row: ["background:#fdd" if flags[row.name] else ""
                                           for _ in row], axis=1)  # fmt: skip
    styler = styler.relabel_index([NAMES.get(c, c.replace("_", " ")) for c in frame.columns],
                                  axis=1)  # fmt: skip
    # a wide table scrolls within the page instead of running past its edge
    table = styler.set_table_attributes('class="t"').to_html()
    return f'<div class="wide">{table}</div>'
