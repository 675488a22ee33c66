"""The benchmark run matrix: for each case and solver a ladder of grids and steps, with the
paper's settings (Tables 1 and 2, section 5.2, its FEM setting) and a few predicted-unstable
configurations that are forced to observe their divergence."""

from __future__ import annotations

from dataclasses import dataclass

from .peers.exudyn_ancf import available

# every case's samples fall on this interval [s], a whole multiple of every step below, so
# all runs of a case share their sample times exactly
SAMPLE_DT = {"S0": 1e-4, "S1": 1e-4, "L0": 2e-5}
REVOLUTIONS = 5


@dataclass(frozen=True)
class Run:
    case: str
    solver: str
    grid: str
    dt: float
    tag: str = ""  # "paper" for the paper's own settings, "" otherwise
    options: tuple[tuple[str, str], ...] = ()

    @property
    def key(self) -> str:
        opts = ",".join(f"{k}={v}" for k, v in self.options)
        return f"{self.case}|{self.solver}|{self.grid}|{self.dt:.6g}|{opts}"


def _fixed_small():
    paper = [("12", 5e-6), ("24", 5e-6), ("36", 5e-6), ("10", 5e-6), ("37", 5e-6), ("38", 5e-6),
             ("12", 2e-6), ("36", 2e-6), ("59", 2e-6), ("10", 2e-6), ("60", 2e-6)]  # fmt: skip
    ladder = [("80", 1e-6), ("118", 5e-7)]
    return paper, ladder


def _variable_small():
    paper = [("3,3", 5e-6), ("6,6", 5e-6), ("14,14", 5e-6), ("22,14", 5e-6), ("23,3", 5e-6),
             ("3,15", 5e-6), ("23,15", 5e-6), ("3,3", 2e-6), ("6,6", 2e-6), ("23,23", 2e-6),
             ("35,23", 2e-6), ("36,3", 2e-6), ("3,24", 2e-6), ("36,24", 2e-6)]  # fmt: skip
    ladder = [("46,30", 1e-6), ("70,46", 5e-7)]
    return paper, ladder


FEM_SMALL = [("2,2", 1e-4), ("4,3", 2e-5), ("6,4", 1e-5), ("8,6", 5e-6)]
GALERKIN_SMALL = [("1", 5e-5), ("2", 5e-5), ("3", 2e-5), ("4", 2e-5), ("6", 1e-5), ("8", 5e-6)]
GALERKIN_S1 = [("2", 5e-5), ("4", 2e-5), ("6", 1e-5), ("8", 1e-5), ("10", 5e-6), ("12", 5e-6)]


EXUDYN_S0 = [("4", 1e-4), ("6", 1e-4), ("8", 1e-4), ("8", 5e-5)]
STRICT = (("strict_geometry", "true"),)
QUICK = {
    ("S0", "fdm-fixed", "12", 5e-6, ()), ("S0", "fdm-fixed", "36", 5e-6, ()),
    ("S0", "fdm-fixed", "38", 5e-6, ()), ("S0", "fdm-fixed", "37", 5e-6, STRICT),
    ("S0", "fdm-variable", "6,6", 5e-6, ()), ("S0", "fdm-variable", "14,14", 5e-6, ()),
    ("S0", "fdm-variable", "23,3", 5e-6, ()), ("S0", "fem", "3,3", 5e-5, ()),
    ("S0", "fem", "6,4", 1e-5, ()), ("S0", "galerkin", "2", 5e-5, ()),
    ("S0", "galerkin", "4", 2e-5, ()), ("S1", "fem", "3,3", 5e-5, ()),
    ("S1", "galerkin", "4", 2e-5, ()), ("S1", "fdm-variable", "14,14", 5e-6, ()),
    ("L0", "fdm-variable", "4,6", 2e-6, ()), ("L0", "galerkin", "2", 4e-6, ()),
    ("S0", "exudyn", "4", 1e-4, ()),
}  # fmt: skip


