"""Crank-speed studies: parameter sweeps on dask.distributed and Floquet stability charts.

A sweep runs one simulation per parameter point on a Dask cluster: by default a LocalCluster
of worker processes on this machine, or an existing cluster at ``--scheduler`` (or the
DASK_SCHEDULER_ADDRESS environment variable), unchanged. Results land in the output Parquet
file as points finish, rewritten atomically each time; an interrupted sweep resumes and
recomputes nothing that finished; a point that fails or diverges is a row with its reason.
"""

from __future__ import annotations

import itertools
import json
import math
import os
from dataclasses import fields
from pathlib import Path

import numpy as np
import pandas as pd

from .cases import load_case
from .core import base, floquet
from .core.base import SolverError
from .core.mechanism import Mechanism
from .core.progress import Progress
from .core.signal import spectrum
from .io import atomic_write, atomic_write_table

PEAKS = 3  # dominant spectral peaks recorded per point
MAX_POINTS = 100_000  # per swept parameter
CONNECT_TIMEOUT = "5s"  # to an existing Dask scheduler


class SweepError(SolverError):
    """Bad sweep input; one line for the user (exit 2, like any solver input)."""


def parse_param(spec: str) -> tuple[str, np.ndarray]:
    """'theta_dot=20:400:2' -> ('theta_dot', [20, 22, ..., 400]); 'r=0.01' -> one value."""
    name, sep, rng = spec.partition("=")
    numeric = {f.name for f in fields(Mechanism) if f.name not in ("units", "name")}
    if not sep or name not in numeric:
        raise SweepError(f"--param: expected FIELD=START:STOP:STEP with FIELD one of "
                         f"{', '.join(sorted(numeric))}, got {spec!r}")  # fmt: skip
    try:
        parts = [float(p) for p in rng.split(":")]
    except ValueError:
        raise SweepError(f"--param {name}: {rng!r} is not START:STOP:STEP") from None
    if not all(math.isfinite(p) for p in parts):
        raise SweepError(f"--param {name}: values must be finite numbers, got {rng!r}")
    if len(parts) == 1:
        values = np.array(parts)
    else:
        if len(parts) != 3 or not parts[2] > 0 or parts[1] < parts[0]:
            raise SweepError(f"--param {name}: need START <= STOP and STEP > 0, got {rng!r}")
        start, stop, step = parts
        count = math.floor((stop - start) / step + 1e-9) + 1
        if count > MAX_POINTS:
            raise SweepError(f"--param {name}: {count} values, more than {MAX_POINTS}")
        values = start + step * np.arange(count)
    if name == "theta_dot" and values.min() <= 0.0:
        raise SweepError(f"--param theta_dot: every value must be > 0 (a crank revolution "
                         f"is the unit of a run), got {values.min():g}")  # fmt: skip
    return name, values


def grid_points(specs: list[str]) -> list[dict[str, float]]:
    axes = [parse_param(s) for s in specs]
    names = [n for n, _ in axes]
    if len(set(names)) != len(names):
        raise SweepError("--param: each field at most once")
    return [dict(zip(names, map(float, combo), strict=True))
            for combo in itertools.product(*(v for _, v in axes))]  # fmt: skip


def point_key(point: dict[str, float]) -> str:
    return json.dumps({k: round(v, 12) for k, v in sorted(point.items())})


def run_point(case: str, solver: str, grid: str, dt: float, revolutions: float,
              point: dict[str, float]) -> dict:  # fmt: skip
    """One simulation; every outcome, a failure included, is a row."""
    row: dict = {"key": point_key(point), **point, "case": case, "solver": solver,
                 "grid": grid, "dt": dt, "revolutions": revolutions}  # fmt: skip
    try:
        mech = load_case(case).with_(**point)
        row.update(units=mech.units, length_unit=mech.length_unit)
        s = base.get(solver)()
        T = mech.period
        sol = s.solve(mech, grid, dt, revolutions * T, samples=int(2000 * revolutions) + 1)
        row.update(status=sol.status, reason="" if sol.completed else
                   f"diverged at t = {sol.t_diverged:.6g} s", cpu_s=sol.cpu_s)  # fmt: skip
        last = sol.t >= sol.t[-1] - T
        v_last = sol.v_tip[last]
        row["max_abs_v_tip_last_rev"] = float(np.max(np.abs(v_last))) if v_last.size else np.nan
        row["rms_v_tip_last_rev"] = float(np.sqrt(np.mean(v_last**2))) if v_last.size else np.nan
        settled = sol.t >= min(T, sol.t[-1] / 2)  # skip the first revolution's transient
        f, amp = spectrum(sol.t[settled], sol.v_tip[settled]) if settled.sum() > 4 else ([], [])
        order = np.argsort(amp)[::-1][:PEAKS] if len(amp) else []
        for i in range(PEAKS):
            row[f"f{i + 1}_hz"] = float(f[order[i]]) if i < len(order) else np.nan
            row[f"a{i + 1}"] = float(amp[order[i]]) if i < len(order) else np.nan
    except Exception as exc:  # noqa: BLE001 - a failed point is a result, not a crash
        row.update(status="failed", reason=f"{type(exc).__name__}: {exc}", cpu_s=np.nan)
    return row


