"""The report's Markdown: one table writer (``pipe_table``) for every README block, the
blocks themselves (``export``: figures, tables and sentences from the results in a bench
folder), and their splicing into the README (``splice_readme``)."""

from __future__ import annotations

import re
from functools import partial
from pathlib import Path

import numpy as np
import pandas as pd

from qrbench.harness.matrix import bench_case
from qrbench.pictures import save_figure
from qrbench.records import store
from qrbench.records.io import MARKDOWN_MARK, atomic_write, check_replaceable
from qrbench.reports.analysis import (
    NOT_SEARCHED,
    completed,
    conclusions,
    higher_order_verdict,
    paper_cpu,
    time_to_accuracy,
)
from qrbench.reports.charts import draw_chart
from qrbench.reports.estimates import estimate_figure, estimate_summary
from qrbench.reports.figures import (
    history_figures,
    loss_figure,
    paper_figure_file,
    spectrum_figures,
    work_precision_figure,
)
from qrbench.reports.studies import damped_frame, latest_studies, loss_studies


def pipe_table(frame: pd.DataFrame) -> str:
    """A frame of text cells as a Markdown table."""
    head = "| " + " | ".join(frame.columns) + " |"
    rule = "|" + "---|" * len(frame.columns)
    body = ["| " + " | ".join(map(str, row)) + " |" for row in frame.itertuples(index=False)]
    return "\n".join([head, rule, *body]) + "\n"


def time_to_accuracy_cells(table: pd.DataFrame) -> pd.DataFrame:
    """The time-to-accuracy table (``analysis.time_to_accuracy``) as text; what each search
    covered is its own table (``searched_cells``), so that neither is wider than a page."""
    rows = []
    for r in table.itertuples():
        cells = {"case": r.case, "target": f"{r.target:.2%}", "solver": r.solver}
        if r.grid in ("not reached", "cannot run this case", NOT_SEARCHED):
            cells.update({"grid": r.grid, "options": "", "dt [s]": "", "error": "",
                          "CPU [ms], calibrated": "", "x fastest": ""})  # fmt: skip
        else:
            cells.update({"grid": r.grid + ("" if r.robust else " (valley)"),
                          "options": r.options, "dt [s]": f"{r.dt:.3g}",
                          "error": f"{r.err_claim:.2g}",
                          "CPU [ms], calibrated": f"{r.cost_s * 1e3:.3g}",
                          "x fastest": f"{r.x_fastest:.2f}" + (" (tie)" if r.tie and
                                                               r.x_fastest > 1.0 else "")})
        rows.append(cells)
    return pd.DataFrame(rows)


def searched_cells(table: pd.DataFrame) -> pd.DataFrame:
    """What each row's search of the time-to-accuracy table covered: how many runs it
    evaluated, over which grids and steps (each searched option's range, " / " apart)."""
    return pd.DataFrame([{"case": r.case, "target": f"{r.target:.2%}", "solver": r.solver,
                          "runs": r.searched_runs, "grids": r.grids,
                          "dt [s]": r.dt_range} for r in table.itertuples()])  # fmt: skip


HEADLINE = ("case", "target", "cheapest", "grid, options", "dt [s]", "CPU [ms]", "error", "next")


def headline_cells(table: pd.DataFrame) -> pd.DataFrame:
    """The README's headline: for each case and target, the cheapest run the searches found
    (its method, setting, calibrated CPU time and error) and the next method's factor; no
    rows where no target was reached."""
    ran = table[~table["grid"].isin(("not reached", "cannot run this case", NOT_SEARCHED))]
    rows = []
    for (case, target), group in ran.groupby(["case", "target"], sort=True):
        best, *rest = group.sort_values("x_fastest", kind="stable").itertuples()
        setting = f"{best.grid}, {best.options}" if best.options else best.grid
        rows.append({"case": case, "target": f"{target:.2%}", "cheapest": best.solver,
                     "grid, options": setting, "dt [s]": f"{best.dt:.3g}",
                     "CPU [ms]": f"{best.cost_s * 1e3:.3g}", "error": f"{best.err_claim:.2g}",
                     "next": f"{rest[0].solver} x{rest[0].x_fastest:.1f}" if rest else ""})
    return pd.DataFrame(rows, columns=list(HEADLINE))


