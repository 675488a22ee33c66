"""The Python API: cases, the solver registry, the planner, one run and its result, and
the benchmark.

    import qrbench
    mech = qrbench.load_case("S0", theta_dot=150.0)       # a built-in case, one value changed
    res = qrbench.run(mech, "fem", "6,4", 1e-5)           # 5 revolutions from rest
    res.v_tip[-1], res.t[-1] == 5 * mech.period           # samples end at t_end
    frame = res.to_pandas()                                # t, v_tip, x1; metadata in .attrs
    ax = res.plot()                                        # matplotlib Axes
    qrbench.plan("S0", "fem", grid="6,4")                  # verdict and a step for the grid
    qrbench.bench("out", cases=["S0"], solvers=["fem"])    # the search's rows, a DataFrame
    qrbench.run(mech, "fem", "6,4", 5e-5, estimate_error=True).error_estimate.total
    qrbench.advise("S0", 1e-3, budget_s=30).advice          # the cheapest run at 0.1 %

Times are in s, deflections in the case's length unit (``Result.length_unit``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from qrbench import registry
from qrbench.cases import load_case as _load_case
from qrbench.solvers.base import Solution, Solver, SolverError
from qrbench.solvers.estimate import ErrorEstimate
from qrbench.solvers.estimate import estimate_error as estimate_run_error
from qrbench.solvers.loads import trace
from qrbench.solvers.mechanism import Mechanism


def load_case(name_or_path: str | Path, **overrides) -> Mechanism:
    """A built-in case (S0, S1, L0) or a case file, with mechanism fields overridden
    (e.g. ``theta_dot=150.0``); every value is checked as in a case file."""
    mech = _load_case(str(name_or_path))
    return mech.with_(**overrides) if overrides else mech


@dataclass
class Result:
    """One run: the tip history and what produced it.

    ``t`` [s], ``v_tip`` [length unit] and ``x1`` (joint position) [length unit] are the
    samples; ``status`` is ``completed``, ``diverged`` (the samples then end at the last
    finite one) or ``interrupted``; ``max_abs_v_tip`` is max |v(L)| over every step taken,
    not only the samples, and ``beyond_model_range`` says it passed the small-deflection
    model's range. ``t_snap`` [s], ``x_snap`` and ``v_snap`` (snapshots x points) [length
    unit] are the whole-rod profiles asked for with ``snapshots``. ``cpu_s`` is the solve's
    CPU time, ``compile_s`` the one-off compilation (or cache load) before it and
    ``snapshot_s`` the making of the profiles after it. ``loads`` (asked for with
    ``loads=True``) is a ``qrbench.solvers.loads.Loads``: the bending moment at the joint
    and along the rod and the forces of the pin O, the joint and the link on the rod at the
    samples, in the case's force and length units (None: the method reports none)."""

    case: str
    solver: str
    grid: str
    dt: float
    options: dict
    units: str  # the case's unit system: SI or in-lbf-s
    length_unit: str  # m or in
    solution: Solution = field(repr=False)
    error_estimate: ErrorEstimate | None = None  # asked for with estimate_error=True
    asked_loads: bool = False  # asked for with loads=True (``loads`` is None where not reported)

    # the solution's fields, read through (see the class docstring for each)
    t = property(lambda self: self.solution.t)
    v_tip = property(lambda self: self.solution.v_tip)
    x1 = property(lambda self: self.solution.x1)
    status = property(lambda self: self.solution.status)
    steps = property(lambda self: self.solution.steps)
    t_diverged = property(lambda self: self.solution.t_diverged)
    max_abs_v_tip = property(lambda self: self.solution.max_abs_v_tip)
    beyond_model_range = property(lambda self: self.solution.beyond_model_range)
    t_snap = property(lambda self: self.solution.t_snap)
    x_snap = property(lambda self: self.solution.x_snap)
    v_snap = property(lambda self: self.solution.v_snap)
    cpu_s = property(lambda self: self.solution.cpu_s)
    compile_s = property(lambda self: self.solution.compile_s)
    snapshot_s = property(lambda self: self.solution.snapshot_s)
    loads = property(lambda self: self.solution.loads)

    def __repr__(self) -> str:
        """What a run is and how it ended, on one line: the run, its status, steps, largest
        |v(L)| and CPU time (the arrays are fields to read, not to print)."""
        options = "".join(f" {k}={v}" for k, v in self.options.items())
        return (f"<Result {self.case} {self.solver} {self.grid}{options} dt={self.dt:g} s: "
                f"{self.status}, {self.steps} steps, max |v_tip| = {self.max_abs_v_tip:.6g} "
                f"{self.length_unit}, cpu {self.cpu_s:.3g} s>")

    @property
    def metadata(self) -> dict:
        return {"case": self.case, "solver": self.solver, "grid": self.grid, "dt": self.dt,
                "options": dict(self.options), "units": self.units,
                "length_unit": self.length_unit, "status": self.status, "steps": self.steps,
                "t_diverged": self.t_diverged, "max_abs_v_tip": self.max_abs_v_tip,
                "beyond_model_range": self.beyond_model_range, "cpu_s": self.cpu_s,
                "compile_s": self.compile_s, "snapshot_s": self.snapshot_s,
                **(self.error_estimate.as_dict() if self.error_estimate else {})}  # fmt: skip

    def to_pandas(self):
        """A DataFrame of t, v_tip, x1 with the metadata in ``.attrs``; with ``loads=True``
        also the loads' columns (``qrbench.solvers.loads.COLUMNS``), each "not reported"
        where the method reports none, and only the samples that have them."""
        import pandas as pd

        frame = pd.DataFrame(trace(self.t, self.v_tip, self.x1, self.loads, self.asked_loads))
        frame.attrs.update(self.metadata)
        return frame

    def plot(self, ax=None):
        """The tip deflection against time on ``ax`` (a new figure's Axes by default);
        returns the Axes."""
        import matplotlib.pyplot as plt

        if ax is None:  # constrained: the axis labels stay inside the saved figure
            _, ax = plt.subplots(figsize=(8, 3.5), layout="constrained")
        label = f"{self.case} {self.solver} {self.grid}, dt = {self.dt:g} s"
        if self.status == "diverged":
            label += f" (diverged at {self.t_diverged:.4g} s)"
        ax.plot(self.t, self.v_tip, lw=0.8, label=label)
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"v(L, t) [{self.length_unit}]")
        ax.grid(alpha=0.3)
        # above the axes, off the data (inside, it covered a peak)
        ax.legend(fontsize=8, loc="lower left", bbox_to_anchor=(0.0, 1.0), frameon=False)
        return ax


