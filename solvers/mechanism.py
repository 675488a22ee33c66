"""The flexible quick-return mechanism (paper section 2, Fig. 1) as one immutable value.

A case file is TOML with a ``[mechanism]`` table. Stiffness may be given as ``EI`` or as
``E`` and ``I``; mass per length as ``rhoA`` or as ``rho`` and ``A``. Every check below names
the field and the rule it breaks, so a bad file gets one clear line (``MechanismError``).
"""

from __future__ import annotations

import math
import os
import stat
import tomllib
from dataclasses import dataclass, fields, replace
from pathlib import Path

from qrbench.solvers.terminal import printable

UNITS = ("SI", "in-lbf-s")
DAMPING = ("eta", "c")  # the structural damping fields, none in the paper
MAX_CASE_BYTES = 65536  # a case file is a few dozen lines
# the sizes a nonzero value may have: every method agrees to 1e-60 scalings of S1 (the
# same problem), and fem failed at 1e160 (0 m), galerkin at m_C = 1e308
MAGNITUDES = (1e-50, 1e50)
# each field's unit in each unit system (for axis labels and tables)
FIELD_UNITS = {
    "SI": {"L": "m", "H": "m", "r": "m", "D": "m", "EI": "N m^2", "rhoA": "kg/m", "m_BC": "kg",
           "m_C": "kg", "F": "N", "theta_dot": "rad/s", "eta": "s", "c": "kg/(m s)"},
    "in-lbf-s": {"L": "in", "H": "in", "r": "in", "D": "in", "EI": "lbf in^2",
                 "rhoA": "lbf s^2/in^2", "m_BC": "lbf s^2/in", "m_C": "lbf s^2/in", "F": "lbf",
                 "theta_dot": "rad/s", "eta": "s", "c": "lbf s/in^2"},
}  # fmt: skip


def field_label(name: str, units: str) -> str:
    """A mechanism field with its unit for an axis, e.g. 'theta_dot [rad/s]'."""
    unit = FIELD_UNITS.get(units, {}).get(name)
    return f"{name} [{unit}]" if unit else name


class MechanismError(ValueError):
    """A case that violates a rule of the model; the message is one line for the user."""


