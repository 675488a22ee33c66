"""The benchmark report: one self-contained HTML page (figures embedded as PNG data, no
network needed) built from the harness's stored results alone, so ``make report`` rebuilds
it without rerunning anything.

Sections: what the rows say (generated findings); work-precision diagrams; time to
accuracy; the paper's CPU-time claims beside ours; stability (Tables 1 and 2, predicted and
observed); tip histories in the layout of Figs. 5-9 and spectra as Figs. 10-11; cost scaling
with fitted exponents; the peer tool; crank-speed studies; timing over commits. A section
without rows in the folder is left out and named in the contents.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import re
from functools import cache
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from qrbench import matrix, registry, store  # noqa: E402
from qrbench.io import atomic_write  # noqa: E402
from qrbench.matrix import Run  # noqa: E402
from qrbench.pictures import legend_off_data, save_figure  # noqa: E402
from qrbench.solvers.base import SolverError  # noqa: E402
from qrbench.solvers.signal import spectrum  # noqa: E402

KNOWN_ORDER = ("fdm-fixed", "fdm-variable", "fem", "galerkin", "exudyn")


def solvers_in(frame: pd.DataFrame) -> list[str]:
    """The solvers present, the built-in ones first in their usual order, then plug-ins."""
    present = list(dict.fromkeys(frame["solver"])) if not frame.empty else []
    return [s for s in KNOWN_ORDER if s in present] + sorted(set(present) - set(KNOWN_ORDER))


def tagged(frame: pd.DataFrame, tag: str) -> pd.Series:
    return frame["tags"].fillna("").str.split().apply(lambda t: tag in t)


def _png(fig) -> str:
    """The figure as an embedded PNG, drawn at the page's full width."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    data = base64.b64encode(buf.getvalue()).decode()
    return f'<img class="fig" alt="figure" src="data:image/png;base64,{data}">'


def _svg(fig, titles: dict[str, str]) -> str:
    """The figure as inline SVG; each artist whose gid is a key of ``titles`` gets that
    text as its SVG title, which a browser shows on hover."""
    buf = io.StringIO()
    fig.savefig(buf, format="svg", bbox_inches="tight")
    plt.close(fig)
    text = buf.getvalue()
    text = text[text.index("<svg"):]  # no XML declaration or DOCTYPE inside HTML
    for gid, title in titles.items():
        text = text.replace(f'<g id="{gid}">', f'<g id="{gid}"><title>{html.escape(title)}'
                            "</title>", 1)  # fmt: skip
    return f'<div class="fig">{text}</div>'


NAMES = {"cpu_s_min": "CPU [s] (min)", "cpu_s_median": "CPU [s] (median)",
         "err_claim": "max error (rel.)", "err_max_rel": "max error (rel.)",
         "x_fastest": "x fastest", "searched_runs": "runs searched", "dt_range": "dt range [s]",
         "max_run_s": "budget per run [s]", "paper_cpu_s": "paper CPU [s]",
         "our_cpu_s": "our CPU [s]", "our_err_max_rel": "our max error (rel.)",
         "speedup": "speed-up", "predicted_stable": "predicted stable",
         "observed_stable": "observed stable", "paper_says_stable": "paper: stable",
         "t_diverged": "diverged at [s]", "estimated_error": "estimated error (rel.)",
         "sample_dt": "sample interval [s]", "dt": "dt [s]", "fitted_exponent": "exponent",
         "crit_mu_f": "mu_f", "crit_mu_v1": "mu_v1", "crit_mu_v2": "mu_v2",
         "check_geometry_ok": "geometry (29) ok"}  # fmt: skip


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


def _table(frame: pd.DataFrame, highlight: pd.Series | None = None) -> str:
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


def _floor(frame: pd.DataFrame) -> pd.Series:
    """The smallest error a run may claim: a multiple of its case's reference error."""
    from qrbench.references import FLOOR

    return FLOOR * frame["ref_err"]


def completed(frame: pd.DataFrame) -> pd.DataFrame:
    """Runs that reached the end, with ``err_claim`` the error they may claim."""
    return frame[frame["status"] == "completed"].copy()


def pareto(s: pd.DataFrame) -> pd.DataFrame:
    """The runs no cheaper run beats in error, cheapest first."""
    s = s.sort_values("cpu_s_min")
    return s[s["err_claim"] < s["err_claim"].cummin().shift(fill_value=np.inf)]