def run(case: str | Path | Mechanism, solver: str | Solver, grid: str | tuple, dt: float,
        revolutions: float = 5.0, t_eval=None, samples: int = 4001, snapshots: int = 0,
        estimate_error: bool = False, loads: bool = False, **options) -> Result:  # fmt: skip
    """Integrate from rest at theta = 0 over ``revolutions`` crank revolutions with step dt
    [s]. Samples: about ``samples`` uniform ones ending at t_end, or the times ``t_eval``
    [s] (whole numbers of steps). ``options`` are the solver's (e.g. strict_geometry=True).
    The scheme's stability is not checked here: ``Solver.stability`` predicts it.
    ``estimate_error``: also estimate the run's relative max error of v_tip from the
    method's own refinement (``Result.error_estimate``, ``qrbench.solvers.estimate``;
    the refinement runs cost a few times the run, ``cost_ratio`` says how many).
    ``loads``: also the loads at every sample (``Result.loads``, ``qrbench.solvers.loads``;
    None where the method reports none), made after the timed solve."""
    mech = case if isinstance(case, Mechanism) else load_case(case)
    if mech.theta_dot == 0.0:
        raise SolverError("run: theta_dot = 0 has no crank revolution (give t_eval or a speed)")
    method = solver if isinstance(solver, Solver) else registry.get(solver)(**options)
    spec = method.parse_grid(grid)
    t_end = revolutions * mech.period
    sol = method.solve(mech, spec, dt, t_end, samples=samples, snapshots=snapshots,
                       t_eval=t_eval, loads=loads)  # fmt: skip
    estimate = estimate_run_error(method, mech, spec, dt, sol) if estimate_error else None
    return Result(case=mech.name or "case", solver=method.name, grid=method.grid_str(spec),
                  dt=dt, options=dict(method.opts), units=mech.units,
                  length_unit=mech.length_unit, solution=sol,
                  error_estimate=estimate, asked_loads=loads)  # fmt: skip


