"""The rod's cross-section, which turns a bending moment into a stress (docs/MODEL.md,
section 10): an optional ``[section]`` table of a case file. The outer fibre's stress is
sigma = M c / I = M / Z, with Z = I / c the section modulus; with an allowable stress
``sigma_allow`` a peak has the margin sigma_allow / max |sigma| - 1 (0 at the allowable,
negative beyond it). Without the table a run has moments only."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qrbench.solvers.mechanism import MechanismError, read_case

KEYS = {"Z": "section modulus I / c [length^3]",
        "c": "outer fibre's distance from the neutral axis [length], with I",
        "I": "second moment of area [length^4] (default: the [mechanism] table's)",
        "sigma_allow": "allowable stress [force / length^2], optional"}  # fmt: skip
STRESS_UNITS = {"SI": "Pa", "in-lbf-s": "psi"}
# the stresses a run's table adds where the case gives its section, with what each is
STRESSES = {"sigma_J": "outer fibre's bending stress at the joint, M_J / Z",
            "sigma_max": "largest outer fibre's bending stress along the rod, M_max / Z"}


@dataclass(frozen=True)
class Section:
    """Z [length^3], the section modulus; sigma_allow [force / length^2] or None."""

    Z: float
    sigma_allow: float | None = None

    def stress(self, M):
        """sigma = M / Z [force / length^2] of a moment M [force length]."""
        return M / self.Z

    def margin(self, M_peak: float) -> float | None:
        """sigma_allow / (M_peak / Z) - 1 for the largest moment M_peak, or None without an
        allowable stress (or with no moment at all)."""
        if self.sigma_allow is None or M_peak == 0.0:
            return None
        return self.sigma_allow / abs(self.stress(M_peak)) - 1.0

    @classmethod
    def from_dict(cls, data: dict, I: float | None = None) -> Section:
        """From a ``[section]`` table: Z, or c with I (the table's, else the [mechanism]
        table's ``I``), and optionally sigma_allow; every fault one ``MechanismError`` line."""
        unknown = sorted(set(data) - set(KEYS))
        if unknown:
            raise MechanismError(f"section.{unknown[0]}: unknown key (known: "
                                 f"{', '.join(KEYS)})")  # fmt: skip
        for key, value in data.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                    not math.isfinite(value) or value <= 0.0:
                raise MechanismError(f"section.{key}: must be a positive finite number, "
                                     f"got {value!r}")  # fmt: skip
        if "Z" in data and "c" in data:
            raise MechanismError("section: give either Z or c (with I), not both")
        second = data.get("I", I)
        if "Z" in data:
            Z = float(data["Z"])
        elif "c" in data and second is not None:
            Z = float(second) / float(data["c"])
        elif "c" in data:
            raise MechanismError("section.c: needs I, in [section] or as the [mechanism] "
                                 "table's E and I")  # fmt: skip
        else:
            raise MechanismError("section: needs Z, or c with I")
        allow = data.get("sigma_allow")
        return cls(Z=Z, sigma_allow=None if allow is None else float(allow))


def load_section(path) -> Section | None:
    """The case file's section, or None where it has no ``[section]`` table."""
    doc = read_case(path)
    if "section" not in doc:
        return None
    if not isinstance(doc["section"], dict):
        raise MechanismError(f"{path}: [section] must be a table")
    mech = doc.get("mechanism", {})
    return Section.from_dict(doc["section"], mech.get("I") if isinstance(mech, dict) else None)


def stress_columns(section: Section, columns: dict) -> dict:
    """A run's table by column (``loads.trace``) with, after the loads, the outer fibre's
    stress at the joint and at the rod's largest moment (``STRESSES``): M / Z of each
    reported moment, NOT_REPORTED where the loads are."""
    out = dict(columns)
    for name, moment in zip(STRESSES, ("M_J", "M_max"), strict=True):
        held = np.asarray(columns[moment])
        out[name] = held if held.dtype == object else section.stress(held)
    return out
