"""qrbench: the command line over the cases, the planner, every registered solver and the
benchmark harness.

Exit codes: 0 success, 2 bad input or a run refused as predicted unstable, 3 a run that
diverged (its output up to the divergence is still written), 130 a run stopped by Ctrl-C
(its output so far is written).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import fields
from pathlib import Path

import numpy as np

from qrbench import registry
from qrbench.cases import BUILTIN, DESCRIPTIONS, case_path, load_case
from qrbench.io import DamagedFile, atomic_write, atomic_write_table, check_writable, is_special
from qrbench.solvers import driver, planner
from qrbench.solvers.base import PeriodicStepper, SolverError
from qrbench.solvers.mechanism import Mechanism, MechanismError
from qrbench.solvers.signal import spectrum

EXIT_BAD_INPUT = 2
EXIT_DIVERGED = 3
# the folder of bench, scan and report when no --out is given: relative, so under the
# current folder (the repository's reports/out when run from its top, as make does)
DEFAULT_OUT = "reports/out"
WHERE = "a relative path is under the current folder"
EXIT_INTERRUPTED = 130  # 128 + SIGINT, as a shell reports a run stopped by Ctrl-C


class UsageError(Exception):
    """Bad command-line input; reported as one line with exit code 2."""


class _Help(argparse.ArgumentDefaultsHelpFormatter):
    """Every option's help shows its default, unless there is none to show."""

    def _get_help_string(self, action):
        if action.default in (None, False, [], argparse.SUPPRESS):
            return action.help
        return super()._get_help_string(action)


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", _Help)
        super().__init__(*args, **kwargs)

    def error(self, message):  # one line, never the usage block
        raise UsageError(message)


# steps per period of a Floquet map: each point runs one period per state variable, so a
# million steps of a 30-variable map is already about a minute a point
MAX_PERIOD_STEPS = 1_000_000


def _at_least(low: int, high: int | None = None):
    def check(text: str) -> int:
        value = _positive_int(text)
        if value < low:
            raise argparse.ArgumentTypeError(f"must be >= {low}, got {text!r}")
        if high is not None and value > high:
            raise argparse.ArgumentTypeError(f"must be <= {high}, got {text!r}")
        return value

    return check


def _suffixed(suffix: str):
    def check(text: str) -> str:
        if Path(text).suffix.lower() != suffix:
            raise argparse.ArgumentTypeError(f"{text!r}: expected a {suffix} file")
        return text

    return check


def _table_file(text: str) -> str:
    """An output table: FILE.csv or FILE.parquet, nothing else (a device or pipe such as
    /dev/stdout gets CSV)."""
    if text and is_special(Path(text)):
        return text
    if Path(text).suffix not in (".csv", ".parquet"):
        raise argparse.ArgumentTypeError(f"{text!r}: a table is written as .csv or .parquet")
    return text


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text!r}")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
    return value


MAX_FRAMES = 1000  # a GIF of more is tens of megabytes and minutes of drawing


def _frames(text: str) -> int:
    value = _positive_int(text)
    if value > MAX_FRAMES:
        raise argparse.ArgumentTypeError(f"at most {MAX_FRAMES} frames, got {text!r}")
    return value


def _targets(text: str) -> tuple[float, ...]:
    values = tuple(_positive_float(t) for t in text.split(",") if t.strip())
    if not values or any(v >= 1.0 for v in values):
        raise argparse.ArgumentTypeError(f"expected errors below 1 such as 1e-2,1e-3, got {text!r}")
    return values