def plan(case: str | Path | Mechanism, solver: str | Solver, dt: float | None = None,
         grid: str | tuple | None = None, max_grid: int | None = None, **options):  # fmt: skip
    """The planner as a DataFrame: every grid up to ``max_grid`` per integer at step dt [s],
    or one ``grid``, its criterion numbers, verdict (``stable``, ``violated``) and largest
    stable step ``dt_max`` [s] (inf: no limit). With ``grid`` and no dt, the step is the
    planner's default (``planner.default_step``: the largest stable one, or the one that
    follows the three lowest modes to 2 %), in the ``dt`` column as for every row."""
    import pandas as pd

    from qrbench.solvers import planner

    mech = case if isinstance(case, Mechanism) else load_case(case)
    method = solver if isinstance(solver, Solver) else registry.get(solver)(**options)
    if grid is not None:
        spec = method.parse_grid(grid)
        if dt is None:
            dt = planner.default_step(method, mech, spec)[0]
        rows = [planner.row(method, mech, spec, dt)]
    elif dt is None:
        raise SolverError("plan: give dt to list the grids, or grid for one grid's step")
    else:
        rows = planner.plan(method, mech, dt, max_grid)
    return pd.DataFrame([{"dt": dt, **r} for r in rows])


def full_bench(out: str | Path, cases: list[str] | None = None,
               solvers: list[str] | None = None, quick: bool = False,
               workers: int | None = None, refresh: bool = False, wait: bool = True,
               targets: tuple[float, ...] | None = None, max_run_s: float | None = None,
               scheduler: str | None = None, studies: bool | None = None,
               metrics: tuple[str, ...] = ()) -> dict:  # fmt: skip
    """A bench (``qrbench.harness.runner.run_bench``; ``metrics``: the quantities searched
    beyond the matrix's, ``references.METRICS``) and, for the whole built-in matrix
    (or ``studies=True``), the studies its report shows: the Floquet charts and the check
    of the error estimates, under the bench folder's lock. Returns the bench's results
    (``frame``, ``search``, ``out``, ``runs``, ``measured``)."""
    from qrbench.harness.runner import run_bench

    def with_studies(plan, workers: int, lock_fd: int) -> None:
        from qrbench.studies.estimates import estimate_study
        from qrbench.studies.floquet import studies as floquet_studies

        floquet_studies(plan.out, plan.quick, plan.fresh_after)
        estimate_study(plan.out, plan.quick, plan.fresh_after, workers, lock_fd)

    full = studies if studies is not None else (cases is None and solvers is None)
    return run_bench(Path(out), cases=cases, solvers=solvers, quick=quick, workers=workers,
                     refresh=refresh, wait=wait, targets=targets, max_run_s=max_run_s,
                     scheduler=scheduler, then=with_studies if full else None,
                     metrics=metrics)  # fmt: skip


def bench(out: str | Path, cases: list[str] | None = None, solvers: list[str] | None = None,
          quick: bool = False, targets: tuple[float, ...] | None = None,
          max_run_s: float | None = None, workers: int | None = None,
          scheduler: str | None = None):  # fmt: skip
    """``qrbench bench`` from Python: the search over each selected case (names or case
    files) and solver, into the folder ``out`` (rows already there with the same identity
    are reused); returns the results table, one row per run (``cpu_s_min``, ``cost_s``,
    ``cpu_ratio``, ``err_claim``, ``status``, ...). ``targets`` (relative errors) and
    ``max_run_s`` override the search settings of the matrix; ``scheduler`` runs the
    tasks on a Dask cluster. It builds no report and removes an older ``index.html``
    (``qrbench report --out`` builds one)."""
    return full_bench(out, cases=cases, solvers=solvers, quick=quick, workers=workers,
                      targets=targets, max_run_s=max_run_s, scheduler=scheduler)["frame"]


def advise(case: str | Path, tol: float, out: str | Path = "reports/out",
           solvers: list[str] | None = None, budget_s: float | None = None):  # fmt: skip
    """``qrbench advise`` from Python: each solver's cheapest run within ``tol`` on the
    case (a name or case file), found by the frontier search within ``budget_s`` CPU
    seconds, rows in (and reused from) ``out``; returns ``qrbench.harness.advice.Advice`` (its
    ``table`` ranked cheapest first, ``advice`` one line)."""
    from qrbench.harness.advice import advise as _advise
    from qrbench.harness.runner import bench_folder

    return _advise(str(case), tol, bench_folder(Path(out)), solvers, budget_s)
