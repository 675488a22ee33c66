"""The benchmark matrix as data: ``matrix.toml`` read into runs and search settings, and the
rules that give every case, built-in or a user's file, its sampling and its reference.

Every case samples the tip on one interval ``sample_dt``, and every step of every run of
that case divides it a whole number of times, so all runs share their sample times exactly
and the error is taken on the same samples. The interval is the largest of 1, 2, 5 x 10^k
seconds that is at most a hundredth of a crank revolution and a third of the period of the
rod's first frozen-joint mode (so the vibration is resolved): 5e-4 s for S0 and S1, 2e-4 s
for L0. The reference is two moving-node FEM levels: 28 elements split between the regions
by their mean lengths, at the largest step dividing the interval with omega_1 dt <= 1e-3
(the step a whole 2^a 5^b fraction of the interval, a >= 1), and 3/4 of the elements at twice
the step; the finer is the reference and their difference its estimated error.
"""

from __future__ import annotations

import itertools
import math
import tomllib
from dataclasses import dataclass, field
from functools import cache
from importlib.resources import files
from pathlib import Path

import numpy as np

from qrbench.cases import BUILTIN, case_path, load_case
from qrbench.records.identity import case_digest
from qrbench.registry import normal_options
from qrbench.solvers import base
from qrbench.solvers.base import SolverError
from qrbench.solvers.loads import times as load_times
from qrbench.solvers.mechanism import Mechanism
from qrbench.solvers.overhang import frequencies

REVOLUTIONS = 5
# the bench compares a run's loads (docs/MODEL.md, section 10) with the reference's at this
# many sample times over the run (a method's loads cost far more per sample than its step)
LOAD_SAMPLES = 100
# the search's candidate steps are sample_dt / d for d on this ladder: whole numbers about
# 2^(1/6) apart, so a step found by bisection is within 12 % of the largest that would do
DIVISORS = np.unique(np.round(2.0 ** (np.arange(0, 6 * 24) / 6.0))).astype(np.int64)
REFERENCE_ELEMENTS = 28
REFERENCE_OMEGA_DT = 1e-3


@dataclass(frozen=True)
class Run:
    """One benchmark run: case label, solver, grid spec, step [s], options (non-default, as
    ``(name, value)`` text pairs) and the tags saying why it is in the matrix."""

    case: str
    solver: str
    grid: str
    dt: float
    options: tuple[tuple[str, str], ...] = ()
    tags: tuple[str, ...] = ()

    @property
    def setting(self) -> str:
        """'S0 fem 3,3 5e-05 [k=v ...]': what a reader calls the run, across commits."""
        opts = "".join(f" {k}={v}" for k, v in self.options)
        return f"{self.case} {self.solver} {self.grid} {self.dt:.6g}{opts}"

    @property
    def options_text(self) -> str:
        return ",".join(f"{k}={v}" for k, v in self.options)


def options_from_text(text: str) -> tuple[tuple[str, str], ...]:
    """'time_order=4' (``Run.options_text``, the rows' options column) -> the options."""
    return normal_options(dict(p.split("=", 1) for p in text.split(",") if p))


def parse_run(text: str) -> Run:
    """'S0 fdm-fixed 36 5e-6 strict_geometry=true' -> Run."""
    parts = text.split()
    if len(parts) < 4:
        raise ValueError(f"run {text!r}: expected 'CASE SOLVER GRID DT [OPTION=VALUE ...]'")
    opts = dict(p.split("=", 1) for p in parts[4:])
    return Run(parts[0], parts[1], parts[2], float(parts[3]), normal_options(opts))


@dataclass(frozen=True)
class BenchCase:
    """A case as the harness uses it: its label, values, where it came from, its sampling
    and its reference pair (coarse, fine)."""

    label: str
    mech: Mechanism = field(repr=False)
    source: str  # a built-in name, or the case file's absolute path
    sample_dt: float
    reference: tuple[Run, Run]
    # whether the bench judges the loads of this case's runs (it searches a load's error):
    # each run then makes its loads at ``load_times``, after its timed loop
    judges_loads: bool = False

    @property
    def digest(self) -> str:
        return case_digest(self.mech)

    @property
    def revolutions(self) -> int:
        return REVOLUTIONS

    @property
    def t_end(self) -> float:
        return REVOLUTIONS * self.mech.period

    @property
    def load_times(self) -> np.ndarray:
        """The LOAD_SAMPLES + 1 sample times [s] spread over the run where the bench compares
        a run's loads with the reference's (sample times, so whole steps of every run)."""
        last = math.floor(self.t_end / self.sample_dt + 1e-9) * self.sample_dt
        return load_times(self.sample_dt, 0.0, last, LOAD_SAMPLES)


def _nice_below(x: float) -> float:
    """The largest of 1, 2, 5 x 10^k not above x."""
    k = math.floor(math.log10(x))
    return max(m * 10.0**k for m in (1, 2, 5) if m * 10.0**k <= x * (1 + 1e-12))