def build_parser() -> argparse.ArgumentParser:
    from qrbench import __version__

    parser = _Parser(prog="qrbench", description=__doc__.split("\n\n")[0].replace("\n", " "),
                     epilog=__doc__.split("\n\n")[1].strip())
    parser.add_argument("--version", action="version", version=f"qrbench {__version__}")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser, metavar="COMMAND")

    cases = sub.add_parser("cases", help="list the built-in cases, or copy one to edit")
    cases.add_argument("--copy", nargs=2, metavar=("NAME", "FILE.toml"),
                       help="write built-in case NAME to a new FILE.toml, a case file of your "
                       "own to edit (an existing file is never replaced)")  # fmt: skip
    sub.add_parser("solvers", help="list the registered solvers")

    def common(p, dt_help=None):
        p.add_argument("--case", required=True, help="S0, S1, L0 or a case FILE.toml")
        p.add_argument("--solver", required=True, help="a registered solver name")
        p.add_argument("--dt", type=_positive_float, required=dt_help is None,
                       help=dt_help or "time step [s]")  # fmt: skip
        p.add_argument(
            "--set", action="append", default=[], metavar="KEY=VALUE",
            help="override a mechanism field or set a solver option (repeatable)",
        )  # fmt: skip

    plan = sub.add_parser("plan", help="stability of every grid up to a bound")
    common(plan, dt_help="time step [s]; with --grid it may be left out: the largest stable "
           "step, or for a scheme without a limit the step that follows the rod's three lowest "
           "modes to about 2 %% in period")
    plan.add_argument("--max-grid", type=_positive_int, help="largest grid integer to list "
                      "(default: the solver's plan_bound)")
    plan.add_argument("--grid", help="one grid: its verdict and largest stable dt")
    plan.add_argument("--json", action="store_true", help="print JSON instead of a table "
                      "(dt_max null: the scheme has no step limit)")

    run = sub.add_parser("run", help="run one simulation")
    common(run)
    run.add_argument("--grid", required=True, help="the solver's grid spec, e.g. 36 or 14,14")
    run.add_argument("--revolutions", type=_positive_float, default=5.0,
                     help="crank revolutions to integrate, from rest at theta = 0")
    run.add_argument("--samples", type=_positive_int, default=4001,
                     help="about this many uniform tip samples, ending at the last step")
    run.add_argument("--out", type=_table_file, help="table FILE.csv or FILE.parquet of "
                     "t [s], v_tip and x1 [length unit]")  # fmt: skip
    run.add_argument("--spectrum", type=_table_file,
                     help="table FILE.csv or FILE.parquet of f_hz, amplitude of v_tip")
    run.add_argument("--plot", type=_suffixed(".png"), metavar="FILE.png",
                     help="a figure: tip history, x1(t) and snapshots of the deflected rod")
    run.add_argument("--animate", type=_suffixed(".gif"), metavar="FILE.gif",
                     help="an animation of the mechanism: crank, pin, rod (deflection "
                     "magnified), link and slider")  # fmt: skip
    run.add_argument("--frames", type=_frames, default=100,
                     help=f"animation frames (whole-rod snapshots) over the run, at most "
                          f"{MAX_FRAMES}")
    run.add_argument("--magnify", type=_positive_float, help="deflection magnification of "
                     "the animation (default: the largest deflection drawn at 5 %% of L)")
    run.add_argument("--json", action="store_true", help="print a JSON summary")
    run.add_argument("--force", action="store_true", help="run even if predicted unstable or "
                     "longer than the work limit (steps x unknowns)")  # fmt: skip
    bench = sub.add_parser("bench", help="the benchmark matrix and frontier searches, then "
                           "the report")  # fmt: skip
    bench.add_argument("--out", default=DEFAULT_OUT, help=f"output folder, {WHERE}")
    bench.add_argument("--quick", action="store_true", help="the reduced matrix and search")
    bench.add_argument("--case", action="append", metavar="NAME|FILE.toml",
                       help="take part: a built-in case or a case file (repeatable; "
                       "default S0, S1, L0)")  # fmt: skip
    bench.add_argument("--solver", action="append", metavar="NAME",
                       help="take part: a registered solver, plug-ins included (repeatable; "
                       "default the built-in ones)")  # fmt: skip
    bench.add_argument("--targets", type=_targets, metavar="E1,E2,...",
                       help="relative maximum errors the search aims at (default: those of "
                       "benchmarks/matrix.toml, 1e-2,1e-3,1e-4; --quick 1e-2,1e-3)")
    bench.add_argument("--max-run-s", type=_positive_float, metavar="S",
                       help="CPU budget of one searched run [s] (default 2; --quick 0.05)")
    bench.add_argument("--workers", type=_positive_int,
                       help="worker processes (default: one per core)")
    bench.add_argument("--refresh", action="store_true",
                       help="measure everything again, references and studies included")
    bench.add_argument("--no-wait", action="store_true",
                       help="refuse, instead of waiting, when another bench writes --out")

    scan = sub.add_parser("scan", help="check the frontier search against a dense scan of "
                          "grid x dt")  # fmt: skip
    scan.add_argument("--case", action="append", required=True,
                      help="S0, S1, L0 or a case FILE.toml (repeatable)")
    scan.add_argument("--solver", action="append", required=True,
                      help="a registered solver name (repeatable: every case x solver)")
    scan.add_argument("--export", metavar="FILE", help="also write the lines as a Markdown "
                      "list into FILE")
    scan.add_argument("--target", type=_positive_float, default=1e-3,
                      help="relative maximum error to reach")
    scan.add_argument("--out", default=DEFAULT_OUT, help="output folder, its rows shared with "
                      f"qrbench bench; {WHERE}")  # fmt: skip
    scan.add_argument("--max-run-s", type=_positive_float, default=2.0,
                      help="CPU budget of one run [s]")

    comp = sub.add_parser("compare", help="CPU-time ratios and error changes between two "
                          "benches")  # fmt: skip
    comp.add_argument("old", help="output folder, results file, or commit in --history")
    comp.add_argument("new", help="output folder, results file, or commit in --history")
    comp.add_argument("--history", default=f"{DEFAULT_OUT}/history.parquet",
                      help="history table for commits (the bench's "
                      f"history.parquet; {WHERE})")  # fmt: skip
    comp.add_argument("--factor", type=_positive_float, default=1.1,
                      help="a ratio beyond this (or its inverse) is marked")
    comp.add_argument("--only-changed", action="store_true", help="list marked runs only")

    def study(p):
        p.add_argument("--case", required=True, help="S0, S1, L0 or a case FILE.toml")
        p.add_argument("--solver", required=True, help="a registered solver name (floquet: "
                       "galerkin or fem, whose step maps are affine)")  # fmt: skip
        p.add_argument("--grid", required=True, help="the solver's grid spec, e.g. 4 or 6,4")
        p.add_argument("--param", action="append", required=True, metavar="FIELD=START:STOP:STEP",
                       help="a mechanism field to sweep (repeatable: a grid of points)")
        p.add_argument("--out", required=True, type=_table_file,
                       help="results FILE.parquet or FILE.csv (resumed if it holds the same "
                            "study)")  # fmt: skip
        p.add_argument("--restart", action="store_true",
                       help="drop the rows of another study in --out and start over")
        p.add_argument("--scheduler", help="address of a running Dask scheduler "
                       "(default: DASK_SCHEDULER_ADDRESS, else a LocalCluster)")  # fmt: skip
        p.add_argument("--workers", type=_positive_int,
                       help="worker processes of the LocalCluster (default: one per core)")

    sweep = sub.add_parser("sweep", help="one simulation per parameter point, on Dask")
    study(sweep)
    sweep.add_argument("--dt", type=_positive_float, required=True, help="time step [s]")
    sweep.add_argument("--revolutions", type=_positive_float, default=5.0,
                       help="crank revolutions per point, from rest at theta = 0")

    flo = sub.add_parser("floquet", help="Floquet multipliers and the periodic response")
    study(flo)
    flo.add_argument("--steps", type=_at_least(32, MAX_PERIOD_STEPS),
                     help="Newmark steps per crank period (default: enough to resolve the top "
                     f"retained mode, at least 200; at most {MAX_PERIOD_STEPS})")
    flo.add_argument("--chart", help="stability chart FILE.png")

    report = sub.add_parser("report", help="rebuild the HTML report from stored results")
    report.add_argument("--out", default=DEFAULT_OUT,
                        help=f"folder with results.csv; {WHERE}")
    report.add_argument("--export", help="also write the README's figures, tables and "
                        "conclusions into this folder")  # fmt: skip
    report.add_argument("--readme", help="with --export: replace the README's generated "
                        "blocks (<!-- qrbench:NAME --> ... <!-- /qrbench:NAME -->) by them")
    return parser


