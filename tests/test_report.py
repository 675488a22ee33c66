"""The report's generated sentences say what the rows say."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from qrbench.reports.analysis import higher_order_verdict


def test_the_fourth_order_verdict_reads_the_cheapest_runs():
    nan = math.nan
    rows = [  # case, target, solver, grid, dt, cpu
        ("S0", 1e-3, "fdm-variable-4", "8,8", 1e-5, 2e-3),
        ("S0", 1e-3, "fem", "3,2", 5e-5, 1e-3),
        ("S0", 1e-3, "galerkin", "4", 2.5e-4, 4e-3),
        ("S0", 1e-4, "fdm-variable-4", "not reached", nan, nan),
        ("S0", 1e-4, "fem", "9,6", 1.25e-4, 1.3e-2),
        ("S0", 1e-2, "fdm-variable-4", "6,6", 2e-5, 1e-6),  # not a target asked about
        ("S0", 1e-2, "fem", "1,1", 5e-4, 1e-3),
        ("S1", 1e-3, "fdm-variable-4", "9,6", 3e-5, 5e-3),
        ("S1", 1e-3, "fem", "not reached", nan, nan),
        ("S1", 1e-3, "galerkin", "1", 5e-4, 1e-3),
        ("L0", 1e-3, "fdm-variable-4", "9,6", 3e-5, 4e-3),  # cheaper, but within the noise
        ("L0", 1e-3, "fem", "6,4", 1e-4, 5e-3),
        ("L0", 1e-3, "galerkin", "2", 1e-4, 5e-3),
    ]
    table = pd.DataFrame(rows, columns=["case", "target", "solver", "grid", "dt", "cost_s"])
    text = higher_order_verdict(table)
    assert "* S0, 0.10%: fdm-variable-4 8,8 at dt = 1e-05 s, 2 ms: x2.00 fem's 1 ms, x0.50 " \
           "galerkin's 4 ms." in text
    assert "* S0, 0.01%: fdm-variable-4 did not reach it." in text
    assert "x0.80 fem's 5 ms (a tie), x0.80 galerkin's 5 ms (a tie)." in text
    assert "1.00%" not in text
    assert text.rstrip().endswith("At 0.10% and 0.01%, fdm-variable-4 beats fem on S1 0.10%; "
                                  "beats galerkin on S0 0.10%.")  # fmt: skip


def test_a_case_label_is_escaped_and_no_stored_name_leads_outside_the_folder(
        plugin_solver, tmp_path, capsys, monkeypatch):  # fmt: skip
    """A case file named like HTML puts text, not markup, into the report (it once put a
    live <img onerror> there); a history name in a stored row that leads outside the folder
    is not opened."""
    import json

    from qrbench.cases import case_path
    from qrbench.cli.main import main
    from qrbench.records import store
    from qrbench.reports import analysis

    label = "<img src=x onerror=alert(1)>"
    case = tmp_path / f"{label}.toml"
    case.write_text(case_path("S0").read_text())
    out = tmp_path / "out"
    assert main(["bench", "--quick", "--case", str(case), "--solver", plugin_solver,
                 "--out", str(out)]) == 0  # fmt: skip
    page = (out / "index.html").read_text()
    assert label not in page and "&lt;img src=x onerror=alert(1)&gt;" in page

    secret = tmp_path / "secret.npz"
    np.savez(secret, t=np.zeros(3), v=np.ones(3))
    key = json.loads((out / "manifest.json").read_text())["rows"].popitem()[0]
    row = store.load_row(out, key)  # stored anew through the writer, with its checksum
    row["history"] = "../secret.npz"
    store.save_row(out, row)
    opened = []
    real = store.load_npz
    monkeypatch.setattr(store, "load_npz", lambda p: opened.append(p) or real(p))
    frame = store.load_results(out)
    run = matrix_run(frame, key)
    capsys.readouterr()
    assert analysis.stored_history(out, frame, run) == (None, None)
    assert "leads outside the folder" in capsys.readouterr().err
    assert secret not in opened and store.inside(out, "histories/a.npz") is not None


def matrix_run(frame, key):
    from qrbench.harness.matrix import Run

    row = frame.set_index("key").loc[key]
    return Run(row["case"], row["solver"], row["grid"], float(row["dt"]))


def test_the_stability_table_shades_exactly_the_rows_that_disagree_and_says_so():
    """The text said disagreeing rows "are highlighted" whether or not any did: it now
    counts them, and the shaded cells are those rows' (the paper's verdict is compared
    with the variable grid's runs and the strict fixed grid's)."""
    import re

    from qrbench.reports.analysis import stability
    from qrbench.reports.build import _stability_text
    from qrbench.reports.html import html_table

    rows = pd.DataFrame({
        "case": "S0", "tags": "paper", "solver": ["fdm-fixed", "fdm-fixed", "fdm-variable"],
        "options": ["", "strict_geometry=true", ""], "grid": ["36", "37", "14,14"],
        "dt": 5e-6, "crit_mu_f": [0.46, 0.49, np.nan], "check_geometry_ok": [True, False, None],
        "crit_mu_v1": [np.nan, np.nan, 0.2], "crit_mu_v2": [np.nan, np.nan, 0.45],
        "predicted_stable": [True, False, True], "observed_stable": [True, False, False],
        "status": ["completed", "completed", "diverged"], "t_diverged": [np.nan, np.nan, 3e-4],
        "err_max_rel": [0.01, 5.0, np.nan]})  # fmt: skip
    table, flags = stability(rows)
    # sorted: fdm-fixed 36, strict 37 (predicted, paper and run agree: unstable), then the
    # variable grid's 14,14, predicted stable and diverged
    assert flags.tolist() == [False, False, True]
    html = html_table(table, flags)
    shaded = {int(r) for r in re.findall(r"row(\d+)_col\d+[^{]*\{\s*background: #fdd", html)}
    assert shaded == {2}
    assert "1 row where they disagree is shaded" in _stability_text(table, flags)
    agree = rows.iloc[:2]
    assert "agree in every row" in _stability_text(*stability(agree))


def test_the_report_figures_keep_their_legends_off_the_data():
    """Legends sat over points and peaks (work-precision, Figs. 5a, 6a, 9, the commits
    chart): each is now beside or below its axes."""
    from qrbench.reports.figures import work_precision_figure

    rng = np.random.default_rng(1)
    n = 40
    frame = pd.DataFrame({"case": "S0", "solver": rng.choice(["fem", "galerkin", "mine"], n),
                          "tags": "search", "options": "", "run": "r", "ref_err": 1e-7,
                          "cpu_s_min": 10 ** rng.uniform(-4, 0, n),
                          "err_claim": 10 ** rng.uniform(-5, -1, n)})  # fmt: skip
    fig = work_precision_figure(frame, "S0")
    ax = fig.axes[0]
    renderer = fig.canvas.get_renderer()
    assert not ax.get_window_extent(renderer).overlaps(ax.get_legend().get_window_extent(renderer))


def test_each_time_to_accuracy_row_is_its_own_targets_search_and_close_costs_tie():
    """A 1 % row once named galerkin grid 4, a run only the 0.1 % search had visited (its
    own search stopped at grid 1): each row now is what that target's search found. Two
    methods within timing.NOISE of each other are called a tie."""
    from qrbench.reports.analysis import conclusions, time_to_accuracy

    def row(solver, grid, dt, err, cost):
        return {"case": "S0", "solver": solver, "grid": grid, "dt": dt, "options": "",
                "tags": "search", "status": "completed", "err_claim": err, "cost_s": cost,
                "cpu_s_min": cost, "cpu_ratio": cost / 1e-3, "cpu_ratio_q1": cost / 1e-3,
                "cpu_ratio_q3": cost / 1e-3}  # fmt: skip

    frame = pd.DataFrame([row("galerkin", "1", 5e-4, 8e-3, 3e-3),
                          row("galerkin", "4", 5e-4, 5e-4, 2e-3),  # cheaper, from 0.1 %'s
                          row("fem", "4,4", 5e-4, 6e-3, 2.5e-3)])  # fmt: skip

    def found(solver, target, grid, dt, err, cost):
        return {"case": "S0", "solver": solver, "options": "", "target": target,
                "found": True, "grid": grid, "dt": dt, "cost_s": cost, "err_claim": err,
                "points": 3, "grids_evaluated": grid, "dt_range": f"{dt:g} .. {dt:g}",
                "max_run_s": 2.0}  # fmt: skip

    searched = pd.DataFrame([found("galerkin", 1e-2, "1", 5e-4, 8e-3, 3e-3),
                             found("galerkin", 1e-3, "4", 5e-4, 5e-4, 2e-3),
                             found("fem", 1e-2, "4,4", 5e-4, 6e-3, 2.5e-3)])  # fmt: skip
    table = time_to_accuracy(frame, searched).set_index(["target", "solver"])
    assert table.loc[(1e-2, "galerkin"), "grid"] == "1"
    assert table.loc[(1e-2, "galerkin"), "cost_s"] == 3e-3
    assert table.loc[(1e-3, "galerkin"), "grid"] == "4"
    assert bool(table.loc[(1e-2, "galerkin"), "tie"])  # x1.2 of fem's: within the noise
    text = conclusions(table.reset_index())
    assert "S0, 1.00%: fem and galerkin tie" in text, text
    assert "S0, 0.10%: cheapest **galerkin**" in text, text


def test_a_search_that_could_not_search_is_named_with_its_reason_not_as_unreached():
    """A plug-in whose every search chain crashed showed as "not reached: ev-segv" while
    search.csv had the reason: the conclusions say it was not searched, and why."""
    from qrbench.reports.analysis import conclusions, time_to_accuracy

    frame = pd.DataFrame([{"case": "S0", "solver": "galerkin", "grid": "3", "dt": 1e-4,
                           "options": "", "status": "completed", "err_claim": 1e-4,
                           "cost_s": 1e-3, "cpu_s_min": 1e-3, "tags": "search",
                           "cpu_ratio": 1.0, "cpu_ratio_q1": 1.0, "cpu_ratio_q3": 1.0,
                           "cal_s_median": 1e-3}])  # fmt: skip
    searched = pd.DataFrame([
        {"case": "S0", "solver": "galerkin", "target": 1e-3, "options": "", "found": True,
         "grid": "3", "dt": 1e-4, "err_claim": 1e-4, "cost_s": 1e-3, "points": 4,
         "grids_evaluated": "2-3", "dt_range": "1e-4", "reason": np.nan},
        {"case": "S0", "solver": "ev-segv", "target": 1e-3, "options": "", "found": False,
         "reason": "its worker process died (BrokenProcessPool: a crash, e.g. SIGSEGV)"},
    ])  # fmt: skip
    text = conclusions(time_to_accuracy(frame, searched))
    assert "not searched: ev-segv (its worker process died" in text, text
    assert "not reached" not in text, text


def test_a_target_below_what_the_reference_judges_is_said_so():
    from qrbench.reports.analysis import conclusions, time_to_accuracy

    frame = pd.DataFrame([{"case": "S0", "solver": "galerkin", "grid": "3", "dt": 1e-4,
                           "options": "", "status": "completed", "err_claim": 8.3e-5,
                           "ref_err": 8.3e-6, "cost_s": 1e-3, "cpu_s_min": 1e-3,
                           "tags": "search", "cpu_ratio": 1.0, "cpu_ratio_q1": 1.0,
                           "cpu_ratio_q3": 1.0, "cal_s_median": 1e-3}])  # fmt: skip
    searched = pd.DataFrame([{"case": "S0", "solver": "galerkin", "target": 1e-5,
                              "options": "", "found": False, "points": 9,
                              "grids_evaluated": "2-9", "dt_range": "1e-4", "reason": np.nan}])
    text = conclusions(time_to_accuracy(frame, searched))
    assert "below what the reference can judge (no error under 8.3e-05 is claimed)" in text
    assert "within the budget" not in text


def test_the_headline_names_each_case_and_targets_cheapest_run_and_the_next():
    from qrbench.reports.markdown import headline_cells

    nan = math.nan
    rows = [  # case, target, solver, grid, options, dt, err_claim, cost_s, x_fastest
        ("S0", 1e-3, "fdm-fixed", "not reached", "", nan, nan, nan, nan),
        ("S0", 1e-3, "fem", "3,2", "", 5e-5, 1.3e-4, 4.9e-3, 2.7),
        ("S0", 1e-3, "galerkin", "4", "time_order=4", 2.5e-4, 4e-4, 1.8e-3, 1.0),
        ("S0", 1e-3, "fdm-variable-4", "11,7", "", 2.2e-5, 6.7e-4, 2.2e-2, 12.4),
        ("S1", 1e-2, "fdm-fixed", "not reached", "", nan, nan, nan, nan),
        ("S1", 1e-2, "fem", "1,1", "", 2.5e-4, 6.3e-3, 7.4e-4, 1.0),
    ]
    table = pd.DataFrame(rows, columns=["case", "target", "solver", "grid", "options", "dt",
                                        "err_claim", "cost_s", "x_fastest"])  # fmt: skip
    head = headline_cells(table).to_dict("records")
    assert head == [
        {"case": "S0", "target": "0.10%", "cheapest": "galerkin",
         "grid, options": "4, time_order=4", "dt [s]": "0.00025", "CPU [ms]": "1.8",
         "error": "0.0004", "next": "fem x2.7"},
        {"case": "S1", "target": "1.00%", "cheapest": "fem", "grid, options": "1,1",
         "dt [s]": "0.00025", "CPU [ms]": "0.74", "error": "0.0063", "next": ""},
    ]


def test_what_each_search_covered_is_a_table_of_its_own():
    """The time-to-accuracy table with the searched space as its last column was wider than
    the docs' page; the space is now its own table, row for row."""
    from qrbench.reports.markdown import searched_cells, time_to_accuracy_cells

    table = pd.DataFrame([{"case": "S0", "target": 1e-3, "solver": "fem", "grid": "3,2",
                           "robust": True, "options": "", "dt": 5e-5, "err_claim": 1.3e-4,
                           "cost_s": 4.9e-3, "x_fastest": 2.7, "tie": False,
                           "searched_runs": 64, "grids": "1,1 .. 11,7 / 1,1 .. 42,28",
                           "dt_range": "0.00025 .. 0.0005 / 3.13e-05 .. 0.0005"}])  # fmt: skip
    assert "searched" not in time_to_accuracy_cells(table).columns
    assert searched_cells(table).to_dict("records") == [
        {"case": "S0", "target": "0.10%", "solver": "fem", "runs": 64,
         "grids": "1,1 .. 11,7 / 1,1 .. 42,28", "dt [s]": "0.00025 .. 0.0005 / 3.13e-05 .. 0.0005"}]


