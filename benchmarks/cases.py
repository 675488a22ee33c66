"""The built-in cases of the paper's section 5 (docs/MODEL.md, section 7), shipped as TOML files."""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from qrbench.solvers.mechanism import Mechanism, MechanismError

BUILTIN = ("S0", "S1", "L0")

DESCRIPTIONS = {
    "S0": "small crank, no rigid link or slider (paper Figs. 5, 6, 10)",
    "S1": "small crank with rigid link BC and slider C (Figs. 7, 8)",
    "L0": "large crank, no rigid link or slider (Figs. 9, 11)",
}


def case_path(name: str) -> Path:
    return Path(str(files("qrbench") / "cases" / f"{name}.toml"))


def case_file(name_or_path: str) -> Path:
    """The file a case is read from: a built-in's in the package, else the path given."""
    return case_path(name_or_path) if name_or_path in BUILTIN else Path(name_or_path)


def load_case(name_or_path: str) -> Mechanism:
    """A built-in case by name (S0, S1, L0) or a case file by path."""
    if name_or_path in BUILTIN:
        return Mechanism.from_toml(case_path(name_or_path))
    path = Path(name_or_path)
    if path.suffix != ".toml":
        raise MechanismError(
            f"case: {name_or_path!r} is neither a built-in case ({', '.join(BUILTIN)}) "
            "nor a .toml file"
        )
    return Mechanism.from_toml(path)
