"""A case's converged reference (the built-in FEM's history at the case's two reference
settings, cached under ``out/cache`` by ``identity.reference_key``) and the judging of a
run's history against it: errors, the error claimed, observed stability."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from qrbench.harness.matrix import BenchCase, Run
from qrbench.records import store
from qrbench.records.identity import error_key, reference_path
from qrbench.registry import solver_for
from qrbench.solvers.signal import relative_errors

# observed stable: ran to the end without growing past this multiple of the reference's peak
GROWTH = 1.5
# no error below this multiple of the reference's estimated error is claimed
FLOOR = 10.0


def _reference_level(case: BenchCase, run: Run) -> tuple[np.ndarray, np.ndarray]:
    solver = solver_for(run.solver, run.options, builtin=True)  # never a plug-in's namesake
    sol = solver.solve(case.mech, run.grid, run.dt, case.t_end, sample_dt=case.sample_dt)
    return sol.t, sol.v_tip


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
        (tc, vc), (t, v) = levels
        err = relative_errors(tc, vc, t, v)[0]
        data = {"t": t, "v": v, "err": np.float64(err), "made": np.float64(time.time())}
        store.save_npz(path, **data)
    ref = {"t": data["t"], "v": data["v"], "err": float(data["err"]), "made": float(data["made"]),
           "error_key": error_key(case), "peak": float(np.max(np.abs(data["v"])))}  # fmt: skip
    _REFERENCES[str(path)] = ref
    return ref


# ---- one run ----------------------------------------------------------------------------
def judge(t: np.ndarray, v: np.ndarray, completed: bool, ref: dict) -> dict:
    """Errors and observed stability of a history against the reference."""
    err_max = err_rms = math.nan
    if completed and t.size:
        err_max, err_rms = relative_errors(t, v, ref["t"], ref["v"])
    peak = float(np.max(np.abs(v))) if v.size else 0.0
    return {"err_max_rel": err_max, "err_rms_rel": err_rms, "ref_err": ref["err"],
            "err_claim": max(err_max, FLOOR * ref["err"]) if completed else math.nan,
            "observed_stable": bool(completed and peak <= GROWTH * ref["peak"]),
            "max_abs_v_tip": peak, "error_key": ref["error_key"]}  # fmt: skip
