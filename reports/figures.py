"""The report's figures of studies: a Floquet chart (spectral radius and periodic amplitude
against the swept parameter) and the damped response at each loss factor."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from qrbench.pictures import pyplot, save_figure
from qrbench.solvers.mechanism import field_label
from qrbench.sweep import SWEEPABLE


def swept_fields(frame: pd.DataFrame) -> list[str]:
    """The parameters a study swept (its mechanism-field columns that take more than one
    value, or all of them if none does), in the order given."""
    fields_ = [c for c in frame.columns if c in SWEEPABLE]
    return [c for c in fields_ if frame[c].nunique() > 1] or fields_


def draw_chart(frame: pd.DataFrame, path: Path, title: str, unit: str) -> Path:
    """The stability chart and the periodic amplitude against the parameters, as PNG."""

    return save_figure(chart_figure(frame, title, unit), path, dpi=90, tight=True)


def chart_figure(frame: pd.DataFrame, title: str, unit: str):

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
            axes[0].fill_between(x, 1.0, radius, where=unstable, color="r",
                                 alpha=0.3, label="parametric resonance (> 1)")  # fmt: skip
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

    fig, axes = pyplot().subplots(2, len(frames), figsize=(6 * len(frames), 7), sharex="col",
                                  squeeze=False)  # fmt: skip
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
        axes[1, col].axhline(1.0, color="k", lw=0.6)
        axes[1, col].set_ylabel("spectral radius (> 1: parametric resonance)")
        axes[1, col].set_xlabel("theta_dot [rad/s]")
        for ax in axes[:, col]:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    return fig