def _split_settings(pairs: list[str], solver_cls) -> tuple[dict, dict]:
    """--set pairs -> (mechanism changes, solver options); unknown keys are errors."""
    mech_fields = {f.name: f for f in fields(Mechanism)}
    mech, opts = {}, {}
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


def _fewer_snapshots(sol, count: int):
    """The solution with at most ``count`` of its snapshots, evenly chosen."""
    import dataclasses

    if sol.t_snap is None or sol.t_snap.size <= count:
        return sol
    pick = np.unique(np.linspace(0, sol.t_snap.size - 1, count).round().astype(int))
    return dataclasses.replace(sol, t_snap=sol.t_snap[pick], x_snap=sol.x_snap[pick],
                               v_snap=sol.v_snap[pick])  # fmt: skip


def _check_outputs(*paths: str | None) -> None:
    """Every output path writable and distinct, before any work is done."""
    seen: dict[str, str] = {}
    for path in paths:
        if path is None:
            continue
        real = str(check_writable(path))
        if real in seen:
            raise UsageError(f"{path}: named for two outputs (also as {seen[real]})")
        seen[real] = path


def cmd_run(args) -> int:
    """``run``; with ``--json`` whatever the solver prints goes to stderr, so stdout holds
    the JSON alone (a plug-in's prints once broke it)."""
    import contextlib

    report = sys.stdout
    with contextlib.redirect_stdout(sys.stderr) if args.json else contextlib.nullcontext():
        return _run(args, report)


