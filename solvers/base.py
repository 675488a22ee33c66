"""The one solver interface: the class data and hooks a method declares, and the discrete
contract every method keeps.

A method subclasses ``Solver``, declares its grid and options as class data (checked where
the subclass is defined), and fills two hooks: ``stability`` (its own predicted stability)
and ``integrate`` (the time loop). Two more have defaults built from the class data:
``setup`` (one-off work before the timed loop) and ``search_grids`` (the ladder of grids
the benchmark's cost-frontier search walks). ``solve`` runs every method through one driver
(``solvers.driver``).

The discrete contract of ``integrate`` (``solvers.loop`` holds the shared code of it):

* it starts from rest (v = v_t = 0) at theta = 0, t = 0, and takes ``n_steps`` steps of dt;
  step j advances the state from t = j dt to (j + 1) dt;
* the samples are the tip deflections v(L, i dt) at the step indices i of ``sample_steps``
  (i = 0 is the rest state), the snapshots the whole rod's at ``snap_steps``;
* divergence: the run stops at the first step whose tip value is beyond ``v_bound`` (the
  rod length, ``divergence_bound``) or not finite, or at a node check (every
  ``loop.NODE_CHECK_EVERY`` steps and at the last) that finds any unknown so; it reports
  the steps done and ``diverged``, and the driver applies the same rule to the samples it
  returns, whoever wrote them;
* the stop flag: a nonzero ``loop.STOP[0]``, looked at every ``loop.STOP_EVERY`` steps, ends
  the run early with what it has (Ctrl-C); the loop writes its step into ``STOP[1]``.
"""

from __future__ import annotations

import itertools
import math
from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np

from qrbench.solvers import driver
from qrbench.solvers.kinematics import kinematics
from qrbench.solvers.mechanism import DAMPING, Mechanism
from qrbench.solvers.results import Raw, Solution, SolverError, Verdict

Grid = tuple[int, ...]
MAX_GRID_INTEGER = 10**6  # no grid integer larger than this (a million nodes per region)