def test_a_headline_with_no_target_reached_has_its_columns_and_no_rows():
    """A bench whose every search fell short (one plug-in's row, "not reached") broke the
    report's findings: the headline had no columns to add the reference's error to."""
    from qrbench.reports.markdown import HEADLINE, headline_cells

    table = pd.DataFrame([{"case": "S0", "target": 1e-3, "solver": "fem", "grid": "not reached",
                           "options": "", "dt": math.nan, "err_claim": math.nan,
                           "cost_s": math.nan, "x_fastest": math.nan}])  # fmt: skip
    head = headline_cells(table)
    assert list(head.columns) == list(HEADLINE) and head.empty


def test_the_peer_section_sums_up_each_case_and_leaves_its_rows_to_the_appendix():
    """The Exudyn section was a raw table of about 150 rows: now one line per case, with
    the most accurate and the cheapest completed run, and the rows in an appendix."""
    from qrbench.reports.analysis import peer_summary

    def row(case, grid, dt, status, err, cost):
        return {"case": case, "solver": "exudyn", "grid": grid, "dt": dt, "options": "",
                "status": status, "err_claim": err, "cost_s": cost, "cpu_s_min": cost}

    frame = pd.DataFrame([row("S0", "8", 1e-5, "completed", 2e-3, 1.0),
                          row("S0", "16", 5e-6, "completed", 4e-4, 3.0),
                          row("S0", "32", 2e-6, "diverged", np.inf, 0.5),
                          row("S1", "8", 1e-5, "failed", np.nan, np.nan),
                          {**row("S0", "4,4", 1e-5, "completed", 1e-9, 1e-3),
                           "solver": "fem"}])  # fmt: skip
    table = peer_summary(frame, "exudyn").set_index("case")
    assert table.loc["S0", ["runs", "completed"]].tolist() == [3, 2]
    assert table.loc["S0", "most accurate"] == "16 @ 5e-06 s"
    assert table.loc["S0", "most accurate: error"] == 4e-4
    assert table.loc["S0", "cheapest"] == "8 @ 1e-05 s"  # the diverged run is not a result
    assert table.loc["S0", "cheapest: CPU [s]"] == 1.0
    assert table.loc["S1", ["runs", "completed"]].tolist() == [1, 0]
    assert table.loc["S1", "cheapest"] == "" and math.isnan(table.loc["S1", "cheapest: error"])