def _even_2a5b_above(x: float) -> int:
    """The smallest 2^a 5^b >= x with a >= 1 (so that half of it is whole too)."""
    best = math.inf
    for a in range(1, 40):
        for b in range(0, 20):
            n = 2**a * 5**b
            if n >= x:
                best = min(best, n)
                break
    return int(best)


def first_omega(mech: Mechanism) -> float:
    """The rod's first frequency [rad/s] with the joint frozen at its mean position and the
    link and slider masses lumped at the tip."""
    return float(frequencies(mech, mech.H, 1, tip_mass=mech.m_BC + mech.m_C)[0])


def sample_interval(mech: Mechanism) -> float:
    """The case's sample interval [s] (module docstring)."""
    t1 = 2.0 * math.pi / first_omega(mech)
    return _nice_below(min(mech.period / 100.0, t1 / 3.0))


def reference_runs(label: str, mech: Mechanism, sample_dt: float) -> tuple[Run, Run]:
    """The two FEM levels of the case's reference (module docstring), coarse first."""
    h = mech.H / mech.L
    n1 = max(1, round(REFERENCE_ELEMENTS * h))
    fine = (n1, max(1, REFERENCE_ELEMENTS - n1))
    coarse = tuple(max(1, round(0.75 * n)) for n in fine)
    d = _even_2a5b_above(first_omega(mech) * sample_dt / REFERENCE_OMEGA_DT)
    grid = base.Solver.grid_str
    return (Run(label, "fem", grid(coarse), sample_dt / (d // 2), tags=("reference",)),
            Run(label, "fem", grid(fine), sample_dt / d, tags=("reference",)))  # fmt: skip


@cache
def bench_case(name_or_path: str) -> BenchCase:
    """A built-in case by name or a case file by path, with its sampling and reference.
    A file is labelled by its name without ``.toml``."""
    mech = load_case(name_or_path)
    if name_or_path in BUILTIN:
        label, source = name_or_path, name_or_path
    else:
        path = Path(name_or_path).resolve()
        label, source = path.stem, str(path)
        if label in BUILTIN and path != case_path(label).resolve():
            label = path.name  # a user's S0.toml is not the built-in S0
    if mech.theta_dot == 0.0:
        raise SolverError(f"case {label}: theta_dot = 0, no crank revolution to benchmark")
    dt = sample_interval(mech)
    return BenchCase(label, mech, source, dt, reference_runs(label, mech, dt))


@dataclass(frozen=True)
class SearchSpec:
    """How the cost-frontier search runs for one solver: targets (relative maximum error),
    the CPU budget of one run [s], and the quantities whose error it meets (a search each,
    ``references.METRICS``)."""

    targets: tuple[float, ...]
    max_run_s: float
    metrics: tuple[str, ...] = ("tip",)


@cache
def document() -> dict:
    return tomllib.loads((files("qrbench.harness") / "matrix.toml").read_text())


def search_spec(solver: str, quick: bool) -> SearchSpec:
    doc = document()["search"]
    own = doc.get("solver", {}).get(solver, {})
    prefix = "quick_" if quick else ""
    merged = {**{k: v for k, v in doc.items() if k != "solver"}, **own}
    return SearchSpec(tuple(merged[f"{prefix}targets"]), float(merged[f"{prefix}max_run_s"]),
                      tuple(merged[f"{prefix}metrics"]))  # fmt: skip


def _selected(entry: dict, values: dict, quick: bool) -> bool:
    flag = entry.get("quick", False)
    if not quick:
        return True
    if isinstance(flag, bool):
        return flag
    return all(values[axis] in allowed for axis, allowed in flag.items())


def fixed_runs(quick: bool = False) -> list[Run]:
    """The [[runs]] entries expanded, each a cross product case x grid x dt, and the
    solvers' representative runs (in the quick matrix too: CI tracks them)."""
    out = [Run(r.case, r.solver, r.grid, r.dt, r.options, ("representative",))
           for r in representative().values()]
    for entry in document()["runs"]:
        opts = normal_options(entry.get("options", {}))
        for case, grid, dt in itertools.product(entry["case"], entry["grid"], entry["dt"]):
            values = {"case": case, "grid": grid, "dt": dt}
            if _selected(entry, values, quick):
                out.append(Run(case, entry["solver"], grid, float(dt), opts,
                               tuple(entry.get("tags", ()))))  # fmt: skip
    return out


def figures() -> dict[str, list[Run]]:
    return {f["title"]: [parse_run(r) for r in f["runs"]] for f in document()["figures"]}


def spectra() -> dict[str, Run]:
    return {title: parse_run(r) for title, r in document()["spectra"].items()}


def paper_cpu() -> dict[Run, float]:
    return {parse_run(r): float(s) for r, s in document()["paper_cpu"].items()}


def representative() -> dict[str, Run]:
    return {name: parse_run(r) for name, r in document()["representative"].items()}
