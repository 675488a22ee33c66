"""The report's figures, each a matplotlib figure drawn from frames the analysis made: work
precision, tip histories (Figs. 5-9) and spectra (Figs. 10-11), cost scaling, timing over
commits and the damped response at each loss factor (a study's own chart: ``charts``)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd

from qrbench.harness import matrix
from qrbench.pictures import legend_off_data, pyplot
from qrbench.records import store
from qrbench.reports.analysis import (
    cost,
    cost_quartiles,
    floor,
    pareto,
    solvers_in,
    stored_history,
    tagged,
)
from qrbench.solvers.signal import spectrum


def loss_figure(frames: dict[str, dict[float, pd.DataFrame]]):
    """The designer's view: per case (a column), the periodic tip amplitude and the
    spectral radius against the crank speed, one line per loss factor."""

    # constrained layout keeps each column's tick labels clear of the next one's y-label
    fig, axes = pyplot().subplots(2, len(frames), figsize=(6 * len(frames), 7), sharex="col",
                                  squeeze=False, layout="constrained")  # fmt: skip
    for col, (case, by_loss) in enumerate(frames.items()):
        for loss, frame in sorted(by_loss.items()):
            label = f"loss factor {loss:.1%}" if loss else "undamped (the paper)"
            axes[0, col].semilogy(frame["theta_dot"], frame["periodic_max_abs_v_tip"], lw=1,
                                  label=label)  # fmt: skip
            axes[1, col].plot(frame["theta_dot"], frame["spectral_radius"], lw=1, label=label)
        first = frame.iloc[0]
        axes[0, col].set_title(f"{case}: periodic response by shooting ({first['solver']} "
                               f"{first['grid']})")  # fmt: skip
        axes[0, col].set_ylabel(f"periodic max |v_tip| [{first['length_unit']}]")
        # the label stays as short as the axis is tall; the line says what 1 means
        axes[1, col].axhline(1.0, color="k", lw=0.6, label="1: above it, parametric resonance")
        axes[1, col].set_ylabel("spectral radius")
        axes[1, col].set_xlabel("theta_dot [rad/s]")
        for ax in axes[:, col]:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    return fig


def work_precision_figure(ok: pd.DataFrame, case: str, titles: dict | None = None,
                          error_label: str = "max |v_tip - v_ref| / max |v_ref|"):  # fmt: skip
    """Every search point of the case (dots) and the paper's settings (crosses); lines join
    each solver's Pareto front of the search points. Each point's gid is entered in
    ``titles`` with its run, for hover labels. The error is ``err_claim`` (the tip's, or
    another quantity's by ``quantities.as_metric``), ``error_label`` on its axis."""
    fig, ax = pyplot().subplots(figsize=(11, 6.5))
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
            ax.loglog(front["cost_s"], front["err_claim"], "-", color=color, label=solver)
        found, paper = found.assign(cost_s=cost(found)), paper.assign(cost_s=cost(paper))
        for kind, rows, style in (("search", found, dict(marker="o", ms=3.5, alpha=0.55)),
                                  ("paper", paper, dict(marker="x", ms=7))):  # fmt: skip
            for r in rows.itertuples():
                gid = f"pt-{case}-{len(titles or {})}"
                ax.loglog([r.cost_s], [r.err_claim], ls="none", color=color, gid=gid,
                          **style)  # fmt: skip
                if titles is not None:
                    titles[gid] = (f"{r.run} ({kind}): error {r.err_claim:.3g}, "
                                   f"{r.cost_s * 1e3:.3g} ms")
        if found.empty:
            ax.plot([], [], "x", color=color, label=f"{solver} (paper's settings)")
    if not sub.empty:
        ax.axhline(floor(sub).min(), color="grey", lw=0.8, ls=":",
                   label="reference error floor")  # fmt: skip
    ax.margins(0.06)
    ax.set_xlabel("CPU time of the solve, calibrated (median of ratios to the calibration "
                  "loop x 1 ms) [s]")
    ax.set_ylabel(error_label)
    ax.set_title(f"{case}: work-precision over 5 revolutions")
    ax.grid(True, which="both", alpha=0.3)
    legend_off_data(ax, fontsize=9)
    return fig


def paper_figure_file(title: str) -> str:
    """The file a paper-figure's drawing is exported to, from its title: "Fig. 5a: ..." ->
    "paper_fig5a.png", "Figs. 7a, 8a: ..." -> "paper_figs7a8a.png"."""
    return "paper_" + re.sub(r"[^0-9a-z]+", "", title.split(":")[0].lower()) + ".png"


def history_figures(out: Path, frame: pd.DataFrame) -> dict:
    """The tip histories in the layout of the paper's Figs. 5-9 (``matrix.figures``), by
    title, one figure each that has a stored history to draw."""
    figs = {}
    for title, runs in matrix.figures().items():
        fig, ax = pyplot().subplots(figsize=(11, 3.8))
        drawn, unit = 0, ""
        for run in runs:
            data, row = stored_history(out, frame, run)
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
            pyplot().close(fig)
            continue
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"v(L, t) [{unit}]")
        ax.set_title(title)
        ax.grid(alpha=0.3)
        legend_off_data(ax, below=True, fontsize=7, ncol=2)
        figs[title] = fig
    return figs