def runs(quick: bool = False) -> list[Run]:
    """The whole matrix, or for ``quick`` a reduced one (a few rungs per solver and case)."""
    out: list[Run] = []
    fixed_paper, fixed_ladder = _fixed_small()
    var_paper, var_ladder = _variable_small()
    for case in ("S0", "S1"):
        out += [Run(case, "fdm-fixed", grid, dt, "paper") for grid, dt in fixed_paper]
        out += [Run(case, "fdm-fixed", grid, dt) for grid, dt in fixed_ladder]
        # the paper's scheme as printed at k = 5e-6 s, Fig. 5
        out += [Run(case, "fdm-fixed", grid, dt, "paper", STRICT) for grid, dt in fixed_paper[:6]]
        out += [Run(case, "fdm-variable", grid, dt, "paper") for grid, dt in var_paper]
        out += [Run(case, "fdm-variable", grid, dt) for grid, dt in var_ladder]
        out.append(Run(case, "fem", "3,3", 5e-5, "paper"))
        out.extend(Run(case, "fem", g, dt) for g, dt in FEM_SMALL)
        for g, dt in GALERKIN_SMALL if case == "S0" else GALERKIN_S1:
            out.append(Run(case, "galerkin", g, dt))
    # the large crank, section 5.2: the variable grid at the paper's limits, one past them
    out += [Run("L0", "fdm-variable", "4,6", 2e-6, "paper"),
            Run("L0", "fdm-variable", "12,19", 2e-7, "paper"),
            Run("L0", "fdm-variable", "5,7", 2e-6), Run("L0", "fdm-variable", "8,12", 4e-7),
            Run("L0", "fdm-variable", "24,38", 5e-8),
            Run("L0", "fdm-fixed", "10", 2e-6), Run("L0", "fdm-fixed", "20", 1e-6),
            Run("L0", "fdm-fixed", "30", 2e-7), Run("L0", "fdm-fixed", "40", 1e-7),
            Run("L0", "fdm-fixed", "30", 2e-7, "", STRICT),
            Run("L0", "fem", "3,4", 4e-6), Run("L0", "fem", "4,6", 2e-6),
            Run("L0", "fem", "6,8", 1e-6),
            Run("L0", "galerkin", "2", 4e-6), Run("L0", "galerkin", "4", 2e-6),
            Run("L0", "galerkin", "6", 1e-6)]  # fmt: skip
    if available():  # the peer tool, when its optional extra is installed
        out += [Run("S0", "exudyn", g, dt) for g, dt in EXUDYN_S0]
    if quick:
        out = [r for r in out if (r.case, r.solver, r.grid, r.dt, r.options) in QUICK]
    return out


# the paper's CPU-time claims of section 5.1, S0 over 5 revolutions
PAPER_CPU = [
    {"solver": "fdm-fixed", "grid": "36", "dt": 5e-6, "paper_cpu_s": 41.0},
    {"solver": "fdm-variable", "grid": "14,14", "dt": 5e-6, "paper_cpu_s": 406.0},
    {"solver": "fem", "grid": "3,3", "dt": 5e-5, "paper_cpu_s": 569.0},
]

# the runs whose tip histories the report draws in the layout of the paper's figures
FIGURES = {
    "Fig. 5a: fixed grid, k = 5e-6 s": [Run("S0", "fdm-fixed", g, 5e-6, "paper")
                                        for g in ("12", "24", "36")],
    "Fig. 5c: fixed grid as printed, (29) violated": [
        Run("S0", "fdm-fixed", g, 5e-6, "paper", STRICT) for g in ("10", "37")],
    "Fig. 5d: fixed grid, mu_f violated": [Run("S0", "fdm-fixed", "38", 5e-6, "paper"),
                                           Run("S0", "fdm-fixed", "60", 2e-6, "paper")],
    "Fig. 6a: variable grid, k = 5e-6 s": [Run("S0", "fdm-variable", g, 5e-6, "paper")
                                          for g in ("3,3", "6,6", "14,14")],
    "Fig. 6c: variable grid, mu_v violated": [Run("S0", "fdm-variable", g, 5e-6, "paper")
                                             for g in ("23,3", "3,15")],
    "Figs. 7a, 8a: with the rigid link and slider": [
        Run("S1", "fdm-fixed", "36", 5e-6, "paper"),
        Run("S1", "fdm-variable", "14,14", 5e-6, "paper")],
    "Fig. 9: large crank, variable grid": [Run("L0", "fdm-variable", "4,6", 2e-6, "paper"),
                                           Run("L0", "fdm-variable", "12,19", 2e-7, "paper")],
}  # fmt: skip
SPECTRA = {
    "Fig. 10: small crank": Run("S0", "fdm-variable", "14,14", 5e-6, "paper"),
    "Fig. 11: large crank": Run("L0", "fdm-variable", "12,19", 2e-7, "paper"),
}
