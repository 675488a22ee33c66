"""What a benchmark result is a result *of*: digests of the case's values, of the solver's
code, of the measuring environment, and the commit and machine a row was measured on.

A stored row, reference, history or study is reused only while every digest in its key
still matches; anything else is recomputed. The solver's code identity is, for a solver
shipped with this project (the built-ins and the peer), a digest of the project's source it
runs: its module and every project module it imports, transitively, found by reading the
imports (no import side effects); for a plug-in, its distribution's name and version and a
digest of its module file (with the project modules it imports, since the shared driver
runs too), plus the versions of any distributions it lists in ``depends_on``.
"""

from __future__ import annotations

import ast
import hashlib
import importlib.util
import inspect
import json
import os
import platform
import subprocess
from dataclasses import asdict
from functools import cache
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from .core import base
from .core.mechanism import Mechanism

PROJECT_PACKAGES = ("qrbench",)
SOURCE_DIRS = ("solvers", "benchmarks", "reports", "pyproject.toml")  # in the checkout
ROOT = Path(__file__).resolve().parent.parent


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


def _imports(name: str, path: Path) -> set[str]:
    """Absolute names of the modules ``name`` (at ``path``) imports, as written."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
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


@cache
def source_closure(module: str) -> tuple[tuple[str, str], ...]:
    """(module, sha256 of its source) for ``module`` and every project module it imports."""
    seen: dict[str, str] = {}
    todo = [module]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        path = _module_file(name)
        if path is None:
            continue
        seen[name] = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
        for dep in _imports(name, path):
            if dep.split(".")[0] in PROJECT_PACKAGES and dep not in seen:
                todo.append(dep)
    return tuple(sorted(seen.items()))


def _dist_version(name: str) -> str:
    try:
        return version(name)
    except PackageNotFoundError:
        return "not installed"


def solver_identity(name: str, builtin: bool = False) -> dict:
    """The solver's code identity: its source digest and, for a plug-in, its distribution."""
    ep = base.entry_point(name, builtin)
    cls = base.get(name, builtin)
    dist = getattr(ep, "dist", None)
    dist_name = base.distribution(ep)
    ident = {"solver": name, "class": f"{cls.__module__}.{cls.__qualname__}"}
    if dist_name.lower() != base.BUILT_IN:
        ident["distribution"] = f"{dist_name} {dist.version if dist is not None else '?'}"
        own = Path(inspect.getfile(cls))
        ident["module_file"] = hashlib.sha256(own.read_bytes()).hexdigest()[:16]
    ident["source"] = digest(source_closure(cls.__module__))
    ident["depends_on"] = {d: _dist_version(d) for d in cls.depends_on}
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


def provenance() -> dict:
    """Columns every row carries about where and when it was measured."""
    env = environment()
    return {"commit": commit()["commit"], "dirty": commit()["dirty"],
            "machine": f"{env['cpu']} x{env['cores']}", "python": env["python"],
            "numpy": env["numpy"], "scipy": env["scipy"], "numba": env["numba"],
            "version": _dist_version("qrbench")}  # fmt: skip