def read_rows(out: Path) -> pd.DataFrame:
    """The sweep's rows so far (.parquet or .csv by suffix; none when absent)."""
    from .store import read_table

    if not out.exists():
        return pd.DataFrame()
    return read_table(out, dtype={"key": str, "grid": str, "reason": str})


def write_rows(out: Path, rows: list[dict]) -> None:
    atomic_write_table(out, pd.DataFrame(rows))


def client_for(scheduler: str | None):
    """A Dask client: the given scheduler, DASK_SCHEDULER_ADDRESS, or a LocalCluster with
    one single-threaded worker process per core."""
    from dask.distributed import Client, LocalCluster

    address = scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS")
    if address:
        try:
            return Client(address, timeout=CONNECT_TIMEOUT)
        except (OSError, TimeoutError, ValueError, TypeError) as exc:
            raise SweepError(f"--scheduler: cannot connect to {address!r} within "
                             f"{CONNECT_TIMEOUT} ({type(exc).__name__}: {exc})") from None
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1
    cluster = LocalCluster(n_workers=cores, threads_per_worker=1, processes=True,
                           dashboard_address=None)  # fmt: skip
    return Client(cluster)


def run_sweep(out: Path, case: str, solver: str, grid: str, dt: float, revolutions: float,
              params: list[str], scheduler: str | None = None) -> pd.DataFrame:  # fmt: skip
    """Run every point not yet in ``out``; rows land as points finish."""
    from dask.distributed import as_completed

    pts = grid_points(params)
    base.get(solver)().parse_grid(grid)  # bad input fails here, before any cluster starts
    done = read_rows(out)
    rows = done.to_dict("records") if not done.empty else []
    have = set(done["key"]) if not done.empty else set()
    todo = [p for p in pts if point_key(p) not in have]
    if not todo:
        return pd.DataFrame(rows)
    client = client_for(scheduler)
    try:
        futures = client.map(run_point, [case] * len(todo), [solver] * len(todo),
                             [grid] * len(todo), [dt] * len(todo), [revolutions] * len(todo),
                             todo, pure=False)  # fmt: skip
        progress = Progress(len(todo), f"sweep {out.name}", unit="point")
        for fut in as_completed(futures):
            row = fut.result()
            rows.append(row)
            write_rows(out, rows)
            progress.update(f"{row['key']} {row['status']}")
        progress.close()
    finally:
        cluster = getattr(client, "cluster", None)
        client.close()
        if cluster is not None:
            cluster.close()
    return pd.DataFrame(rows)


def default_steps(solver, mech: Mechanism, grid) -> int:
    """Steps per crank period that resolve the top retained mode (omega dt <= 0.5)."""
    crit = solver.stability(mech, solver.parse_grid(grid), 1.0).criteria
    w_max = crit.get("omega_max_dt", 0.0)  # with dt = 1, the criterion is omega_max itself
    return max(200, int(math.ceil(mech.period * w_max / 0.5)))


# a Floquet study's columns besides the swept parameters
FLOQUET_COLUMNS = ("case", "solver", "grid", "dt", "steps_per_period", "units", "length_unit",
                   "spectral_radius", "periodic_max_abs_v_tip", "status", "reason")  # fmt: skip


def floquet_chart(case: str, solver: str, grid: str, params: list[str],
                  steps: int | None = None) -> pd.DataFrame:  # fmt: skip
    """Spectral radius and periodic-response amplitude at every parameter point."""
    s = base.get(solver)()
    rows = []
    for point in grid_points(params):
        mech = load_case(case).with_(**point)
        n = steps or default_steps(s, mech, grid)
        row = {"case": mech.name or case, "solver": solver, "grid": grid,
               "dt": mech.period / n, **point, "steps_per_period": n, "units": mech.units,
               "length_unit": mech.length_unit}  # fmt: skip
        try:
            pm = floquet.period_map(s, mech, grid, n)
            _, tip = floquet.periodic_tip(s, mech, grid, pm)
            row.update(spectral_radius=pm.spectral_radius,
                       periodic_max_abs_v_tip=float(np.max(np.abs(tip))), status="completed",
                       reason="")  # fmt: skip
        except Exception as exc:  # noqa: BLE001 - a failed point is recorded
            row.update(spectral_radius=np.nan, periodic_max_abs_v_tip=np.nan, status="failed",
                       reason=f"{type(exc).__name__}: {exc}")  # fmt: skip
        rows.append(row)
    return pd.DataFrame(rows)


