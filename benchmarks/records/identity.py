"""What a benchmark result is a result *of*, in one place: the identity keys of rows,
references, errors, sweep and Floquet studies and their points, and the commit and machine
a row was measured on.

A stored row, reference, history or study is reused only while every digest in its key
still matches; anything else is recomputed. Code enters a key as the digest of its syntax
tree with docstrings left out (``ast.dump`` drops comments, blank lines and positions), so a
docstring or comment fix re-measures nothing while a changed constant or statement does.
The solver's code identity is the digest of its module and every module it imports,
transitively, that belongs to this project or to the solver's own top-level package (found
by reading the imports, with no import side effects); for a plug-in also its distribution's
name and version, and the versions of any distributions it lists in ``hints.depends_on``. The
code that measures a row, judges its errors or makes a study row enters its key the same
way (``PROTOCOL``, ``METRIC``, the study keys).
"""

from __future__ import annotations

import ast
import hashlib
import importlib.util
import json
import os
import platform
import subprocess
from dataclasses import asdict
from functools import cache
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import TYPE_CHECKING, cast

from qrbench import registry
from qrbench.solvers.mechanism import Mechanism

if TYPE_CHECKING:
    from qrbench.harness.matrix import BenchCase, Run

PROJECT_PACKAGES = ("qrbench",)
SOURCE_DIRS = ("solvers", "benchmarks", "reports", "pyproject.toml")  # in the checkout
ROOT = Path(__file__).resolve().parents[2]


def digest(*parts) -> str:
    """A short stable digest of JSON-serialisable parts."""
    text = json.dumps(parts, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def case_digest(mech: Mechanism) -> str:
    """The resolved mechanism values (not the case's name or file path)."""
    values = {k: (repr(v) if isinstance(v, float) else v) for k, v in asdict(mech).items()}
    values.pop("name")
    return digest(values)


def _module_file(name: str) -> Path | None:
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.origin or not spec.origin.endswith(".py"):
        return None
    return Path(spec.origin)


def _without_docstrings(tree: ast.AST) -> ast.AST:
    """``tree`` with the docstring of the module, every class and every function removed."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if (body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant)
                    and isinstance(body[0].value.value, str)):  # fmt: skip
                node.body = body[1:] or [ast.Pass()]
    return tree


@cache
def _tree(path: Path, mtime_ns: int) -> ast.Module:
    return cast(ast.Module, _without_docstrings(ast.parse(path.read_text(), str(path))))


def _parsed(path: Path) -> ast.Module:
    """The module's syntax tree without docstrings, parsed once per version of the file."""
    return _tree(path, path.stat().st_mtime_ns)


def syntax_digest(node: ast.AST) -> str:
    """The digest of a syntax tree from ``_parsed`` (no docstrings; comments and layout
    are not in a tree): what the code does, not how it is written down."""
    text = ast.dump(node)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _imports(name: str, tree: ast.Module, is_package: bool) -> set[str]:
    """Absolute names of the modules ``name`` imports, as written."""
    package = name if is_package else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                stem = ".".join(parts[: len(parts) - node.level + 1])
                mod = f"{stem}.{node.module}" if node.module else stem
            else:
                mod = node.module or ""
            out.add(mod)
            out.update(f"{mod}.{alias.name}" for alias in node.names)  # submodules
    return out


def source_closure(module: str, roots: tuple[str, ...] = PROJECT_PACKAGES
                   ) -> tuple[tuple[str, str], ...]:  # fmt: skip
    """(module, syntax digest) for ``module`` and every module it imports, transitively,
    under the top-level packages ``roots``."""
    seen: dict[str, str] = {}
    todo = [module]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        path = _module_file(name)
        if path is None:
            continue
        tree = _parsed(path)
        seen[name] = syntax_digest(tree)
        for dep in _imports(name, tree, path.name == "__init__.py"):
            if dep.split(".")[0] in roots and dep not in seen:
                todo.append(dep)
    return tuple(sorted(seen.items()))


def _dist_version(name: str) -> str:
    try:
        return version(name)
    except PackageNotFoundError:
        return "not installed"


def solver_identity(name: str, builtin: bool = False) -> dict:
    """The solver's code identity: its source digest and, for a plug-in, its distribution."""
    ep = registry.entry_point(name, builtin)
    cls = registry.get(name, builtin)
    dist = getattr(ep, "dist", None)
    dist_name = registry.distribution(ep)
    ident: dict[str, object] = {"solver": name, "class": f"{cls.__module__}.{cls.__qualname__}"}
    if dist_name.lower() != registry.BUILT_IN:
        ident["distribution"] = f"{dist_name} {dist.version if dist is not None else '?'}"
    own_package = cls.__module__.split(".")[0]
    ident["source"] = digest(source_closure(cls.__module__, (*PROJECT_PACKAGES, own_package)))
    ident["depends_on"] = {d: _dist_version(d) for d in cls.hints.depends_on}
    return ident


@cache
def code_digest(name: str, builtin: bool = False) -> str:
    """The solver's code identity as a digest (read once per process: a bench, a worker)."""
    return digest(solver_identity(name, builtin))


@cache
def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


@cache
def environment() -> dict:
    """What a timing depends on besides the code: machine and library versions."""
    import numba
    import numpy
    import scipy

    return {"cpu": cpu_model(), "cores": os.cpu_count(), "python": platform.python_version(),
            "numpy": numpy.__version__, "scipy": scipy.__version__,
            "numba": numba.__version__}  # fmt: skip


def env_digest() -> str:
    return digest(environment())


def git(*args: str) -> str | None:
    try:
        done = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True,
                              timeout=10, check=True)  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip()


