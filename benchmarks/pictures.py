"""Pictures of one run: a figure of the tip history, the joint's position and snapshots of
the deflected rod (``qrbench run --plot``), and an animation of the whole mechanism moving
(``qrbench run --animate``): crank, pin, rod with its deflection magnified by a stated
factor, link and slider. Both are written atomically."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from qrbench.records.io import IMAGE_METADATA, MARK, atomic_write
from qrbench.solvers.base import Solution
from qrbench.solvers.kinematics import kinematics
from qrbench.solvers.loads import unit as load_unit
from qrbench.solvers.mechanism import Mechanism


def pyplot():
    """matplotlib.pyplot on the file-only Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def run_figure(mech: Mechanism, sol: Solution, title: str):
    """Three panels: v(L, t); x1(t); the rod's deflection v(x) at the snapshot times; and
    with the loads three more: M_J(t) and T_A(t); the forces R_J, R_O, F_B over t; M(x)
    along the rod at eight of the samples."""
    plt = pyplot()
    unit = mech.length_unit
    panels = 3 if sol.loads is None else 6
    fig, axes = plt.subplots(panels, 1, figsize=(9, 3 * panels), constrained_layout=True)
    axes[0].plot(sol.t, sol.v_tip, lw=0.8)
    axes[0].set_ylabel(f"v(L, t) [{unit}]")
    axes[0].set_xlabel("t [s]")
    axes[0].set_title(title + (f" (diverged at {sol.t_diverged:.4g} s)"
                               if sol.status == "diverged" else ""))  # fmt: skip
    axes[1].plot(sol.t, sol.x1, lw=0.8, color="C1")
    axes[1].set_ylabel(f"x1(t) [{unit}]")
    axes[1].set_xlabel("t [s]")
    snaps = sol.t_snap if sol.t_snap is not None else np.zeros(0)
    colors = plt.cm.viridis(np.linspace(0, 1, max(1, snaps.size)))
    for k, t in enumerate(snaps):
        assert sol.x_snap is not None and sol.v_snap is not None  # beside their times
        axes[2].plot(sol.x_snap[k], sol.v_snap[k], lw=0.8, color=colors[k], label=f"{t:.4g} s")
    if snaps.size:
        legend_off_data(axes[2], fontsize=7, title="t")
    else:
        axes[2].text(0.5, 0.5, "this solver returns no whole-rod snapshots", ha="center",
                     transform=axes[2].transAxes)  # fmt: skip
    axes[2].set_xlabel(f"x [{unit}] (rotating frame)")
    axes[2].set_ylabel(f"v(x) [{unit}]")
    if sol.loads is not None:
        loads_panels(axes[3:], mech, sol.loads)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 3), useOffset=False)
    return fig


def loads_panels(axes, mech: Mechanism, loads) -> None:
    """The loads on three panels: the joint's moment and the crank's torque over t, the
    forces on the rod over t, and the moment along the rod at eight evenly chosen samples."""
    moment, force = (load_unit(name, mech.units) for name in ("M_J", "R_J"))
    axes[0].plot(loads.t, loads.M_J, lw=0.8, color="C3", label="M_J (moment at the joint)")
    axes[0].plot(loads.t, loads.T_A, lw=0.8, color="C2", label="T_A (crank's drive torque)")
    axes[0].set_ylabel(f"moment [{moment}]")
    legend_off_data(axes[0], fontsize=7)
    for k, (name, what) in enumerate((("R_J", "joint J"), ("R_O", "pin O"), ("F_B", "link"))):
        axes[1].plot(loads.t, getattr(loads, name), lw=0.8, color=f"C{k + 4}",
                     label=f"{name} ({what})")  # fmt: skip
    axes[1].set_ylabel(f"force on the rod [{force}]")
    legend_off_data(axes[1], fontsize=7)
    for ax in axes[:2]:
        ax.set_xlabel("t [s]")
    pick = np.unique(np.linspace(0, loads.t.size - 1, 8).round().astype(int))
    colors = pyplot().cm.viridis(np.linspace(0, 1, max(1, pick.size)))
    for k, row in enumerate(pick):
        axes[2].plot(loads.x[row], loads.M[row], lw=0.8, color=colors[k],
                     label=f"{loads.t[row]:.4g} s")  # fmt: skip
    if pick.size:
        legend_off_data(axes[2], fontsize=7, title="t")
    axes[2].set_xlabel(f"x [{mech.length_unit}] (rotating frame)")
    axes[2].set_ylabel(f"M(x) [{moment}]")


