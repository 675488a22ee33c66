"""The same results on another processor: every compiled loop built for numba's generic
x86-64 target (no AVX, no fused multiply-add) gives this machine's tip history bit for bit.
Without fast-math (``solvers/jit.py``) a target changes the instructions, not the IEEE
operations or their order; what is left to differ between machines is the math library
(docs/harness/processors.md)."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np

import qrbench

RUNS = (("fdm-fixed", "36", 5e-6), ("fdm-variable", "14,14", 5e-6), ("fem", "3,3", 5e-5),
        ("galerkin", "4", 5e-5))  # fmt: skip

CODE = """
import sys, numpy as np, qrbench
mech = qrbench.load_case("S1")
out = {}
for name, grid, dt in %r:
    sol = qrbench.available_solvers()[name]().solve(mech, grid, dt, 5 * mech.period, samples=2001)
    out[name] = sol.v_tip
np.savez(sys.argv[1], **out)
"""


def test_the_generic_target_gives_this_machines_results(tmp_path):
    env = {**os.environ, "NUMBA_CPU_NAME": "generic", "NUMBA_CACHE_DIR": str(tmp_path / "nc")}
    out = tmp_path / "generic.npz"
    done = subprocess.run([sys.executable, "-c", CODE % (RUNS,), str(out)], env=env,
                          capture_output=True, text=True, timeout=600)  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    generic = np.load(out)
    mech = qrbench.load_case("S1")
    for name, grid, dt in RUNS:
        solver = qrbench.available_solvers()[name]()
        here = solver.solve(mech, grid, dt, 5 * mech.period, samples=2001)
        np.testing.assert_array_equal(generic[name], here.v_tip, err_msg=name)
