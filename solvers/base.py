"""The one solver interface: ``Solver``, whose docstring is the solver contract (the class
data a method declares, the hooks it fills and the discrete contract its time loop keeps),
its check where a subclass is defined, and the periodic-stepper capability of Floquet
studies."""

from __future__ import annotations

import itertools
import math
from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np

from qrbench.solvers import driver
from qrbench.solvers.contract import ContractError, contract_problems
from qrbench.solvers.hints import Hints
from qrbench.solvers.jit import prepare_cache
from qrbench.solvers.kinematics import kinematics
from qrbench.solvers.loads import Loads
from qrbench.solvers.mechanism import DAMPING, Mechanism
from qrbench.solvers.results import Raw, Solution, SolverError, Verdict

Grid = tuple[int, ...]
MAX_GRID_INTEGER = 10**6  # no grid integer larger than this (a million nodes per region)


class Solver(ABC):
    """The solver contract, stated here once: what a method declares, the hooks it fills and
    the discrete contract its time loop keeps. What the benchmark harness may use beyond the
    method is one optional object, ``hints`` (``solvers.hints.Hints``); the driver
    (``solvers.driver``) owns the rest: the timing, the warm-up, and holding what
    ``integrate`` returns to this contract whoever wrote it.

    A method subclasses ``Solver``. Its class data, checked where the subclass is defined
    (defaults in brackets):

        name: the registry name, e.g. "fem" (an entry point's name must match)
        grid_fields: names of the grid-spec integers, e.g. ("N_1", "N_2")
        min_grid: the smallest grid, one integer per field [1 each]
        grid_help: what a grid spec is, for messages [the fields' names]
        grid_limit, grid_limit_reason: the largest grid resolved, and why [no limit]
        plan_bound: the planner's bound per grid integer (``qrbench plan``) [40]
        options: option name -> default; a value given is coerced to its type [{}]
        models_damping: the Mechanism damping fields (eta, c) the method models; a case with
            another is refused [()]
        hints: search hints, cost model, error orders (``solvers.hints.Hints``) [Hints()]

    Its hooks:

        stability(mech, grid, dt) -> Verdict: the scheme's predicted stability (required)
        integrate(mech, grid, dt, n_steps, sample_steps, snap_steps, v_bound) -> Raw: the time
            loop (required)
        setup(mech, grid): one-off work before the timed loop, such as modal tables [nothing]
        profiles(mech, grid, dt, snap_steps, raw) -> (x, v): the whole-rod profiles, made
            after the timed loop from what ``integrate`` kept [those it returned]
        loads(mech, grid, dt, steps, raw) -> Loads: the bending moment and the forces of O,
            J and the link on the rod (``solvers.loads``) at ``steps``, after the timed loop
            from the states ``integrate`` kept there [None: not reported]
        size(grid): the unknowns of a grid, for cost models and the work guard [the sum of
            its integers]
        highest_frequency(mech, grid): the highest natural frequency [rad/s] the grid resolves
            with the joint frozen at its mean position [None: not known]
        divergence_bound(mech): |v| past which a run has diverged [the rod length L]

    A method that also subclasses ``PeriodicStepper`` (``state_size``, ``advance``) can be
    used by Floquet studies. The discrete contract of ``integrate`` (``solvers.loop`` holds
    the shared code of it):

    * it starts from rest (v = v_t = 0) at theta = 0, t = 0, and takes ``n_steps`` steps of
      dt; step j advances the state from t = j dt to (j + 1) dt;
    * the samples are the tip deflections v(L, i dt) at the step indices i of ``sample_steps``
      (i = 0 is the rest state), the snapshots the whole rod's at ``snap_steps``;
    * divergence: the run stops at the first step whose tip value is beyond ``v_bound`` (the
      rod length, ``divergence_bound``) or not finite, or at a node check (every
      ``loop.NODE_CHECK_EVERY`` steps and at the last) that finds any unknown so; it returns
      ``Raw(v_tip, steps_done, diverged)``, and the driver applies the same rule to the
      samples, whoever wrote them;
    * the stop flag: the run's own (``loop.stop_flag()``, read where ``integrate`` starts);
      a nonzero flag[0], looked at every ``loop.STOP_EVERY`` steps, ends the run early with
      what it has (Ctrl-C); the loop writes its step into flag[1].
    """

    name: ClassVar[str]
    grid_fields: ClassVar[tuple[str, ...]]
    min_grid: ClassVar[Grid]  # [1 per field]
    grid_help: ClassVar[str]  # [the fields' names]
    grid_limit: ClassVar[Grid | None] = None
    grid_limit_reason: ClassVar[str] = ""
    plan_bound: ClassVar[int] = 40
    options: ClassVar[dict[str, object]] = {}
    models_damping: ClassVar[tuple[str, ...]] = ()
    hints: ClassVar[Hints] = Hints()

    def __init_subclass__(cls, **kwargs):
        """Hold a concrete subclass to the contract where it is defined: a missing or
        malformed class datum fails here, naming it, instead of as an AttributeError in
        whatever command first reads it. A class that still leaves a hook abstract (a base
        for other methods) is checked where its concrete subclasses are."""
        super().__init_subclass__(**kwargs)
        if any(getattr(getattr(cls, hook), "__isabstractmethod__", False)
               for hook in ("stability", "integrate")):  # fmt: skip
            return
        fields = getattr(cls, "grid_fields", None)
        if isinstance(fields, tuple) and fields:  # the defaults of the optional grid data
            if not hasattr(cls, "min_grid"):
                cls.min_grid = (1,) * len(fields)
            if not hasattr(cls, "grid_help"):
                cls.grid_help = f"'{','.join(map(str, fields))}' (positive integers)"
        for problem in contract_problems(cls):
            raise ContractError(f"{cls.__module__}.{cls.__qualname__}: {problem}")

    def __new__(cls, *args, **kwargs):
        # numba's disk cache made current before any of this solver's compiled code loads,
        # even for a plug-in whose ``__init__`` skips this class's
        prepare_cache()
        return super().__new__(cls)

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
        try:
            return self.__dict__["_opts"]
        except KeyError:  # no copy of the defaults on every read, only on the first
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

    def loads(self, mech: Mechanism, grid: Grid, dt: float, steps: np.ndarray,
              raw: Raw) -> Loads | None:  # fmt: skip
        """The loads at the step indices ``steps`` (``solvers.loads.Loads``), from the states
        ``integrate`` kept there (``raw.snap_state`` or its profiles, one row a step); run
        after the timed solve, like ``profiles``. Default: None, the method reports none."""
        return None

    def highest_frequency(self, mech: Mechanism, grid: Grid) -> float | None:
        """The highest natural frequency [rad/s] the grid resolves, with the joint frozen at
        its mean position, where the method knows it (None: it does not say). Default:
        None."""
        return None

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
        loads: bool | np.ndarray = False,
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
        within a moment with the samples so far (status ``interrupted``). ``loads`` asks for
        the loads (``Solution.loads``; None where the method reports none) at every sample
        (True) or at the times [s] given (each a whole number of steps, as ``t_eval``'s):
        the loop keeps its state there as at the snapshots."""
        return driver.solve(self, mech, grid, dt, t_end, samples, snapshots, sample_dt, t_eval,
                            max_work, interruptible, loads)  # fmt: skip

    def divergence_bound(self, mech: Mechanism) -> float:
        """|v| beyond the rod length is no solution of a small-deflection beam model."""
        return mech.L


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
