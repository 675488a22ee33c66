"""A run's result is a function of its inputs alone: the same bits in a process that compiled
its loops, in one that loaded them from numba's disk cache, and in one that had loaded other
compiled functions first and ran the solvers in another order (``solvers/jit.py``: numba
compiles a callee again inside each loop that calls it, and the copy a run executes depends
on the process; evaluated without fast-math, every copy rounds alike)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

# each built-in method and time order, and an adaptive integrator at a loose tolerance,
# whose step control turns a difference in the last bit into other steps and another error
RUNS = [("fdm-fixed", {}, "36", 5e-6), ("fdm-variable", {}, "14,14", 5e-6),
        ("fdm-variable-4", {}, "8,8", 1e-5), ("fem", {}, "3,3", 5e-5),
        ("fem", {"time_order": "4"}, "3,3", 5e-5), ("galerkin", {}, "3", 5e-5),
        ("galerkin", {"time_order": "4"}, "3", 5e-5),
        ("scipy-mol", {"method": "DOP853", "rtol": "1e-4"}, "2,2", 5e-4)]  # fmt: skip

# two revolutions of S0 per run, the tip's samples as hex bytes; "other order" first calls a
# compiled function that every method's loops call too, then runs the list backwards
CHILD = """
import json, sys, qrbench
from qrbench.solvers import jit
from qrbench.solvers.kinematics import frame, kin_params
runs = json.loads(sys.argv[1])
mech = qrbench.load_case("S0")
if sys.argv[2] == "other order":
    jit.prepare_cache()
    frame(0.0, kin_params(mech))
    runs = runs[::-1]
tips = {}
for name, opts, grid, dt in runs:
    sol = qrbench.available_solvers()[name](**opts).solve(mech, grid, dt, 2 * mech.period,
                                                          samples=101)
    tips[f"{name} {opts}"] = sol.v_tip.tobytes().hex()
print(json.dumps(tips))
"""


def child(cache, order: str) -> dict:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    done = subprocess.run([sys.executable, "-c", CHILD, json.dumps(RUNS), order], env=env,
                          capture_output=True, text=True, timeout=600)  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout)


def test_a_run_gives_the_same_bits_compiled_loaded_and_after_other_code(tmp_path):
    cache = tmp_path / "numba"  # empty: the first process compiles every loop
    compiled = child(cache, "as listed")
    loaded = child(cache, "as listed")
    other = child(cache, "other order")
    assert len(compiled) == len(RUNS)
    for run, tip in compiled.items():
        assert loaded[run] == tip, f"{run}: loaded from the cache, other bits"
        assert other[run] == tip, f"{run}: after other compiled code, other bits"
