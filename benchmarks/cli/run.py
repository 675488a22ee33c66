"""The commands about one mechanism and one run: ``cases``, ``solvers``, ``plan`` and
``run`` (with its outputs: tip history, JSON, spectrum, plot and animation)."""

from __future__ import annotations

import contextlib
import json
import math
import os
import sys
from dataclasses import fields

from qrbench import registry
from qrbench.cases import BUILTIN, DESCRIPTIONS, case_file, case_path, load_case
from qrbench.cli.args import EXIT_DIVERGED, EXIT_INTERRUPTED, UsageError
from qrbench.cli.lines import estimate_line, loads_line
from qrbench.cli.outputs import Output, check_outputs
from qrbench.execution.workers import Crashed, apart
from qrbench.records.io import atomic_write_table
from qrbench.solvers import driver, planner
from qrbench.solvers.base import SolverError
from qrbench.solvers.estimate import estimate_error
from qrbench.solvers.loads import COLUMNS as LOADS
from qrbench.solvers.loads import NOT_REPORTED, trace
from qrbench.solvers.loads import peaks as load_peaks
from qrbench.solvers.mechanism import Mechanism, MechanismError
from qrbench.solvers.section import STRESSES, load_section, stress_columns
from qrbench.solvers.signal import spectrum


def _split_settings(pairs: list[str], solver_cls) -> tuple[dict, dict]:
    """--set pairs -> (mechanism changes, solver options); unknown keys are errors."""
    mech_fields = {f.name: f for f in fields(Mechanism)}
    mech: dict[str, object] = {}
    opts: dict[str, str] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        key = key.strip()
        if not sep or not key:
            raise UsageError(f"--set: expected KEY=VALUE, got {pair!r}")
        if key == "units":
            raise UsageError("--set units: changing the unit system would relabel the "
                             "numbers without converting them; write a case file in those "
                             "units")  # fmt: skip
        if key in mech_fields:
            if key in ("units", "name"):
                mech[key] = value
            else:
                try:
                    mech[key] = float(value)
                except ValueError:
                    raise UsageError(f"--set {key}: must be a number, got {value!r}") from None
        elif key in solver_cls.options:
            opts[key] = value
        else:
            known = sorted(set(mech_fields) - {"name"} | set(solver_cls.options))
            raise UsageError(f"--set: unknown key {key!r} (known: {', '.join(known)})")
    return mech, opts


def _setup(args):
    solver_cls = registry.get(args.solver)
    mech_changes, opts = _split_settings(args.set, solver_cls)
    mech = load_case(args.case)
    if mech_changes:
        mech = mech.with_(**mech_changes)
    return mech, solver_cls(**opts)


def cmd_cases(args) -> int:
    if args.copy:
        return _copy_case(*args.copy)
    print(f"{'case':5} {'units':9} {'L':>8} {'H':>8} {'r':>8} {'EI':>11} {'rhoA':>10} "
          f"{'m_BC':>6} {'m_C':>5} {'theta_dot':>9}  description")  # fmt: skip
    for name in BUILTIN:
        m = load_case(name)
        print(
            f"{name:5} {m.units:9} {m.L:8.5g} {m.H:8.5g} {m.r:8.5g} {m.EI:11.5g} "
            f"{m.rhoA:10.5g} {m.m_BC:6.4g} {m.m_C:5.3g} {m.theta_dot:9.4g}  {DESCRIPTIONS[name]}"
        )
    return 0


def _copy_case(name: str, target: str) -> int:
    if name not in BUILTIN:
        raise UsageError(f"--copy: {name!r} is no built-in case ({', '.join(BUILTIN)})")
    if not target.endswith(".toml"):
        raise UsageError(f"--copy: {target}: a case file ends in .toml")
    text = case_path(name).read_text()
    try:
        with open(target, "x") as f:  # exclusive: a user's file is never replaced
            f.write(text)
    except FileExistsError:
        raise UsageError(f"--copy: {target} exists; it is left as it is") from None
    except OSError as exc:
        raise UsageError(f"--copy: {target}: {exc.strerror}") from None
    print(f"{target}: a copy of {name} to edit (qrbench run --case {target} ...)")
    return 0


