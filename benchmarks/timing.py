"""The timing protocol: a run's solve repeated after compilation and timed in process CPU
time of the solve alone (at least MIN_REPEATS repeats, more while they add up to less than
MIN_TOTAL_S, at most MAX_REPEATS; work-precision figures use the minimum), its peak
resident memory, and the wall-clock limit on any one run."""

from __future__ import annotations

import os
import resource
from pathlib import Path

MIN_REPEATS, MAX_REPEATS, MIN_TOTAL_S = 3, 15, 0.5


def protocol_cost(run_s: float) -> float:
    """CPU time [s] ``timed_solves`` spends on a run of ``run_s`` s: the first solve and
    the repeats it adds (at least MIN_REPEATS in all, more up to MIN_TOTAL_S, at most
    MAX_REPEATS)."""
    if run_s <= 0.0:
        return 0.0
    repeats = max(MIN_REPEATS, min(MAX_REPEATS, -int(-MIN_TOTAL_S // run_s)))
    return repeats * run_s


def timed_solves(solver, mech, grid, dt, t_end, sample_dt):
    """The solution and the CPU times of repeated solves (the timing protocol)."""
    sol = solver.solve(mech, grid, dt, t_end, sample_dt=sample_dt)
    compile_s = sol.compile_s
    cpu = [sol.cpu_s]
    slow = int(os.environ.get("QRBENCH_SLOWDOWN", "1"))
    while len(cpu) < MIN_REPEATS or (sum(cpu) < MIN_TOTAL_S and len(cpu) < MAX_REPEATS):
        sol = solver.solve(mech, grid, dt, t_end, sample_dt=sample_dt)
        spent = sol.cpu_s
        for _ in range(slow - 1):  # an injected slowdown counts in the timing it slows
            spent += solver.solve(mech, grid, dt, t_end, sample_dt=sample_dt).cpu_s
        cpu.append(spent)
    return sol, cpu, compile_s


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


def within_limit(fn, *args, **kwargs):
    """``fn(*args, **kwargs)`` in a thread of its own, TimeoutError after RUN_LIMIT_S
    (QRBENCH_RUN_LIMIT_S) of wall time: a run that never returns (a plug-in's solve that
    sleeps or waits forever) fails instead of holding the bench or the sweep. A thread,
    not a signal: Dask runs sweep points in worker threads, where no signal reaches; the
    stuck thread is left behind and ends with its process."""
    import threading

    limit = float(os.environ.get("QRBENCH_RUN_LIMIT_S", RUN_LIMIT_S))
    box: dict = {}

    def target() -> None:
        try:
            box["value"] = fn(*args, **kwargs)
        except BaseException as exc:  # noqa: BLE001 - handed to the caller's thread
            box["error"] = exc

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(limit)
    if thread.is_alive():
        raise TimeoutError(f"the run took more than {limit:g} s of wall time (the per-run "
                           "limit, QRBENCH_RUN_LIMIT_S)")  # fmt: skip
    if "error" in box:
        raise box["error"]
    return box["value"]