def fewer_snapshots(sol: Solution, count: int) -> Solution:
    """The solution with at most ``count`` of its snapshots, evenly chosen."""
    if sol.t_snap is None or sol.t_snap.size <= count:
        return sol
    assert sol.x_snap is not None and sol.v_snap is not None  # beside their times
    pick = np.unique(np.linspace(0, sol.t_snap.size - 1, count).round().astype(int))
    return dataclasses.replace(sol, t_snap=sol.t_snap[pick], x_snap=sol.x_snap[pick],
                               v_snap=sol.v_snap[pick])  # fmt: skip


def legend_off_data(ax, below: bool = False, **kw):
    """A legend beside the axes (right of them), or ``below`` them for wide, short panels:
    never over the data (a legend inside hid a peak or points in several figures)."""
    if below:
        ncol = kw.pop("ncol", 3)
        return ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=ncol,
                         frameon=False, **kw)  # fmt: skip
    return ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, **kw)


def save_figure(fig, path: str | Path, dpi: int = 100, tight: bool = False) -> Path:
    """Write ``fig`` as PNG atomically (``tight``: cropped to its content) and close it."""
    plt = pyplot()
    out = atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=dpi,
                                                     bbox_inches="tight" if tight else None,
                                                     metadata=IMAGE_METADATA))  # fmt: skip
    plt.close(fig)
    return out


MAX_DRAWN = 10.0  # the largest deflection an animation draws, in rod lengths L


def mechanism_frames(mech: Mechanism, sol: Solution, magnify: float | None = None):
    """Per snapshot: the points of the crank, the deflected rod, link and slider in the
    fixed frame, with the magnification used (default: the largest deflection drawn at
    5 % of L)."""
    if sol.t_snap is None or not sol.t_snap.size or sol.x_snap is None or sol.v_snap is None:
        raise ValueError("animation: the run has no whole-rod snapshots")
    peak = float(np.max(np.abs(sol.v_snap))) or 1.0
    factor = magnify if magnify is not None else 0.05 * mech.L / peak
    if factor * peak > MAX_DRAWN * mech.L:  # off any frame, and past what Agg can draw
        raise ValueError(f"--magnify {factor:g} draws the largest deflection at "
                         f"{factor * peak / mech.L:.3g} times L; at most {MAX_DRAWN:g} L is "
                         f"drawn (--magnify <= {MAX_DRAWN * mech.L / peak:.3g} for this run)")
    kin = kinematics(mech, sol.t_snap)
    frames = []
    for k, t in enumerate(sol.t_snap):
        theta = mech.theta_dot * t
        phi = kin.phi[k]
        e = np.array([math.cos(phi), math.sin(phi)])
        n = np.array([-math.sin(phi), math.cos(phi)])
        rod = np.outer(sol.x_snap[k], e) + np.outer(factor * sol.v_snap[k], n)
        pin = np.array([mech.H + mech.r * math.cos(theta), mech.r * math.sin(theta)])
        tip = rod[-1]
        slider = np.array([mech.L * math.cos(phi) + mech.D * math.cos(kin.beta[k]), 0.0])
        frames.append({"t": t, "rod": rod, "pin": pin, "tip": tip, "slider": slider})
    return frames, factor


def animate(mech: Mechanism, sol: Solution, path: str | Path, title: str,
            magnify: float | None = None, fps: int = 20) -> Path:  # fmt: skip
    """A GIF of the mechanism moving over the run's snapshots. The fixed parts are drawn
    once and each frame draws only the moving ones on a copy of them (a whole redraw per
    frame, twice as matplotlib's writer does it, was the animation's whole cost). A crank too small
    to see at the rod's scale (r under 5 % of L) gets an inset around A at its own scale."""
    from PIL import Image

    plt = pyplot()
    frames, factor = mechanism_frames(mech, sol, magnify)
    fig, views, moving, clock = stage(mech, frames, f"{title}: deflection magnified x{factor:.3g}")
    ax = views[0]
    fig.canvas.draw()
    background = fig.canvas.copy_from_bbox(fig.bbox)

    def image(f) -> Image.Image:
        fig.canvas.restore_region(background)
        pose(mech, f, moving, clock)
        for view, artists in zip(views, moving, strict=True):
            for artist in artists:
                view.draw_artist(artist)
        ax.draw_artist(clock)
        rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3]
        # a GIF frame is a palette image; FASTOCTREE is ten times quicker than median cut
        return Image.fromarray(rgb).quantize(colors=64, method=Image.Quantize.FASTOCTREE)

    first, rest = image(frames[0]), (image(f) for f in frames[1:])

    def write(tmp: Path) -> None:
        first.save(tmp, format="GIF", save_all=True, append_images=rest,
                   duration=round(1000 / fps), loop=0, comment=MARK.encode())  # fmt: skip

    out = atomic_write(path, write)
    plt.close(fig)
    return out


