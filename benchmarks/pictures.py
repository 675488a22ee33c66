"""Pictures of one run: a figure of the tip history, the joint's position and snapshots of
the deflected rod (``qrbench run --plot``), and an animation of the whole mechanism moving
(``qrbench run --animate``): crank, pin, rod with its deflection magnified by a stated
factor, link and slider. Both are written atomically."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .core.base import Solution
from .core.kinematics import kinematics
from .core.mechanism import Mechanism
from .io import atomic_write


def pyplot():
    """matplotlib.pyplot on the file-only Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def run_figure(mech: Mechanism, sol: Solution, title: str):
    """Three panels: v(L, t); x1(t); the rod's deflection v(x) at the snapshot times."""
    plt = pyplot()
    unit = mech.length_unit
    fig, axes = plt.subplots(3, 1, figsize=(9, 9), constrained_layout=True)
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
        axes[2].plot(sol.x_snap[k], sol.v_snap[k], lw=0.8, color=colors[k], label=f"{t:.4g} s")
    if snaps.size:
        axes[2].legend(fontsize=7, ncol=min(4, snaps.size), title="t")
    else:
        axes[2].text(0.5, 0.5, "this solver returns no whole-rod snapshots", ha="center",
                     transform=axes[2].transAxes)  # fmt: skip
    axes[2].set_xlabel(f"x [{unit}] (rotating frame)")
    axes[2].set_ylabel(f"v(x) [{unit}]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 3), useOffset=False)
    return fig


def save_figure(fig, path: str | Path, dpi: int = 100, tight: bool = False) -> Path:
    """Write ``fig`` as PNG atomically (``tight``: cropped to its content) and close it."""
    plt = pyplot()
    out = atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=dpi,
                                                     bbox_inches="tight" if tight else None))
    plt.close(fig)
    return out


def mechanism_frames(mech: Mechanism, sol: Solution, magnify: float | None = None):
    """Per snapshot: the points of the crank, the deflected rod, link and slider in the
    fixed frame, with the magnification used (default: the largest deflection drawn at
    5 % of L)."""
    if sol.t_snap is None or not sol.t_snap.size:
        raise ValueError("animation: the run has no whole-rod snapshots")
    peak = float(np.max(np.abs(sol.v_snap))) or 1.0
    factor = magnify if magnify is not None else 0.05 * mech.L / peak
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
    """A GIF of the mechanism moving over the run's snapshots (Pillow writer)."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    plt = pyplot()
    frames, factor = mechanism_frames(mech, sol, magnify)
    unit = mech.length_unit
    reach = max(f["slider"][0] for f in frames)
    high = max(np.abs(f["rod"][:, 1]).max() for f in frames)
    high = max(high, mech.r, 0.05 * mech.L) * 1.6
    left, right = -0.05 * mech.L, reach + 0.1 * mech.L
    fig, ax = plt.subplots(figsize=(9, 4.2))
    ax.set_xlim(left, right)
    ax.set_ylim(-high, high)
    ax.set_xlabel(f"x [{unit}]")
    ax.set_ylabel(f"y [{unit}] (stretched)")
    ax.set_title(f"{title}: deflection magnified x{factor:.3g}")
    ax.grid(alpha=0.3)
    ax.plot([0.0], [0.0], "ks", ms=6)  # the pin O
    ax.plot([mech.H], [0.0], "k^", ms=7)  # the crank pivot A
    ax.axhline(0.0, color="0.6", lw=0.6, ls="--")  # the slider's guide
    (crank,) = ax.plot([], [], "C3-", lw=2.5, label="crank AJ")
    (rod,) = ax.plot([], [], "C0-", lw=2, label="rod OB")
    (pin,) = ax.plot([], [], "o", color="C3", ms=6, label="pin J")
    (link,) = ax.plot([], [], "C2-", lw=2, label="link BC")
    (slider,) = ax.plot([], [], "s", color="C2", ms=10, label="slider C")
    clock = ax.text(0.02, 0.92, "", transform=ax.transAxes)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.18), fontsize=8, ncol=5, frameon=False)
    fig.subplots_adjust(bottom=0.28)

    def draw(i):
        f = frames[i]
        crank.set_data([mech.H, f["pin"][0]], [0.0, f["pin"][1]])
        rod.set_data(f["rod"][:, 0], f["rod"][:, 1])
        pin.set_data([f["pin"][0]], [f["pin"][1]])
        link.set_data([f["tip"][0], f["slider"][0]], [f["tip"][1], f["slider"][1]])
        slider.set_data([f["slider"][0]], [f["slider"][1]])
        clock.set_text(f"t = {f['t']:.4f} s")
        return crank, rod, pin, link, slider, clock

    anim = FuncAnimation(fig, draw, frames=len(frames), blit=True)
    out = atomic_write(path, lambda tmp: anim.save(tmp, writer=PillowWriter(fps=fps)))
    plt.close(fig)
    return out
