"""The timing protocol: a run's solve repeated after compilation and timed in process CPU
time of the solve alone (at least MIN_REPEATS samples, more while they add up to less than
MIN_TOTAL_S, at most MAX_REPEATS), each sample paired with a calibration loop timed just
before it on the same worker (``calibration``); a run shorter than BATCH_S is solved in
batches, a sample being a batch's mean, so the timer's resolution and the call's own
overhead do not decide. A row records the samples' minimum, median and quartiles, the
calibration's minimum, and the median and quartiles of the paired ratios sample /
calibration (``cpu_ratio``: the run in calibration loops, comparable across machines and
moments), from which ``cost_s``, what the search and the report weigh. Also: its peak
resident memory, and the wall-clock limit on any one run."""

from __future__ import annotations

import math
import os
import resource
import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import numpy as np

from qrbench.timing import calibration

T = TypeVar("T")  # what a function run within the limit returns

MIN_REPEATS, MAX_REPEATS, MIN_TOTAL_S = 3, 15, 0.5
BATCH_S = 1e-3  # a sample is at least this long: shorter runs are solved in batches


def protocol_cost(run_s: float) -> float:
    """CPU time [s] ``timed_solves`` spends on a run of ``run_s`` s: the solves of its
    samples (at least MIN_REPEATS, more up to MIN_TOTAL_S, at most MAX_REPEATS; a sample of
    a run shorter than BATCH_S is a batch of solves) and their calibrations."""
    if run_s <= 0.0:
        return 0.0
    sample = max(run_s, batch_of(run_s) * run_s)
    repeats = max(MIN_REPEATS, min(MAX_REPEATS, -int(-MIN_TOTAL_S // sample)))
    first = run_s + 2 * BATCH_S if batch_of(run_s) > 1 else 0.0  # a batched run's sizing
    return repeats * sample + first + (repeats + 1) * CALIBRATION_S


CALIBRATION_S = 1.1e-3  # about one calibration loop, for the cost prediction above

# A run's cost as the bench compares it: its CPU time in calibration loops (the median of
# the ratios of each sample to the calibration timed just before it) times NOMINAL_CAL_S,
# i.e. CPU seconds on a machine whose loop takes that long (about this project's AMD EPYC).
# Raw CPU times of one run on one machine swing between speeds that the calibration follows
# (docs/harness/timing.md); the ratio cancels them and a slower machine alike.
NOMINAL_CAL_S = 1.0e-3
# Costs closer than this factor are not told apart: one run's calibrated cost still moves
# between two benches of the same code (one process's memory layout, which the calibration
# does not see; docs/harness/timing.md). ``qrbench compare`` calls no smaller change
# significant, and the time-to-accuracy table calls methods this close a tie.
NOISE = 1.5


def tied(a, b):
    """Whether costs ``a`` and ``b`` (numbers or arrays) are closer than NOISE, either way
    round: a tie, not a ranking."""
    return np.maximum(a, b) < NOISE * np.minimum(a, b)


def batch_of(run_s: float) -> int:
    """Solves per sample for a run of ``run_s`` s: enough to last BATCH_S."""
    return 1 if run_s >= BATCH_S else min(1000, math.ceil(BATCH_S / max(run_s, 1e-6)))


@dataclass(frozen=True)
class Timing:
    """A run's timed samples [CPU s per solve] and the calibrations timed before each."""

    samples: tuple[float, ...]
    calibrations: tuple[float, ...]
    batch: int
    compile_s: float

    def columns(self) -> dict:
        """The row's timing columns: CPU seconds (minimum, quartiles, median, maximum, the
        samples), the calibration's, the paired ratios' median and quartiles
        (``cpu_ratio``), and ``cost_s``, the ratio in NOMINAL_CAL_S seconds."""
        q1, med, q3 = np.percentile(self.samples, [25, 50, 75])
        paired = np.asarray(self.samples) / np.asarray(self.calibrations)
        r1, ratio, r3 = np.percentile(paired, [25, 50, 75])
        return {"cpu_s_min": min(self.samples), "cpu_s_median": float(med),
                "cpu_s_q1": float(q1), "cpu_s_q3": float(q3), "cpu_s_max": max(self.samples),
                "repeats": len(self.samples), "batch": self.batch,
                "cpu_samples": " ".join(f"{s:.6g}" for s in self.samples),
                "cal_samples": " ".join(f"{s:.6g}" for s in self.calibrations),
                "cal_s_min": min(self.calibrations),
                "cal_s_median": float(np.median(self.calibrations)),
                "cpu_ratio": float(ratio), "cpu_ratio_q1": float(r1),
                "cpu_ratio_q3": float(r3), "cost_s": float(ratio) * NOMINAL_CAL_S,
                "compile_s": self.compile_s}  # fmt: skip


def timed_solves(solver, mech, grid, dt, t_end, sample_dt, loads=False):
    """The solution and its ``Timing`` (the timing protocol); the solution is the first
    solve's, with the ``loads`` it asks for (``Solver.solve``), made after its timed loop."""
    slow = conditions().factor(solver.name) * calibration.machine_slowdown()

    def solve_s(loads=False):
        sol = solver.solve(mech, grid, dt, t_end, sample_dt=sample_dt, loads=loads)
        spent = sol.cpu_s
        for _ in range(slow - 1):  # an injected slowdown counts in the timing it slows
            spent += solver.solve(mech, grid, dt, t_end, sample_dt=sample_dt).cpu_s
        return sol, spent

    calibration.warm()
    cal = calibration.calibration_s()
    sol, first = solve_s(loads)
    compile_s = sol.compile_s
    batch = batch_of(first / slow)
    # a short run's first solves are slow (cold caches; sized on the second, batches lasted
    # a third of BATCH_S): the batch is sized again on two trial batches
    for _ in range(2 if batch > 1 else 0):
        batch = batch_of(sum(solve_s()[1] for _ in range(batch)) / batch / slow)
    samples, cals = ([first], [cal]) if batch == 1 else ([], [])  # a batch starts afresh
    while len(samples) < MIN_REPEATS or (sum(samples) * batch < MIN_TOTAL_S
                                         and len(samples) < MAX_REPEATS):  # fmt: skip
        cals.append(calibration.calibration_s())
        spent = 0.0
        for _ in range(batch):
            spent += solve_s()[1]
        samples.append(spent / batch)
    return sol, Timing(tuple(samples), tuple(cals), batch, compile_s)


def reset_peak_rss() -> None:
    """Start a run's peak resident memory afresh (Linux: VmHWM; elsewhere a no-op)."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        pass


def peak_rss_mb() -> float:
    """Peak resident memory since the last reset [MB] (the process's lifetime peak where
    the kernel cannot reset it)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


# wall-clock seconds a run (a stability verdict; a row's solves and repeats; a sweep point) may
# take before it fails (``within_limit``); QRBENCH_RUN_LIMIT_S sets another
RUN_LIMIT_S = 600.0


class SettingError(ValueError):
    """An environment setting (QRBENCH_RUN_LIMIT_S, QRBENCH_SLOWDOWN) that cannot be used:
    one line for the user."""


def seconds_from_env(name: str, default: float) -> float:
    """A duration [s] set by the environment variable ``name`` (``default`` where unset);
    SettingError, one line, for anything but a finite number > 0."""
    text = os.environ.get(name, str(default)).strip()
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise SettingError(f"{name} must be a number of seconds > 0, got {text!r}")
    return value


@dataclass(frozen=True)
class Conditions:
    """What a row is measured under besides its run and the code: the per-run wall-time
    limit [s] (QRBENCH_RUN_LIMIT_S; a run that passes it is a failed row) and the injected
    slowdown (QRBENCH_SLOWDOWN, a factor for every solver, "3", or per solver,
    "fem=2,galerkin=3": a regression of the code, emulated). Both decide what a row holds, so
    both are in its key (``key``): a row failed under a limit of 0.05 s, or timed with its
    solves done three times, is never reused by a bench without them. A bench reads them
    once, in its own process, and hands them to every task (``under``): a plug-in that sets
    ``os.environ`` in a worker changes no later row."""

    run_limit_s: float = RUN_LIMIT_S
    slowdown: str = "1"

    @classmethod
    def from_env(cls) -> Conditions:
        found = cls(seconds_from_env("QRBENCH_RUN_LIMIT_S", RUN_LIMIT_S),
                    os.environ.get("QRBENCH_SLOWDOWN", "1").strip() or "1")
        found.factors()  # a malformed slowdown is one line now, not a failure in a worker
        try:
            calibration.machine_slowdown()  # likewise the emulated machine's
        except ValueError as exc:
            raise SettingError(str(exc)) from None
        return found

    def factors(self) -> dict[str, int]:
        """The slowdown per solver name ("*" for every solver)."""
        text = self.slowdown
        try:
            parts = [("*", text)] if "=" not in text else [
                tuple(part.split("=", 1)) for part in text.split(",") if part.strip()]
            found = {name.strip(): int(k) for name, k in parts}
        except ValueError:  # a part without "=", or a factor that is no whole number
            found = {}
        if not found or min(found.values()) < 1:
            raise SettingError("QRBENCH_SLOWDOWN must be a whole factor >= 1 (\"3\") or factors "
                             f"per solver (\"fem=2,galerkin=3\"), got {text!r}")  # fmt: skip
        return found

    def factor(self, solver_name: str) -> int:
        """The injected slowdown of ``solver_name``'s solves."""
        f = self.factors()
        return f.get(solver_name, f.get("*", 1))

    def key(self, solver_name: str) -> dict:
        """What of the conditions determines ``solver_name``'s rows (``identity.run_key``)."""
        return {"run_limit_s": self.run_limit_s, "slowdown": self.factor(solver_name)}


_handed: Conditions | None = None  # the conditions a bench handed to this task (``under``)
STOP_GRACE_S = 2.0  # how long a timed-out run is given to end once told to
RUN_THREAD = "qrbench-run"  # the name of the thread a run under a limit runs in
_stuck = False  # a timed-out run neither stopped nor demoted runs in this process
_cpu_until = math.inf  # this process's CPU time [s] past which a run is stopped (``cpu_budget``)
POLL_S = 0.05  # how often a run under a CPU budget has the process's CPU time looked at


class OutOfBudget(Exception):
    """A run stopped because the CPU budget it ran under (``cpu_budget``) was spent: the
    run has no result, so no row is stored for it (a failed row would be reused by a
    search with a larger budget)."""


@contextmanager
def cpu_budget(seconds: float):
    """Within the block, a run still going once this process has used ``seconds`` more CPU
    time [s] is stopped (``within_limit``) with OutOfBudget: a search's budget bounds even a
    run that never returns and spins, not only the runs it chooses to start."""
    global _cpu_until
    before = _cpu_until
    _cpu_until = min(before, time.process_time() + seconds)
    try:
        yield
    finally:
        _cpu_until = before


def conditions() -> Conditions:
    """The conditions of the run being made: those its bench handed over, else the
    environment's (a run outside a bench, or the bench's own process)."""
    return _handed if _handed is not None else Conditions.from_env()


def under(handed: Conditions, fn, *args):
    """``fn(*args)`` under the conditions ``handed`` (a task of a bench, in a worker). A
    worker in which a timed-out run could be neither stopped nor demoted (not Linux) ends
    once its task is done (its rows are stored; the bench runs what it had left
    elsewhere, reusing them): the stuck run would take CPU from every later run timed
    there."""
    global _handed
    before, _handed = _handed, handed
    try:
        return fn(*args)
    finally:
        _handed = before
        if _stuck:
            os._exit(70)  # EX_SOFTWARE: the process cannot time runs any more


def _stopped(thread) -> bool:
    """Tell a timed-out run's ``thread`` to end (SystemExit raised in it at its next
    bytecode: a Python loop that never returns stops there; one waiting in a C call, or
    in compiled code without the GIL, does not) and whether it ended within
    STOP_GRACE_S."""
    import ctypes

    ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(thread.ident),
                                               ctypes.py_object(SystemExit))  # fmt: skip
    thread.join(STOP_GRACE_S)
    return not thread.is_alive()


def _demoted(thread) -> bool:
    """Put a run that could not be stopped on Linux's SCHED_IDLE policy, and whether that
    was done: it then runs only where its core would otherwise idle, taking next to no
    CPU from the runs timed after it beside it."""
    try:
        os.sched_setscheduler(thread.native_id, os.SCHED_IDLE, os.sched_param(0))
    except (AttributeError, OSError):  # not Linux, or the thread ended meanwhile
        return not thread.is_alive()
    return True


def within_limit(fn: Callable[..., T], *args, **kwargs) -> T:
    """``fn(*args, **kwargs)`` in a thread of its own, TimeoutError after the run limit
    (``Conditions.run_limit_s``) of wall time, OutOfBudget once a CPU budget
    (``cpu_budget``) is spent: a run that never returns (a plug-in's solve that sleeps,
    waits or spins forever) fails instead of holding the bench or the sweep. A thread,
    not a signal: Dask runs sweep points in worker threads, where no signal reaches. A
    run past the limit is told to stop (``_stopped``); one that cannot be is left behind
    on the idle policy (``_demoted``), or, where there is none, a bench's worker holding
    it ends after its task (``under``)."""
    import threading

    limit = conditions().run_limit_s
    box: dict = {}

    def target() -> None:
        try:
            box["value"] = fn(*args, **kwargs)
        except BaseException as exc:  # noqa: BLE001 - handed to the caller's thread
            box["error"] = exc

    thread = threading.Thread(target=target, daemon=True, name=RUN_THREAD)
    thread.start()
    deadline = time.monotonic() + limit
    spent = False
    while thread.is_alive():
        left = deadline - time.monotonic()
        spent = time.process_time() >= _cpu_until
        if left <= 0.0 or spent:
            break
        thread.join(left if math.isinf(_cpu_until) else min(left, POLL_S))
    if thread.is_alive():
        if not (_stopped(thread) or _demoted(thread)):
            global _stuck
            _stuck = True
        if spent:
            raise OutOfBudget("the run was still going when the CPU budget was spent")
        raise TimeoutError(f"the run took more than {limit:g} s of wall time (the per-run "
                           "limit, QRBENCH_RUN_LIMIT_S)")  # fmt: skip
    if "error" in box:
        raise box["error"]
    return box["value"]
