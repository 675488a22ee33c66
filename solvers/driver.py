"""The shared driver every method runs through (``Solver.solve``): the request checked, the
step count, sample and snapshot steps laid out, one-off setup and compilation outside the
timed solve, the time loop timed in process CPU, and its output held to the contract of
``Solver.integrate`` (the divergence rule applied to the samples too, NaN trimmed) before it
becomes a ``Solution``."""

from __future__ import annotations

import dataclasses
import math
import os
import resource
import time
import weakref
from time import process_time as _process_time

import numpy as np

from qrbench.solvers.loop import running
from qrbench.solvers.results import Raw, Solution, SolverError

MAX_STEPS = 2e9  # no run takes more steps than this
SMALL_DEFLECTION = 0.1  # of L: beyond it the model's linear beam theory does not hold
PROGRESS_AFTER_S = 2.0  # a run still going after this long shows its progress on stderr
MIN_STEPS_PER_REV = 8  # a step longer than an eighth of a revolution resolves nothing
WORK_LIMIT = 2e10  # steps x unknowns the CLI runs without --force (minutes of CPU)
MEMORY_FRACTION = 0.5  # of the machine's memory a run may plan to hold without --force
_WARM: weakref.WeakSet = weakref.WeakSet()  # the solvers whose first solve is done


def _warm_up(solver, first) -> float:
    """``first()``, a two-step solve that compiles the solver's loops (or loads them from
    numba's cache) outside the timed solve, unless ``solver`` has solved before; its wall
    time [s]. The driver's own state: nothing is set on the solver (a plug-in whose
    ``__init__`` skips Solver's still solves)."""
    try:
        if solver in _WARM:
            return 0.0
    except TypeError:  # unhashable (an __eq__ without __hash__): warmed every time
        pass
    w0 = time.perf_counter()
    first()
    spent = time.perf_counter() - w0
    try:
        _WARM.add(solver)
    except TypeError:
        pass
    return spent