def stage(mech: Mechanism, frames: list[dict], title: str):
    """The animation's figure: the fixed parts (pins O and A, the guide, axes) and, per
    view, the moving artists (crank, rod, pin, link, slider), with the clock. A crank too
    small to see at the rod's scale (r under 5 % of L) gets a second view, an inset around
    A at its own scale. Returns (figure, views, moving artists per view, clock)."""
    plt = pyplot()
    unit = mech.length_unit
    reach = max(f["slider"][0] for f in frames)
    high = max(np.abs(f["rod"][:, 1]).max() for f in frames)
    high = max(high, mech.r, 0.05 * mech.L) * 1.6
    fig, ax = plt.subplots(figsize=(9, 4.2))
    ax.set_xlim(-0.05 * mech.L, reach + 0.1 * mech.L)
    ax.set_ylim(-high, high)
    ax.set_xlabel(f"x [{unit}]")
    ax.set_ylabel(f"y [{unit}] (stretched)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    views = [ax]
    if mech.r < 0.05 * mech.L:
        zoom = ax.inset_axes((0.03, 0.03, 0.2, 0.36))  # below the rod near O, barely deflected
        zoom.set_xlim(mech.H - 3 * mech.r, mech.H + 3 * mech.r)
        zoom.set_ylim(-3 * mech.r, 3 * mech.r)
        zoom.set_aspect("equal", adjustable="box")
        zoom.set_xticks([])
        zoom.set_yticks([])
        zoom.set_title(f"crank, r = {mech.r:.3g} {unit}", fontsize=7)
        circle = np.linspace(0.0, 2 * math.pi, 100)
        zoom.plot(mech.H + mech.r * np.cos(circle), mech.r * np.sin(circle), color="0.7", lw=0.6)
        views.append(zoom)
    moving = []
    for view in views:
        view.plot([0.0], [0.0], "ks", ms=6)  # the pin O
        view.plot([mech.H], [0.0], "k^", ms=7)  # the crank pivot A
        view.axhline(0.0, color="0.6", lw=0.6, ls="--")  # the slider's guide
        moving.append([view.plot([], [], style, lw=lw, ms=ms, color=color, label=label,
                                 animated=True)[0]
                       for style, lw, ms, color, label in (
                           ("-", 2.5, 0, "C3", "crank AJ"), ("-", 2, 0, "C0", "rod OB"),
                           ("o", 0, 6, "C3", "pin J"), ("-", 2, 0, "C2", "link BC"),
                           ("s", 0, 10, "C2", "slider C"))])  # fmt: skip
    clock = ax.text(0.02, 0.92, "", transform=ax.transAxes, animated=True)
    ax.legend(handles=moving[0], loc="upper center", bbox_to_anchor=(0.5, -0.18), fontsize=8,
              ncol=5, frameon=False)  # fmt: skip
    fig.subplots_adjust(bottom=0.28)
    return fig, views, moving, clock


def pose(mech: Mechanism, frame: dict, moving: list, clock) -> None:
    """Every view's moving artists (from ``stage``) and the clock at one frame."""
    for crank, rod, pin, link, slider in moving:
        crank.set_data([mech.H, frame["pin"][0]], [0.0, frame["pin"][1]])
        rod.set_data(frame["rod"][:, 0], frame["rod"][:, 1])
        pin.set_data([frame["pin"][0]], [frame["pin"][1]])
        link.set_data([frame["tip"][0], frame["slider"][0]],
                      [frame["tip"][1], frame["slider"][1]])  # fmt: skip
        slider.set_data([frame["slider"][0]], [frame["slider"][1]])
    clock.set_text(f"t = {frame['t']:.4f} s")