class Solver(ABC):
    """Base of all methods. Subclasses set the class data and implement the hooks.

    Required class data:
        name: the registry name, e.g. "fem" (the entry point's name must match)
        grid_fields: names of the grid-spec integers, e.g. ("N_1", "N_2")
        grid_help: what a grid spec is, for messages, e.g. "'n1,n2' (elements per region)"
        min_grid: the smallest grid, one integer per field

    Optional class data (defaults in brackets):
        plan_bound: the planner's bound per grid integer [40]
        grid_limit, grid_limit_reason: the largest grid resolved, and why [None: no limit]
        options: option name -> default; a value's type is enforced [{}]
        search_options: option name -> values the frontier search tries [{}]
        search_bound: the largest grid integer the search's ladder reaches [plan_bound]
        depends_on: distributions whose version is part of the solver's identity [()]
        models_damping: the Mechanism damping fields (eta, c) the method models [()]
        step_cost: the search's cost model, (overhead, per unknown): nominal CPU seconds of
            one step, calibrated as a row's ``cost_s`` (the built-in methods' are fitted to
            quick benches; the report's Cost scaling section fits them to a folder's runs).
            It declares that a run costs more on a finer grid or with more steps, so the
            search chooses runs without timing them [None: the search compares the costs
            it measures]
        step_cost_options: (option, value) -> the step_cost of runs with that value [{}]

    Hooks: ``stability`` and ``integrate`` (required); ``setup``, ``profiles``,
    ``search_grids``, ``size`` and ``divergence_bound`` (defaults given). ``integrate``
    returns a ``Raw``; ``solve`` is the shared driver every method runs through.
    """

    name: ClassVar[str]
    grid_fields: ClassVar[tuple[str, ...]]  # names of the grid-spec integers, in order
    grid_help: ClassVar[str]
    min_grid: ClassVar[Grid]
    plan_bound: ClassVar[int] = 40  # planner bound per grid integer
    # the largest grid the method resolves (None: no limit), with the reason for refusing
    grid_limit: ClassVar[Grid | None] = None
    grid_limit_reason: ClassVar[str] = ""
    options: ClassVar[dict[str, object]] = {}  # option name -> default (its type is enforced)
    # the cost-frontier search: option values it tries as a further axis (name -> values),
    # the largest grid integer its ladder reaches (default plan_bound), and
    # distributions whose version is part of the solver's identity (e.g. a wrapped tool)
    search_options: ClassVar[dict[str, tuple]] = {}
    search_bound: ClassVar[int | None] = None
    depends_on: ClassVar[tuple[str, ...]] = ()
    # the structural damping fields of Mechanism (eta, c) the method models
    models_damping: ClassVar[tuple[str, ...]] = ()
    # the search's cost model [s per step]: (overhead, per unknown), or None (step_cost_s)
    step_cost: ClassVar[tuple[float, float] | None] = None
    step_cost_options: ClassVar[dict[tuple[str, object], tuple[float, float]]] = {}

    def __init_subclass__(cls, **kwargs):
        """Hold a concrete subclass to the contract where it is defined: a missing or
        malformed class datum fails here, naming it, instead of as an AttributeError in
        whatever command first reads it. A class that still leaves a hook abstract (a base
        for other methods) is checked where its concrete subclasses are."""
        super().__init_subclass__(**kwargs)
        if any(getattr(getattr(cls, hook), "__isabstractmethod__", False)
               for hook in ("stability", "integrate")):  # fmt: skip
            return
        for problem in _contract_problems(cls):
            raise ContractError(f"{cls.__module__}.{cls.__qualname__}: {problem}")

    def check_model(self, mech: Mechanism) -> None:
        """Refuse a mechanism this method would not model faithfully (damping it ignores)."""
        for name in DAMPING:
            if getattr(mech, name) > 0.0 and name not in self.models_damping:
                modelled = ", ".join(self.models_damping) or "none"
                raise SolverError(f"{self.name} does not model structural damping {name} = "
                                  f"{getattr(mech, name):g} (it models: {modelled}); use a "
                                  f"solver that does, or set it to 0")

    def __init__(self, **options):
        unknown = sorted(set(options) - set(self.options))
        if unknown:
            known = ", ".join(sorted(self.options)) or "none"
            raise SolverError(f"{unknown[0]}: not an option of {self.name} (options: {known})")
        self._opts = dict(self.options)
        for key, value in options.items():
            self._opts[key] = _coerce_option(self.name, key, value, self.options[key])

    @property
    def opts(self) -> dict:
        """The options in force: the defaults (``options``) with those given replaced (a
        plug-in whose ``__init__`` does not call this class's has the defaults)."""
        return self.__dict__.setdefault("_opts", dict(self.options))

    # ---- grids -------------------------------------------------------------------------
    @classmethod
    def parse_grid(cls, spec: str | Grid) -> Grid:
        """'36' -> (36,), '14,14' -> (14, 14); wrong arity or non-integers are refused."""
        if isinstance(spec, tuple):
            parts = list(spec)
        else:
            try:
                parts = [int(p) for p in str(spec).split(",")]
            except ValueError:
                raise SolverError(
                    f"grid: {spec!r} is not {cls.grid_help} for {cls.name}"
                ) from None
        if len(parts) != len(cls.grid_fields):
            raise SolverError(f"grid: {spec!r} is not {cls.grid_help} for {cls.name}")
        grid = tuple(int(p) for p in parts)
        for name, value, low in zip(cls.grid_fields, grid, cls.min_grid, strict=True):
            if value < low:
                raise SolverError(f"grid: {name} must be >= {low} for {cls.name}, got {value}")
            if value > MAX_GRID_INTEGER:
                raise SolverError(f"grid: {name} must be <= {MAX_GRID_INTEGER} for any "
                                  f"solver, got {value}")  # fmt: skip
        for name, value, high in zip(cls.grid_fields, grid, cls.grid_limit or (), strict=False):
            if value > high:
                raise SolverError(f"grid: {name} must be <= {high} for {cls.name}, got "
                                  f"{value} ({cls.grid_limit_reason})")  # fmt: skip
        return grid

    @staticmethod
    def grid_str(grid: Grid) -> str:
        return ",".join(str(g) for g in grid)

    @classmethod
    def candidate_grids(cls, bound: int | None = None):
        """Every grid from ``min_grid`` up to ``bound`` (default ``plan_bound``) in each
        integer, for the planner; a bound below ``min_grid`` or one listing more than
        100 000 grids is refused."""
        top = bound or cls.plan_bound
        if top < max(cls.min_grid):
            raise SolverError(f"max-grid: {top} is below the smallest grid of {cls.name} "
                              f"({cls.grid_str(cls.min_grid)})")  # fmt: skip
        ranges = [range(low, top + 1) for low in cls.min_grid]
        count = math.prod(len(r) for r in ranges)
        if count > 100_000:
            raise SolverError(f"max-grid: {top} lists {count:.3g} grids of {cls.name}, more "
                              "than 100000")  # fmt: skip
        return itertools.product(*ranges)

    def size(self, grid: Grid) -> int:
        """Unknowns of the grid, for cost estimates (default: the sum of its integers)."""
        return max(1, sum(grid))

    def step_cost_model(self) -> tuple[float, float] | None:
        """The cost model of this instance's options: (overhead, per unknown) [s per step],
        or None."""
        cost = self.step_cost
        for (option, value), option_cost in self.step_cost_options.items():
            if self.opts.get(option) == value:
                cost = option_cost
        return cost

    def step_cost_s(self, grid: Grid) -> float | None:
        """Nominal CPU time [s] of one step on the grid by the cost model (None without
        one): a prediction that is the same on every machine, so that the benchmark's
        search leaves out the same runs everywhere (``qrbench.harness.search``)."""
        cost = self.step_cost_model()
        if cost is None:
            return None
        overhead, per_unknown = cost
        return overhead + per_unknown * self.size(grid)

    def grid_weights(self, mech: Mechanism) -> tuple[float, ...]:
        """Relative sizes of the grid integers along the search ladder (default: equal).
        Methods with one integer per region return the regions' lengths."""
        return (1.0,) * len(self.grid_fields)

    def search_grids(self, mech: Mechanism) -> list[Grid]:
        """The grids the cost-frontier search walks, coarsest first: the total size grows by
        about 1.25 per rung from ``min_grid``, split as ``grid_weights``, up to
        ``search_bound`` (default ``plan_bound``) in the largest integer."""
        top = self.search_bound or self.plan_bound
        weights = np.asarray(self.grid_weights(mech), float)
        weights = weights / weights.max()
        low = np.asarray(self.min_grid)
        out: list[Grid] = []
        scale = float(max(low / weights))
        while True:
            grid = tuple(int(g) for g in np.maximum(low, np.round(scale * weights)))
            if max(grid) > top:
                return out
            if not out or grid != out[-1]:
                out.append(grid)
            scale = max(scale * 1.25, scale + 1.0)

    # ---- hooks -------------------------------------------------------------------------
    @abstractmethod
    def stability(self, mech: Mechanism, grid: Grid, dt: float) -> Verdict:
        """The scheme's predicted stability, with its criterion numbers."""

    @abstractmethod
    def integrate(
        self,
        mech: Mechanism,
        grid: Grid,
        dt: float,
        n_steps: int,
        sample_steps: np.ndarray,
        snap_steps: np.ndarray,
        v_bound: float,
    ) -> Raw:
        """March ``n_steps`` steps of size dt from rest at theta = 0, recording v(L) at the
        step indices ``sample_steps`` and whole-rod snapshots at ``snap_steps``; stop as
        diverged at the first non-finite value or |v| > v_bound."""

    def profiles(self, mech: Mechanism, grid: Grid, dt: float, snap_steps: np.ndarray,
                 raw: Raw) -> tuple[np.ndarray | None, np.ndarray | None]:  # fmt: skip
        """The whole-rod profiles x, v (snapshots x points) at ``snap_steps``, from what
        ``integrate`` recorded; run after the timed solve (its CPU time is the solution's
        ``snapshot_s``), so the solve time is the time loop's whatever the output asks for.
        Default: the profiles ``integrate`` returned."""
        return raw.x_snap, raw.v_snap

    def highest_frequency(self, mech: Mechanism, grid: Grid) -> float | None:
        """The highest natural frequency [rad/s] the grid resolves, with the joint frozen at
        its mean position, where the method knows it (None: it does not say). Default:
        None."""
        return None

    def error_orders(self) -> tuple[float | None, float | None]:
        """(temporal, spatial): the orders of the tip history's error in dt and in the grid
        spacing, for the run's error estimate (``solvers.estimate``); None where the method
        does not know it (the estimate then uses the order it observes). Default: neither."""
        return None, None

    def refined_grid(self, grid: Grid, factor: float) -> Grid | None:
        """The grid with its spacing divided by ``factor`` (2: twice as fine, 0.5: twice as
        coarse), for the error estimate; None where there is none. Default: every integer
        times factor, None below ``min_grid``, beyond ``grid_limit`` or for a grid without
        integers (then no estimate is made)."""
        if not grid:
            return None
        out = tuple(math.floor(g * factor + 0.5) for g in grid)
        if out == tuple(grid) or any(g < low for g, low in zip(out, self.min_grid, strict=True)):
            return None
        if self.grid_limit and any(g > top for g, top in zip(out, self.grid_limit, strict=True)):
            return None
        return out

    def setup(self, mech: Mechanism, grid: Grid) -> None:
        """One-off preparation for (mechanism, grid) before the timed loop, such as modal
        tables; cached by the solver as it sees fit. Default: nothing."""
        return None

    def x1_at(self, mech: Mechanism, t: np.ndarray) -> np.ndarray:
        """Joint position at the sample times (prescribed kinematics for every method)."""
        return kinematics(mech, t).x1

    # ---- the shared driver -------------------------------------------------------------
    def solve(
        self,
        mech: Mechanism,
        grid: str | Grid,
        dt: float,
        t_end: float,
        samples: int = 2001,
        snapshots: int = 0,
        sample_dt: float | None = None,
        t_eval: np.ndarray | None = None,
        max_work: float | None = None,
        interruptible: bool = False,
    ) -> Solution:
        """Run from rest at theta = 0 to t_end [s] with step dt [s]; about ``samples`` tip
        values and ``snapshots`` whole-rod profiles, uniform in time and ending at the last
        step (n dt with n = round(t_end / dt)). ``sample_dt`` [s], a whole multiple of dt,
        fixes the sample interval instead, so runs with different steps share their sample
        times exactly; ``t_eval`` [s] asks for samples at these times (each a whole number
        of steps, within t_end). ``max_work`` refuses a run of more steps x unknowns, and
        one that plans to hold more than MEMORY_FRACTION of the machine's memory (the CLI's
        guard against runs of hours or an out-of-memory kill; None: no limit).
        ``interruptible`` runs the time loop in a worker thread, so that Ctrl-C ends it
        within a moment with the samples so far (status ``interrupted``)."""
        return driver.solve(self, mech, grid, dt, t_end, samples, snapshots, sample_dt, t_eval,
                            max_work, interruptible)  # fmt: skip

    def divergence_bound(self, mech: Mechanism) -> float:
        """|v| beyond the rod length is no solution of a small-deflection beam model."""
        return mech.L