def test_the_time_to_accuracy_table_is_two_that_fit_the_page_and_lose_no_column():
    """The report's time-to-accuracy table had 20 columns, its last ones behind a scroll
    bar: it is two tables of at most 12, which together show every column."""
    from qrbench.reports.analysis import time_to_accuracy
    from qrbench.reports.build import COVERED, FOUND

    frame = pd.DataFrame([{"case": "S0", "solver": "fem", "grid": "2,2", "dt": 1e-4,
                           "options": "", "tags": "search", "status": "completed",
                           "err_claim": 1e-3, "cost_s": 1e-3, "cpu_s_min": 1e-3,
                           "cpu_ratio": 1.0, "cpu_ratio_q1": 1.0, "cpu_ratio_q3": 1.0}])
    searched = pd.DataFrame([{"case": "S0", "solver": "fem", "options": "", "target": 1e-2,
                              "found": True, "grid": "2,2", "dt": 1e-4, "cost_s": 1e-3,
                              "err_claim": 1e-3, "points": 1, "grids_evaluated": "2,2",
                              "dt_range": "0.0001 .. 0.0001", "max_run_s": 2.0}])
    columns = set(time_to_accuracy(frame, searched).columns)
    assert set(FOUND) | set(COVERED) == columns
    assert max(len(FOUND), len(COVERED)) <= 12 < len(columns)