def work_precision_figure(ok: pd.DataFrame, case: str, titles: dict | None = None):
    """Every search point of the case (dots) and the paper's settings (crosses); lines join
    each solver's Pareto front of the search points. Each point's gid is entered in
    ``titles`` with its run, for hover labels."""
    fig, ax = plt.subplots(figsize=(11, 6.5))
    sub = ok[ok["case"] == case]
    for k, solver in enumerate(solvers_in(sub)):
        color = f"C{k}"
        s = sub[sub["solver"] == solver]
        found = s[tagged(s, "search")]
        paper = s[tagged(s, "paper") & (s["options"] == "")]
        if found.empty and paper.empty:
            continue
        if not found.empty:
            front = pareto(found)
            ax.loglog(front["cpu_s_min"], front["err_claim"], "-", color=color, label=solver)
        for kind, rows, style in (("search", found, dict(marker="o", ms=3.5, alpha=0.55)),
                                  ("paper", paper, dict(marker="x", ms=7))):  # fmt: skip
            for r in rows.itertuples():
                gid = f"pt-{case}-{len(titles or {})}"
                ax.loglog([r.cpu_s_min], [r.err_claim], ls="none", color=color, gid=gid,
                          **style)  # fmt: skip
                if titles is not None:
                    titles[gid] = (f"{r.run} ({kind}): error {r.err_claim:.3g}, "
                                   f"{r.cpu_s_min * 1e3:.3g} ms")
        if found.empty:
            ax.plot([], [], "x", color=color, label=f"{solver} (paper's settings)")
    if not sub.empty:
        ax.axhline(_floor(sub).min(), color="grey", lw=0.8, ls=":",
                   label="reference error floor")  # fmt: skip
    ax.margins(0.06)
    ax.set_xlabel("CPU time of the solve, minimum of repeats [s]")
    ax.set_ylabel("max |v_tip - v_ref| / max |v_ref|")
    ax.set_title(f"{case}: work-precision over 5 revolutions")
    ax.grid(True, which="both", alpha=0.3)
    legend_off_data(ax, fontsize=9)
    return fig


def work_precision(frame: pd.DataFrame) -> str:
    ok = completed(frame)
    parts = []
    for case in sorted(ok["case"].unique()):
        titles: dict[str, str] = {}
        fig = work_precision_figure(ok, case, titles)
        parts.append(f"<h3>{html.escape(str(case))}</h3>" + _svg(fig, titles))
    return "".join(parts)


def time_to_accuracy(frame: pd.DataFrame, searched: pd.DataFrame) -> pd.DataFrame:
    """Per case, target and solver: the cheapest search point within the target, its CPU
    time and its ratio to the fastest solver, with what the search covered. ``robust`` is
    False where a smaller step on the same grid misses the target: the point sits in a
    valley where spatial and temporal errors cancel."""
    ok = completed(frame)
    ok = ok[tagged(ok, "search")]
    ok_all = frame[tagged(frame, "search")].assign(
        err_claim=lambda f: f["err_claim"].where(f["status"] == "completed", np.inf))
    rows = []
    for (case, target), group in searched.groupby(["case", "target"], sort=True):
        for solver in solvers_in(group):
            spaces = group[group["solver"] == solver]  # one search per option combination
            space = spaces.iloc[0]
            s = ok[(ok["case"] == case) & (ok["solver"] == solver) & (ok["err_claim"] <= target)]
            row = {"case": case, "target": target, "solver": solver, "grid": "not reached",
                   "dt": np.nan, "options": "", "err_claim": np.nan, "cpu_s_min": np.nan,
                   "searched_runs": int(spaces["points"].sum()),
                   "grids": " / ".join(dict.fromkeys(spaces["grids_evaluated"])),
                   "dt_range": " / ".join(dict.fromkeys(spaces["dt_range"])),
                   "max_run_s": space["max_run_s"],
                   "robust": np.nan}  # fmt: skip
            mine = ok_all[(ok_all["case"] == case) & (ok_all["solver"] == solver)]
            if s.empty and not mine.empty and (mine["status"] == "failed").all():
                row["grid"] = "cannot run this case"
            if not s.empty:
                best = s.sort_values("cpu_s_min").iloc[0]
                same = ok_all[(ok_all["case"] == case) & (ok_all["solver"] == solver)
                              & (ok_all["grid"] == best["grid"])
                              & (ok_all["options"] == best["options"])
                              & (ok_all["dt"] < best["dt"])]  # fmt: skip
                row.update(grid=best["grid"], dt=best["dt"], options=best["options"],
                           err_claim=best["err_claim"], cpu_s_min=best["cpu_s_min"],
                           robust=bool((same["err_claim"] <= target).all()))
            rows.append(row)
    table = pd.DataFrame(rows)
    if not table.empty:
        fastest = table.groupby(["case", "target"])["cpu_s_min"].transform("min")
        table.insert(8, "x_fastest", table["cpu_s_min"] / fastest)
    return table


