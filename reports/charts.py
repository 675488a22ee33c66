"""The charts of a study over mechanism fields: a Floquet study's spectral radius and
periodic amplitude (``chart_figure``), a sweep's peak tip deflections and loads
(``sweep_figure``), over one field as curves (with the case's operating speed, omega_1 and
2 omega_1 where the field is the crank speed) or over two as colour maps."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from qrbench.pictures import pyplot, save_figure
from qrbench.solvers.loads import unit as load_unit
from qrbench.solvers.mechanism import Mechanism, field_label
from qrbench.solvers.overhang import first_frequency
from qrbench.solvers.section import STRESS_UNITS, Section
from qrbench.studies.sweep import SWEEPABLE

# the loads a sweep's chart draws below the tip, by their sweep column (``sweep.load_peaks``)
SWEEP_LOADS = {"max_abs_M_max_last_rev": "max |M| along the rod",
               "max_abs_R_J_last_rev": "max |R_J| at the joint"}  # fmt: skip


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


def mark_speeds(axes, x: pd.Series, marks: dict[str, float]) -> None:
    """Each speed of ``marks`` inside the swept range as a labelled vertical line on every
    one of ``axes``."""
    for (what, speed), style in zip(marks.items(), ("-", "--", ":"), strict=True):
        if x.min() <= speed <= x.max():
            for ax in axes:
                ax.axvline(speed, color="0.35", lw=0.9, ls=style,
                           label=f"{what}, {speed:.4g} rad/s")  # fmt: skip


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
            mark_speeds(axes, x, speed_marks(frame, mech))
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


def draw_sweep(frame: pd.DataFrame, path: Path, title: str, unit: str,
               mech: Mechanism | None = None, section: Section | None = None) -> Path:
    """A sweep's chart (``sweep_figure``) as PNG."""
    figure = sweep_figure(frame, title, unit, mech, section)
    return save_figure(figure, path, dpi=90, tight=True)


def sweep_figure(frame: pd.DataFrame, title: str, unit: str, mech: Mechanism | None = None,
                 section: Section | None = None):  # fmt: skip
    """A sweep's max |v_tip| over the whole run (the start-up transient included) and over
    its last revolution against the swept field, each diverged or failed point a red cross
    on the axis, and below, where the method reports loads, the last revolution's largest
    bending moment (with the case's ``section``, its stress on the right-hand axis) and
    joint force (``SWEEP_LOADS``); over two fields, the last revolution's tip peak as a
    colour map."""
    params = swept_fields(frame)
    frame = frame.sort_values(params[::-1])
    units = frame["units"].iloc[0] if "units" in frame and not frame.empty else ""
    done = frame[frame["status"] == "completed"]
    loaded = done[done["loads"] == "reported"] if "loads" in done else done.iloc[:0]
    panels = 1 + len(SWEEP_LOADS) * (len(params) == 1 and not loaded.empty)
    fig, axes = pyplot().subplots(panels, 1, figsize=(11, 4.5 + 2.5 * (panels - 1)),
                                  sharex=True, squeeze=False)  # fmt: skip
    axes = list(axes[:, 0])
    ax = axes[0]
    if len(params) == 1:
        (p,) = params
        ax.semilogy(done[p], done["max_abs_v_tip"], "-o", ms=3, lw=1,
                    label="max |v_tip|, whole run")  # fmt: skip
        ax.semilogy(done[p], done["max_abs_v_tip_last_rev"], "-o", ms=3, lw=1,
                    label="max |v_tip|, last revolution")  # fmt: skip
        bad = frame[frame["status"] != "completed"]
        if not bad.empty:
            low = ax.get_ylim()[0]
            ax.plot(bad[p], np.full(len(bad), low), "x", color="r", ms=7, clip_on=False,
                    label="diverged or failed")  # fmt: skip
        ax.set_ylabel(f"max |v_tip| [{unit}]")
        for panel, (column, what) in zip(axes[1:], SWEEP_LOADS.items(), strict=False):
            name = column.removeprefix("max_abs_").removesuffix("_last_rev")
            panel.semilogy(loaded[p], loaded[column], "-o", ms=3, lw=1,
                           label=f"{what}, last revolution")  # fmt: skip
            panel.set_ylabel(f"{what} [{load_unit(name, units)}]")
            if section is not None and name == "M_max":
                stress = panel.secondary_yaxis("right", functions=(
                    lambda m: m / section.Z, lambda s: s * section.Z))  # fmt: skip
                stress.set_ylabel(f"max |sigma| = M / Z [{STRESS_UNITS.get(units, '')}]")
        if mech is not None and p == "theta_dot":
            mark_speeds(axes, frame[p], speed_marks(frame, mech))
        axes[-1].set_xlabel(field_label(p, units))
        for panel in axes:
            panel.legend(fontsize=8, loc="upper left")
    else:
        a, b = params[:2]
        amp = done.pivot_table(index=b, columns=a, values="max_abs_v_tip_last_rev")
        im = ax.pcolormesh(amp.columns, amp.index, np.log10(amp.to_numpy()), shading="auto")
        fig.colorbar(im, ax=ax, label=f"log10 max |v_tip|, last revolution [{unit}]")
        ax.set_xlabel(field_label(a, units))
        ax.set_ylabel(field_label(b, units))
    ax.set_title(title)
    for panel in axes:
        panel.grid(alpha=0.3)
    return fig
