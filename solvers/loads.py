"""The loads a designer sizes the rod by (docs/MODEL.md, section 10): the bending moment
along the rod, at the joint and at its largest, the transverse forces of the pin O, the
joint J and the link BC on the rod, and the crank's driving torque, at the steps a run
keeps its states for. Each method
makes them from its own discretisation (``Solver.loads``); what is shared is here: the
record, its units, the tip force from the tip balance (13h), and the peak of a moment
profile."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from qrbench.solvers.kinematics import TIP_C, TIP_K, TIP_M, TIP_P, kinematics

# the loads' names, as columns and fields, with what each is
COLUMNS = {
    "M_J": "bending moment at the joint, EI (v'' + eta v_txx) at x1",
    "M_max": "largest |M(x)| along the rod",
    "x_M_max": "where |M(x)| is largest",
    "R_J": "transverse force of the joint J on the rod, +v, EI [v'''] at x1",
    "R_O": "transverse force of the pin O on the rod, +v, EI v'''(0+)",
    "F_B": "transverse force of the link BC on the tip B, +v, -EI v'''(L)",
    "T_A": "torque of the drive on the crank AJ about A, + along theta, to keep its speed",
}
MOMENTS = ("M_J", "M_max", "T_A")


def unit(name: str, units: str) -> str:
    """The unit of the load ``name`` in the unit system ``units``."""
    length, force = {"SI": ("m", "N"), "in-lbf-s": ("in", "lbf")}[units]
    return f"{force} {length}" if name in MOMENTS else length if name == "x_M_max" else force


@dataclass(frozen=True)
class Loads:
    """The loads at the times ``t`` [s] (one entry a time; see ``COLUMNS`` for each, in
    force and length units of the case): ``M_J``, ``M_max``, ``x_M_max``, ``R_J``, ``R_O``,
    ``F_B``, ``T_A``; and the moment along the rod, ``M`` (times x points) at ``x``."""

    t: np.ndarray
    M_J: np.ndarray
    M_max: np.ndarray
    x_M_max: np.ndarray
    R_J: np.ndarray
    R_O: np.ndarray
    F_B: np.ndarray
    T_A: np.ndarray
    x: np.ndarray
    M: np.ndarray

    def columns(self) -> dict[str, np.ndarray]:
        """The loads by name (``COLUMNS``), one value a time."""
        return {name: getattr(self, name) for name in COLUMNS}

    def where(self, keep: np.ndarray) -> Loads:
        """The loads at the times ``keep`` selects."""
        return dataclasses.replace(self, **{f.name: getattr(self, f.name)[keep]
                                            for f in dataclasses.fields(self)})  # fmt: skip


def assembled(mech, t: np.ndarray, x: np.ndarray, M: np.ndarray, M_J, R_J, R_O, F_B,
              v_x_J) -> Loads:  # fmt: skip
    """The ``Loads`` of moment profiles M (times x points) at x, with the peak |M| and its
    place read off each profile, and the crank torque from R_J and the rod's slope at the
    joint ``v_x_J`` (``crank_torque``)."""
    def load(values) -> np.ndarray:  # + 0.0: a load at rest is 0, never -0 in a table
        return np.asarray(values, float) + 0.0

    at = np.argmax(np.abs(M), axis=1)
    rows = np.arange(M.shape[0])
    return Loads(t=t, M_J=load(M_J), M_max=np.abs(M[rows, at]), x_M_max=x[rows, at],
                 R_J=load(R_J), R_O=load(R_O), F_B=load(F_B),
                 T_A=load(crank_torque(mech, t, np.asarray(R_J), np.asarray(v_x_J))), x=x,
                 M=load(M))  # fmt: skip


def crank_torque(mech, t: np.ndarray, R_J: np.ndarray, v_x_J: np.ndarray) -> np.ndarray:
    """T_A [force length], the drive's torque on the crank AJ about A (+ along theta) that
    keeps its prescribed speed: the pin J takes -R_J along the rod's normal, which the
    slope v'(x1) tilts, so T_A = R_J ((x1 - H cos phi) + H sin phi v'(x1)). Its power
    T_A theta_dot is R_J times the rod's transverse velocity at the joint,
    R_J (x1 phi_t - x1_t v'(x1)) (docs/MODEL.md, section 10)."""
    kin = kinematics(mech, t)
    return R_J * (kin.x1 - mech.H * np.cos(kin.phi) + mech.H * np.sin(kin.phi) * v_x_J)


def tip_force(fr, v_L: float, v_L_t: float, v_L_tt: float) -> float:
    """F_B [force], the link's transverse force on the tip (+v), from the tip balance
    (13h) at the kinematic frame ``fr`` (``kinematics.frame``): -(M v_L_tt + C v_L_t + K v_L
    + P), the whole shear -EI (v''' + eta v_txxx)(L)."""
    return -(fr[TIP_M] * v_L_tt + fr[TIP_C] * v_L_t + fr[TIP_K] * v_L + fr[TIP_P])


NOT_REPORTED = "not reported"  # a load's column where the method has no loads hook


def trace(t: np.ndarray, v_tip: np.ndarray, x1: np.ndarray, loads: Loads | None,
          with_loads: bool) -> dict[str, np.ndarray]:  # fmt: skip
    """A run's table by column: t [s], v_tip, x1 at the samples and, ``with_loads``, the
    loads' columns (COLUMNS) after them: their values at the samples that have them (a
    diverged run's last samples may have no finite loads), or NOT_REPORTED in every row
    where the method reports none (``loads`` None), never zeros."""
    rows, columns = np.ones(t.size, bool), {}
    if with_loads and loads is None:
        columns = {name: np.full(t.size, NOT_REPORTED, dtype=object) for name in COLUMNS}
    elif with_loads and loads is not None:
        rows = np.isin(t, loads.t)
        columns = loads.where(np.isin(loads.t, t)).columns()
    return {"t": t[rows], "v_tip": v_tip[rows], "x1": x1[rows], **columns}


def times(dt: float, t_start: float, t_end: float, count: int) -> np.ndarray:
    """About ``count`` + 1 times [s], whole steps of dt spread evenly over [t_start, t_end]
    (the last step's included), where a run may ask for its loads (``Solver.solve``)."""
    first, last = math.ceil(t_start / dt - 1e-9), max(1, round(t_end / dt))
    return np.unique(np.round(np.linspace(min(first, last), last, count + 1))) * dt


def peaks(loads: Loads) -> dict[str, float]:
    """The largest magnitude of each load over the run (``max_abs_<name>``), the largest
    moment's place ``x_M_max`` included (at the time of the largest ``M_max``); empty when
    there are no samples."""
    if not loads.t.size:
        return {}
    out = {f"max_abs_{name}": float(np.max(np.abs(getattr(loads, name))))
           for name in COLUMNS if name != "x_M_max"}  # fmt: skip
    out["x_M_max"] = float(loads.x_M_max[np.argmax(loads.M_max)])
    return out
