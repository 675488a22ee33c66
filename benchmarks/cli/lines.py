"""The lines ``run`` prints about a run beyond its status: its error estimate and its
largest loads."""

from __future__ import annotations

from qrbench.solvers.loads import NOT_REPORTED
from qrbench.solvers.loads import unit as load_unit
from qrbench.solvers.section import STRESS_UNITS


def estimate_line(e) -> str:
    """A run's error estimate on one line, or why there is none."""
    if e.status != "ok":
        return f"{e.status} ({e.why})"
    # the method refined against itself: what its own equations leave out does not show
    return (f"{e.total:.2g} relative max error of v_tip, of the discretisation only (the "
            f"solver's own equations refined: an error in them does not show; temporal "
            f"{e.temporal:.2g}, spatial {e.spatial:.2g}; {e.why})")


def loads_line(name: str, mech, summary: dict) -> str:
    """The run's largest loads on one line, with their units, or that there are none."""
    if summary.get("loads") == NOT_REPORTED:
        return f"{NOT_REPORTED} by {name} (it has no loads hook)"
    if "max_abs_M_J" not in summary:
        return "no sample reached"

    def peak(load: str) -> str:
        return f"max |{load}| {summary['max_abs_' + load]:.6g} {load_unit(load, mech.units)}"
    return (f"{peak('M_J')}, {peak('M_max').replace('|M_max|', '|M|')} at x = "
            f"{summary['x_M_max']:.4g} {mech.length_unit}, {peak('R_J')}, {peak('R_O')}, "
            f"{peak('F_B')}, {peak('T_A')}{stress_text(mech, summary)}; made in "
            f"{summary['loads_s'] * 1e3:.1f} ms cpu after the solve")


def stress_text(mech, summary: dict) -> str:
    """The largest bending stress and its margin, where the case gives its section."""
    if "max_abs_sigma" not in summary:
        return ""
    unit = STRESS_UNITS[mech.units]
    margin = summary.get("sigma_margin")
    against = "" if margin is None else f" (margin {margin:+.3g} against the allowable)"
    return f", max |sigma| {summary['max_abs_sigma']:.6g} {unit}{against}"
