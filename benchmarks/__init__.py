"""qrbench: the flexible quick-return mechanism, four numerical methods and a fair benchmark.

The Python API (``qrbench.api``): ``load_case``, ``available_solvers``, ``plan``, ``run``
and its ``Result``, ``bench``, ``advise``;
the solver interface for plug-ins: ``Solver``, ``Verdict``, ``Raw`` and the optional
``Hints`` (its contract: ``qrbench.solvers.base``); the model:
``Mechanism``. The library itself is ``qrbench.solvers`` (the folder solvers/); the registry, the
harness, the CLI and the report sit on top (``qrbench.registry``, ``qrbench.harness.runner``,
``qrbench.cli.main``, ``qrbench.reports``). The model and every
equation the code implements are in docs/MODEL.md of the repository.
"""

import importlib
from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("qrbench")
except PackageNotFoundError:  # a source tree that is not installed
    __version__ = "unknown"

# each name of the API and the module it comes from, loaded on first use: importing qrbench
# (or qrbench.cli.main, for the command) loads no numpy, numba or scipy, so that a Ctrl-C while
# they load meets the command's own handling, not a traceback. Absolute module names:
# pytest imports this file as "benchmarks" when it collects the speed suites in
# benchmarks/suites/, and these must resolve to the installed qrbench all the same.
_FROM = {
    "Result": "qrbench.api", "advise": "qrbench.api", "bench": "qrbench.api",
    "load_case": "qrbench.api", "plan": "qrbench.api", "run": "qrbench.api",
    "available_solvers": "qrbench.registry",
    "Raw": "qrbench.solvers.base", "Solution": "qrbench.solvers.base",
    "Solver": "qrbench.solvers.base", "SolverError": "qrbench.solvers.base",
    "Verdict": "qrbench.solvers.base", "Hints": "qrbench.solvers.hints",
    "Mechanism": "qrbench.solvers.mechanism", "MechanismError": "qrbench.solvers.mechanism",
}  # fmt: skip

__all__ = ["Hints", "Mechanism", "MechanismError", "Raw", "Result", "Solution", "Solver",
           "SolverError", "Verdict", "__version__", "advise", "available_solvers", "bench",
           "load_case", "plan", "run"]  # fmt: skip


def __getattr__(name: str):
    if name not in _FROM:
        raise AttributeError(f"module 'qrbench' has no attribute {name!r}")
    value = getattr(importlib.import_module(_FROM[name]), name)
    globals()[name] = value  # once loaded, an ordinary attribute
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
