"""Crank-speed studies: parameter sweeps on dask.distributed, the engine Floquet studies
(``studies.floquet``) run on too.

A sweep runs one simulation per parameter point on a Dask cluster: by default a LocalCluster
of worker processes on this machine, or an existing cluster at ``--scheduler`` (or the
DASK_SCHEDULER_ADDRESS environment variable), unchanged. Results land in the output Parquet
file as points finish, rewritten atomically each time; an interrupted sweep resumes and
recomputes nothing that finished; a point that fails or diverges is a row with its reason
(a failed one is run again when the sweep resumes).

Every row carries its study (``study_of``: the case's values, the solver and its code,
grid, dt, revolutions, the swept fields and the sampling; ``studies.floquet`` likewise),
and a file is resumed only by the same study: another is refused with one line naming the
difference (``restart`` starts over). One study writes a file at a time (a lock beside
it); a second waits, then resumes. The cluster side is ``cluster``.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import fields
from pathlib import Path

import numpy as np
import pandas as pd

from qrbench import registry
from qrbench.cases import load_case
from qrbench.execution.cluster import SweepError, batches, client_for, close_quietly, outcomes
from qrbench.records.identity import point_key, study_identity
from qrbench.records.io import atomic_write_table
from qrbench.registry import solver_for
from qrbench.solvers.loads import NOT_REPORTED, Loads, peaks
from qrbench.solvers.loads import times as load_times
from qrbench.solvers.mechanism import Mechanism
from qrbench.solvers.progress import Progress
from qrbench.solvers.signal import spectrum
from qrbench.timing.protocol import within_limit

PEAKS = 3  # dominant spectral peaks recorded per point
MAX_POINTS = 100_000  # per study, over every swept parameter together
SWEEPABLE = {f.name for f in fields(Mechanism) if f.name not in ("units", "name")}


def parse_param(spec: str) -> tuple[str, np.ndarray]:
    """'theta_dot=20:400:2' -> ('theta_dot', [20, 22, ..., 400]); 'r=0.01' -> one value."""
    name, sep, rng = spec.partition("=")
    if not sep or name not in SWEEPABLE:
        raise SweepError(f"--param: expected FIELD=START:STOP:STEP with FIELD one of "
                         f"{', '.join(sorted(SWEEPABLE))}, got {spec!r}")  # fmt: skip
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
        if count > MAX_POINTS:  # before the values are made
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
    total = math.prod(v.size for _, v in axes)
    if total > MAX_POINTS:
        raise SweepError(f"--param: {' x '.join(str(v.size) for _, v in axes)} = {total} "
                         f"points, more than {MAX_POINTS}")  # fmt: skip
    return [dict(zip(names, map(float, combo), strict=True))
            for combo in itertools.product(*(v for _, v in axes))]  # fmt: skip


def swept(params: list[str]) -> list[str]:
    """The fields a study's parameters sweep."""
    return [parse_param(p)[0] for p in params]


SAMPLES_PER_REV = 2000  # tip samples per crank revolution of each point
# the loads' samples over each point's last revolution (a method's loads cost far more a
# sample than its step); a load at N_v rod periods a revolution is sampled 400 / N_v
# times a period, so its peak reads low by at most 1 - cos(pi N_v / 400)
LOAD_SAMPLES_PER_REV = 400
def study_of(mech: Mechanism, solver: str, grid: str, dt: float, revolutions: float,
             params: list[str]) -> dict:  # fmt: skip
    """The identity of a sweep: ``identity.study_identity`` with its step, length and sampling."""
    return study_identity(mech, solver, grid, swept(params), dt=float(dt),
                          revolutions=float(revolutions), samples_per_rev=SAMPLES_PER_REV,
                          load_samples_per_rev=LOAD_SAMPLES_PER_REV)  # fmt: skip


def _difference(done: pd.DataFrame, study: dict) -> str | None:
    """The first study field in which the file's rows differ from ``study``."""
    for name in study:
        if name not in done.columns:
            return f"{name}: not recorded in the file"
        held = set(done[name])
        if len(held) != 1 or not _same(held.pop(), study[name]):
            shown = ", ".join(sorted({str(v) for v in done[name]}))
            return f"{name}: {shown} in the file, {study[name]} now"
    return None


def _same(held, now) -> bool:
    """A stored study value equal to this study's: numbers by value (a CSV gives back 2.0
    written with %.17g as the integer 2, and a rerun of the same sweep was refused as
    another study), everything else by its text."""
    numbers = (int, float, np.integer, np.floating)
    if isinstance(held, numbers) and isinstance(now, numbers):
        return not isinstance(held, bool | np.bool_) and float(held) == float(now)
    return str(held) == str(now)


