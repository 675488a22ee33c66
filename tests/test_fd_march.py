"""The finite-difference grids' shared time loop (``solvers.fd.march``): each scheme's copy
of the loop is filed in numba's disk cache under its own name, so a new process loads it
instead of compiling it, and loads each scheme's own machine code; a plug-in's step runs in
a copy compiled in the process, which its edits cannot leave stale."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np

from qrbench.cases import case_path
from qrbench.solvers.fd import fixed as fdm_fixed
from qrbench.solvers.fd import march as fd_march

# each (step, snapshot) pair a grid hands to the loop: the fixed and the variable grid,
# undamped and damped, and the fourth-order variable grid
RUNS = [("fdm-fixed", "S0", "36"), ("fdm-fixed", "study/crank_damped", "36"),
        ("fdm-variable", "S0", "14,14"), ("fdm-variable", "study/crank_damped", "14,14"),
        ("fdm-variable-4", "S0", "8,8")]  # fmt: skip

# one revolution of each run at half its stable step; the loops it compiled or loaded, with
# numba's count of loads from the disk cache and of compilations
CHILD = """
import json, sys
from qrbench import load_case, registry
from qrbench.solvers.fd import march as fd_march
loops, compile_loop = {}, fd_march.march_of
def recorded(step, snapshot):
    loop = compile_loop(step, snapshot)
    loops[loop.py_func.__name__] = loop
    return loop
fd_march.march_of = recorded
tips = []
for name, case, grid in json.loads(sys.argv[1]):
    mech, solver = load_case(case), registry.get(name)()
    dt = 0.5 * solver.stability(mech, solver.parse_grid(grid), 1e-4).dt_max
    sol = solver.solve(mech, grid, dt, mech.period)
    tips.append(sol.v_tip.tolist() if sol.completed else None)
print(json.dumps({"tips": tips, "loops": {n: [sum(f.stats.cache_hits.values()),
                  sum(f.stats.cache_misses.values())] for n, f in loops.items()}}))
"""


def child() -> dict:
    runs = [(name, str(case_path(case)), grid) for name, case, grid in RUNS]
    done = subprocess.run([sys.executable, "-c", CHILD, json.dumps(runs)], capture_output=True,
                          text=True, timeout=600)  # fmt: skip
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def test_each_scheme_loads_its_own_loop_from_the_cache_in_a_new_process():
    first = child()  # compiles what the cache lacks
    again = child()
    assert len(again["loops"]) == len(RUNS), again["loops"]
    assert all(hits >= 1 and misses == 0 for hits, misses in again["loops"].values()), again
    for (name, case, _), a, b in zip(RUNS, first["tips"], again["tips"], strict=True):
        assert a is not None and b is not None, (name, case)
        # the same bits whether the loop was compiled or loaded (no fast-math); a wrong
        # pair's machine code is off by far more, or dies
        np.testing.assert_array_equal(np.array(b), np.array(a), err_msg=f"{name} on {case}")


@numba.njit
def constant_rate_step(v, vp, vn, ipar, kin, k, frame_j, frame_j1):
    """A plug-in's one-step scheme: every node rises at 1 m/s."""
    for q in range(v.size):
        vn[q] = v[q] + k


@numba.njit
def no_snapshot(v, x1, ipar, kin, x_row, v_row):
    pass


def test_a_plugins_step_runs_in_a_loop_compiled_in_the_process(S0):
    dt, n_steps = 1e-4, 50
    raw = fd_march.run_march(constant_rate_step, no_snapshot, 3, 2, 3, np.zeros(1, np.int64),
                             S0, dt, n_steps, np.arange(0, n_steps + 1, 10),
                             np.zeros(0, np.int64), 1.0, three_level=False)  # fmt: skip
    np.testing.assert_allclose(raw.v_tip, dt * np.arange(0, n_steps + 1, 10), rtol=1e-12)
    # a plug-in's loop is compiled in the process and filed nowhere (its step may change with
    # no trace in this package's sources, and a filed loop would then run stale); the
    # package's own pairs are filed in a cache folder, where nothing of the plug-in's lies
    plugin = fd_march.march_of(constant_rate_step, no_snapshot)
    ours = fd_march.march_of(fdm_fixed.step, fdm_fixed.snapshot)
    assert plugin.stats.cache_path is None
    folder = Path(ours.stats.cache_path)
    assert folder.is_dir() and not list(folder.glob(f"*{plugin.py_func.__name__}*"))