def _run(args, report) -> int:
    _check_outputs(args.out, args.spectrum, args.plot, args.animate)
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
    sol = solver.solve(mech, grid, args.dt, args.revolutions * mech.period, args.samples,
                       snapshots=snapshots, max_work=None if args.force else driver.WORK_LIMIT,
                       interruptible=True)  # fmt: skip
    title = f"{mech.name or args.case} {solver.name} {solver.grid_str(grid)}, dt = {args.dt:g} s"
    if args.plot or args.animate:
        from qrbench import pictures

        if args.plot:
            pictures.save_figure(pictures.run_figure(mech, _fewer_snapshots(sol, 8), title),
                                 args.plot)  # fmt: skip
        if args.animate:
            if sol.t_snap is None or not sol.t_snap.size:
                raise UsageError(f"--animate: {solver.name} returns no whole-rod snapshots")
            pictures.animate(mech, sol, args.animate, title, args.magnify)
    if args.out:
        atomic_write_table(args.out, {"t": sol.t, "v_tip": sol.v_tip, "x1": sol.x1})
    if args.spectrum and sol.t.size >= 4:
        f_hz, amp = spectrum(sol.t, sol.v_tip)
        atomic_write_table(args.spectrum, {"f_hz": f_hz, "amplitude": amp})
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
    if args.json:
        print(json.dumps(summary), file=report)
    else:
        tail = f" at t = {sol.t_diverged:.6g} s" if sol.t_diverged is not None else ""
        print(
            f"{summary['case']} {solver.name} grid {summary['grid']} dt {args.dt:g} s: "
            f"{sol.status}{tail}, {sol.steps} steps, max |v_tip| = {max_abs:.6g} "
            f"{mech.length_unit}, solve {sol.cpu_s * 1e3:.1f} ms cpu", file=report
        )
        if summary["snapshots"]:
            print(f"{summary['snapshots']} whole-rod snapshots: recorded in the time loop, "
                  f"their profiles made in {sol.snapshot_s * 1e3:.1f} ms cpu after it (not "
                  "in the solve time)", file=report)  # fmt: skip
    if sol.beyond_model_range:
        why = ("the scheme is predicted stable, so the growth is the rod's own response (a "
               "resonance?), not the scheme's" if verdict.stable and sol.status == "diverged"
               else "the numbers are the linear model's, not the rod's")  # fmt: skip
        print(f"qrbench: max |v_tip| = {max_abs / mech.L:.0%} of L, beyond the small-deflection "
              f"model's range ({driver.SMALL_DEFLECTION:.0%} of L): {why}", file=sys.stderr)
    if sol.status == "interrupted":
        return EXIT_INTERRUPTED
    return EXIT_DIVERGED if sol.status == "diverged" else 0


def cmd_bench(args) -> int:
    from qrbench.reports.build import build, conclusions, time_to_accuracy
    from qrbench.runner import run_bench
    from qrbench.store import BusyError, load_search

    out = Path(args.out)
    try:
        done = run_bench(out, cases=args.case, solvers=args.solver, quick=args.quick,
                         workers=args.workers, refresh=args.refresh, wait=not args.no_wait,
                         targets=args.targets, max_run_s=args.max_run_s)  # fmt: skip
    except BusyError as exc:
        raise UsageError(str(exc)) from None
    out = done["out"]  # the folder as resolved at the start
    print(f"{done['runs']} runs ({done['measured']} measured, {done['runs'] - done['measured']} "
          f"reused); {len(done['frame'])} rows in {out / 'results.csv'}; report {build(out)}")
    table = time_to_accuracy(done["frame"], load_search(out))
    if not table.empty:
        print(f"the cheapest run found for each case and target in {out} (CPU time, min of "
              "repeats):")
        print(conclusions(table, markdown=False), end="")
    return 0


def cmd_scan(args) -> int:
    from qrbench.scan import dense_scan

    lines = []
    for case in args.case:
        for solver in args.solver:
            text = dense_scan(Path(args.out), case, solver, args.target, args.max_run_s)["text"]
            print(text, flush=True)
            lines += text.splitlines()
    print(f"rows in {Path(args.out).resolve()}")
    if args.export:
        md = "".join(f"* {line}\n" for line in lines)
        atomic_write(args.export, lambda tmp: tmp.write_text(md))
    return 0


def cmd_compare(args) -> int:
    from qrbench.compare import CompareError, main

    try:
        print(main(args.old, args.new, Path(args.history), args.factor, args.only_changed))
    except CompareError as exc:
        raise UsageError(str(exc)) from None
    return 0