@cache
def commit() -> dict:
    """The checkout's commit and whether its project source differs from it."""
    head = git("rev-parse", "HEAD")
    if head is None:
        return {"commit": "unknown", "dirty": False, "label": "unknown"}
    paths = ("--", *SOURCE_DIRS)
    dirty = bool(git("status", "--porcelain", "--untracked-files=no", *paths))
    # two different sets of uncommitted changes are two labels, so neither replaces the other
    label = head[:10] + (f"+dirty.{digest(git('diff', 'HEAD', *paths))[:6]}" if dirty else "")
    return {"commit": head, "dirty": dirty, "label": label}


def machine() -> str:
    """What a row's time was measured on: the CPU model and core count (and an emulated
    slowdown, QRBENCH_MACHINE_SLOWDOWN, which makes this another machine)."""
    from qrbench.timing.calibration import machine_slowdown

    env, slow = environment(), machine_slowdown()
    return f"{env['cpu']} x{env['cores']}" + (f" slowed x{slow}" if slow > 1 else "")


def provenance() -> dict:
    """Columns every row carries about where and when it was measured."""
    env = environment()
    return {"commit": commit()["commit"], "dirty": commit()["dirty"],
            "machine": machine(), "python": env["python"],
            "numpy": env["numpy"], "scipy": env["scipy"], "numba": env["numba"],
            "version": _dist_version("qrbench")}  # fmt: skip


# ---- the keys -------------------------------------------------------------------------
# what a row's measurement depends on besides the run: the code that measures and records it
# (``runs`` and every module of this project it imports: the timing protocol, the
# calibration, the per-run limit, the failure reasons, the store), by its syntax, as a
# solver's code is (``source_closure``): no hand-kept list of what matters
PROTOCOL = digest(source_closure("qrbench.harness.runs"))
# what a row's errors depend on besides the reference: the code that judges them
METRIC = digest(source_closure("qrbench.harness.references"))


def run_identity(case: BenchCase, run: Run) -> dict:
    """What determines a run's solution: the case's values, the solver, its code, grid,
    step and options, the length and sampling, whether its loads are judged, the machine's
    libraries, the protocol."""
    solver = registry.solver_for(run.solver, run.options)
    return {"case": case.digest, "solver": run.solver, "code": code_digest(run.solver),
            "grid": solver.grid_str(solver.parse_grid(run.grid)), "dt": f"{run.dt:.12g}",
            "options": registry.normal_options(solver.opts), "revolutions": case.revolutions,
            "sample_dt": case.sample_dt, "loads": case.judges_loads, "env": env_digest(),
            "protocol": PROTOCOL}


def run_key(case: BenchCase, run: Run, conditions: dict) -> str:
    """The identity digest of a run's row: everything that determines it, the run's
    identity and the ``conditions`` it is measured under (``timing.Conditions.key``: the
    run limit and an injected slowdown)."""
    return digest({**run_identity(case, run), "conditions": conditions})


def reference_key(case: BenchCase) -> str:
    """The identity of a case's reference: its values, the built-in FEM's code, the
    reference settings, sampling and length, the loads' times, the machine's libraries, and
    the code that makes it (``METRIC``'s: the reference is made where it is judged)."""
    return digest(case.digest, code_digest("fem", builtin=True),
                  [r.setting for r in case.reference], case.sample_dt, case.revolutions,
                  case.load_times.tolist(), env_digest(), METRIC)  # fmt: skip


def error_key(case: BenchCase) -> str:
    """What a row's errors depend on: the reference and the error metric (which
    ``reference_key`` holds)."""
    return reference_key(case)


def reference_path(case: BenchCase, out: Path) -> Path:
    """Where the case's reference is cached in the bench folder ``out``."""
    return out / "cache" / f"reference_{case.label}_{reference_key(case)}.npz"


def study_identity(mech: Mechanism, solver: str, grid: str, swept: list[str],
                   **settings) -> dict:  # fmt: skip
    """A sweep's or Floquet study's identity, in every row: the case's values, the solver
    and its code, the grid, the swept fields and the study's own ``settings``."""
    return {"case_digest": case_digest(mech), "solver": solver,
            "code_digest": code_digest(solver), "grid": grid,
            "swept": ",".join(sorted(swept)), **settings}  # fmt: skip


def point_key(point: dict[str, float]) -> str:
    """A point's identity: its values exactly (JSON writes a float's shortest repr, which
    reads back to the same float), so points 1e-13 apart are two points."""
    return json.dumps(dict(sorted(point.items())))


def floquet_study_key(mech: Mechanism, solver: str, grid: str, params: list[str]) -> str:
    """A report's Floquet study file: the case's values, the solver's code, grid, the
    parameters, and the study code (``qrbench.studies.floquet`` and what it imports)."""
    return digest(case_digest(mech), code_digest(solver), grid, *params,
                  source_closure("qrbench.studies.floquet"))  # fmt: skip


def estimate_key(case: BenchCase, run: Run) -> str:
    """A row of the error-estimate study: the run's identity, the code that makes the row
    (``qrbench.studies.estimates`` and what it imports, the estimate's own code among it), and what
    the run's true error depends on (the reference and the metric)."""
    return digest(run_identity(case, run), source_closure("qrbench.studies.estimates"),
                  error_key(case))
