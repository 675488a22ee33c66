"""The layout as tools see it: the import layers of pyproject.toml hold (and an upward import
breaks them), and go-to-definition follows qrbench's imports into the working tree."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import package_copy

ROOT = Path(__file__).resolve().parent.parent
LINT = Path(sys.executable).with_name("lint-imports")


def _lint(path: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(path)}
    return subprocess.run([str(LINT), "--config", str(ROOT / "pyproject.toml"), "--no-cache"],
                          cwd=path, env=env, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("upward", [None, "import qrbench.timing.protocol",
                                    "from qrbench import registry"])
def test_the_library_imports_nothing_above_it(tmp_path, upward):
    tree = package_copy(tmp_path)
    if upward:
        base = tree / "qrbench" / "solvers" / "base.py"
        base.write_text(base.read_text() + f"\n{upward}  # noqa\n")
    done = _lint(tree)
    if upward is None:
        assert done.returncode == 0, done.stdout
        assert "6 kept, 0 broken" in done.stdout
    else:
        assert done.returncode == 1, done.stdout
        assert "qrbench.solvers is not allowed to import qrbench." in done.stdout


@pytest.mark.parametrize(("module", "line", "broken"), [
    ("registry.py", "from qrbench.peers import scipy_mol", "qrbench.registry"),
    ("reports/texts.py", "from qrbench.checks import gate", "qrbench.reports.texts"),
    ("studies/sweep.py", "from qrbench.harness import runs", "qrbench.studies.sweep"),
    ("harness/search.py", "from qrbench.timing import protocol", "qrbench.harness.search"),
    ("solvers/fem/moving_node.py", "from qrbench.solvers.galerkin import modal",
     "qrbench.solvers.fem.moving_node"),
    ("solvers/fd/fixed.py", "from qrbench.solvers.fd import variable", "qrbench.solvers.fd.fixed"),
])  # fmt: skip
def test_siblings_that_must_not_know_each_other_do_not(tmp_path, module, line, broken):
    """Siblings of a layer are independent, and so are the method families and the two
    finite-difference grids; the search and the studies are forbidden what they must not
    know. The first three imports broke no contract while siblings were split by ':'."""
    tree = package_copy(tmp_path)
    path = tree / "qrbench" / module
    path.write_text(path.read_text() + f"\n{line}  # noqa\n")
    done = _lint(tree)
    assert done.returncode == 1, done.stdout
    assert "BROKEN" in done.stdout and f"{broken} ->" in done.stdout, done.stdout


def test_a_new_module_needs_a_layer(tmp_path):
    tree = package_copy(tmp_path)
    (tree / "qrbench" / "stray.py").write_text("X = 1\n")
    done = _lint(tree)
    assert done.returncode != 0 and "stray" in done.stdout + done.stderr


def test_go_to_definition_reaches_the_working_tree():
    import jedi

    code = ("from qrbench.solvers.fem.moving_node import MovingNodeFEM\n"
            "from qrbench.registry import solver_for\n"
            "MovingNodeFEM\nsolver_for\n")  # fmt: skip
    script = jedi.Script(code, path=ROOT / "tests" / "probe.py",
                         project=jedi.Project(ROOT))  # fmt: skip
    fem = script.goto(3, 0, follow_imports=True)
    assert [d.name for d in fem] == ["MovingNodeFEM"]
    assert Path(fem[0].module_path).resolve() == ROOT / "solvers" / "fem" / "moving_node.py"
    # a cross-folder import of benchmarks/ (the registry imports the library's base)
    reg = script.goto(4, 0, follow_imports=True)
    assert Path(reg[0].module_path).resolve() == ROOT / "benchmarks" / "registry.py"
    registry = jedi.Script(path=ROOT / "benchmarks" / "registry.py", project=jedi.Project(ROOT))
    line = next(i for i, t in enumerate((ROOT / "benchmarks" / "registry.py").read_text()
                                        .splitlines(), 1) if t.startswith("from qrbench.solvers"))
    solver = registry.goto(line, len("from qrbench.solvers.base import "), follow_imports=True)
    assert Path(solver[0].module_path).resolve() == ROOT / "solvers" / "base.py"


def test_no_module_is_over_350_lines():
    """A module holds one idea: past 350 lines it holds two (the report's builder reached 364
    with its HTML helpers in it; they are ``reports/html.py`` now)."""
    modules = [p for d in ("solvers", "benchmarks", "reports") for p in (ROOT / d).rglob("*.py")
               if "out" not in p.relative_to(ROOT).parts]  # fmt: skip
    long = {str(p.relative_to(ROOT)): n for p in modules
            if (n := len(p.read_text().splitlines())) > 350}  # fmt: skip
    assert modules and not long, long