def cmd_sweep(args) -> int:
    from qrbench.sweep import run_sweep

    out = Path(args.out)
    _check_outputs(args.out)
    mech = load_case(args.case)
    frame = run_sweep(out, args.case, args.solver, args.grid, args.dt, args.revolutions,
                      args.param, args.scheduler, args.restart, args.workers)  # fmt: skip
    print(f"{_points_done(frame, args.param)} in {out}")
    peak = _peak(frame, args.param, mech.length_unit)
    if peak:
        print(peak)
    return 0


def _peak(frame, params: list[str], unit: str) -> str:
    """The largest last-revolution tip amplitude among the study's completed points, and
    where it is (what a sweep is run to find); at the edge of a swept range, it says the
    peak may lie beyond."""
    from qrbench.sweep import grid_points, point_key

    points = grid_points(params)
    asked = {point_key(p) for p in points}
    if frame.empty:
        return ""
    done = frame[frame["key"].isin(asked) & (frame["status"] == "completed")]
    if done.empty:
        return ""
    top = done.loc[done["max_abs_v_tip_last_rev"].idxmax()]
    names = sorted(points[0])
    at = ", ".join(f"{n} = {top[n]:.6g}" for n in names)
    edges = [n for n in names if len({p[n] for p in points}) > 2
             and top[n] in (min(p[n] for p in points), max(p[n] for p in points))]  # fmt: skip
    beyond = (f"; at the edge of the swept {', '.join(edges)}: the peak may lie beyond"
              if edges else "")  # fmt: skip
    return (f"peak: max |v_tip| over the last revolution {top['max_abs_v_tip_last_rev']:.4g} "
            f"{unit} at {at} (of {len(done)} completed points){beyond}")


def _points_done(frame, params: list[str]) -> str:
    """How many of the points the study asked for are in the file, and how many of those
    failed or diverged (a file may also hold points of an earlier, wider range)."""
    from qrbench.sweep import grid_points, point_key

    asked = {point_key(p) for p in grid_points(params)}
    mine = frame[frame["key"].isin(asked)] if not frame.empty else frame
    failed = int((mine["status"] != "completed").sum()) if not mine.empty else 0
    return f"{len(mine)} of {len(asked)} points ({failed} failed or diverged)"


def cmd_floquet(args) -> int:
    from qrbench.floquet_studies import run_floquet
    from qrbench.reports.figures import draw_chart
    from qrbench.sweep import grid_points

    _check_outputs(args.out, args.chart)
    mech = load_case(args.case)
    solver = registry.get(args.solver)()
    solver.parse_grid(args.grid)
    if not isinstance(solver, PeriodicStepper):
        raise UsageError(f"--solver: {args.solver} has no period map (use galerkin or fem)")
    grid_points(args.param)  # bad values fail here, before any cluster starts
    out = Path(args.out)
    frame = run_floquet(out, args.case, args.solver, args.grid, args.param, args.steps,
                        args.scheduler, args.restart, args.workers)  # fmt: skip
    if args.chart:
        title = f"{mech.name or args.case} {args.solver} {args.grid}: Floquet stability"
        draw_chart(frame, Path(args.chart), title, mech.length_unit)
    worst = frame["spectral_radius"].max()
    print(f"{_points_done(frame, args.param)} in {out}; largest spectral radius {worst:.6g}")
    return 0


def cmd_report(args) -> int:
    from qrbench.reports.build import build

    if not (Path(args.out) / "results.csv").exists():
        raise UsageError(f"--out: no results.csv in {args.out} (run `qrbench bench` first)")
    if args.readme and not args.export:
        raise UsageError("--readme: needs --export (the folder of the generated blocks)")
    print(build(Path(args.out), Path(args.export) if args.export else None))
    if args.readme:
        from qrbench.reports.build import splice_readme

        print(f"{splice_readme(Path(args.readme), Path(args.export))} blocks replaced in "
              f"{args.readme}")
    return 0


COMMANDS = {"cases": cmd_cases, "solvers": cmd_solvers, "plan": cmd_plan, "run": cmd_run,
            "bench": cmd_bench, "report": cmd_report, "sweep": cmd_sweep,
            "floquet": cmd_floquet, "scan": cmd_scan, "compare": cmd_compare}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if args.command is None:  # bare qrbench: what it can do
            parser.print_help()
            return 0
        return COMMANDS[args.command](args)
    except (UsageError, MechanismError, SolverError, DamagedFile) as exc:
        print(f"qrbench: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:
        sys.stderr.close()  # the reader went away (e.g. `| head`): nothing left to report
        return 0
    except KeyboardInterrupt:  # outside a run's loop, which keeps its output itself
        print("qrbench: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"qrbench: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