def paper_cpu(frame: pd.DataFrame) -> pd.DataFrame:
    ok = completed(frame)
    s0 = ok[(ok["case"] == "S0") & (ok["options"] == "")]
    rows = []
    for claim, paper_s in matrix.paper_cpu().items():
        r = s0[s0["run"] == claim.setting]
        if r.empty:
            continue
        r = r.iloc[0]
        rows.append({"solver": claim.solver, "setting": f"{claim.grid} @ {claim.dt:g} s",
                     "paper_cpu_s": paper_s, "our_cpu_s": r["cpu_s_min"],
                     "speedup": paper_s / r["cpu_s_min"],
                     "our_err_max_rel": r["err_claim"]})  # fmt: skip
    table = pd.DataFrame(rows)
    if not table.empty:
        # at equal error: the cheapest search point of each solver reaching the worst of them
        target = table["our_err_max_rel"].max()
        found = s0[tagged(s0, "search")]
        for solver in solvers_in(found):
            s = found[(found["solver"] == solver) & (found["err_claim"] <= target)]
            if not s.empty:
                best = s.sort_values("cpu_s_min").iloc[0]
                table.loc[len(table)] = {
                    "solver": solver, "setting": f"cheapest within {target:.2%}: "
                    f"{best['grid']} @ {best['dt']:.3g} s", "paper_cpu_s": np.nan,
                    "our_cpu_s": best["cpu_s_min"], "speedup": np.nan,
                    "our_err_max_rel": best["err_claim"]}  # fmt: skip
    return table


def stability(frame: pd.DataFrame) -> tuple[pd.DataFrame, pd.Series]:
    """Tables 1 and 2 with the paper's verdict, our prediction and what the run did."""
    paper = frame[(frame["case"] == "S0") & tagged(frame, "paper")
                  & frame["solver"].isin(["fdm-fixed", "fdm-variable"])].copy()  # fmt: skip
    if paper.empty:
        return pd.DataFrame(), pd.Series(dtype=bool)
    crit = [c for c in ("crit_mu_f", "check_geometry_ok", "crit_mu_v1", "crit_mu_v2")
            if c in paper]  # fmt: skip
    table = paper[["solver", "options", "grid", "dt", *crit, "predicted_stable",
                   "observed_stable", "status", "t_diverged", "err_max_rel"]].copy()  # fmt: skip
    table["paper_says_stable"] = table.apply(_paper_verdict, axis=1)
    table = table.sort_values(["solver", "options", "dt", "grid"],
                              ascending=[True, True, False, True])  # fmt: skip
    # the paper's verdict belongs to its own scheme: compare it with strict runs of the fixed
    # grid and with every run of the variable grid
    mine = table["predicted_stable"] != table["observed_stable"]
    theirs = (table["paper_says_stable"] != table["observed_stable"]) & (
        (table["solver"] == "fdm-variable") | (table["options"] != "")
    )
    return table, (mine | theirs).reset_index(drop=True)


def _paper_verdict(row) -> bool:
    """The paper's rule: (28) and (29) for the fixed grid, (33) and (34) for the variable."""
    if row["solver"] == "fdm-fixed":
        return bool(row["crit_mu_f"] < 0.5 and row["check_geometry_ok"])
    return bool(row["crit_mu_v1"] < 0.5 and row["crit_mu_v2"] < 0.5)


def _history(out: Path, frame: pd.DataFrame, run: Run):
    row = frame[frame["run"] == run.setting]
    if row.empty or not row.iloc[0]["history"]:
        return None, None
    path = store.inside(out, row.iloc[0]["history"])
    data = store.load_npz(path) if path is not None else None
    return (data, row.iloc[0]) if data is not None else (None, None)


def histories(out: Path, frame: pd.DataFrame) -> str:
    parts = []
    for title, runs in matrix.figures().items():
        fig, ax = plt.subplots(figsize=(11, 3.8))
        drawn, unit = 0, ""
        for run in runs:
            data, row = _history(out, frame, run)
            if data is None:
                continue
            unit = matrix.bench_case(run.case).mech.length_unit
            label = f"{run.solver} {run.grid} k={run.dt:g}"
            if run.options:
                label += " (as printed)"
            if row["status"] == "diverged":
                label += f", diverged at {row['t_diverged']:.3g} s"
            ax.plot(data["t"], data["v"], lw=0.8, label=label)
            drawn += 1
        if not drawn:
            plt.close(fig)
            continue
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"v(L, t) [{unit}]")
        ax.set_title(title)
        ax.grid(alpha=0.3)
        legend_off_data(ax, below=True, fontsize=7, ncol=2)
        parts.append(_png(fig))
    return "".join(parts)


