"""The one solver interface, and the registry that finds solvers by name.

A method subclasses ``Solver``, declares its grid and options as class data, and fills two
hooks: ``stability`` (its own predicted stability) and ``integrate`` (the time loop). Two
more have defaults built from the class data: ``setup`` (one-off work before the timed loop)
and ``search_grids`` (the ladder of grids the benchmark's cost-frontier search walks).
Everything shared, from step counting and sampling to CPU timing, divergence flags and NaN
trimming, lives here once.
Solvers are found through the ``qrbench.solvers`` entry-point group, so a package outside
this repository adds one by declaring an entry point.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from .kinematics import kinematics
from .loop import STOP
from .mechanism import DAMPING, Mechanism

Grid = tuple[int, ...]
MAX_STEPS = 2e9  # no run takes more steps than this
SMALL_DEFLECTION = 0.1  # of L: beyond it the model's linear beam theory does not hold
MAX_GRID_INTEGER = 10**6  # nor a grid integer larger than this (a million nodes per region)
PROGRESS_AFTER_S = 2.0  # a run still going after this long shows its progress on stderr
MIN_STEPS_PER_REV = 8  # a step longer than an eighth of a revolution resolves nothing
WORK_LIMIT = 2e10  # steps x unknowns the CLI runs without --force (minutes of CPU)
MEMORY_FRACTION = 0.5  # of the machine's memory a run may plan to hold without --force


class SolverError(ValueError):
    """Bad grid, option or request; the message is one line for the user."""


@dataclass(frozen=True)
class Verdict:
    """A solver's predicted stability for (mechanism, grid, dt).

    ``criteria`` holds the dimensionless criterion numbers (e.g. ``mu_f``), ``checks`` the
    pass/fail conditions that do not depend on dt (e.g. ``geometry_ok``), ``violated`` one
    line per failed condition, and ``dt_max`` the largest stable time step [s] for the grid
    (``inf`` for an unconditionally stable scheme, 0 when no dt helps).
    """

    stable: bool
    criteria: dict[str, float] = field(default_factory=dict)
    checks: dict[str, bool] = field(default_factory=dict)
    violated: tuple[str, ...] = ()
    dt_max: float = math.inf


@dataclass
class Solution:
    """What every solver returns. Times in s, deflections in the case's length unit.

    ``x_snap``/``v_snap`` (snapshots x nodes) hold v over physical x at ``t_snap`` when
    snapshots were requested. After a divergence the arrays end at the last finite sample.
    """

    t: np.ndarray
    v_tip: np.ndarray
    x1: np.ndarray
    status: str  # "completed", "diverged" or "interrupted"
    t_diverged: float | None
    steps: int
    cpu_s: float
    compile_s: float
    units: str
    setup_s: float = 0.0  # one-off work before the time loop (e.g. modal tables), untimed
    # CPU time [s] of making the snapshots' rod profiles after the solve (not in cpu_s)
    snapshot_s: float = 0.0
    max_abs_v_tip: float = math.nan  # over every step taken, not only the samples
    t_snap: np.ndarray | None = None
    x_snap: np.ndarray | None = None
    v_snap: np.ndarray | None = None
    # max |v_tip| past SMALL_DEFLECTION of L: the linear small-deflection model no longer
    # describes the rod (near a resonance, say), whatever the numbers
    beyond_model_range: bool = False

    @property
    def completed(self) -> bool:
        return self.status == "completed"


@dataclass
class Raw:
    """What ``integrate`` hands back: samples at the requested steps, and where it stopped.

    Fields:
        v_tip: v(L) [length unit] at each requested sample step (NaN where not reached)
        x_snap, v_snap: whole-rod profiles (snapshots x points) over physical x, or None
            when ``snap_state`` carries them for ``Solver.profiles``
        steps_done: the steps taken (n_steps unless it stopped early)
        diverged: stopped by the divergence rule (a non-finite value or |v| > v_bound)
        peak: max |v(L)| over every step taken (NaN: taken from the samples)
        snap_state: the solver's own state at each snapshot step (e.g. modal coordinates)
    """

    v_tip: np.ndarray
    x_snap: np.ndarray | None
    v_snap: np.ndarray | None
    steps_done: int
    diverged: bool
    peak: float = math.nan  # max |v(L)| over every step taken (nan: the samples' is used)
    # the solver's own state at each snapshot step (e.g. modal coordinates), when it makes
    # the whole-rod profiles from it in ``profiles``, after the timed solve
    snap_state: np.ndarray | None = None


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
        self.opts = dict(self.options)
        for key, value in options.items():
            self.opts[key] = _coerce_option(self.name, key, value, self.options[key])
        self._warm = False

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
                raise SolverError(f"grid: {name} must be <= {MAX_GRID_INTEGER:.0e} for any "
                                  f"solver, got {value:.3g}")  # fmt: skip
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
        grid = self.parse_grid(grid)
        self.check_model(mech)
        if not (math.isfinite(dt) and dt > 0.0):
            raise SolverError(f"dt: must be a positive finite number, got {dt!r}")
        if not (math.isfinite(t_end) and t_end > 0.0):
            raise SolverError(f"t_end: must be a positive finite number, got {t_end!r}")
        if samples < 2:
            raise SolverError(f"samples: must be >= 2, got {samples}")
        if t_end / dt > MAX_STEPS:
            raise SolverError(f"dt: {dt!r} s takes {t_end / dt:.3g} steps to t_end = "
                              f"{t_end:.6g} s, more than {MAX_STEPS:.0e}")  # fmt: skip
        if math.isfinite(mech.period) and mech.period / dt < MIN_STEPS_PER_REV:
            raise SolverError(f"dt: {dt!r} s leaves {mech.period / dt:.3g} steps per crank "
                              f"revolution (at least {MIN_STEPS_PER_REV} are needed)")
        if t_end < 0.5 * dt:  # rounds to no step at all (it once ran one step silently)
            raise SolverError(f"t_end: {t_end:.3g} s is shorter than one step of dt = "
                              f"{dt!r} s")  # fmt: skip
        n_steps = max(1, round(t_end / dt))
        if max_work is not None and n_steps * self.size(grid) > max_work:
            raise SolverError(f"{n_steps} steps x {self.size(grid)} unknowns = "
                              f"{n_steps * self.size(grid):.3g}, more than {max_work:.0e} "
                              "(a run of many minutes; force it to run anyway)")  # fmt: skip
        stride = 1
        if t_eval is None and sample_dt is not None:
            stride = round(sample_dt / dt)
            if stride < 1 or abs(stride * dt - sample_dt) > 1e-9 * sample_dt:
                raise SolverError(f"sample_dt: {sample_dt!r} is not a whole multiple of dt {dt!r}")
        if max_work is not None:
            n_samples = (np.size(t_eval) if t_eval is not None else
                         n_steps // stride + 1 if sample_dt is not None else
                         min(samples, n_steps + 1))  # fmt: skip
            _check_memory(self.size(grid), n_samples, min(snapshots, n_steps + 1))
        if t_eval is not None:
            sample_steps = _steps_at(np.asarray(t_eval, float), dt, n_steps)
        elif sample_dt is None:
            sample_steps = _even_steps(n_steps, samples)
        else:
            sample_steps = np.arange(0, n_steps + 1, stride, dtype=np.int64)
        snap_steps = _even_steps(n_steps, snapshots) if snapshots else np.zeros(0, np.int64)
        v_bound = self.divergence_bound(mech)
        s0 = time.process_time()
        self.setup(mech, grid)
        setup_s = time.process_time() - s0
        compile_s = 0.0
        if not self._warm:
            # compile (or load from cache) outside the timed solve
            w0 = time.perf_counter()
            self.integrate(mech, grid, dt, 2, _even_steps(2, 2), np.zeros(0, np.int64), v_bound)
            compile_s = time.perf_counter() - w0
            self._warm = True
        args = (mech, grid, dt, n_steps, sample_steps, snap_steps, v_bound)
        c0 = time.process_time()
        raw, interrupted = (_interruptibly(self.integrate, args, n_steps) if interruptible
                            else (self.integrate(*args), False))  # fmt: skip
        cpu_s = time.process_time() - c0
        p0 = time.process_time()
        if snap_steps.size:
            x_snap, v_snap = self.profiles(mech, grid, dt, snap_steps, raw)
            raw = dataclasses.replace(raw, x_snap=x_snap, v_snap=v_snap)
        snapshot_s = time.process_time() - p0
        sol = self._solution(mech, dt, sample_steps, snap_steps, raw, cpu_s, compile_s,
                             v_bound)
        sol.snapshot_s = snapshot_s
        if interrupted and not raw.diverged and raw.steps_done < n_steps:
            sol.status = "interrupted"
        sol.setup_s = setup_s
        return sol

    def divergence_bound(self, mech: Mechanism) -> float:
        """|v| beyond the rod length is no solution of a small-deflection beam model."""
        return mech.L

    def _checked(self, raw: Raw, sample_steps: np.ndarray, v_bound: float) -> Raw:
        """``raw`` held to the contract of ``integrate`` whoever wrote it: one finite tip
        value per requested step, and the divergence rule applied to the samples too (a
        plug-in that returns NaN or a value past v_bound has diverged there, not completed)."""
        v_tip = np.asarray(raw.v_tip, dtype=float)
        if v_tip.shape != sample_steps.shape:
            raise SolverError(f"{self.name}: integrate returned tip samples of shape "
                              f"{v_tip.shape} for {sample_steps.size} requested steps")
        steps, diverged = raw.steps_done, raw.diverged
        bad = (sample_steps <= steps) & ~(np.abs(v_tip) <= v_bound)  # NaN fails the comparison
        if bad.any():
            first = int(np.argmax(bad))
            v_tip = v_tip.copy()
            v_tip[first:] = np.nan
            if not diverged or sample_steps[first] < steps:
                steps, diverged = int(sample_steps[first]), True
        return dataclasses.replace(raw, v_tip=v_tip, steps_done=steps, diverged=diverged)

    def _solution(self, mech, dt, sample_steps, snap_steps, raw: Raw, cpu_s, compile_s,
                  v_bound: float):
        raw = self._checked(raw, sample_steps, v_bound)
        done = sample_steps <= raw.steps_done
        t = sample_steps[done] * dt
        v_tip = raw.v_tip[done]
        keep = np.isfinite(v_tip)
        if raw.diverged:
            # the last sample may hold the non-finite value that stopped the run
            t, v_tip = t[keep], v_tip[keep]
        t_snap = x_snap = v_snap = None
        given = raw.v_snap is not None and raw.v_snap.shape[0] == snap_steps.size
        if snap_steps.size and not given:  # a solver without whole-rod profiles
            t_snap, x_snap, v_snap = np.zeros(0), np.zeros((0, 0)), np.zeros((0, 0))
        elif snap_steps.size:
            ok = snap_steps <= raw.steps_done
            ok &= np.all(np.isfinite(raw.v_snap), axis=1)
            t_snap, x_snap, v_snap = snap_steps[ok] * dt, raw.x_snap[ok], raw.v_snap[ok]
        peak = raw.peak if math.isfinite(raw.peak) else (
            float(np.max(np.abs(v_tip))) if v_tip.size else 0.0)  # fmt: skip
        return Solution(
            t=t,
            v_tip=v_tip,
            x1=self.x1_at(mech, t),
            status="diverged" if raw.diverged else "completed",
            t_diverged=raw.steps_done * dt if raw.diverged else None,
            steps=raw.steps_done,
            cpu_s=cpu_s,
            compile_s=compile_s,
            units=mech.units,
            t_snap=t_snap,
            x_snap=x_snap,
            v_snap=v_snap,
            max_abs_v_tip=peak,
            beyond_model_range=peak > SMALL_DEFLECTION * mech.L,
        )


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


def _interruptibly(integrate, args, n_steps: int) -> tuple[Raw, bool]:
    """Run ``integrate(*args)`` in a worker thread (the compiled loops release the GIL);
    on KeyboardInterrupt in this thread, raise STOP, wait for the loop to return what it
    has, and report it as interrupted. A run still going after PROGRESS_AFTER_S shows its
    progress on stderr (a bar on a terminal, a line every 30 s in a log), from the step the
    solver writes into STOP[1]; one that writes none still shows it is under way."""
    import threading

    from .progress import Progress

    box: dict = {}
    # an Event, not Thread.join: a join interrupted by Ctrl-C can leave the thread marked
    # as finished while it still runs (CPython before 3.13)
    finished = threading.Event()

    def work() -> None:
        try:
            box["raw"] = integrate(*args)
        except BaseException as exc:  # noqa: BLE001 - handed to the caller's thread
            box["error"] = exc
        finally:
            finished.set()

    interrupted = False
    STOP[:] = 0
    started, bar = time.monotonic(), None
    threading.Thread(target=work, name="qrbench-solve", daemon=True).start()
    try:
        while not finished.wait(0.1):
            if bar is None and time.monotonic() - started > PROGRESS_AFTER_S:
                bar = Progress(n_steps, "run", unit="step", started=started)
            if bar is not None:
                bar.update(done=int(STOP[1]))
    except KeyboardInterrupt:
        interrupted = True
        STOP[0] = 1
        while not finished.wait(0.1):
            pass
    finally:
        STOP[0] = 0
        if bar is not None:
            bar.close()
    if "error" in box:
        raise box["error"]
    return box["raw"], interrupted


def _even_steps(n_steps: int, count: int) -> np.ndarray:
    """About ``count`` step indices 0, s, 2s, ..., n_steps, within a quarter of ``count``:
    the stride s is the divisor of n_steps nearest (by ratio) to n_steps / (count - 1)
    among those within a factor 1.25 of it, so the samples are uniform and end at the last
    step; where there is none, s = ceil(n_steps / (count - 1)) and the last step is added
    after the uniform ones (a shorter last interval). (Divisors up to four times that once
    gave 378 samples for 777.)"""
    ideal = max(1.0, n_steps / max(1, count - 1))
    near = [d for d in _divisors(n_steps) if ideal / 1.25 <= d <= 1.25 * ideal]
    stride = min(near, key=lambda d: abs(math.log(d / ideal))) if near else math.ceil(ideal)
    steps = np.arange(0, n_steps + 1, stride, dtype=np.int64)
    return steps if steps[-1] == n_steps else np.append(steps, n_steps)


def _check_memory(unknowns: int, n_samples: int, n_snapshots: int) -> None:
    """Refuse a run that plans to hold more than MEMORY_FRACTION of the machine's memory:
    four 8-byte numbers a sample (step, t, v_tip, x1), two rod profiles a snapshot (x and v
    at about one point an unknown) and the solver's workspace (states and banded or modal
    matrices, about 64 numbers an unknown)."""
    need = 8 * (4 * n_samples + 2 * n_snapshots * (unknowns + 2) + 64 * unknowns)
    have = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    if need > MEMORY_FRACTION * have:
        raise SolverError(
            f"the run would hold about {need / 1e9:.3g} GB ({n_samples} samples, {n_snapshots} "
            f"snapshots of {unknowns} unknowns), more than {MEMORY_FRACTION:.0%} of this "
            f"machine's {have / 1e9:.3g} GB (fewer samples or snapshots; force it to run anyway)"
        )


def _divisors(n: int) -> list[int]:
    """Every divisor of n >= 1, by trial division up to sqrt(n) (4.5e4 for MAX_STEPS)."""
    small = [d for d in range(1, math.isqrt(n) + 1) if n % d == 0]
    return small + [n // d for d in reversed(small) if d * d != n]


def _steps_at(t_eval: np.ndarray, dt: float, n_steps: int) -> np.ndarray:
    """Step indices of the requested sample times; each must be a whole number of steps."""
    if t_eval.ndim != 1 or t_eval.size == 0 or not np.all(np.isfinite(t_eval)):
        raise SolverError("t_eval: must be a non-empty 1-d array of finite times")
    if t_eval.min() < 0.0 or t_eval.max() > (n_steps + 1e-6) * dt:
        raise SolverError(f"t_eval: times must lie within [0, t_end = {n_steps * dt:.6g} s], "
                          f"got {t_eval.min():.6g} .. {t_eval.max():.6g} s")  # fmt: skip
    steps = np.round(t_eval / dt).astype(np.int64)
    off = np.abs(steps * dt - t_eval) > 1e-6 * dt
    if off.any():
        raise SolverError(f"t_eval: {t_eval[off][0]!r} s is not a whole number of steps of "
                          f"dt = {dt!r} s")  # fmt: skip
    if steps.min() < 0 or steps.max() > n_steps or np.any(np.diff(steps) <= 0):
        raise SolverError("t_eval: times must increase strictly and lie within [0, t_end]")
    return steps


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
