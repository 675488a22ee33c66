"""The same results on another processor: every compiled loop built for numba's generic
x86-64 target (no AVX, no fused multiply-add) gives the tip history of this machine's
build to far below any tolerance the other tests assert. The loops are compiled with the
fast-math subset of ``solvers/jit.py`` (contraction into FMA and reassociation), which is
where processors may differ (README, "Results on any processor")."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np

import qrbench

RUNS = (("fdm-fixed", "36", 5e-6), ("fdm-variable", "14,14", 5e-6), ("fem", "3,3", 5e-5),
        ("galerkin", "4", 5e-5))  # fmt: skip
AGREE = 1e-9  # relative to the peak; the tightest error a solver test asserts is 3e-8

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
        diff = np.abs(generic[name] - here.v_tip).max() / np.abs(here.v_tip).max()
        print(f"{name}: generic target against this machine's {diff:.1e}")
        assert diff < AGREE, name