def spectra(out: Path, frame: pd.DataFrame, refs: dict) -> str:
    parts = []
    for title, run in matrix.spectra().items():
        data, row = _history(out, frame, run)
        if data is None:
            continue
        f, amp = spectrum(data["t"], data["v"])
        crank_hz = matrix.bench_case(run.case).mech.theta_dot / (2 * np.pi)
        fig, ax = plt.subplots(figsize=(11, 3.8))
        ax.semilogy(f / crank_hz, np.maximum(amp, 1e-12), lw=0.8,
                    label=f"{run.solver} {run.grid}, k = {run.dt:g} s (the paper's setting)")
        ref_file = refs.get(run.case, {}).get("file")
        ref_path = store.inside(out, f"cache/{ref_file}") if ref_file else None
        data_ref = store.load_npz(ref_path) if ref_path is not None else None
        if data_ref is not None:
            f_ref, amp_ref = spectrum(data_ref["t"], data_ref["v"])
            ax.semilogy(f_ref / crank_hz, np.maximum(amp_ref, 1e-12), lw=0.6, alpha=0.7,
                        label="converged reference (fem)")  # fmt: skip
        legend_off_data(ax, below=True, fontsize=7, ncol=2)
        # the paper's Fig. 11 reaches 140 times the crank frequency; no further than Nyquist
        ax.set_xlim(0, min(160.0, float(f.max()) / crank_hz))
        ax.set_ylim(max(amp.max() * 1e-7, 1e-12), amp.max() * 2)
        ax.set_xlabel("frequency / crank frequency")
        ax.set_ylabel(f"amplitude [{matrix.bench_case(run.case).mech.length_unit}]")
        ax.set_title(f"{title}: {run.solver} {run.grid}, FFT over 5 revolutions")
        ax.grid(alpha=0.3)
        parts.append(_png(fig))
    return "".join(parts)


@cache
def unknowns(solver: str, grid: str) -> int:
    """The run's unknowns (``Solver.size``); the sum of the grid's integers for a solver
    no longer installed."""
    g = tuple(int(x) for x in str(grid).split(","))
    try:
        return registry.get(solver)().size(g)
    except SolverError:
        return sum(g)


def scaling(frame: pd.DataFrame) -> tuple[str, pd.DataFrame]:
    """CPU time per step against the number of unknowns, per solver (S0 ladders)."""
    ok = completed(frame)
    ok = ok[(ok["case"] == "S0") & (ok["options"] == "")].copy()
    if ok.empty:
        return "", pd.DataFrame()
    ok["unknowns"] = [unknowns(s, g) for s, g in zip(ok["solver"], ok["grid"], strict=True)]
    ok["cpu_per_step_us"] = ok["cpu_s_min"] / ok["steps"] * 1e6
    fig, ax = plt.subplots(figsize=(11, 5))
    rows = []
    for solver in solvers_in(ok):
        s = ok[ok["solver"] == solver].groupby("unknowns")["cpu_per_step_us"].min()
        if s.size < 2:
            continue
        p = np.polyfit(np.log(s.index.to_numpy(float)), np.log(s.to_numpy()), 1)[0]
        rows.append({"solver": solver, "unknowns": f"{s.index.min()}-{s.index.max()}",
                     "fitted_exponent": p})  # fmt: skip
        ax.loglog(s.index, s.to_numpy(), "o-", label=f"{solver} (exponent {p:.2f})")
    ax.set_xlabel("unknowns")
    ax.set_ylabel("CPU time per step [us]")
    ax.set_title("S0: cost per step against size")
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())  # no crowded minor labels
    ax.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.grid(True, which="both", alpha=0.3)
    if rows:
        legend_off_data(ax, fontsize=8)
    return _png(fig), pd.DataFrame(rows)


CSS = """body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}
table.t{border-collapse:collapse;font-size:12px;margin:0.5em 0}
table.t td,table.t th{border:1px solid #ccc;padding:2px 6px;text-align:right}
table.t td{white-space:nowrap}.wide{overflow-x:auto}
.fig{width:100%;margin:0.5em 0}.fig svg{width:100%;height:auto}
h2{border-bottom:1px solid #ccc}"""