def run_point(case: str, mech: Mechanism, solver: str, grid: str, dt: float,
              revolutions: float, point: dict[str, float],
              study: dict | None = None) -> dict:  # fmt: skip
    """One simulation of the case ``case`` (its values ``mech``, read once for the whole
    study: editing the file meanwhile changes no point) with ``point`` changed; every
    outcome, a failure included, is a row (with the seconds of setup, such as table
    building, and of compilation it cost, zero once the worker has paid them)."""
    row: dict = {"key": point_key(point), **point, "case": case, "solver": solver,
                 "grid": grid, "dt": dt, "revolutions": revolutions,
                 **(study or {})}  # fmt: skip
    try:
        mech = mech.with_(**point)
        row.update(units=mech.units, length_unit=mech.length_unit)
        s = solver_for(solver, ())  # the worker's instance: tables and compilation once
        T = mech.period
        t_end = revolutions * T
        sol = within_limit(s.solve, mech, grid, dt, t_end,
                           samples=int(SAMPLES_PER_REV * revolutions) + 1,
                           loads=load_times(dt, max(0.0, t_end - T), t_end,
                                            LOAD_SAMPLES_PER_REV))  # fmt: skip
        row.update(status=sol.status, reason="" if sol.completed else
                   f"diverged at t = {sol.t_diverged:.6g} s", cpu_s=sol.cpu_s,
                   setup_s=sol.setup_s, compile_s=sol.compile_s,
                   max_abs_v_tip=sol.max_abs_v_tip,
                   beyond_model_range=sol.beyond_model_range)  # fmt: skip
        last = sol.t >= sol.t[-1] - T
        v_last = sol.v_tip[last]
        row["max_abs_v_tip_last_rev"] = float(np.max(np.abs(v_last))) if v_last.size else np.nan
        row["rms_v_tip_last_rev"] = float(np.sqrt(np.mean(v_last**2))) if v_last.size else np.nan
        row.update(load_peaks(sol.loads))
        settled = sol.t >= min(T, sol.t[-1] / 2)  # skip the first revolution's transient
        f, amp = (spectrum(sol.t[settled], sol.v_tip[settled]) if settled.sum() > 4 else
                  (np.zeros(0), np.zeros(0)))  # fmt: skip
        order = np.argsort(amp)[::-1][:PEAKS]
        for i in range(PEAKS):
            row[f"f{i + 1}_hz"] = float(f[order[i]]) if i < len(order) else np.nan
            row[f"a{i + 1}"] = float(amp[order[i]]) if i < len(order) else np.nan
    except Exception as exc:  # noqa: BLE001 - a failed point is a result, not a crash
        row.update(status="failed", reason=f"{type(exc).__name__}: {exc}", cpu_s=np.nan)
    return row


# what a sweep's safe band may limit (``sweep --safe-below NAME=LIMIT``): the last
# revolution's largest tip deflection, bending moment along the rod and joint force, and
# the stress M / Z where the case gives its section (``solvers.section``)
LIMITED = {"v_tip": "max_abs_v_tip_last_rev", "M": "max_abs_M_max_last_rev",
           "R_J": "max_abs_R_J_last_rev", "sigma": "max_abs_M_max_last_rev"}  # fmt: skip


def load_peaks(loads: Loads | None) -> dict:
    """A point's largest loads over its last revolution (``loads.peaks``, each name with
    ``_last_rev``), with ``loads``: "reported", or "not reported" and no peaks where the
    method reports none."""
    if loads is None:
        return {"loads": NOT_REPORTED}
    return {"loads": "reported", **{f"{name}_last_rev": value
                                    for name, value in peaks(loads).items()}}  # fmt: skip


def run_points(case, mech, solver, grid, dt, revolutions, points, study) -> list[dict]:
    """A batch of points in one task, so the scheduler's overhead per point stays small."""
    return [run_point(case, mech, solver, grid, dt, revolutions, p, study) for p in points]


def read_rows(out: Path) -> pd.DataFrame:
    """The sweep's rows so far (.parquet or .csv by suffix; none when absent)."""
    from qrbench.records.store import read_table

    if not out.exists():
        return pd.DataFrame()
    return read_table(out, dtype={"key": str, "grid": str, "reason": str})


def write_rows(out: Path, rows: list[dict]) -> None:
    atomic_write_table(out, pd.DataFrame(rows))


