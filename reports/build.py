"""The benchmark report: one self-contained HTML page (figures embedded, no network needed)
built from the harness's stored results alone, so ``make report`` rebuilds it without
rerunning anything: the analysis (``analysis``) makes frames, ``figures`` draws them, each
section of ``SECTIONS`` turns them into HTML (with ``html``'s tables and images), and the
template ``templates/report.html`` (Jinja2) lays out the page.

A section whose body is empty (no rows for it in the folder) is left out and named in the
contents instead.
"""

from __future__ import annotations

import html
import re
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import pandas as pd
from jinja2 import Environment, PackageLoader

from qrbench.harness.matrix import bench_case
from qrbench.harness.references import GROWTH
from qrbench.records import store
from qrbench.records.io import atomic_write, check_replaceable
from qrbench.reports import charts, figures
from qrbench.reports.analysis import (
    completed,
    conclusions,
    cost_model,
    paper_cpu,
    peer_summary,
    scaling,
    solvers_in,
    stability,
    time_to_accuracy,
)
from qrbench.reports.estimates import estimate_figure, estimate_summary
from qrbench.reports.html import html_table, png, svg
from qrbench.reports.markdown import export, headline_cells
from qrbench.reports.quantities import (
    ERROR_LABELS,
    QUANTITIES,
    as_metric,
    searched_metrics,
    time_to_accuracy_of,
    winners,
)
from qrbench.reports.studies import damped_frame, latest_studies, loss_studies
from qrbench.reports.texts import (
    COST_MODEL,
    CRANK_SPEED,
    ESTIMATES,
    FINDINGS,
    OVER_COMMITS,
    PAPER_CPU,
    SEARCH,
    WORK_PRECISION,
)
from qrbench.reports.texts import QUANTITIES as QUANTITIES_TEXT
from qrbench.studies.floquet import DESIGN


@dataclass
class Context:
    """What every section reads: the bench folder and what it holds."""

    out: Path
    frame: pd.DataFrame
    searched: pd.DataFrame
    refs: dict
    tta: pd.DataFrame


@dataclass(frozen=True)
class Section:
    """One section of the report: its anchor, its title and how its introduction and body
    are made (an empty body leaves the section out, named at the end of the contents with
    what ``absent`` says of why, in plain text)."""

    key: str
    title: str
    make: Callable[[Context], tuple[str, str]]
    absent: Callable[[Context], str] | None = None
    appendix: bool = False  # raw rows, after the sections that read them