def _markdown(table: pd.DataFrame) -> str:
    lines = ["| case | target | solver | grid | options | dt [s] | error | CPU [ms] | x fastest "
             "| searched |", "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in table.itertuples():
        space = f"{r.searched_runs} runs, grids {r.grids}, dt {r.dt_range} s"
        if r.grid in ("not reached", "cannot run this case"):
            cells = f"{r.grid} | | | | | | {space}"
        else:
            mark = "" if r.robust else " (valley)"
            cells = (f"{r.grid}{mark} | {r.options} | {r.dt:.3g} | {r.err_claim:.2g} | "
                     f"{r.cpu_s_min * 1e3:.3g} | {r.x_fastest:.2f} | {space}")
        lines.append(f"| {r.case} | {r.target:.2%} | {r.solver} | {cells} |")
    return "\n".join(lines) + "\n"


def conclusions(table: pd.DataFrame, markdown: bool = True) -> str:
    """The findings, as sentences generated from the time-to-accuracy table: a Markdown
    list (the README, the report) or plain lines (the end of ``qrbench bench``)."""
    out = []
    for (case, target), g in table.groupby(["case", "target"], sort=True):
        ok = g.dropna(subset=["cpu_s_min"]).sort_values("cpu_s_min")
        left = [f"{what}: {', '.join(g[g['grid'] == flag]['solver'])}"
                for what, flag in (("not reached", "not reached"),
                                   ("cannot run the case", "cannot run this case"))
                if (g["grid"] == flag).any()]  # fmt: skip
        if ok.empty:
            out.append(f"* {case}, {target:.2%}: no solver reached it within the budget.")
            continue
        first = ok.iloc[0]
        rest = "; ".join(f"{r.solver} x{r.x_fastest:.1f}" for r in ok.iloc[1:].itertuples())
        valley = "" if first.robust else ", in a valley where spatial and temporal errors cancel"
        options = f", {first.options}" if first.options else ""
        out.append(f"* {case}, {target:.2%}: cheapest **{first.solver}** ({first.grid}{options} "
                   f"at "
                   f"dt = {first['dt']:.3g} s, {first.cpu_s_min * 1e3:.3g} ms{valley}); "
                   f"{rest or 'no other solver reached it'}"
                   + "".join(f"; {x}" for x in left) + ".")
    text = "\n".join(out) + "\n"
    return text if markdown else text.replace("**", "").replace("* ", "  ")


def higher_order_verdict(table: pd.DataFrame, solver: str = "fdm-variable-4",
                         rivals: tuple[str, ...] = ("fem", "galerkin"),
                         targets: tuple[float, ...] = (1e-3, 1e-4)) -> str:  # fmt: skip
    """Does ``solver`` (the fourth-order grid) beat each of ``rivals`` at ``targets`` on any
    case? One line per case and target from the time-to-accuracy table (each method's
    cheapest run found by its own search), and the answer."""
    lines, beaten = [], {r: [] for r in rivals}
    for (case, target), g in table.groupby(["case", "target"], sort=True):
        if not any(math.isclose(target, t) for t in targets):
            continue
        cpu = dict(zip(g["solver"], g["cpu_s_min"], strict=True))
        mine = cpu.get(solver, math.nan)
        if not math.isfinite(mine):
            lines.append(f"* {case}, {target:.2%}: {solver} did not reach it.")
            continue
        row = g[g["solver"] == solver].iloc[0]
        parts = []
        for rival in rivals:
            theirs = cpu.get(rival, math.nan)
            if not math.isfinite(theirs):
                parts.append(f"{rival} did not reach it")
                beaten[rival].append(f"{case} {target:.2%}")
                continue
            parts.append(f"x{mine / theirs:.2f} {rival}'s {theirs * 1e3:.3g} ms")
            if mine < theirs:
                beaten[rival].append(f"{case} {target:.2%}")
        lines.append(f"* {case}, {target:.2%}: {solver} {row['grid']} at dt = {row['dt']:.3g} s, "
                     f"{mine * 1e3:.3g} ms: " + ", ".join(parts) + ".")
    answer = "; ".join(f"beats {rival} on {', '.join(where) if where else 'no case'}"
                       for rival, where in beaten.items())  # fmt: skip
    return "\n".join(lines) + f"\n\nAt {' and '.join(f'{t:.2%}' for t in targets)}, {solver} " \
        f"{answer}.\n"


def splice_readme(readme: Path, folder: Path) -> int:
    """Replace each block ``<!-- qrbench:NAME -->`` ... ``<!-- /qrbench:NAME -->`` of the
    README by the Markdown file of that name (plus its suffix) in ``folder``; returns how
    many blocks were replaced."""
    import re

    text = readme.read_text()
    count = 0

    def fill(m: re.Match) -> str:
        nonlocal count
        path = folder / f"{m.group(1)}.md"
        if not path.exists():
            return m.group(0)
        count += 1
        return f"<!-- qrbench:{m.group(1)} -->\n{path.read_text()}<!-- /qrbench:{m.group(1)} -->"

    new = re.sub(r"<!-- qrbench:([\w-]+) -->\n.*?<!-- /qrbench:\1 -->", fill, text, flags=re.S)
    atomic_write(readme, lambda tmp: tmp.write_text(new))
    return count


def _latest_studies(out: Path) -> dict[str, Path]:
    path = out / "studies.json"
    try:
        names = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    paths = {case: store.inside(out, name) for case, name in names.items()}
    return {case: p for case, p in paths.items() if p is not None and p.exists()}


def export(frame: pd.DataFrame, out: Path, folder: Path) -> None:
    """The README's excerpts: S0's work-precision figure, the time-to-accuracy table, the
    generated conclusions and S0's Floquet chart, from the results in ``out``."""
    folder.mkdir(parents=True, exist_ok=True)
    save_figure(work_precision_figure(completed(frame), "S0"), folder / "work_precision_S0.png",
                dpi=90, tight=True)  # fmt: skip
    table = time_to_accuracy(frame, store.load_search(out))
    text = _markdown(table)
    atomic_write(folder / "time_to_accuracy.md", lambda tmp: tmp.write_text(text))
    found = conclusions(table)
    atomic_write(folder / "conclusions.md", lambda tmp: tmp.write_text(found))
    verdict = higher_order_verdict(table)
    atomic_write(folder / "fourth_order.md", lambda tmp: tmp.write_text(verdict))
    claims = paper_cpu(frame)
    lines = ["| solver | setting | paper [s] | ours [ms] | speed-up | our error |",
             "|---|---|---|---|---|---|"]  # fmt: skip
    for r in claims.itertuples():
        paper = f"{r.paper_cpu_s:g}" if np.isfinite(r.paper_cpu_s) else ""
        speed = f"{r.speedup:,.0f}" if np.isfinite(r.speedup) else ""
        lines.append(f"| {r.solver} | {r.setting} | {paper} | {r.our_cpu_s * 1e3:.3g} | {speed} "
                     f"| {r.our_err_max_rel:.2%} |")
    claims_md = "\n".join(lines) + "\n"
    atomic_write(folder / "paper_cpu.md", lambda tmp: tmp.write_text(claims_md))
    study = _latest_studies(out).get("S0")
    if study is not None:
        from qrbench.reports.figures import draw_chart

        chart = store.read_table(study)
        draw_chart(chart, folder / "floquet_S0.png", "S0 galerkin 4: Floquet stability", "m")
    by_case = loss_studies(out)
    if by_case:
        from qrbench.reports.figures import loss_figure

        save_figure(loss_figure(by_case), folder / "damped_response.png", dpi=90, tight=True)
        table = pipe_table(damped_frame(by_case))
        atomic_write(folder / "damped_response.md", lambda tmp: tmp.write_text(table))


def loss_studies(out: Path) -> dict[str, dict[float, pd.DataFrame]]:
    """The current designer studies (``floquet_studies.DESIGN``) of each case run at more than one
    loss factor, by case and loss factor."""
    from qrbench.floquet_studies import DESIGN

    found: dict[str, dict[float, pd.DataFrame]] = {}
    for name, path in _latest_studies(out).items():
        if name in DESIGN:
            case, *_, loss = DESIGN[name]
            found.setdefault(case, {})[loss] = store.read_table(path, dtype={"grid": str})
    return {case: by_loss for case, by_loss in found.items() if len(by_loss) > 1}


def _zones(theta_dot: np.ndarray, unstable: np.ndarray) -> str:
    """The crank-speed ranges where ``unstable`` holds, as 'a-b' items."""
    spans, start = [], None
    for x, bad in zip(theta_dot, unstable, strict=True):
        if bad and start is None:
            start = x
        if bad:
            end = x
        elif start is not None:
            spans.append((start, end))
            start = None
    if start is not None:
        spans.append((start, end))
    return ", ".join(f"{a:g}" if a == b else f"{a:g}-{b:g}" for a, b in spans) or "none"


def damped_frame(by_case: dict[str, dict[float, pd.DataFrame]]) -> pd.DataFrame:
    """Per case and loss factor: the largest periodic tip amplitude and where, the largest
    spectral radius and where, the parametric-resonance zones (radius > 1), and where the
    linear model's periodic amplitude passes the rod length (no small deflection)."""
    rows = []
    for case, by_loss in by_case.items():
        for loss, f in sorted(by_loss.items()):
            f = f[f["status"] == "completed"].sort_values("theta_dot")
            amp, rad, speed = f["periodic_max_abs_v_tip"], f["spectral_radius"], f["theta_dot"]
            unstable = (rad > 1.0 + 1e-6).to_numpy()
            rows.append({
                "case": case, "loss factor": f"{loss:.1%}",
                "eta [s]": f"{f['eta'].iloc[0]:.3g}" if "eta" in f else "0",
                "largest periodic max abs v_tip": f"{amp.max():.3g} {f['length_unit'].iloc[0]}",
                "amplitude peak at theta_dot [rad/s]": f"{speed[amp.idxmax()]:g}",
                "largest spectral radius": f"{rad.max():.4f}",
                "radius peak at theta_dot [rad/s]": f"{speed[rad.idxmax()]:g}",
                "crank speeds with radius > 1 [rad/s]": _zones(speed.to_numpy(), unstable),
                "crank speeds with amplitude > L [rad/s]":
                    _zones(speed.to_numpy(), f["periodic_beyond_bound"].astype(bool).to_numpy()),
            })  # fmt: skip
    return pd.DataFrame(rows)


def pipe_table(frame: pd.DataFrame) -> str:
    """A frame of text cells as a Markdown table."""
    head = "| " + " | ".join(frame.columns) + " |"
    rule = "|" + "---|" * len(frame.columns)
    body = ["| " + " | ".join(map(str, row)) + " |" for row in frame.itertuples(index=False)]
    return "\n".join([head, rule, *body]) + "\n"


def crank_speed(out: Path) -> str:
    """The Floquet charts of the harness's undamped studies (``studies.json``), then each
    case's periodic response and spectral radius at every loss factor studied."""
    from qrbench.floquet_studies import DESIGN
    from qrbench.reports.figures import chart_figure, loss_figure

    parts = []
    for name, path in _latest_studies(out).items():
        if name in DESIGN:
            continue  # the designer's studies are drawn together below
        chart = store.read_table(path, dtype={"grid": str})
        solver, grid, case = chart["solver"].iloc[0], chart["grid"].iloc[0], chart["case"].iloc[0]
        unit = chart["length_unit"].iloc[0]
        worst = chart["spectral_radius"].max()
        what = html.escape(f"{case}: {solver} {grid}")
        parts.append(f"<h3>{what}, {len(chart)} crank speeds, largest spectral radius "
                     f"{worst:.4f}</h3>"
                     + _png(chart_figure(chart, f"{case} {solver} {grid}: Floquet stability",
                                         unit)))  # fmt: skip
    by_case = loss_studies(out)
    if by_case:
        parts.append("<h3>With structural damping: what a real rod does</h3><p>Kelvin-Voigt "
                     "damping with the loss factor given at the first mode (eta = loss / "
                     "omega_1, docs/MODEL.md section 3).</p>"
                     + _png(loss_figure(by_case)) + _table(damped_frame(by_case)))
    return "".join(parts)


def over_commits(out: Path) -> str:
    """Each solver's representative run against the commits of ``history.parquet``."""
    hist = store.read_results(out / "history.parquet")
    if hist.empty:
        return ""
    order = hist.groupby("bench_label")["bench_time"].min().sort_values().index.tolist()
    fig, ax = plt.subplots(figsize=(11, 4))
    drawn = 0
    for solver, run in matrix.representative().items():
        s = hist[hist["run"] == run.setting].sort_values("bench_time", kind="stable")
        s = s.drop_duplicates("bench_label", keep="last")
        if s.empty:
            continue
        x = [order.index(b) for b in s["bench_label"]]
        ax.plot(x, s["cpu_s_min"] * 1e3, "o-", label=f"{solver}: {run.setting}")
        drawn += 1
    if not drawn:
        plt.close(fig)
        return ""
    ax.set_xticks(range(len(order)), [b[:10] + ("*" if "dirty" in b else "") for b in order],
                  rotation=30, fontsize=7)  # fmt: skip
    ax.set_ylabel("CPU time [ms], minimum of repeats")
    ax.set_xlabel("commit (* uncommitted changes)")
    ax.set_title("Representative runs over commits")
    ax.grid(alpha=0.3)
    legend_off_data(ax, fontsize=7)
    return _png(fig)


def build(out: Path, export_to: Path | None = None) -> Path:
    """Write ``out/index.html`` from ``out/results.csv`` and the stored histories (and the
    README's excerpts to ``export_to``): the findings first, a table of contents, then each
    section that has something to show; the sections without rows in this folder are named
    at the end of the contents instead of shown empty."""
    frame = store.require_columns(store.load_results(out), str(out / "results.csv"))
    searched = store.load_search(out)
    if export_to is not None:
        export(frame, out, export_to)
    ref_path = out / "references.json"
    refs = store.read_json(ref_path) if ref_path.exists() else {}
    stab, flags = stability(frame)
    scale_fig, scale_table = scaling(frame)
    tta = time_to_accuracy(frame, searched)
    ref_table = pd.DataFrame([{"case": c, "reference": " vs ".join(v["settings"]),
                               "sample_dt": v["sample_dt"], "estimated_error": v["err"]}
                              for c, v in refs.items()])  # fmt: skip
    v = frame.iloc[0] if not frame.empty else {}
    solvers = solvers_in(frame)
    # title -> (what it shows, its body; an empty body leaves the section out)
    sections = {
        "findings": ("What the rows say", FINDINGS, _findings(tta)),
        "work-precision": ("Work-precision", WORK_PRECISION,
                           (_table(ref_table) + work_precision(frame)) if not frame.empty else ""),
        "time-to-accuracy": ("Time to accuracy: the cheapest run found by search", SEARCH,
                             _table(tta)),
        "paper-cpu": ("The paper's CPU-time claims", PAPER_CPU, _table(paper_cpu(frame))),
        "stability": ("Stability: Tables 1 and 2", _stability_text(stab, flags),
                      _table(stab, flags)),
        "histories": ("Tip deflection, Figs. 5-9", "", histories(out, frame)),
        "spectra": ("Tip spectra, Figs. 10-11", "", spectra(out, frame, refs)),
        "scaling": ("Cost scaling", "", (scale_fig + _table(scale_table)) if scale_fig else ""),
        "peer": ("The peer tool (Exudyn)", _peer_text(frame), _peer_table(frame)),
        "crank-speed": ("Crank-speed studies: Floquet stability and periodic response",
                        CRANK_SPEED, crank_speed(out)),
        "over-commits": ("Timing over commits", OVER_COMMITS, over_commits(out)),
    }  # fmt: skip
    shown = {k: s for k, s in sections.items() if s[2]}
    missing = [t for k, (t, _, body) in sections.items() if not body and k != "findings"]
    esc = {k: html.escape(str(v.get(k, "?"))) for k in ("version", "commit", "machine")}
    meta = (f"project {esc['version']}, commit {esc['commit'][:10]}, {esc['machine']}, "
            f"numpy {v.get('numpy', '?')}, numba {v.get('numba', '?')}, Python "
            f"{v.get('python', '?')}; {len(frame)} runs of "
            f"{html.escape(', '.join(solvers) or 'no solver')}")
    toc = "".join(f'<li><a href="#{k}">{html.escape(t)}</a></li>'
                  for k, (t, _, _) in shown.items())  # fmt: skip
    if missing:
        toc += (f"<li>Not in this folder (no rows for them): "
                f"{html.escape('; '.join(missing))}</li>")
    body = "".join(f'<h2 id="{k}">{n}. {html.escape(t)}</h2>{intro}{content}'
                   for n, (k, (t, intro, content)) in enumerate(shown.items(), 1))  # fmt: skip
    count = len(solvers)
    title = (f"qrbench: {count} method{'s' if count != 1 else ''} on the flexible quick-return "
             "mechanism")  # fmt: skip
    page = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{title}</title>"
            f"<style>{CSS}</style></head><body><h1>{title}</h1><p>{meta}</p>"
            f"<h2>Contents</h2><ol class='toc'>{toc}</ol>{body}</body></html>")  # fmt: skip
    return atomic_write(out / "index.html", lambda tmp: tmp.write_text(page))