def paper_cpu_cells(claims: pd.DataFrame) -> pd.DataFrame:
    """The paper's CPU-time claims beside ours (``analysis.paper_cpu``) as text."""
    return pd.DataFrame([{
        "solver": r.solver, "setting": r.setting,
        "paper [s]": f"{r.paper_cpu_s:g}" if np.isfinite(r.paper_cpu_s) else "",
        "ours [ms]": f"{r.our_cpu_s * 1e3:.3g}",
        "speed-up": f"{r.speedup:,.0f}" if np.isfinite(r.speedup) else "",
        "our error": f"{r.our_err_max_rel:.2%}"} for r in claims.itertuples()])  # fmt: skip


def export(frame: pd.DataFrame, out: Path, folder: Path) -> None:
    """The README's and the docs' blocks, from the results in ``out``: S0's work-precision
    figure, the time-to-accuracy table, what its searches covered and its headline, the
    generated conclusions, the fourth-order verdict, the paper's CPU claims, the paper's
    Figs. 5-11 as the bench drew them (``figures.paper_figure_file`` names them), S0's
    Floquet chart, the damped response and the error-estimate study. Each is made only when every
    file it would replace in ``folder`` is one qrbench wrote (``io.check_replaceable``),
    checked before any is written."""
    table = time_to_accuracy(frame, store.load_search(out))
    texts = {"time_to_accuracy": pipe_table(time_to_accuracy_cells(table)),
             "searched": pipe_table(searched_cells(table)),
             "headline": pipe_table(headline_cells(table)),
             "conclusions": conclusions(table), "fourth_order": higher_order_verdict(table),
             "paper_cpu": pipe_table(paper_cpu_cells(paper_cpu(frame)))}  # fmt: skip
    # file name -> what writes it there; the figures drawn only once every name is checked
    figures = {"work_precision_S0.png": lambda p: save_figure(
        work_precision_figure(completed(frame), "S0"), p, dpi=90, tight=True)}  # fmt: skip
    drawn = {**history_figures(out, frame),
             **spectrum_figures(out, frame, store.read_references(out))}
    for title, fig in drawn.items():
        figures[paper_figure_file(title)] = partial(save_figure, fig, dpi=80, tight=True)
    study = latest_studies(out).get("S0")
    if study is not None:
        chart = store.read_table(study)
        figures["floquet_S0.png"] = lambda p: draw_chart(
            chart, p, "S0 galerkin 4: Floquet stability", "m", bench_case("S0").mech)
    by_case = loss_studies(out)
    if by_case:
        figures["damped_response.png"] = lambda p: save_figure(loss_figure(by_case), p, dpi=90,
                                                               tight=True)  # fmt: skip
        texts["damped_response"] = pipe_table(damped_frame(by_case))
    if (out / "estimates.csv").exists():
        estimates = store.read_table(out / "estimates.csv", dtype={"grid": str})
        figures["estimates.png"] = lambda p: save_figure(estimate_figure(estimates), p, dpi=80,
                                                         tight=True)  # fmt: skip
        texts["estimates"] = pipe_table(estimate_summary(estimates))
    for name in [*figures, *(f"{n}.md" for n in texts)]:
        check_replaceable(folder / name)
    folder.mkdir(parents=True, exist_ok=True)
    for name, draw in figures.items():
        draw(folder / name)
    for name, text in texts.items():
        marked = f"{MARKDOWN_MARK}\n{text}"
        atomic_write(folder / f"{name}.md", partial(Path.write_text, data=marked))


def splice_readme(readme: Path, folder: Path) -> int:
    """Replace each block ``<!-- qrbench:NAME -->`` ... ``<!-- /qrbench:NAME -->`` of the
    README by the Markdown file of that name (plus its suffix) in ``folder``; returns how
    many blocks were replaced."""
    text = readme.read_text()
    count = 0

    def fill(m: re.Match) -> str:
        nonlocal count
        path = folder / f"{m.group(1)}.md"
        if not path.exists():
            return m.group(0)
        count += 1
        text = path.read_text().removeprefix(f"{MARKDOWN_MARK}\n")  # the file's, not the block's
        return f"<!-- qrbench:{m.group(1)} -->\n{text}<!-- /qrbench:{m.group(1)} -->"

    new = re.sub(r"<!-- qrbench:([\w-]+) -->\n.*?<!-- /qrbench:\1 -->", fill, text, flags=re.S)
    atomic_write(readme, lambda tmp: tmp.write_text(new))
    return count