@dataclass(frozen=True)
class Mechanism:
    """Geometry, rod properties, rigid-link inertia and crank speed.

    Units are those of ``units`` throughout (``SI``: m, kg, N, s; ``in-lbf-s``: in,
    lbf s^2/in, lbf, s), so lengths, EI [force length^2], rhoA [mass/length], masses,
    F [force] and theta_dot [rad/s] are consistent within the case.
    """

    L: float  # rod length OB
    H: float  # distance from O to the crank pivot A
    r: float  # crank length AJ
    D: float  # rigid link length BC
    EI: float  # bending stiffness of OB
    rhoA: float  # mass per unit length of OB
    m_BC: float = 0.0  # mass of the rigid link BC
    m_C: float = 0.0  # mass of the slider C
    F: float = 0.0  # load on the slider C, eq. (10)
    theta_dot: float = 100.0  # constant crank speed [rad/s]
    # structural damping, none in the paper: Kelvin-Voigt EI (v_xxxx + eta v_txxxx) with the
    # retardation time eta [s], and external viscous c v_t with c [mass/(length s)]
    eta: float = 0.0
    c: float = 0.0
    units: str = "SI"
    name: str = ""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.type == "str":
                if not isinstance(value, str):
                    raise MechanismError(f"{f.name}: must be a string, got {value!r}")
                if printable(value) != value:  # a name is shown: no input drives the terminal
                    raise MechanismError(f"{f.name}: '{printable(value)}' holds a control "
                                         "character; it is one line of plain text (a case "
                                         "without a name takes its file's)")  # fmt: skip
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise MechanismError(f"{f.name}: must be a number, got {value!r}")
            if not math.isfinite(value):
                raise MechanismError(f"{f.name}: must be finite, got {value!r}")
            if value != 0.0 and not MAGNITUDES[0] <= abs(value) <= MAGNITUDES[1]:
                raise MechanismError(f"{f.name}: {value!r} is outside {MAGNITUDES[0]:g} .. "
                                     f"{MAGNITUDES[1]:g} in size; give the case in units "
                                     "where it is not (the solvers' products of such values "
                                     "overflow or vanish)")  # fmt: skip
            object.__setattr__(self, f.name, float(value))
        if self.units not in UNITS:
            raise MechanismError(f"units: must be one of {', '.join(UNITS)}, got {self.units!r}")
        for name in ("L", "H", "r", "D", "EI", "rhoA"):
            if getattr(self, name) <= 0.0:
                raise MechanismError(f"{name}: must be > 0, got {getattr(self, name)!r}")
        for name in ("m_BC", "m_C", "eta", "c"):
            if getattr(self, name) < 0.0:
                raise MechanismError(f"{name}: must be >= 0, got {getattr(self, name)!r}")
        if self.theta_dot < 0.0:
            raise MechanismError(f"theta_dot: must be >= 0, got {self.theta_dot!r}")
        if self.r >= self.H:
            raise MechanismError(
                f"r: must be < H (the crank pin would reach O), got r={self.r} >= H={self.H}"
            )
        if self.H + self.r >= self.L:
            raise MechanismError(
                f"H + r: must be < L (the joint would leave the rod), got "
                f"{self.H + self.r} >= L={self.L}"
            )
        reach = self.L * (1.0 - math.cos(self.phi_max))
        if reach > self.D:
            raise MechanismError(
                f"D: must be >= L(1 - cos phi_max) = {reach:.6g} for beta (eq. 16a) to exist, "
                f"got {self.D}"
            )

    @property
    def damped(self) -> bool:
        """Whether any structural damping field is nonzero."""
        return any(getattr(self, name) > 0.0 for name in DAMPING)

    @property
    def length_unit(self) -> str:
        """The unit of lengths and deflections in this case."""
        return {"SI": "m", "in-lbf-s": "in"}[self.units]

    @property
    def a(self) -> float:
        """sqrt(EI/rhoA) [length^2/s], the constant of eqs. (21) and (28)."""
        return math.sqrt(self.EI / self.rhoA)

    @property
    def phi_max(self) -> float:
        """Largest rod swing |phi| [rad], reached when the crank is normal to the rod."""
        return math.asin(self.r / self.H)

    @property
    def mean_regions(self) -> tuple[float, float]:
        """Lengths of the regions O-J and J-B with the joint at its mean position x1 = H."""
        return self.H, self.L - self.H

    @property
    def period(self) -> float:
        """One crank revolution 2 pi / theta_dot [s]; infinite for a frozen crank."""
        return math.inf if self.theta_dot == 0.0 else 2.0 * math.pi / self.theta_dot

    def with_(self, **changes) -> Mechanism:
        """A copy with some fields changed, checked like a new case."""
        unknown = sorted(set(changes) - {f.name for f in fields(self)})
        if unknown:
            raise MechanismError(f"{unknown[0]}: not a mechanism field")
        return replace(self, **changes)

    @classmethod
    def from_dict(cls, data: dict, name: str = "") -> Mechanism:
        """Build from a ``[mechanism]`` table, accepting E*I and rho*A forms."""
        data = dict(data)
        data = _combine(data, "EI", ("E", "I"))
        data = _combine(data, "rhoA", ("rho", "A"))
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise MechanismError(f"{unknown[0]}: unknown key (known: {', '.join(sorted(known))})")
        for required in ("L", "H", "r", "D", "EI", "rhoA"):
            if required not in data:
                raise MechanismError(f"{required}: missing")
        data.setdefault("name", name)
        return cls(**data)

    @classmethod
    def from_toml(cls, path: str | Path) -> Mechanism:
        """Load a case file's ``[mechanism]`` table (``read_case``); every failure is a
        one-line ``MechanismError``."""
        doc = read_case(path)
        if not isinstance(doc.get("mechanism"), dict):
            raise MechanismError(f"{path}: missing [mechanism] table")
        return cls.from_dict(doc["mechanism"], name=Path(path).stem)


def read_case(path: str | Path) -> dict:
    """A case file's TOML document: a ``[mechanism]`` table and, optionally, a ``[section]``
    one (``solvers.section``); every failure is a one-line ``MechanismError``. Only a regular
    file of at most MAX_CASE_BYTES is read (a FIFO once blocked the command forever, a link
    to /dev/zero was read until memory ran out, millions of keys took minutes)."""
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)  # a FIFO's open does not wait
        try:
            info = os.fstat(fd)
            if not stat.S_ISREG(info.st_mode):
                raise MechanismError(f"{path}: not a regular file (a case file is UTF-8 "
                                     "TOML)")  # fmt: skip
            if info.st_size > MAX_CASE_BYTES:
                raise MechanismError(f"{path}: {info.st_size} bytes; a case file has at "
                                     f"most {MAX_CASE_BYTES}")  # fmt: skip
            data = os.read(fd, MAX_CASE_BYTES + 1)
        finally:
            os.close(fd)
        text = data.decode("utf-8-sig")  # a byte-order mark (some editors write one) read past
    except OSError as exc:
        raise MechanismError(f"{path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise MechanismError(f"{path}: not a text file (a case file is UTF-8 TOML)") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MechanismError(f"{path}: not valid TOML ({exc})") from None
    extra = sorted(set(doc) - {"mechanism", "section"})
    if extra:
        raise MechanismError(f"{extra[0]}: unknown table (a case file has [mechanism] and "
                             "optionally [section])")  # fmt: skip
    return doc


def _combine(data: dict, product: str, factors: tuple[str, str]) -> dict:
    given = [f for f in factors if f in data]
    if product in data and given:
        raise MechanismError(f"{product}: give either {product} or {' and '.join(factors)}")
    if given and len(given) != len(factors):
        missing = next(f for f in factors if f not in data)
        raise MechanismError(f"{missing}: missing (needed with {given[0]} to form {product})")
    if given:
        values = [data.pop(f) for f in factors]
        for f, v in zip(factors, values, strict=True):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise MechanismError(f"{f}: must be a number, got {v!r}")
        data[product] = values[0] * values[1]
    return data