FINDINGS = ("<p>Generated from the time-to-accuracy table below: per case and target error, "
            "the cheapest run each method's search found, and how many times dearer the "
            "others are.</p>")
WORK_PRECISION = (
    "<p>Dots: the search's points; crosses: the paper's settings; lines: each solver's Pareto "
    "front. Hover a point for its run. Maximum error of v(L, t) over 5 revolutions against "
    "the reference, relative to max |v_ref|, against the solve's CPU time (minimum of "
    "repeats). Errors below the floor (a multiple of the reference's estimated error) are "
    "drawn at the floor.</p>")
SEARCH = (
    "<p>The search (<code>benchmarks/search.py</code>): for each case, solver and target, "
    "every grid of the solver's ladder (<code>Solver.search_grids</code>) in turn, steps dt = "
    "sample_dt / d for whole d about 2<sup>1/6</sup> apart, from the largest the scheme "
    "admits, halved until the target is met, then bisected; a grid is left when the step "
    "stops mattering, and the walk ends when a run would cost more than the best so far or "
    "than the <em>budget per run</em>, the CPU seconds one searched run may take (runs past "
    "it are not made). The table says how many runs each search evaluated, over which grids "
    "and steps. <em>robust</em>: a smaller step on the same grid also meets the target (no: "
    "the point sits in a valley where spatial and temporal errors cancel, a real result for "
    "this case but not one to extrapolate).</p>")