def cpu_clock() -> float:
    """CPU time [s] of this process and of its children that have ended: work a solve
    hands to a child process counts in its time. The clock is bound at import, so a
    plug-in that replaces ``time.process_time`` changes no timing."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return _process_time() + children.ru_utime + children.ru_stime


def solve(solver, mech, grid, dt: float, t_end: float, samples: int, snapshots: int,
          sample_dt: float | None, t_eval: np.ndarray | None, max_work: float | None,
          interruptible: bool, loads: bool | np.ndarray = False) -> Solution:  # fmt: skip
    """``Solver.solve`` of ``solver`` (its docstring says what each argument asks)."""
    grid = solver.parse_grid(grid)
    solver.check_model(mech)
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
    if max_work is not None and n_steps * solver.size(grid) > max_work:
        raise SolverError(f"{n_steps} steps x {solver.size(grid)} unknowns = "
                          f"{n_steps * solver.size(grid):.3g}, more than {max_work:.0e} "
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
        kept = min(snapshots, n_steps + 1) + (n_samples if loads is True else
                                              np.size(loads) if loads is not False else 0)
        check_memory(solver.size(grid), n_samples, kept)
    if t_eval is not None:
        sample_steps = steps_at(np.asarray(t_eval, float), dt, n_steps)
    elif sample_dt is None:
        sample_steps = even_steps(n_steps, samples)
    else:
        sample_steps = np.arange(0, n_steps + 1, stride, dtype=np.int64)
    snap_steps = even_steps(n_steps, snapshots) if snapshots else np.zeros(0, np.int64)
    load_steps = (sample_steps if loads is True else np.zeros(0, np.int64) if loads is False
                  else steps_at(np.asarray(loads, float), dt, n_steps, "loads"))  # fmt: skip
    # the steps whose states the loop keeps: the snapshots', and the loads'
    kept_steps = np.union1d(snap_steps, load_steps)
    v_bound = solver.divergence_bound(mech)
    s0 = cpu_clock()
    solver.setup(mech, grid)
    setup_s = cpu_clock() - s0
    compile_s = _warm_up(solver, lambda: solver.integrate(
        mech, grid, dt, 2, even_steps(2, 2), np.zeros(0, np.int64), v_bound))
    args = (mech, grid, dt, n_steps, sample_steps, kept_steps, v_bound)
    c0 = cpu_clock()
    raw, interrupted = (interruptibly(solver.integrate, args, n_steps) if interruptible
                        else (solver.integrate(*args), False))  # fmt: skip
    cpu_s = cpu_clock() - c0
    if not (math.isfinite(cpu_s) and cpu_s >= 0.0):
        raise SolverError(f"{solver.name}: the solve's CPU time read {cpu_s!r} s (the process "
                          "clock went back: something in the solve changed it); no time to "
                          "record")  # fmt: skip
    p0 = cpu_clock()
    found = None
    if loads is not False:
        found = solver.loads(mech, grid, dt, load_steps, kept_at(raw, kept_steps, load_steps))
    loads_s = cpu_clock() - p0
    p0 = cpu_clock()
    raw = kept_at(raw, kept_steps, snap_steps)
    if snap_steps.size:
        x_snap, v_snap = solver.profiles(mech, grid, dt, snap_steps, raw)
        raw = dataclasses.replace(raw, x_snap=x_snap, v_snap=v_snap)
    snapshot_s = cpu_clock() - p0
    sol = solution(solver, mech, dt, n_steps, sample_steps, snap_steps, raw, cpu_s, compile_s,
                   v_bound, interrupted)  # fmt: skip
    sol.snapshot_s, sol.loads_s, sol.setup_s = snapshot_s, loads_s, setup_s
    if found is not None:
        done = load_steps <= sol.steps
        finite = np.all([np.isfinite(v) for v in found.columns().values()], axis=0)
        sol.loads = found.where(done & finite)
    return sol


def kept_at(raw: Raw, kept_steps: np.ndarray, steps: np.ndarray) -> Raw:
    """``raw`` with its kept states (``snap_state``, ``x_snap``, ``v_snap``) at ``steps``
    alone, a subset of the ``kept_steps`` the loop kept them at (a plug-in's array of
    another length is none: ``solution`` treats it as no profiles, as before)."""
    if steps.size == kept_steps.size:
        return raw
    at = np.searchsorted(kept_steps, steps)

    def rows(kept: np.ndarray | None) -> np.ndarray | None:
        held = None if kept is None else np.asarray(kept)
        return held[at] if held is not None and len(held) == kept_steps.size else None

    return dataclasses.replace(raw, snap_state=rows(raw.snap_state), x_snap=rows(raw.x_snap),
                               v_snap=rows(raw.v_snap))  # fmt: skip


def checked(solver, raw: Raw, n_steps: int, sample_steps: np.ndarray, v_bound: float,
            interrupted: bool = False) -> Raw:  # fmt: skip
    """``raw`` held to the contract of ``integrate`` whoever wrote it: one finite tip
    value per requested step, the divergence rule applied to the samples too (a plug-in
    that returns NaN or a value past v_bound has diverged there, not completed), and every
    one of ``n_steps`` taken unless it diverged or was interrupted (a run that stopped
    short is never "completed")."""
    v_tip = np.asarray(raw.v_tip, dtype=float)
    if v_tip.shape != sample_steps.shape:
        raise SolverError(f"{solver.name}: integrate returned tip samples of shape "
                          f"{v_tip.shape} for {sample_steps.size} requested steps")
    if not isinstance(raw.steps_done, int | np.integer) or isinstance(raw.steps_done, bool):
        raise SolverError(f"{solver.name}: integrate returned steps_done = {raw.steps_done!r}, "
                          "not a count of steps (Raw(v_tip, steps_done, diverged, ...))")
    steps, diverged = int(raw.steps_done), bool(raw.diverged)
    if not 0 <= steps <= n_steps:
        raise SolverError(f"{solver.name}: integrate says it took {steps} steps of "
                          f"{n_steps}")  # fmt: skip
    bad = (sample_steps <= steps) & ~(np.abs(v_tip) <= v_bound)  # NaN fails the comparison
    if bad.any():
        first = int(np.argmax(bad))
        v_tip = v_tip.copy()
        v_tip[first:] = np.nan
        if not diverged or sample_steps[first] < steps:
            steps, diverged = int(sample_steps[first]), True
    if steps < n_steps and not (diverged or interrupted):
        raise SolverError(f"{solver.name}: integrate stopped after {steps} of {n_steps} steps "
                          "without diverging or being interrupted")  # fmt: skip
    return dataclasses.replace(raw, v_tip=v_tip, steps_done=steps, diverged=diverged)


def solution(solver, mech, dt, n_steps, sample_steps, snap_steps, raw: Raw, cpu_s, compile_s,
             v_bound: float, interrupted: bool = False) -> Solution:  # fmt: skip
    """The ``Solution`` of a checked ``raw``. Its peak is the largest of the solver's own
    (over every step) and its samples', and for a diverged run at least ``v_bound``: the
    value that stopped it lay beyond (a run that diverged at its first step once reported
    a peak of 0)."""
    raw = checked(solver, raw, n_steps, sample_steps, v_bound, interrupted)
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
    elif snap_steps.size and raw.x_snap is not None and raw.v_snap is not None:
        ok = snap_steps <= raw.steps_done
        ok &= np.all(np.isfinite(raw.v_snap), axis=1)
        t_snap, x_snap, v_snap = snap_steps[ok] * dt, raw.x_snap[ok], raw.v_snap[ok]
    peak = float(np.max(np.abs(v_tip))) if v_tip.size else 0.0
    if math.isfinite(raw.peak):
        peak = max(peak, abs(float(raw.peak)))
    if raw.diverged:
        peak = max(peak, v_bound)
    status = ("diverged" if raw.diverged else
              "interrupted" if raw.steps_done < n_steps else "completed")  # fmt: skip
    return Solution(
        t=t,
        v_tip=v_tip,
        x1=solver.x1_at(mech, t),
        status=status,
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


def interruptibly(integrate, args, n_steps: int) -> tuple[Raw, bool]:
    """Run ``integrate(*args)`` in a worker thread (the compiled loops release the GIL);
    on KeyboardInterrupt in this thread, raise the run's own stop flag (``loop.stop_flag``
    in the worker thread), wait for the loop to return what it has, and report it as
    interrupted. A run still going after PROGRESS_AFTER_S shows its progress on stderr (a
    bar on a terminal, a line every 30 s in a log), from the step the solver writes into
    flag[1]; one that writes none still shows it is under way."""
    import threading

    from qrbench.solvers.progress import Progress

    box: dict = {}
    # an Event, not Thread.join: a join interrupted by Ctrl-C can leave the thread marked
    # as finished while it still runs (CPython before 3.13)
    finished = threading.Event()

    stop = np.zeros(2, np.int64)  # this run's, not the process's: runs in other threads go on

    def work() -> None:
        try:
            with running(stop):
                box["raw"] = integrate(*args)
        except BaseException as exc:  # noqa: BLE001 - handed to the caller's thread
            box["error"] = exc
        finally:
            finished.set()

    interrupted = False
    started, bar = time.monotonic(), None
    threading.Thread(target=work, name="qrbench-solve", daemon=True).start()
    try:
        while not finished.wait(0.1):
            if bar is None and time.monotonic() - started > PROGRESS_AFTER_S:
                bar = Progress(n_steps, "run", unit="step", started=started)
            if bar is not None:
                bar.update(done=int(stop[1]))
    except KeyboardInterrupt:
        interrupted = True
        stop[0] = 1
        while not finished.wait(0.1):
            pass
    finally:
        if bar is not None:
            bar.close()
    if "error" in box:
        raise box["error"]
    return box["raw"], interrupted


def even_steps(n_steps: int, count: int) -> np.ndarray:
    """About ``count`` step indices 0, s, 2s, ..., n_steps, within a quarter of ``count``:
    the stride s is the divisor of n_steps nearest (by ratio) to n_steps / (count - 1)
    among those within a factor 1.25 of it, so the samples are uniform and end at the last
    step; where there is none, s = ceil(n_steps / (count - 1)) and the last step is added
    after the uniform ones (a shorter last interval). (Divisors up to four times that once
    gave 378 samples for 777.)"""
    ideal = max(1.0, n_steps / max(1, count - 1))
    near = [d for d in divisors(n_steps) if ideal / 1.25 <= d <= 1.25 * ideal]
    stride = min(near, key=lambda d: abs(math.log(d / ideal))) if near else math.ceil(ideal)
    steps = np.arange(0, n_steps + 1, stride, dtype=np.int64)
    return steps if steps[-1] == n_steps else np.append(steps, n_steps)


def check_memory(unknowns: int, n_samples: int, n_snapshots: int) -> None:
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


def divisors(n: int) -> list[int]:
    """Every divisor of n >= 1, by trial division up to sqrt(n) (4.5e4 for MAX_STEPS)."""
    small = [d for d in range(1, math.isqrt(n) + 1) if n % d == 0]
    return small + [n // d for d in reversed(small) if d * d != n]


def steps_at(t_eval: np.ndarray, dt: float, n_steps: int, what: str = "t_eval") -> np.ndarray:
    """Step indices of the requested times (``what``: the argument that asked for them, as
    errors name it); each must be a whole number of steps."""
    if t_eval.ndim != 1 or t_eval.size == 0 or not np.all(np.isfinite(t_eval)):
        raise SolverError(f"{what}: must be a non-empty 1-d array of finite times")
    if t_eval.min() < 0.0 or t_eval.max() > (n_steps + 1e-6) * dt:
        raise SolverError(f"{what}: times must lie within [0, t_end = {n_steps * dt:.6g} s], "
                          f"got {t_eval.min():.6g} .. {t_eval.max():.6g} s")  # fmt: skip
    steps = np.round(t_eval / dt).astype(np.int64)
    off = np.abs(steps * dt - t_eval) > 1e-6 * dt
    if off.any():
        raise SolverError(f"{what}: {t_eval[off][0]!r} s is not a whole number of steps of "
                          f"dt = {dt!r} s")  # fmt: skip
    if steps.min() < 0 or steps.max() > n_steps or np.any(np.diff(steps) <= 0):
        raise SolverError(f"{what}: times must increase strictly and lie within [0, t_end]")
    return steps