def _findings(c: Context) -> tuple[str, str]:
    """The first screen: per case and target, the cheapest run, its cost and how sure (the
    case's reference error, below which errors are not told apart); then the conclusions as
    an HTML list (their Markdown bold as strong)."""
    if c.tta.empty:
        return FINDINGS, ""
    head = headline_cells(c.tta).rename(columns={"target": "target error"})  # text already
    head.insert(len(head.columns) - 1, "reference error",
                [f"{c.refs[case]['err']:.1g}" if case in c.refs else "" for case in head["case"]])
    items = []
    for line in conclusions(c.tta).splitlines():
        text = html.escape(line.removeprefix("* "))
        items.append("<li>" + re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", text) + "</li>")
    # no target reached: the conclusions say so, with no empty table above them
    return FINDINGS, (html_table(head) if len(head) else "") + "<ul>" + "".join(items) + "</ul>"


def _stability_text(table: pd.DataFrame, flags: pd.Series) -> str:
    disagree = int(flags.sum())
    said = (f"{disagree} row{'s' if disagree != 1 else ''} where they disagree "
            f"{'are' if disagree != 1 else 'is'} shaded." if disagree else
            "They agree in every row.")  # fmt: skip
    return (f"<p>Predicted by each scheme's criterion, the paper's rule ((28)-(29), (33)-(34)) "
            f"and what the run did over 5 revolutions: <em>observed stable</em> means it ran "
            f"to the end with its tip within {GROWTH:g} times the reference's peak. {said} "
            "Rows with <code>strict_geometry=true</code> are the paper's own fixed-grid "
            "scheme, refused where the joint reaches a node (geometry (29) fails): forced "
            "there, they complete but grow (their max error says how far), which is what "
            "(29) predicts; the default scheme survives node crossings.</p>")


def _peer(c: Context) -> tuple[str, str]:
    summary = peer_summary(c.frame, "exudyn")
    if summary.empty:
        return "", ""  # named among the sections not in this folder, with why (``_no_peer``)
    return ("<p>Exudyn's ANCF cables with a sliding joint, searched over elements, step and "
            "Newton tolerance (<code>newton_rtol</code>): per case, its most accurate and its "
            "cheapest completed run (calibrated CPU, as everywhere in this report). Its "
            f"searches are in the time-to-accuracy table; all {int(summary['runs'].sum())} "
            'rows are in <a href="#peer-rows">the appendix</a>.</p>', html_table(summary))


def _peer_rows(c: Context) -> tuple[str, str]:
    rows = c.frame[c.frame["solver"] == "exudyn"]
    return ("<p>Every Exudyn row of this folder, by case, elements, step and options.</p>",
            html_table(rows[["case", "grid", "dt", "options", "status", "cost_s",
                             "err_max_rel"]]))  # fmt: skip


def _no_peer(c: Context) -> str:
    """Why the peer took no part in this bench, in plain text."""
    try:
        installed = version("exudyn")
    except PackageNotFoundError:
        return "Exudyn is not installed: pip install .[peers]"
    return f"Exudyn {installed} is installed: qrbench bench --solver exudyn adds it"


def crank_speed(out: Path) -> str:
    """The Floquet charts of the harness's undamped studies (``studies.json``), then each
    case's periodic response and spectral radius at every loss factor studied."""
    parts = []
    for name, path in latest_studies(out).items():
        if name in DESIGN:
            continue  # the designer's studies are drawn together below
        chart = store.read_table(path, dtype={"grid": str})
        solver, grid, case = chart["solver"].iloc[0], chart["grid"].iloc[0], chart["case"].iloc[0]
        unit = chart["length_unit"].iloc[0]
        worst = chart["spectral_radius"].max()
        what = html.escape(f"{case}: {solver} {grid}")
        parts.append(f"<h3>{what}, {len(chart)} crank speeds, largest spectral radius "
                     f"{worst:.4f}</h3>"
                     + png(charts.chart_figure(chart, f"{case} {solver} {grid}: Floquet stability",
                                                 unit, bench_case(case).mech)))  # fmt: skip
    by_case = loss_studies(out)
    if by_case:
        parts.append("<h3>With structural damping: what a real rod does</h3><p>Kelvin-Voigt "
                     "damping with the loss factor given at the first mode (eta = loss / "
                     "omega_1, docs/MODEL.md section 3).</p>"
                     + png(figures.loss_figure(by_case)) + html_table(damped_frame(by_case)))
    return "".join(parts)



def _work_precision(c: Context) -> tuple[str, str]:
    if c.frame.empty:
        return WORK_PRECISION, ""
    refs = pd.DataFrame([{"case": case, "reference": " vs ".join(v["settings"]),
                          "sample_dt": v["sample_dt"], "estimated_error": v["err"]}
                         for case, v in c.refs.items()])  # fmt: skip
    ok = completed(c.frame)
    parts = []
    for case in sorted(ok["case"].unique()):
        titles: dict[str, str] = {}
        fig = figures.work_precision_figure(ok, case, titles)
        parts.append(f"<h3>{html.escape(str(case))}</h3>" + svg(fig, titles))
    return WORK_PRECISION, html_table(refs) + "".join(parts)


# the time-to-accuracy table in two, each no wider than the page: what each search found,
# then what it covered and how the found run's time spread
FOUND = ["case", "target", "solver", "grid", "dt", "options", "err_claim", "cost_s",
         "x_fastest", "tie", "robust", "floor"]  # fmt: skip
COVERED = ["case", "target", "solver", "searched_runs", "grids", "dt_range", "max_run_s",
           "cost_q1", "cost_q3", "cpu_s_min", "reason"]  # fmt: skip


def _time_to_accuracy(c: Context) -> tuple[str, str]:
    if c.tta.empty:
        return SEARCH, ""
    return SEARCH, (html_table(c.tta[FOUND]) + "<h3>What each search covered</h3>"
                    + html_table(c.tta[COVERED]))  # fmt: skip


def _quantities(c: Context) -> tuple[str, str]:
    """Which method wins per quantity, then each load's time-to-accuracy table and
    work-precision figures."""
    loads = [m for m in searched_metrics(c.searched) if m != "tip"]
    if c.tta.empty or not loads:  # a bench that searched the tip alone (bench --quick)
        return QUANTITIES_TEXT, ""
    by_metric = {"tip": c.tta, **{m: time_to_accuracy_of(c.frame, c.searched, m) for m in loads}}
    parts = [html_table(winners(by_metric))]
    for metric in loads:
        parts.append(f"<h3>{html.escape(QUANTITIES[metric])}</h3>")
        parts.append(html_table(by_metric[metric][FOUND]))
        ok = completed(as_metric(c.frame, metric))
        for case in sorted(ok["case"].unique()):
            titles: dict[str, str] = {}
            fig = figures.work_precision_figure(ok, case, titles, ERROR_LABELS[metric])
            parts.append(f"<h4>{html.escape(str(case))}</h4>" + svg(fig, titles))
    return QUANTITIES_TEXT, "".join(parts)


def _stability(c: Context) -> tuple[str, str]:
    table, flags = stability(c.frame)
    return _stability_text(table, flags), html_table(table, flags)


def _scaling(c: Context) -> tuple[str, str]:
    points, fits = scaling(c.frame)
    model = cost_model(c.frame)
    parts = "" if model.empty else COST_MODEL + html_table(model)
    if not (points.empty and fits.empty):
        parts = png(figures.scaling_figure(points, fits)) + html_table(fits) + parts
    return "", parts


def _estimates(c: Context) -> tuple[str, str]:
    path = c.out / "estimates.csv"
    if not path.exists():
        return "", ""
    study = store.read_table(path, dtype={"grid": str})
    return ESTIMATES, png(estimate_figure(study)) + html_table(estimate_summary(study))


def _over_commits(c: Context) -> tuple[str, str]:
    hist = store.read_results(c.out / "history.parquet")
    fig = figures.over_commits_figure(hist) if not hist.empty else None
    return OVER_COMMITS, png(fig) if fig is not None else ""


SECTIONS = (
    Section("findings", "What the rows say", _findings),
    Section("work-precision", "Work-precision", _work_precision),
    Section("time-to-accuracy", "Time to accuracy: the cheapest run found by search",
            _time_to_accuracy),
    Section("quantities", "Per quantity: the tip, the joint moment and the joint force",
            _quantities, lambda c: "the bench searched the tip alone: bench --metric adds a load"),
    Section("paper-cpu", "The paper's CPU-time claims",
            lambda c: (PAPER_CPU, html_table(paper_cpu(c.frame)))),
    Section("stability", "Stability: Tables 1 and 2", _stability),
    Section("histories", "Tip deflection, Figs. 5-9", lambda c: (
        "", "".join(png(f) for f in figures.history_figures(c.out, c.frame).values()))),
    Section("spectra", "Tip spectra, Figs. 10-11", lambda c: (
        "", "".join(png(f) for f in figures.spectrum_figures(c.out, c.frame, c.refs).values()))),
    Section("scaling", "Cost scaling", _scaling),
    Section("peer", "The peer tool (Exudyn)", _peer, _no_peer),
    Section("crank-speed", "Crank-speed studies: Floquet stability and periodic response",
            lambda c: (CRANK_SPEED, crank_speed(c.out))),
    Section("estimates", "Error estimates: a run's own refinement against the reference",
            _estimates),
    Section("over-commits", "Timing over commits", _over_commits),
    Section("peer-rows", "The peer tool's rows", _peer_rows, appendix=True),
)  # fmt: skip


def build(out: Path, export_to: Path | None = None) -> Path:
    """Write ``out/index.html`` from ``out/results.csv`` and the stored histories (and the
    README's blocks to ``export_to``): the findings first, a table of contents, then each
    section that has something to show; the sections without rows in this folder are named
    at the end of the contents instead of shown empty."""
    check_replaceable(out / "index.html")  # a user's own page of that name stays
    frame = store.require_columns(store.load_results(out), str(out / "results.csv"))
    searched = store.load_search(out)
    if export_to is not None:
        export(frame, out, export_to)
    refs = store.read_references(out)
    context = Context(out, frame, searched, refs, time_to_accuracy(frame, searched))
    shown: list[dict] = []
    appendices: list[dict] = []
    missing: list[str] = []
    for section in SECTIONS:
        intro, body = section.make(context)
        if body:
            (appendices if section.appendix else shown).append(
                {"key": section.key, "title": section.title, "intro": intro, "body": body})
        elif section.key != "findings" and not section.appendix:
            why = section.absent(context) if section.absent is not None else ""
            missing.append(f"{section.title} ({why})" if why else section.title)
    first = frame.iloc[0] if not frame.empty else {}
    meta = {k: str(first.get(k, "?")) for k in ("version", "commit", "machine", "numpy",
                                                 "numba", "python")}  # fmt: skip
    solvers = solvers_in(frame)
    count = len(solvers)
    title = (f"qrbench: {count} method{'s' if count != 1 else ''} on the flexible quick-return "
             "mechanism")  # fmt: skip
    env = Environment(loader=PackageLoader("qrbench.reports", "templates"), autoescape=True)
    page = env.get_template("report.html").render(
        title=title, meta=meta, runs=len(frame), solvers=solvers, shown=shown, missing=missing,
        appendices=appendices)
    return atomic_write(out / "index.html", lambda tmp: tmp.write_text(page))