PAPER_CPU = (
    "<p>Section 5.1 reports 41 s, 406 s and 569 s for these S0 runs; ours are the solve's CPU "
    "time on this machine, and the last rows compare at equal measured error.</p>")
CRANK_SPEED = (
    "<p>Spectral radius of the one-period map of the Galerkin equations (above 1: parametric "
    "resonance) and the amplitude of the periodic forced response found by shooting, against "
    "the crank speed.</p>")
OVER_COMMITS = (
    "<p>Each solver's representative run in every bench recorded in "
    "<code>history.parquet</code> (<code>qrbench compare OLD NEW</code> lists every run).</p>")


def _findings(table: pd.DataFrame) -> str:
    """The conclusions as an HTML list (their Markdown bold as strong)."""
    if table.empty:
        return ""
    items = []
    for line in conclusions(table).splitlines():
        text = html.escape(line.removeprefix("* "))
        items.append("<li>" + re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", text) + "</li>")
    return "<ul>" + "".join(items) + "</ul>"


def _stability_text(table: pd.DataFrame, flags: pd.Series) -> str:
    from qrbench.references import GROWTH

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


def _peer_text(frame: pd.DataFrame) -> str:
    if (frame["solver"] == "exudyn").any():
        return ("<p>Exudyn's ANCF cables with a sliding joint, by case, elements, step and "
                "Newton tolerance (<code>newton_rtol</code>).</p>")
    try:
        installed = version("exudyn")
    except PackageNotFoundError:
        return ("<p>Exudyn is not installed (<code>pip install .[peers]</code>), so the peer "
                "was not run.</p>")
    return (f"<p>Exudyn {html.escape(installed)} is installed but took no part in this bench "
            "(<code>qrbench bench --solver exudyn ...</code> adds it).</p>")


def _peer_table(frame: pd.DataFrame) -> str:
    rows = frame[frame["solver"] == "exudyn"]
    if rows.empty:
        return " "  # the section still says whether the peer is installed
    return _table(rows[["case", "grid", "dt", "options", "status", "cpu_s_min", "err_max_rel"]])


def main(argv: list[str] | None = None) -> int:
    import argparse

    parser = argparse.ArgumentParser(description="Rebuild the HTML report from stored results")
    parser.add_argument("--out", default="reports/out")
    parser.add_argument("--export", help="folder for the README's figure and table")
    args = parser.parse_args(argv)
    print(build(Path(args.out), Path(args.export) if args.export else None))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
