"""The report's figures, each a matplotlib figure drawn from frames the analysis made: work
precision, tip histories (Figs. 5-9) and spectra (Figs. 10-11), cost scaling, timing over
commits, a Floquet chart (spectral radius and periodic amplitude against the swept
parameter) and the damped response at each loss factor."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd

from qrbench.harness import matrix
from qrbench.pictures import legend_off_data, pyplot, save_figure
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
from qrbench.solvers.mechanism import Mechanism, field_label
from qrbench.solvers.overhang import first_frequency
from qrbench.solvers.signal import spectrum
from qrbench.studies.sweep import SWEEPABLE


def swept_fields(frame: pd.DataFrame) -> list[str]:
    """The parameters a study swept (its mechanism-field columns that take more than one
    value, or all of them if none does), in the order given."""
    fields_ = [c for c in frame.columns if c in SWEEPABLE]
    return [c for c in fields_ if frame[c].nunique() > 1] or fields_


def draw_chart(frame: pd.DataFrame, path: Path, title: str, unit: str,
               mech: Mechanism | None = None, limit: float | None = None) -> Path:  # fmt: skip
    """The stability chart and the periodic amplitude against the parameters, as PNG."""

    return save_figure(chart_figure(frame, title, unit, mech, limit), path, dpi=90, tight=True)


def speed_marks(frame: pd.DataFrame, mech: Mechanism) -> dict[str, float]:
    """Where a chart over the crank speed marks the case's operating speed, omega_1 and
    2 omega_1 (the primary and the principal parametric resonance), omega_1 of the case with
    the study's other settings (those every point shares) applied."""
    shared = {c: float(frame[c].iloc[0]) for c in frame.columns
              if c in SWEEPABLE and c != "theta_dot" and frame[c].nunique() == 1}  # fmt: skip
    omega_1 = first_frequency(mech.with_(**shared))
    return {"operating speed": mech.theta_dot, "omega_1": omega_1, "2 omega_1": 2 * omega_1}


def chart_figure(frame: pd.DataFrame, title: str, unit: str, mech: Mechanism | None = None,
                 limit: float | None = None):  # fmt: skip
    """The chart of a Floquet study: over one swept field, the spectral radius (every point
    above 1 marked, so a resonance one point wide shows) and the periodic amplitude, with the
    amplitude ``limit`` a design allows as a line; over the crank speed with the case
    ``mech`` given, the speeds of ``speed_marks`` too. Over two fields, both as colour maps
    with the radius-1 contour."""

    plt = pyplot()
    params = swept_fields(frame)
    frame = frame.sort_values(params[::-1])  # a line joins the points in the swept order
    units = frame["units"].iloc[0] if "units" in frame and not frame.empty else ""
    label = {p: field_label(p, units) for p in params}
    fig, axes = plt.subplots(2, 1, figsize=(11, 7), sharex=len(params) == 1)
    if len(params) == 1:
        x = frame[params[0]]
        radius = frame["spectral_radius"]
        axes[0].plot(x, radius, "-", lw=1, label="spectral radius")
        unstable = radius > 1.0 + 1e-6
        if unstable.any():  # a legend entry only for what is drawn
            axes[0].fill_between(x, 1.0, radius, where=unstable, color="r", alpha=0.3)
            axes[0].plot(x[unstable], radius[unstable], "o", color="r", ms=3,
                         label="parametric resonance (> 1)")  # fmt: skip
        if mech is not None and params == ["theta_dot"]:
            for (what, speed), style in zip(speed_marks(frame, mech).items(),
                                            ("-", "--", ":"), strict=True):  # fmt: skip
                if x.min() <= speed <= x.max():
                    for ax in axes:
                        ax.axvline(speed, color="0.35", lw=0.9, ls=style,
                                   label=f"{what}, {speed:.4g} rad/s")  # fmt: skip
        axes[0].axhline(1.0, color="k", lw=0.6)
        axes[0].set_ylabel("spectral radius")
        off = float(radius.sub(1.0).abs().max())
        if off < 1e-3:  # all at 1 but round-off (L0's 1e-8 drew 9-decimal ticks): 1 +- 1 %
            axes[0].set_ylim(0.99, 1.01)
            axes[0].text(0.01, 0.05, f"every radius within {off:.1e} of 1: neutrally stable",
                         transform=axes[0].transAxes, fontsize=8)  # fmt: skip
        axes[0].ticklabel_format(axis="y", useOffset=False)
        axes[0].legend(fontsize=8, loc="upper left")
        axes[1].semilogy(x, frame["periodic_max_abs_v_tip"], "-", lw=1)
        axes[1].set_ylabel(f"periodic max |v_tip| [{unit}]")
        if limit is not None:
            axes[1].axhline(limit, color="g", lw=0.9, ls="--", label=f"limit {limit:g} {unit}")
        if axes[1].get_legend_handles_labels()[0]:
            axes[1].legend(fontsize=8, loc="upper left")
        axes[1].set_xlabel(label[params[0]])
    else:
        a, b = params[:2]
        piv = frame.pivot_table(index=b, columns=a, values="spectral_radius")
        im = axes[0].pcolormesh(piv.columns, piv.index, piv.to_numpy(), shading="auto")
        axes[0].contour(piv.columns, piv.index, piv.to_numpy(), levels=[1.0 + 1e-6], colors="r")
        fig.colorbar(im, ax=axes[0], label="spectral radius")
        axes[0].set_xlabel(label[a])
        axes[0].set_ylabel(label[b])
        amp = frame.pivot_table(index=b, columns=a, values="periodic_max_abs_v_tip")
        im2 = axes[1].pcolormesh(amp.columns, amp.index, np.log10(amp.to_numpy()), shading="auto")
        fig.colorbar(im2, ax=axes[1], label=f"log10 periodic max |v_tip| [{unit}]")
        axes[1].set_xlabel(label[a])
        axes[1].set_ylabel(label[b])
    axes[0].set_title(title)
    for ax in axes:
        ax.grid(alpha=0.3)
    return fig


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


def work_precision_figure(ok: pd.DataFrame, case: str, titles: dict | None = None):
    """Every search point of the case (dots) and the paper's settings (crosses); lines join
    each solver's Pareto front of the search points. Each point's gid is entered in
    ``titles`` with its run, for hover labels."""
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
    ax.set_ylabel("max |v_tip - v_ref| / max |v_ref|")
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
