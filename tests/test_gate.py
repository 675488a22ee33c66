"""The timing gate (``make bench-check``) on a loaded machine: an unchanged tree passes and a
tree whose solver does its work twice fails, naming exactly that solver, with two CPU-bound
processes running beside it on this machine's cores. ``QRBENCH_GATE_TRIALS=5`` repeats each
verdict five times and slows each solver in turn (README, "The timing gate")."""

from __future__ import annotations

import importlib
import os
import shutil
import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
TRIALS = int(os.environ.get("QRBENCH_GATE_TRIALS", "1"))
SOLVERS = ("fdm-fixed", "galerkin")  # a compiled time loop and a small Python-driven one


@pytest.fixture
def loaded():
    """Two CPU-bound processes for the duration of the test."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    yield
    for hog in hogs:
        hog.kill()
        hog.wait()


def _copy(dest: Path) -> Path:
    for part in ("pyproject.toml", "README.md", "solvers", "benchmarks", "reports"):
        src = ROOT / part
        if src.is_dir():
            shutil.copytree(src, dest / part, ignore=shutil.ignore_patterns("__pycache__", "out"))
        else:
            shutil.copy(src, dest / part)
    return dest


def _slow_down(tree: Path, solver: str) -> None:
    """Make ``solver`` solve twice per call, in the tree's source of its class."""
    module, cls = entry_points(group="qrbench.solvers")[solver].value.split(":")
    source = Path(importlib.import_module(module).__file__).resolve().relative_to(ROOT)
    with open(tree / source, "a") as f:
        f.write(f"\n\n_solve_once = {cls}.solve\n\n\n"
                "def _solve_twice(self, *args, **kwargs):\n"
                "    _solve_once(self, *args, **kwargs)\n"
                "    return _solve_once(self, *args, **kwargs)\n\n\n"
                f"{cls}.solve = _solve_twice\n")  # fmt: skip


def _gate(*args: str) -> subprocess.CompletedProcess:
    solvers = [a for s in SOLVERS for a in ("--solver", s)]
    return subprocess.run([sys.executable, "-m", "qrbench.check", *solvers, *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=600)  # fmt: skip


@pytest.mark.parametrize("trial", range(TRIALS))
@pytest.mark.parametrize("slowed", SOLVERS if TRIALS > 1 else SOLVERS[:1])
def test_a_2x_slowdown_fails_exactly_its_solver_and_unchanged_ones_pass_under_load(
        tmp_path, loaded, slowed, trial):  # fmt: skip
    """One gate run of a tree with one solver slowed: that solver fails, every other, its
    code unchanged, passes (a gate that flagged everything, or nothing, fails this)."""
    tree = _copy(tmp_path)
    _slow_down(tree, slowed)
    done = _gate("--head", str(tree))
    print(done.stdout, done.stderr)
    assert done.returncode == 1, done.stdout + done.stderr
    flagged = [line.split()[0] for line in done.stdout.splitlines() if "SLOWER" in line]
    assert flagged == [slowed]
    assert done.stdout.count(" ok") == len(SOLVERS) - 1