def spectrum_figures(out: Path, frame: pd.DataFrame, refs: dict) -> dict:
    """The tip spectra of the paper's Figs. 10-11 (``matrix.spectra``) beside the converged
    reference's, by title, one figure each that has a stored history."""
    figs = {}
    for title, run in matrix.spectra().items():
        data, row = stored_history(out, frame, run)
        if data is None:
            continue
        f, amp = spectrum(data["t"], data["v"])
        crank_hz = matrix.bench_case(run.case).mech.theta_dot / (2 * np.pi)
        fig, ax = pyplot().subplots(figsize=(11, 3.8))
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
        figs[title] = fig
    return figs


def scaling_figure(points: pd.DataFrame, fits: pd.DataFrame):
    """CPU time per step against unknowns (``analysis.scaling``), per solver with its
    fitted exponent."""
    import matplotlib.ticker

    fig, ax = pyplot().subplots(figsize=(11, 5))
    for fit in fits.itertuples():
        s = points[points["solver"] == fit.solver]
        ax.loglog(s["unknowns"], s["cpu_per_step_us"], "o-",
                  label=f"{fit.solver} (exponent {fit.fitted_exponent:.2f})")  # fmt: skip
    ax.set_xlabel("unknowns")
    ax.set_ylabel("CPU time per step [us]")
    ax.set_title("S0: cost per step against size")
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())  # no crowded minor labels
    ax.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.grid(True, which="both", alpha=0.3)
    if not fits.empty:
        legend_off_data(ax, fontsize=8)
    return fig


def over_commits_figure(hist: pd.DataFrame):
    """Each solver's representative run against the commits of ``history.parquet`` (None
    when none of them is in it)."""
    order = hist.groupby("bench_label")["bench_time"].min().sort_values().index.tolist()
    fig, ax = pyplot().subplots(figsize=(11, 4))
    drawn = 0
    for solver, run in matrix.representative().items():
        s = hist[hist["run"] == run.setting].sort_values("bench_time", kind="stable")
        s = s.drop_duplicates("bench_label", keep="last")
        if s.empty:
            continue
        x = [order.index(b) for b in s["bench_label"]]
        y = cost(s).to_numpy() * 1e3
        q1, q3 = cost_quartiles(s)  # none on rows from before calibration: no bar
        lo, hi = np.nan_to_num(y - q1 * 1e3), np.nan_to_num(q3 * 1e3 - y)
        ax.errorbar(x, y, yerr=[lo, hi], fmt="o-", capsize=3, label=f"{solver}: {run.setting}")
        drawn += 1
    if not drawn:
        pyplot().close(fig)
        return None
    ax.set_xticks(range(len(order)), [b[:10] + ("*" if "dirty" in b else "") for b in order],
                  rotation=30, fontsize=7)  # fmt: skip
    ax.set_ylabel("CPU time [ms], calibrated\n(bars: quartiles of the samples)")
    ax.set_xlabel("commit (* uncommitted changes)")
    ax.set_title("Representative runs over commits")
    ax.grid(alpha=0.3)
    legend_off_data(ax, fontsize=7)
    return fig
