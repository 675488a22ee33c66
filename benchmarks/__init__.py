"""qrbench: the flexible quick-return mechanism, four numerical methods and a fair benchmark.

The Python API (``qrbench.api``): ``load_case``, ``available_solvers``, ``plan``, ``run``
and its ``Result``, ``bench``, ``advise``;
the solver interface for plug-ins: ``Solver``, ``Verdict``, ``Raw``; the model:
``Mechanism``. The library itself is ``qrbench.solvers`` (the folder solvers/); the registry, the
harness, the CLI and the report sit on top (``qrbench.registry``, ``qrbench.runner``,
``qrbench.cli``, ``qrbench.reports``). The model and every
equation the code implements are in docs/MODEL.md of the repository.
"""

from importlib.metadata import PackageNotFoundError, version

# absolute imports: pytest imports this file as "benchmarks" when it collects the speed
# suites in benchmarks/suites/, and these must resolve to the installed qrbench all the same
from qrbench.api import Result, advise, bench, load_case, plan, run
from qrbench.registry import available_solvers
from qrbench.solvers.base import Raw, Solution, Solver, SolverError, Verdict
from qrbench.solvers.mechanism import Mechanism, MechanismError

try:
    __version__ = version("qrbench")
except PackageNotFoundError:  # a source tree that is not installed
    __version__ = "unknown"

__all__ = ["Mechanism", "MechanismError", "Raw", "Result", "Solution", "Solver", "SolverError",
           "Verdict", "__version__", "advise", "available_solvers", "bench", "load_case",
           "plan", "run"]  # fmt: skip