def test_the_damped_response_figure_keeps_each_label_clear_of_ticks_and_other_axes():
    """The right column's y-label of the damped-response figure sat over its own log tick
    labels (minor ones, printed where the axis spans less than a decade) and the other
    column: every y-label now clears every tick label and every other axes."""
    from qrbench.reports.figures import loss_figure

    speeds = np.linspace(20, 2000, 50)

    def study(scale):
        return pd.DataFrame({"theta_dot": speeds, "solver": "galerkin", "grid": "4",
                             "length_unit": "m", "spectral_radius": 1 - 0.1 / speeds,
                             "periodic_max_abs_v_tip": scale * (1 + speeds / 4000)})

    fig = loss_figure({"S0": {0.0: study(1e-3), 0.02: study(9e-4)},
                       "S1": {0.0: study(2e-2), 0.02: study(1.9e-2)}})  # fmt: skip
    renderer = fig.canvas.get_renderer()
    fig.draw(renderer)
    for ax in fig.axes:
        label = ax.yaxis.label.get_window_extent(renderer)
        ticks = [t.get_window_extent(renderer) for t in ax.get_yticklabels(which="both")
                 if t.get_visible() and t.get_text()]
        assert ticks and not any(label.overlaps(t) for t in ticks), ax.get_title()
        others = [o.get_window_extent(renderer) for o in fig.axes if o is not ax]
        assert not any(label.overlaps(o) for o in others), ax.get_title()