def draw_chart(frame: pd.DataFrame, path: Path, title: str, unit: str) -> Path:
    """The stability chart and the periodic amplitude against the parameters, as PNG."""
    import matplotlib.pyplot as plt

    fig = chart_figure(frame, title, unit)

    def save(tmp: Path) -> None:
        fig.savefig(tmp, format="png", dpi=90, bbox_inches="tight")

    atomic_write(path, save)
    plt.close(fig)
    return path


def chart_figure(frame: pd.DataFrame, title: str, unit: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    params = [c for c in frame.columns if c not in FLOQUET_COLUMNS]
    fig, axes = plt.subplots(2, 1, figsize=(11, 7), sharex=len(params) == 1)
    if len(params) == 1:
        x = frame[params[0]]
        axes[0].plot(x, frame["spectral_radius"], "-", lw=1, label="spectral radius")
        unstable = frame["spectral_radius"] > 1.0 + 1e-6
        if unstable.any():  # a legend entry only for what is drawn
            axes[0].fill_between(x, 1.0, frame["spectral_radius"], where=unstable, color="r",
                                 alpha=0.3, label="parametric resonance (> 1)")  # fmt: skip
        axes[0].axhline(1.0, color="k", lw=0.6)
        axes[0].set_ylabel("spectral radius")
        axes[0].ticklabel_format(axis="y", useOffset=False)
        axes[0].legend(fontsize=8)
        axes[1].semilogy(x, frame["periodic_max_abs_v_tip"], "-", lw=1)
        axes[1].set_ylabel(f"periodic max |v_tip| [{unit}]")
        axes[1].set_xlabel(params[0])
    else:
        a, b = params[:2]
        piv = frame.pivot_table(index=b, columns=a, values="spectral_radius")
        im = axes[0].pcolormesh(piv.columns, piv.index, piv.to_numpy(), shading="auto")
        axes[0].contour(piv.columns, piv.index, piv.to_numpy(), levels=[1.0 + 1e-6], colors="r")
        fig.colorbar(im, ax=axes[0], label="spectral radius")
        axes[0].set_xlabel(a)
        axes[0].set_ylabel(b)
        amp = frame.pivot_table(index=b, columns=a, values="periodic_max_abs_v_tip")
        im2 = axes[1].pcolormesh(amp.columns, amp.index, np.log10(amp.to_numpy()), shading="auto")
        fig.colorbar(im2, ax=axes[1], label=f"log10 periodic max |v_tip| [{unit}]")
        axes[1].set_xlabel(a)
        axes[1].set_ylabel(b)
    axes[0].set_title(title)
    for ax in axes:
        ax.grid(alpha=0.3)
    return fig


# the report's crank-speed studies: (case, solver, grid, sweep) in full and in quick mode
STUDIES = {
    "S0": ("galerkin", "4", "theta_dot=20:2000:10", "theta_dot=100:2000:100"),
    "L0": ("galerkin", "4", "theta_dot=20:400:5", "theta_dot=50:400:50"),
}


def study_key(case: str, solver: str, grid: str, param: str) -> str:
    """A Floquet study's identity: the case's values, the solver's code, grid, the swept
    parameter, and the source of this module and the Floquet code it runs."""
    from .identity import case_digest, code_digest, digest, source_closure

    return digest(case_digest(load_case(case)), code_digest(solver), grid, param,
                  source_closure(__name__))  # fmt: skip


def studies(out: Path, quick: bool, fresh_after: float = 0.0) -> dict[str, Path]:
    """Floquet charts for the report, cached as CSV files named by their identity; a file
    made before ``fresh_after`` (a time stamp, for ``--refresh``) is made again. Which file
    is current for each case is recorded in ``out/studies.json``."""
    paths = {}
    for case, (solver, grid, full, coarse) in STUDIES.items():
        param = coarse if quick else full
        path = out / f"floquet_{case}_{study_key(case, solver, grid, param)}.csv"
        if not path.exists() or path.stat().st_mtime < fresh_after:
            frame = floquet_chart(case, solver, grid, [param])
            atomic_write(path, lambda tmp, frame=frame: frame.to_csv(tmp, index=False))
        paths[case] = path
    text = json.dumps({case: p.name for case, p in paths.items()}, indent=1)
    atomic_write(out / "studies.json", lambda tmp: tmp.write_text(text))
    return paths
