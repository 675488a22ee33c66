"""What vulture (``make lint``) cannot see used, each with why: the entry points and hooks
other code calls by name, the public API, and the library's closed forms and stencils that
only the tests call. A name missing here and used nowhere is dead code: remove it."""
# ruff: noqa
from types import SimpleNamespace

_ = SimpleNamespace()

# solver classes: loaded by name through the qrbench.solvers entry points (pyproject.toml)
_.FixedGrid, _.VariableGrid4, _.ModalGalerkin, _.ExudynANCF, _.ScipyMOL
# the package's lazy attributes (PEP 562): Python calls them
_.__getattr__, _.__dir__
# hooks called by other libraries: Dask's worker plugin (setup(worker)), a signal handler's
# arguments, a file-like object's writelines, numpy's flags, Exudyn's simulation settings
_.worker, _.signum, _.writelines, _.writeable
_.endTime, _.numberOfSteps, _.verboseMode, _.relativeTolerance, _.writePeriod
_.computationTime, _.statistics
# held for its effect: a worker's core lock lives as long as the worker
_._fd
# the public API (qrbench.api.Result) and what the README's plug-in imports
_.to_pandas, _.quasi_static
# the advice's timing, read by tests/test_advise.py
_.estimate_s
# closed forms and operators the tests check the solvers against
_.frozen_operator, _.operator_frequencies, _.rotation, _.D1C, _.D2C
# a cache key: the file's modification time keys its parsed tree
_.mtime_ns