def test_each_paper_figure_has_a_file_of_its_own_and_the_docs_show_every_one():
    """``qrbench report --export`` writes the paper's Figs. 5-11 under names made from their
    titles, which the method pages show: no two titles share a file, and every figure of
    the matrix is on a page of docs/methods/."""
    from pathlib import Path

    from qrbench.harness import matrix
    from qrbench.reports.figures import paper_figure_file

    titles = [*matrix.figures(), *matrix.spectra()]
    names = [paper_figure_file(t) for t in titles]
    assert len(set(names)) == len(names) and paper_figure_file("Figs. 7a, 8a: x") == \
        "paper_figs7a8a.png"
    pages = Path(__file__).resolve().parent.parent / "docs" / "methods"
    shown = "".join(p.read_text() for p in pages.glob("*.md"))
    assert [n for n in names if f"reports/figures/{n})" not in shown] == []


def test_the_floquet_chart_marks_every_unstable_point_the_operating_speed_and_omega_1():
    """A single crank speed with radius above 1 (S0 at 1760 rad/s, 1.0083) was left unshaded
    between two stable neighbours although the legend said red means > 1; and the chart
    marked neither the case's operating speed nor omega_1. Every point above 1 is a red
    marker now, and the speeds are lines on both panels, omega_1 that of the case with the
    study's shared settings (here a heavier link)."""
    from qrbench.cases import load_case
    from qrbench.reports.charts import chart_figure
    from qrbench.solvers.overhang import first_frequency

    mech = load_case("S0")
    speeds = np.arange(20.0, 2001.0, 20.0)
    radius = np.where(speeds == 1760.0, 1.0083, 1.0)
    frame = pd.DataFrame({"theta_dot": speeds, "m_BC": 0.5, "spectral_radius": radius,
                          "periodic_max_abs_v_tip": 1e-3 + 0 * speeds})  # fmt: skip
    fig = chart_figure(frame, "S0", "m", mech)
    top, bottom = fig.axes
    red = [line for line in top.get_lines() if line.get_label() == "parametric resonance (> 1)"]
    assert len(red) == 1 and list(red[0].get_xdata()) == [1760.0]
    omega_1 = first_frequency(mech.with_(m_BC=0.5))
    assert omega_1 != first_frequency(mech)
    for ax in (top, bottom):
        marked = {line.get_label().split(",")[0]: line.get_xdata()[0] for line in ax.get_lines()
                  if "rad/s" in line.get_label()}  # fmt: skip
        assert marked == {"operating speed": mech.theta_dot, "omega_1": omega_1,
                          "2 omega_1": 2 * omega_1}