class ContractError(TypeError):
    """A Solver subclass that breaks the solver contract (missing or malformed class data)."""


def _contract_problems(cls) -> list[str]:
    """What is wrong with the class data of a concrete Solver subclass (nothing: [])."""
    problems = []
    for attr, what in (("name", "the registry name, e.g. 'fem'"),
                       ("grid_fields", "names of the grid-spec integers, e.g. ('N_1', 'N_2')"),
                       ("grid_help", "what a grid spec is, for messages"),
                       ("min_grid", "the smallest grid, one integer per field")):  # fmt: skip
        if not hasattr(cls, attr):
            problems.append(f"class attribute {attr} is missing ({what})")
    if problems:
        return problems
    fields, low = cls.grid_fields, cls.min_grid
    if not (isinstance(cls.name, str) and cls.name):
        problems.append(f"name must be a non-empty string, got {cls.name!r}")
    if not (isinstance(fields, tuple) and fields and all(isinstance(f, str) for f in fields)):
        problems.append(f"grid_fields must be a non-empty tuple of names, got {fields!r}")
    elif not (isinstance(low, tuple) and len(low) == len(fields)
              and all(isinstance(g, int) and g >= 1 for g in low)):  # fmt: skip
        problems.append(f"min_grid must be {len(fields)} integers >= 1 (one per grid field "
                        f"{', '.join(fields)}), got {low!r}")
    elif cls.grid_limit is not None and len(cls.grid_limit) != len(fields):
        problems.append(f"grid_limit must have one integer per grid field, got "
                        f"{cls.grid_limit!r}")
    if not isinstance(cls.grid_help, str):
        problems.append(f"grid_help must be a string, got {cls.grid_help!r}")
    if not isinstance(cls.options, dict):
        problems.append(f"options must be a dict of name -> default, got {cls.options!r}")
    else:
        unknown = sorted(set(cls.search_options) - set(cls.options))
        if unknown:
            problems.append(f"search_options names {unknown[0]!r}, which is not an option")
    if not (isinstance(cls.plan_bound, int) and cls.plan_bound >= 1):
        problems.append(f"plan_bound must be an integer >= 1, got {cls.plan_bound!r}")
    if cls.search_bound is not None and not isinstance(cls.search_bound, int):
        problems.append(f"search_bound must be an integer or None, got {cls.search_bound!r}")
    unknown = sorted({option for option, _ in cls.step_cost_options} - set(cls.options))
    if unknown:
        problems.append(f"step_cost_options names {unknown[0]!r}, which is not an option")
    for cost in (cls.step_cost, *cls.step_cost_options.values()):
        if cost is not None and not (isinstance(cost, tuple) and len(cost) == 2 and all(
                isinstance(c, int | float) and math.isfinite(c) and c >= 0 for c in cost)):
            problems.append("step_cost must be None or (overhead, per unknown), two seconds "
                            f">= 0, got {cost!r}")
    bad = sorted(set(cls.models_damping) - set(DAMPING))
    if bad:
        problems.append(f"models_damping names {bad[0]!r}, not one of {', '.join(DAMPING)}")
    return problems