def run_sweep(out: Path, case: str, solver: str, grid: str, dt: float, revolutions: float,
              params: list[str], scheduler: str | None = None, restart: bool = False,
              workers: int | None = None) -> pd.DataFrame:  # fmt: skip
    """Run every point of this sweep not yet in ``out`` (see ``run_study``)."""
    pts = grid_points(params)
    registry.get(solver)().parse_grid(grid)  # bad input fails here, before any cluster starts
    mech = load_case(case)
    study = study_of(mech, solver, grid, dt, revolutions, params)
    task = functools.partial(run_points, case, mech, solver, grid, dt, revolutions,
                             study=study)  # fmt: skip
    return run_study(out, task, pts, study, scheduler, restart, workers)


# the columns of every study file qrbench writes (a point's key and status, and those of the
# study's identity, ``identity.study_identity``, that the study has): a file without them is
# no study of qrbench's
STUDY_COLUMNS = ("key", "status", "case_digest", "solver", "code_digest", "grid", "swept")


def run_study(out: Path, task, points: list[dict], study: dict, scheduler: str | None = None,
              restart: bool = False, workers: int | None = None) -> pd.DataFrame:  # fmt: skip
    """Every point not yet in ``out`` through ``task`` (points -> rows) on Dask; rows land
    as batches finish. A file of another study is refused (``restart``: its rows are
    dropped and the study starts over); a second writer of the same file waits for the
    first, then resumes; a worker that dies fails its batch's points with the reason."""
    from qrbench.records.store import BENCH_TABLES, exclusive

    out = out.resolve()  # once: a link replaced meanwhile does not split the rows
    if out.name in BENCH_TABLES and (out.parent / "rows").is_dir():
        raise SweepError(f"--out: {out} is a table of the bench in {out.parent}; choose "
                         "another name")  # fmt: skip

    def pending() -> tuple[list[dict], list[dict]]:
        """(rows kept, points to run), refusing a file of another study."""
        done = read_rows(out)
        lacking = [c for c in STUDY_COLUMNS if c not in done.columns
                   and (c in study or c in ("key", "status"))]  # fmt: skip
        if out.exists() and out.stat().st_size and lacking:
            raise SweepError(f"{out}: holds no study of qrbench (no column {lacking[0]!r}), "
                             "so it is neither resumed nor replaced, --restart or not; give "
                             "another --out")  # fmt: skip
        if not done.empty and not restart:
            why = _difference(done, study)
            if why is not None:
                raise SweepError(f"{out}: holds another study ({why}); use --restart to start "
                                 "over or another --out")  # fmt: skip
        if restart or done.empty:
            return [], list(points)
        kept = done[done["status"] != "failed"]  # a failed point is run again; diverged is a result
        have = set(kept["key"])
        return kept.to_dict("records"), [p for p in points if point_key(p) not in have]

    order = {point_key(p): i for i, p in enumerate(points)}

    def in_order(rows: list[dict]) -> list[dict]:
        """Rows in the order of the study's points (by the swept values), however they
        finished: a chart joins its points in this order."""
        return sorted(rows, key=lambda r: order.get(r["key"], len(order)))

    rows, todo = pending()  # bad input is refused before a cluster starts or a lock is made
    if not todo:
        return pd.DataFrame(in_order(rows))
    client = client_for(scheduler, workers)
    try:
        # the folder's lock shared (a bench of this folder waits for the sweeps in it, and
        # they for it), the file's own held alone (one study writes a file at a time)
        with exclusive(out.parent, lock=out.parent / ".lock", what="bench or study",
                       shared=True), \
                exclusive(out, lock=out.with_name(out.name + ".lock"), what="study"):
            rows, todo = pending()  # what another writer finished meanwhile is kept
            count = len(client.scheduler_info().get("workers", {})) or 1
            futures = {client.submit(task, batch, pure=False): batch
                       for batch in batches(todo, count)}  # fmt: skip
            progress = Progress(len(todo), out.name, unit="point", every=10.0)
            for batch, new, why in outcomes(client, futures):
                new = new or [{"key": point_key(p), **p, **study, "status": "failed",
                               "reason": f"worker failed: {why}"} for p in batch]
                rows = in_order(rows + new)
                write_rows(out, rows)
                progress.update(f"{new[-1]['key']} {new[-1]['status']}",
                                done=progress.done + len(new))  # fmt: skip
            progress.close()
    finally:
        close_quietly(client)
    return pd.DataFrame(rows)


