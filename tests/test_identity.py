"""What re-measures a row: the code's syntax, not how it is written down. A docstring or
comment fix changes no key; a changed constant changes exactly the keys of the solvers whose
code holds it; a plug-in's identity covers the helper modules of its package."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

from conftest import package_copy

BUILTINS = ("fdm-fixed", "fdm-variable", "fdm-variable-4", "fem", "galerkin", "scipy-mol")
# every row of a bench is keyed by run_key, which holds code_digest: equal digests, equal
# keys, nothing re-measured; one run per solver shows it for the keys themselves
KEYS = textwrap.dedent("""
    import json, sys
    from qrbench.records.identity import code_digest, run_key
    from qrbench.harness.matrix import Run, bench_case
    from qrbench.timing.protocol import Conditions
    case, handed = bench_case("S0"), Conditions()
    grids = {"fdm-fixed": "36", "fdm-variable": "14,14", "fdm-variable-4": "8,8", "fem": "3,3",
             "galerkin": "4", "scipy-mol": "3,3"}
    names = sys.argv[1:]
    print(json.dumps({n: [code_digest(n), run_key(case, Run("S0", n, grids.get(n, "2"), 5e-5),
                                                   handed.key(n))] for n in names}))
""")


def _keys(path: Path, names) -> dict:
    env = {**os.environ, "PYTHONPATH": str(path)}
    done = subprocess.run([sys.executable, "-c", KEYS, *names], env=env, capture_output=True,
                          text=True, timeout=300, check=True)  # fmt: skip
    return json.loads(done.stdout)


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, old
    path.write_text(text.replace(old, new, 1))


PLUGIN_INIT = '"""A plug-in package."""\n'
PLUGIN_PARAMS = '"""Its constants."""\n\nGAIN = 1.0\n'
PLUGIN_SOLVER = '''
import math

import numpy as np

from qrbench import Raw, Solver, Verdict
from .params import GAIN


class Crude(Solver):
    name = "crude"
    grid_fields = ("points",)
    grid_help = "'points' (unused)"
    min_grid = (1,)

    def stability(self, mech, grid, dt):
        return Verdict(stable=True, dt_max=math.inf)

    def integrate(self, mech, grid, dt, n_steps, sample_steps, snap_steps, v_bound):
        return Raw(GAIN * np.zeros(sample_steps.size), n_steps)
'''


def _plugin(path: Path) -> Path:
    """A plug-in package ``crude_qr`` whose solver imports its constants from a helper."""
    pkg = path / "crude_qr"
    pkg.mkdir()
    (pkg / "__init__.py").write_text(PLUGIN_INIT)
    (pkg / "params.py").write_text(PLUGIN_PARAMS)
    (pkg / "solver.py").write_text(PLUGIN_SOLVER)
    info = path / "crude_qr-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: crude-qr\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[qrbench.solvers]\ncrude = crude_qr.solver:Crude\n")
    return pkg


def test_docstrings_change_no_key_and_a_constant_exactly_its_solvers_plugin_helpers_too(
        tmp_path):  # fmt: skip
    """Built-ins (a copy of the project's source) and a plug-in package side by side: a
    docstring and comment pass over a solver, the shared base and the plug-in's helper
    module changes no key; a constant changed in fdm-fixed's module and in the plug-in's
    helper changes exactly those two solvers' keys."""
    tree = package_copy(tmp_path)
    pkg = _plugin(tree)
    names = (*BUILTINS, "crude")
    before = _keys(tree, names)
    fixed = tree / "qrbench" / "solvers" / "fd" / "fixed.py"
    _edit(fixed, '"""', '"""A docstring fixed, and\n')  # the module's docstring
    _edit(fixed, "BAND = 0.025", "# a comment, and a blank line\n\nBAND = 0.025")
    _edit(tree / "qrbench" / "solvers" / "base.py", "    def solve(",
          "    # the driver, documented anew\n    def solve(")
    _edit(pkg / "params.py", '"""Its constants."""', '"""Its constants, documented."""')
    assert _keys(tree, names) == before
    _edit(fixed, "BAND = 0.025", "BAND = 0.026")
    _edit(pkg / "params.py", "GAIN = 1.0", "GAIN = 2.0")
    after = _keys(tree, names)
    changed = {n for n in names if after[n] != before[n]}
    assert changed == {"fdm-fixed", "crude"}, changed
    assert all(a != b for a, b in zip(after["fdm-fixed"], before["fdm-fixed"], strict=True))


def test_the_measuring_code_is_in_every_key_by_its_syntax(tmp_path):
    """The timing protocol's digest was a hand-kept list of names that missed
    calibration.warm, runs.failure_reason and the per-run limit: edits there re-measured
    nothing. It is the syntax of the measuring code and what it imports, as a solver's: a
    docstring there changes no key, each of those edits changes every key."""
    tree = package_copy(tmp_path)
    names = ("galerkin",)
    before = _keys(tree, names)
    pkg = tree / "qrbench"
    _edit(pkg / "harness" / "runs.py", "def failure_reason(exc: Exception) -> str:\n    \"\"\"",
          "def failure_reason(exc: Exception) -> str:\n    \"\"\"Documented anew. ")
    assert _keys(tree, names) == before
    for module, old, new in [
        ("timing/calibration.py", "def warm() -> None:\n", "def warm() -> None:\n    pass\n"),
        ("harness/runs.py", 'f"{type(exc).__name__}: {exc}"',
         'f"{type(exc).__name__} - {exc}"'),
        ("timing/protocol.py", "POLL_S = 0.05", "POLL_S = 0.1"),  # the per-run limit
    ]:
        _edit(pkg / module, old, new)
        after = _keys(tree, names)
        assert all(after[n][1] != before[n][1] for n in names), module
        before = after