class PeriodicStepper(ABC):
    """The capability Floquet studies need (``solvers.floquet``): a solver whose discrete
    system is advanced by a map affine in its state, from any state at theta = 0. A method
    offers it by subclassing this beside ``Solver``."""

    @abstractmethod
    def state_size(self, grid) -> int:
        """The length of the state vector ``advance`` takes and returns."""

    @abstractmethod
    def advance(self, mech: Mechanism, grid, dt: float, n_steps: int, state: np.ndarray,
                sample_steps: np.ndarray | None = None, frozen_x1: float = 0.0):  # fmt: skip
        """From ``state`` at theta = 0, ``n_steps`` steps of dt [s] on: (state, the tip
        values at ``sample_steps``, diverged). ``frozen_x1`` > 0 freezes the joint there."""


def _coerce_option(solver: str, key: str, value, default):
    kind = type(default)
    if isinstance(value, str) and kind is bool:
        lowered = value.strip().lower()
        if lowered in ("true", "1", "yes"):
            return True
        if lowered in ("false", "0", "no"):
            return False
        raise SolverError(f"{key}: must be true or false for {solver}, got {value!r}")
    try:
        return kind(value)
    except (TypeError, ValueError):
        raise SolverError(f"{key}: must be {kind.__name__} for {solver}, got {value!r}") from None
