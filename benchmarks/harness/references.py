"""A case's converged reference (the built-in FEM's history, and its loads at the case's
``load_times``, at the case's two reference settings, cached under ``out/cache`` by
``identity.reference_key``) and the judging of a run's history against it: errors of the
tip and of the loads, the errors claimed, observed stability."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from qrbench.harness.matrix import BenchCase, Run
from qrbench.records import store
from qrbench.records.identity import error_key, reference_path
from qrbench.registry import solver_for
from qrbench.solvers.loads import NOT_REPORTED
from qrbench.solvers.signal import relative_errors

# observed stable: ran to the end without growing past this multiple of the reference's peak
GROWTH = 1.5
# no error below this multiple of the reference's estimated error is claimed
FLOOR = 10.0


# the loads the bench judges beside the tip (``solvers.loads.COLUMNS``), each by its own
# error columns: err_<name> (max over ``BenchCase.load_times`` of the difference from the
# reference's, over the reference's largest magnitude) and err_claim_<name>
JUDGED_LOADS = ("M_J", "M_max", "R_J")
# the quantity a time-to-accuracy table is drawn for (``--metric``): its row's claim column
METRICS = {"tip": "err_claim", "moment": "err_claim_M_J", "joint_force": "err_claim_R_J"}


def judged_loads(loads) -> dict[str, np.ndarray]:
    """The judged loads of a ``solvers.loads.Loads`` (none: empty arrays) with their times,
    as a history stores them."""
    if loads is None:
        return {"load_t": np.zeros(0), **{name: np.zeros(0) for name in JUDGED_LOADS}}
    return {"load_t": loads.t, **{name: getattr(loads, name) for name in JUDGED_LOADS}}


def _reference_level(case: BenchCase, run: Run) -> tuple[np.ndarray, np.ndarray, dict]:
    solver = solver_for(run.solver, run.options, builtin=True)  # never a plug-in's namesake
    sol = solver.solve(case.mech, run.grid, run.dt, case.t_end, sample_dt=case.sample_dt,
                       loads=case.load_times)  # fmt: skip
    return sol.t, sol.v_tip, judged_loads(sol.loads)


_REFERENCES: dict[str, dict] = {}


def reference(case: BenchCase, out: Path, fresh_after: float = 0.0, pool=None) -> dict:
    """The case's reference history and its estimated error, cached under ``out/cache``."""
    path = reference_path(case, out)
    cached = _REFERENCES.get(str(path))
    if cached is not None and cached["made"] >= fresh_after:
        return cached
    data = store.load_npz(path)
    if data is None or float(data["made"]) < fresh_after:
        if pool is None:
            levels = [_reference_level(case, r) for r in case.reference]
        else:
            levels = list(pool.map(_reference_level, [case] * 2, case.reference))
        (tc, vc, lc), (t, v, loads) = levels
        err = relative_errors(tc, vc, t, v)[0]
        data = {"t": t, "v": v, "err": np.float64(err), "made": np.float64(time.time()),
                **loads, **{f"err_{name}": np.float64(_load_error(lc, loads, name))
                            for name in JUDGED_LOADS}}  # fmt: skip
        store.save_npz(path, **data)
    ref = {"t": data["t"], "v": data["v"], "err": float(data["err"]), "made": float(data["made"]),
           "error_key": error_key(case), "peak": float(np.max(np.abs(data["v"]))),
           "load_t": data["load_t"], **{name: data[name] for name in JUDGED_LOADS},
           **{f"err_{name}": float(data[f"err_{name}"]) for name in JUDGED_LOADS}}  # fmt: skip
    _REFERENCES[str(path)] = ref
    return ref


def _load_error(loads: dict, ref: dict, name: str) -> float:
    """The largest difference of the load ``name`` from the reference's at the case's load
    times, over the reference's largest magnitude; NaN unless both have it at every one of
    them (a method that reports no loads, or a run whose loads are not finite throughout)."""
    t, ref_t = np.asarray(loads["load_t"]), np.asarray(ref["load_t"])
    scale = float(np.max(np.abs(ref[name]))) if ref_t.size else 0.0
    # the times are the same sample times, each as steps x dt of its own run's step
    if t.shape != ref_t.shape or not t.size or scale == 0.0 or \
            not np.allclose(t, ref_t, rtol=0.0, atol=1e-9 * ref_t[-1]):
        return math.nan
    return float(np.max(np.abs(np.asarray(loads[name]) - np.asarray(ref[name]))) / scale)


# ---- one run ----------------------------------------------------------------------------
def judge(t: np.ndarray, v: np.ndarray, completed: bool, ref: dict,
          loads: dict | None = None) -> dict:  # fmt: skip
    """Errors and observed stability of a history against the reference; where the bench
    judges the loads, the errors of its ``loads`` (``judged_loads``: empty where the method
    reports none) beside the tip's."""
    err_max = err_rms = math.nan
    if completed and t.size:
        err_max, err_rms = relative_errors(t, v, ref["t"], ref["v"])
    peak = float(np.max(np.abs(v))) if v.size else 0.0
    row = {"err_max_rel": err_max, "err_rms_rel": err_rms, "ref_err": ref["err"],
           "err_claim": max(err_max, FLOOR * ref["err"]) if completed else math.nan,
           "observed_stable": bool(completed and peak <= GROWTH * ref["peak"]),
           "max_abs_v_tip": peak, "error_key": ref["error_key"]}  # fmt: skip
    if loads is None:
        return row
    row["loads"] = "reported" if np.size(loads["load_t"]) else NOT_REPORTED
    for name in JUDGED_LOADS:
        err = _load_error(loads, ref, name) if completed else math.nan
        row[f"err_{name}"], row[f"ref_err_{name}"] = err, ref[f"err_{name}"]
        row[f"err_claim_{name}"] = max(err, FLOOR * ref[f"err_{name}"])  # NaN stays NaN
    return row
