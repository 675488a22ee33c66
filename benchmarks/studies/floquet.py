"""Floquet studies on the sweep engine: the spectral radius and periodic-response amplitude
at each point of a parameter grid (``solvers.floquet``), and the report's studies (crank
speed charts, undamped and with loss factors), cached under their identity."""

from __future__ import annotations

import functools
import json
import math
from pathlib import Path
from typing import cast

import numpy as np
import pandas as pd

from qrbench.cases import load_case
from qrbench.records.identity import floquet_study_key, point_key, study_identity
from qrbench.records.io import atomic_write
from qrbench.registry import solver_for
from qrbench.solvers import floquet
from qrbench.solvers.base import PeriodicStepper, SolverError
from qrbench.solvers.mechanism import Mechanism
from qrbench.studies.sweep import grid_points, run_study, swept
from qrbench.timing.protocol import within_limit


def default_steps(solver, mech: Mechanism, grid) -> int:
    """Steps per crank period that resolve the top retained mode (omega dt <= 0.5), at
    least 200."""
    w_max = solver.highest_frequency(mech, solver.parse_grid(grid)) or 0.0
    return max(200, int(math.ceil(mech.period * w_max / 0.5)))


def floquet_study_of(mech: Mechanism, solver: str, grid: str, params: list[str],
                     steps: int | None) -> dict:  # fmt: skip
    """The identity of a Floquet study: ``identity.study_identity`` with its steps per period."""
    return study_identity(mech, solver, grid, swept(params),
                          steps="default" if steps is None else int(steps))


def floquet_point(case: str, mech: Mechanism, solver: str, grid: str, steps: int | None,
                  point: dict, study: dict) -> dict:  # fmt: skip
    """Spectral radius and periodic-response amplitude of the case (values ``mech``, read
    once per study) at one parameter point; a failure is a row with its reason."""
    s = solver_for(solver, ())  # the worker's instance: tables and compilation once
    row = {"key": point_key(point), **point, "case": mech.name or case, "solver": solver,
           "grid": grid, "units": mech.units, "length_unit": mech.length_unit,
           **study}  # fmt: skip
    try:
        mech = mech.with_(**point)  # a swept value may make the mechanism invalid: a failed row
        n = steps or default_steps(s, mech, grid)
        row.update(dt=mech.period / n, steps_per_period=n)
        pm = within_limit(floquet.period_map, s, mech, grid, n)
        # period_map refused a solver without a period map
        _, tip = floquet.periodic_tip(cast(PeriodicStepper, s), mech, grid, pm)
        amplitude = float(np.max(np.abs(tip)))
        if not np.isfinite(amplitude):
            raise SolverError("no periodic response: I - Phi is singular (a resonance of the "
                              "undamped rod) or a run diverged")  # fmt: skip
        # beyond |v| = L the linear small-deflection model no longer holds: flagged
        row.update(spectral_radius=pm.spectral_radius, periodic_max_abs_v_tip=amplitude,
                   periodic_beyond_bound=amplitude > s.divergence_bound(mech),
                   status="completed", reason="")  # fmt: skip
    except Exception as exc:  # noqa: BLE001 - a failed point is recorded
        row.update(spectral_radius=np.nan, periodic_max_abs_v_tip=np.nan,
                   periodic_beyond_bound=False, status="failed",
                   reason=f"{type(exc).__name__}: {exc}")  # fmt: skip
    return row


def floquet_points(case, mech, solver, grid, steps, points, study) -> list[dict]:
    return [floquet_point(case, mech, solver, grid, steps, p, study) for p in points]


def floquet_chart(case: str, solver: str, grid: str, params: list[str],
                  steps: int | None = None) -> pd.DataFrame:  # fmt: skip
    """Every point of a Floquet study in this process (the report's small studies)."""
    mech = load_case(case)
    study = floquet_study_of(mech, solver, grid, params, steps)
    return pd.DataFrame(floquet_points(case, mech, solver, grid, steps, grid_points(params),
                                       study))  # fmt: skip


def run_floquet(out: Path, case: str, solver: str, grid: str, params: list[str],
                steps: int | None = None, scheduler: str | None = None, restart: bool = False,
                workers: int | None = None) -> pd.DataFrame:  # fmt: skip
    """A Floquet study on Dask, written and resumed as a sweep is (``run_study``)."""
    pts = grid_points(params)
    mech = load_case(case)
    study = floquet_study_of(mech, solver, grid, params, steps)
    task = functools.partial(floquet_points, case, mech, solver, grid, steps, study=study)
    return run_study(out, task, pts, study, scheduler, restart, workers)


# the report's crank-speed studies, name -> (case, solver, grid, sweep in full and in quick
# mode, loss factor at the first mode: ``overhang.loss_factor_eta``): the Floquet charts of
# the paper's undamped rod, and the designer's curves at each loss factor, which step
# 2 rad/s so that the resonance peaks of a 0.5 % rod (half-width zeta omega_1, 2 rad/s on
# S0) show
LOSS_FACTORS = (0.0, 0.005, 0.02)


CHARTS = {
    "S0": ("S0", "galerkin", "4", "theta_dot=20:2000:10", "theta_dot=100:2000:100", 0.0),
    "L0": ("L0", "galerkin", "4", "theta_dot=20:400:5", "theta_dot=50:400:50", 0.0),
}


DESIGN = {
    f"{case} loss {loss:.1%}": (case, "galerkin", "4", "theta_dot=20:2000:2",
                                "theta_dot=100:2000:100", loss)
    for case in ("S0", "S1") for loss in LOSS_FACTORS
}  # fmt: skip


STUDIES = {**CHARTS, **DESIGN}


def study_params(case: str, sweep: str, loss: float) -> list[str]:
    """A report study's parameters: the sweep, and the eta of its loss factor if damped."""
    from qrbench.solvers.overhang import loss_factor_eta

    return [sweep, f"eta={float(loss_factor_eta(load_case(case), loss))!r}"] if loss else [sweep]


def studies(out: Path, quick: bool, fresh_after: float = 0.0) -> dict[str, Path]:
    """Floquet charts for the report, cached as CSV files named by their identity; a file
    made before ``fresh_after`` (a time stamp, for ``--refresh``) is made again. Which file
    is current for each study is recorded in ``out/studies.json``."""
    paths = {}
    for name, (case, solver, grid, full, coarse, loss) in STUDIES.items():
        params = study_params(case, coarse if quick else full, loss)
        key = floquet_study_key(load_case(case), solver, grid, params)
        path = out / f"floquet_{case}_{key}.csv"
        if not path.exists() or path.stat().st_mtime < fresh_after:
            frame = floquet_chart(case, solver, grid, params)
            atomic_write(path, functools.partial(frame.to_csv, index=False))
        paths[name] = path
    text = json.dumps({name: p.name for name, p in paths.items()}, indent=1)
    atomic_write(out / "studies.json", lambda tmp: tmp.write_text(text))
    return paths