def cmd_solvers(args) -> int:
    for name, cls in registry.survey().items():
        if isinstance(cls, SolverError):  # listed with the reason, the others still shown
            print(f"{name:14} unusable: {str(cls).removeprefix('solver: ')}")
            continue
        opts = ", ".join(f"{k}={v}" for k, v in cls.options.items()) or "no options"
        print(f"{name:14} grid {cls.grid_help}; {opts}")
    return 0


def _jsonable(value):
    """JSON has no infinity: a number that is not finite is null (for dt_max: no limit)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def cmd_plan(args) -> int:
    """``plan``. Its eigensolves are small (a few hundred unknowns) and many: on one BLAS
    thread each, since a thread per core spins against the machine's other work and made
    a plan of 1600 grids take minutes on a busy machine."""
    from threadpoolctl import threadpool_limits

    mech, solver = _setup(args)
    solver.check_model(mech)  # no verdict for damping the method does not model: run refuses
    if args.dt is None and not args.grid:
        raise UsageError("plan: give --dt to list the grids, or --grid for one grid's "
                         "largest stable step")  # fmt: skip
    dt, chosen = args.dt, ""
    with threadpool_limits(1):
        if args.grid:
            grid = solver.parse_grid(args.grid)
            if dt is None:
                dt, why = planner.default_step(solver, mech, grid)
                chosen = f" (no --dt: {why})"
            rows = [planner.row(solver, mech, grid, dt)]
        else:
            rows = planner.plan(solver, mech, dt, args.max_grid)
    if args.json:
        print(json.dumps([{"dt": dt, **{k: _jsonable(v) for k, v in r.items()}} for r in rows],
                         indent=1))  # fmt: skip
        return 0
    keys = [k for k in rows[0] if k not in ("grid", "stable", "violated")]
    print(f"{mech.name or args.case} {solver.name} dt = {dt:.4g} s{chosen}")
    print(f"{'grid':>8} {'stable':>7} " + " ".join(f"{k:>12}" for k in keys))
    for r in rows:
        cells = []
        for k in keys:
            v = r[k]
            cells.append(f"{str(v):>12}" if isinstance(v, bool) else f"{v:12.4g}")
        print(f"{r['grid']:>8} {('yes' if r['stable'] else 'no'):>7} " + " ".join(cells))
    if args.grid:
        if rows[0]["violated"]:
            print("not stable: " + "; ".join(rows[0]["violated"]))
        _print_accuracy(mech, dt, rows[0])
    return 0


def _print_accuracy(mech, dt: float, row: dict) -> None:
    """What the step resolves: the rod's lowest modes with their omega dt and a
    second-order step's period error, and where the grid's top mode stands."""
    omega = planner.lowest_modes(mech)
    print(f"accuracy at dt = {dt:.4g} s: the rod's lowest modes (shortest overhang, "
          f"x1 = H + r), period error about (omega dt)^2/12 for a second-order step")
    print(f"{'mode':>8} {'omega':>12} {'omega_dt':>12} {'period_err':>12}")
    for k, w in enumerate(omega, 1):
        print(f"{k:>8} {w:12.4g} {w * dt:12.4g} {(w * dt) ** 2 / 12:12.2%}")
    print(f"dt = {planner.accuracy_step(mech):.3g} s follows the three to about 2 %; "
          + ("the grid's top mode is not followed in time (omega_max dt = "
             f"{row['omega_max_dt']:.3g}): it is the stepping scheme that keeps it bounded"
             if row.get("omega_max_dt", 0) > 1 else "the grid's top mode is followed too"))


@contextlib.contextmanager
def _stdout_to_stderr():
    """For the block, whatever is written to stdout, by Python or to file descriptor 1
    itself (a plug-in's C code, ``os.write(1, ...)``), goes to stderr; yields the stream
    that still reaches the real stdout, for the JSON alone."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # not a file (a test's capture)
        fd = None
    if fd != 1:
        report = sys.stdout
        with contextlib.redirect_stdout(sys.stderr):
            yield report
        return
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(2, 1)
    try:
        with os.fdopen(os.dup(saved), "w") as report, contextlib.redirect_stdout(sys.stderr):
            yield report
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def cmd_run(args) -> int:
    """``run``; with ``--json`` whatever the solver writes to stdout goes to stderr, so
    stdout holds the JSON alone (a plug-in's prints, and its writes to descriptor 1, once
    broke it)."""
    with _stdout_to_stderr() if args.json else contextlib.nullcontext(sys.stdout) as report:
        try:
            return _run(args, report)
        except (UsageError, SolverError, MechanismError, OSError, KeyboardInterrupt):
            raise
        except Exception as exc:
            if args.solver in registry.builtin_names():
                raise  # this project's own bug: its traceback is the report
            # a plug-in's bug in a hook (stability, integrate, profiles): one line, as a
            # bench makes it a failed row
            raise SolverError(f"{args.solver}: the plug-in raised {type(exc).__name__}: "
                              f"{exc}") from None  # fmt: skip


TRACE_COLUMNS = ("t", "v_tip", "x1")  # run --out: the tip's history and the joint's place
LOADS_TRACE = TRACE_COLUMNS + tuple(LOADS)  # run --loads --out: and the loads at each sample
STRESS_TRACE = LOADS_TRACE + tuple(STRESSES)  # and the stresses, for a case with a section
SPECTRUM_COLUMNS = ("f_hz", "amplitude")  # run --spectrum


def _run(args, report) -> int:
    section = load_section(case_file(args.case)) if args.loads else None
    header = (STRESS_TRACE if section else LOADS_TRACE) if args.loads else TRACE_COLUMNS
    alike = tuple(h for h in (TRACE_COLUMNS, LOADS_TRACE, STRESS_TRACE) if h != header)
    check_outputs(Output(args.out, header, alike), Output(args.spectrum, SPECTRUM_COLUMNS),
                  Output(args.plot), Output(args.animate), inputs=(case_file(args.case),))
    if args.out or args.spectrum:
        import pandas  # noqa: F401 - loaded before the run, so a Ctrl-C'd run ends at once
    mech, solver = _setup(args)
    grid = solver.parse_grid(args.grid)
    verdict = solver.stability(mech, grid, args.dt)
    if not verdict.stable and not args.force:
        near = planner.nearest_stable(solver, mech, grid, args.dt)
        hint = f"; nearest admissible grids at this dt: {', '.join(near)}" if near else ""
        raise UsageError(
            f"{solver.name} grid {args.grid} at dt = {args.dt:g} s is predicted unstable: "
            f"{'; '.join(verdict.violated)}{hint} (use --force to run it anyway)"
        )
    if mech.theta_dot == 0.0:
        raise UsageError("--revolutions needs theta_dot > 0")
    snapshots = args.frames if args.animate else (8 if args.plot else 0)

    def compute():
        sol = solver.solve(mech, grid, args.dt, args.revolutions * mech.period, args.samples,
                           snapshots=snapshots,
                           max_work=None if args.force else driver.WORK_LIMIT,
                           interruptible=True, loads=args.loads)  # fmt: skip
        return sol, (estimate_error(solver, mech, grid, args.dt, sol)
                     if args.estimate_error else None)  # fmt: skip

    if args.solver in registry.builtin_names():
        sol, estimate = compute()
    else:  # a plug-in's crash in its compiled code ends a child process, not the command
        try:
            sol, estimate = apart(compute)
        except Crashed as exc:
            raise SolverError(f"{args.solver}: the plug-in's run ended its process ({exc}: "
                              "a crash in its compiled code); no result") from None
    title = f"{mech.name or args.case} {solver.name} {solver.grid_str(grid)}, dt = {args.dt:g} s"
    if args.plot or args.animate:
        from qrbench import pictures

        if args.plot:
            pictures.save_figure(pictures.run_figure(mech, pictures.fewer_snapshots(sol, 8), title),
                                 args.plot)  # fmt: skip
        if args.animate:
            if sol.t_snap is None or not sol.t_snap.size:
                raise UsageError(f"--animate: {solver.name} returns no whole-rod snapshots")
            try:
                pictures.animate(mech, sol, args.animate, title, args.magnify)
            except ValueError as exc:  # a magnification past what can be drawn
                raise UsageError(f"--animate: {exc}") from None
    if args.out:
        table = trace(sol.t, sol.v_tip, sol.x1, sol.loads, args.loads)
        atomic_write_table(args.out, stress_columns(section, table) if section else table)
    if args.spectrum and sol.t.size >= 4:
        f_hz, amp = spectrum(sol.t, sol.v_tip)
        atomic_write_table(args.spectrum, dict(zip(SPECTRUM_COLUMNS, (f_hz, amp), strict=True)))
    elif args.spectrum:
        print(f"qrbench: {args.spectrum} not written: {sol.t.size} finite samples are too "
              "few for a spectrum", file=sys.stderr)  # fmt: skip
    max_abs = sol.max_abs_v_tip
    summary = {
        "case": mech.name or args.case,
        "solver": solver.name,
        "grid": solver.grid_str(grid),
        "dt": args.dt,
        "status": sol.status,
        "t_diverged": sol.t_diverged,
        "steps": sol.steps,
        "max_abs_v_tip": max_abs,
        "units": mech.units,
        "length_unit": mech.length_unit,
        "cpu_s": sol.cpu_s,
        "compile_s": sol.compile_s,
        "snapshots": 0 if sol.t_snap is None else int(sol.t_snap.size),
        "snapshot_s": sol.snapshot_s,
        "predicted_stable": verdict.stable,
        "beyond_model_range": sol.beyond_model_range,
    }
    if args.loads:
        summary.update({"loads": NOT_REPORTED} if sol.loads is None else
                       {**load_peaks(sol.loads), "loads_s": sol.loads_s})  # fmt: skip
        if section and "max_abs_M_max" in summary:
            summary.update(max_abs_sigma=section.stress(summary["max_abs_M_max"]),
                           sigma_margin=section.margin(summary["max_abs_M_max"]))
    if estimate is not None:
        summary.update(estimate.as_dict())
    # a diverged run's peak is the bound it passed (the value that passed it is no number)
    at = ">=" if sol.status == "diverged" else "="
    if args.json:
        print(json.dumps(summary), file=report)
    else:
        tail = f" at t = {sol.t_diverged:.6g} s" if sol.t_diverged is not None else ""
        peak = f"{at} {max_abs:.6g}"
        print(
            f"{summary['case']} {solver.name} grid {summary['grid']} dt {args.dt:g} s: "
            f"{sol.status}{tail}, {sol.steps} steps, max |v_tip| {peak} "
            f"{mech.length_unit}, solve {sol.cpu_s * 1e3:.1f} ms cpu", file=report
        )
        if estimate is not None:
            print(f"error estimate: {estimate_line(estimate)}", file=report)
        if args.loads:
            print(f"loads: {loads_line(solver.name, mech, summary)}", file=report)
        if summary["snapshots"]:
            print(f"{summary['snapshots']} whole-rod snapshots: recorded in the time loop, "
                  f"their profiles made in {sol.snapshot_s * 1e3:.1f} ms cpu after it (not "
                  "in the solve time)", file=report)  # fmt: skip
    if sol.beyond_model_range:
        why = ("the scheme is predicted stable, so the growth is the rod's own response (a "
               "resonance?), not the scheme's" if verdict.stable and sol.status == "diverged"
               else "the run diverged" if sol.status == "diverged"
               else "the numbers are the linear model's, not the rod's")  # fmt: skip
        print(f"qrbench: max |v_tip| {at} {max_abs / mech.L:.0%} of L, beyond the "
              f"small-deflection model's range ({driver.SMALL_DEFLECTION:.0%} of L): {why}",
              file=sys.stderr)  # fmt: skip
    if sol.status == "interrupted":
        return EXIT_INTERRUPTED
    return EXIT_DIVERGED if sol.status == "diverged" else 0
