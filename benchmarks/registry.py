"""The solver registry: solvers found by name through the ``qrbench.solvers`` entry-point
group (so a package outside this repository adds one by declaring an entry point), and one
instance per process and settings for the harness, its workers and sweeps."""

from __future__ import annotations

import warnings
from importlib.metadata import PackageNotFoundError, entry_points, version

from qrbench.solvers.base import Solver, SolverError

ENTRY_POINT_GROUP = "qrbench.solvers"
BUILT_IN = "qrbench"  # the distribution whose solvers are the built-ins


def distribution(ep) -> str:
    """The name of the distribution that registers an entry point."""
    dist = getattr(ep, "dist", None)
    return dist.metadata["Name"] if dist is not None else "an unknown distribution"


def available() -> dict[str, list]:
    """Registered solver names -> their entry points (loaded lazily by ``get``): one each,
    or more where distributions claim a name alike, which ``get`` refuses."""
    by_name: dict[str, list] = {}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        by_name.setdefault(ep.name, []).append(ep)
    return by_name


def entry_point(name: str, builtin: bool = False):
    """The one entry point registered under ``name``. A name registered by two
    distributions is refused, naming both: neither may silently replace the other.
    ``builtin`` takes the one this project ships under that name, whatever plug-ins claim
    it too (references are always computed by the built-in)."""
    eps = available()
    if name not in eps:
        known = ", ".join(sorted(eps)) or "none installed"
        raise SolverError(f"solver: unknown {name!r} (available: {known})")
    candidates = eps[name]
    if builtin:
        candidates = [ep for ep in candidates if distribution(ep).lower() == BUILT_IN]
        if not candidates:
            raise SolverError(f"solver: {name!r} is not one of {BUILT_IN}'s own solvers")
    if len(candidates) > 1:
        dists = " and ".join(sorted(distribution(ep) for ep in candidates))
        raise SolverError(f"solver: {name!r} is registered by both {dists}; solver names "
                          "must be unique (uninstall or rename one)")  # fmt: skip
    return candidates[0]


def get(name: str, builtin: bool = False) -> type[Solver]:
    """The solver class registered under ``name`` (``entry_point`` says which). A class
    that breaks the solver contract fails where it is defined (``Solver.__init_subclass__``),
    so loading it names what it lacks."""
    ep = entry_point(name, builtin)
    try:
        cls = ep.load()
    except Exception as exc:  # a plug-in's import may fail in any way; it is named, not raised
        raise SolverError(f"solver: {name!r} ({distribution(ep)}) cannot be loaded: "
                          f"{type(exc).__name__}: {exc}") from None  # fmt: skip
    if not (isinstance(cls, type) and issubclass(cls, Solver)):
        raise SolverError(f"solver: entry point {name!r} is not a Solver subclass")
    if cls.name != name:  # every line and row says which solver it is by cls.name
        raise SolverError(f"solver: {name!r} ({distribution(ep)}) registers a class that calls "
                          f"itself {cls.name!r}; its name attribute must be the name it is "
                          "registered under")  # fmt: skip
    return cls


def _rank(name: str, eps: dict[str, list]) -> tuple:
    """The paper's methods (``qrbench.solvers``) first, then the peers this project wraps
    (``qrbench.peers``), then plug-ins and names no longer installed, each by name."""
    # by this project's own entry point where a plug-in claims the name too (a namesake is
    # refused by ``get``, not silently ranked among the plug-ins)
    ours = [ep for ep in eps.get(name, []) if distribution(ep).lower() == BUILT_IN]
    value = (ours or eps.get(name) or [None])[0].value if name in eps else ""
    group = 0 if value.startswith("qrbench.solvers.") else 1 if value.startswith("qrbench.") else 2
    return group, name


def ordered(names) -> list[str]:
    """``names`` in the order tables and figures show solvers (``_rank``)."""
    eps = available()
    return sorted(dict.fromkeys(names), key=lambda n: _rank(n, eps))


def builtin_names() -> list[str]:
    """The solvers this project ships whose ``hints.depends_on`` distributions are installed (the
    built-in matrix), in ``ordered`` order."""
    names = []
    for name, eps in available().items():
        if not any(distribution(ep).lower() == BUILT_IN for ep in eps):
            continue
        try:
            for dist in get(name, builtin=True).hints.depends_on:
                version(dist)
        except (SolverError, PackageNotFoundError):
            continue
        names.append(name)
    return ordered(names)


def method_names() -> list[str]:
    """The built-in solvers of ``qrbench.solvers`` (no peer), in ``ordered`` order."""
    eps = available()
    return [n for n in builtin_names() if _rank(n, eps)[0] == 0]


def survey() -> dict[str, type[Solver] | SolverError]:
    """Every registered name -> its class, or the error that makes it unusable."""
    found: dict[str, type[Solver] | SolverError] = {}
    for name in sorted(available()):
        try:
            found[name] = get(name)
        except SolverError as exc:
            found[name] = exc
    return found


def available_solvers() -> dict[str, type[Solver]]:
    """Every usable registered solver, built-in and plug-in, by name. One that cannot be
    used (its import fails, it breaks the solver contract, or two distributions claim its
    name) is left out with a warning saying why, so one broken plug-in hides no other."""
    found = {}
    for name, cls in survey().items():
        if isinstance(cls, SolverError):
            warnings.warn(str(cls), stacklevel=2)
        else:
            found[name] = cls
    return found


def _option_text(value) -> str:
    return str(value).lower() if isinstance(value, bool) else str(value)


def normal_options(options: dict) -> tuple[tuple[str, str], ...]:
    """Options as sorted ``(name, value)`` text pairs: how runs, rows and keys name them."""
    return tuple(sorted((str(k), _option_text(v)) for k, v in options.items()))


_SOLVERS: dict[tuple, Solver] = {}  # one instance per process: tables and warm-up reused


def solver_for(name: str, options: tuple[tuple[str, str], ...],
               builtin: bool = False) -> Solver:
    """The process's instance of solver ``name`` with these options."""
    key = (name, options, builtin)
    if key not in _SOLVERS:
        _SOLVERS[key] = get(name, builtin)(**dict(options))
    return _SOLVERS[key]

