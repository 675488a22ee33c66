"""The commands about many runs: ``bench``, ``scan``, ``compare``, ``sweep``, ``floquet``
and ``report``."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from qrbench import registry
from qrbench.cases import case_file, load_case
from qrbench.cli.args import UsageError
from qrbench.cli.outputs import Output, check_outputs
from qrbench.records.io import MARKDOWN_MARK, atomic_write, check_replaceable
from qrbench.solvers.base import PeriodicStepper


def cmd_bench(args) -> int:
    from qrbench.api import full_bench
    from qrbench.records.store import BusyError, load_search
    from qrbench.reports.build import build
    from qrbench.reports.quantities import searched_metrics

    out = Path(args.out)
    if not args.no_report:  # the report's page replaces only one qrbench wrote
        check_replaceable(out / "index.html")
    try:
        done = full_bench(out, cases=args.case, solvers=args.solver, quick=args.quick,
                          workers=args.workers, refresh=args.refresh, wait=not args.no_wait,
                          targets=args.targets, max_run_s=args.max_run_s,
                          scheduler=args.scheduler, metrics=tuple(args.metric))  # fmt: skip
    except BusyError as exc:
        raise UsageError(str(exc)) from None
    out = done["out"]  # the folder as resolved at the start
    report = (f"not built (`qrbench report --out {out}` builds it)" if args.no_report else
              build(out))  # fmt: skip
    print(f"{done['runs']} runs ({done['measured']} measured, {done['runs'] - done['measured']} "
          f"reused); {len(done['frame'])} rows in {out / 'results.csv'}; report {report}")
    searched = load_search(out)
    for metric in searched_metrics(searched):
        print(_cheapest(done["frame"], searched, out, metric), end="")
    return 0


def _cheapest(frame, searched, out: Path, metric: str) -> str:
    """The conclusions of the time-to-accuracy table for ``metric``, in plain lines."""
    from qrbench.reports.analysis import conclusions
    from qrbench.reports.quantities import QUANTITIES, time_to_accuracy_of

    table = time_to_accuracy_of(frame, searched, metric)
    if table.empty:
        return ""
    return (f"the cheapest run found for each case and target in {out}, by the error of the "
            f"{QUANTITIES[metric]} (CPU time, calibrated):\n"
            + conclusions(table, markdown=False))


def cmd_scan(args) -> int:
    from qrbench.harness.scan import dense_scan

    check_outputs(Output(args.export), inputs=tuple(case_file(c) for c in args.case))
    lines = []
    for case in args.case:
        for solver in args.solver:
            text = dense_scan(Path(args.out), case, solver, args.target, args.max_run_s)["text"]
            print(text, flush=True)
            lines += text.splitlines()
    print(f"rows in {Path(args.out).resolve()}")
    if args.export:
        md = MARKDOWN_MARK + "\n" + "".join(f"* {line}\n" for line in lines)
        atomic_write(args.export, lambda tmp: tmp.write_text(md))
    return 0


def cmd_advise(args) -> int:
    import json

    import pandas as pd

    from qrbench.api import advise

    check_outputs(Output(args.export), inputs=(case_file(args.case),))
    adv = advise(args.case, args.tol, args.out, args.solver, args.budget_s)
    table = adv.table
    if args.json:
        records = json.loads(table.to_json(orient="records")) if not table.empty else []
        print(json.dumps({"case": args.case, "tol": args.tol, "budget_s": adv.budget_s,
                          "spent_s": adv.spent_s, "ranked": records, "searched": adv.searched,
                          "unreached": adv.unreached,
                          "advice": adv.advice}))  # fmt: skip
        return 0
    budget = "no budget" if adv.budget_s is None else f"budget {adv.budget_s:g} s CPU"
    lines = [f"{args.case} at {args.tol:g}: each method's cheapest run found by the frontier "
             f"search ({budget}, {adv.spent_s:.1f} s spent)"]
    if not table.empty:
        shown = pd.DataFrame({
            "solver": table["solver"], "options": table["options"], "grid": table["grid"],
            "dt [s]": table["dt"].map(lambda v: f"{v:.3g}"),
            "CPU [ms]": (table["cpu_s"] * 1e3).map(lambda v: f"{v:.3g}"),
            "error": table["error"].map(lambda v: f"{v:.2g}"),
            "estimate": [f"{e:.2g}" if s == "ok" else s
                         for e, s in zip(table["estimate"], table["estimate_status"],
                                         strict=True)],
            "dearer": table["dearer"].map(lambda v: f"x{v:.1f}")})  # fmt: skip
        shown.index = range(1, len(shown) + 1)
        lines += shown.to_string().splitlines()
    if adv.unreached:  # the ranking holds only what met it: the rest are named
        lines.append(f"met no run at {args.tol:g}: {', '.join(adv.unreached)}")
    lines.append("searched (grid ladder x steps sample_dt / d, each searched option):")
    lines += [f"  {line}" for line in adv.searched]
    lines.append(f"advice: {adv.advice}")
    print("\n".join(lines))
    print(f"rows in {Path(args.out).resolve()}")
    if args.export:
        solvers = "".join(f" --solver {s}" for s in args.solver or [])
        budget_arg = f" --budget-s {args.budget_s:g}" if args.budget_s is not None else ""
        command = f"$ qrbench advise --case {args.case} --tol {args.tol:g}{solvers}{budget_arg}"
        text = MARKDOWN_MARK + "\n```\n" + "\n".join([command, *lines]) + "\n```\n"
        atomic_write(args.export, lambda tmp: tmp.write_text(text))
    return 0


def cmd_compare(args) -> int:
    from qrbench.checks.compare import CompareError, main

    try:
        print(main(args.old, args.new, Path(args.history), args.factor, args.only_changed))
    except CompareError as exc:
        raise UsageError(str(exc)) from None
    return 0


def cmd_sweep(args) -> int:
    from qrbench.reports.charts import draw_sweep
    from qrbench.reports.studies import sweep_safe_zones
    from qrbench.solvers.mechanism import field_label
    from qrbench.solvers.section import load_section
    from qrbench.studies.sweep import run_sweep

    out = Path(args.out)
    check_outputs(Output(args.out, study=True), Output(args.chart),
                  inputs=(case_file(args.case),))  # fmt: skip
    mech = load_case(args.case)
    limits = dict(args.safe_below or ())
    varied = _varied(args.param) if limits else []
    if limits and len(varied) != 1:
        raise UsageError(f"--safe-below: needs a sweep over one field; this one varies "
                         f"{len(varied)} ({', '.join(varied) or 'none'})")  # fmt: skip
    section = load_section(case_file(args.case))  # a bad one is refused before the sweep
    moments = _as_moments(limits, args.case, section)
    frame = run_sweep(out, args.case, args.solver, args.grid, args.dt, args.revolutions,
                      args.param, args.scheduler, args.restart, args.workers)  # fmt: skip
    print(f"{_points_done(frame, args.param)} in {out}")
    if args.chart:
        title = f"{mech.name or args.case} {args.solver} {args.grid}, dt {args.dt:g} s: sweep"
        draw_sweep(frame, Path(args.chart), title, mech.length_unit, mech, section)
    for line in (_peak(frame, args.param, mech.length_unit), _load_peak(frame, args.param, mech)):
        if line:
            print(line)
    if limits:
        (field,) = varied
        shown = ", ".join(f"{name} <= {limit:g} {_limit_unit(name, mech)}"
                          for name, limit in limits.items())  # fmt: skip
        print(f"safe (completed, last revolution's {shown}) at "
              f"{field_label(field, mech.units)}: {sweep_safe_zones(frame, field, moments)}")
    beyond = _beyond_range(frame, args.param)
    if beyond:
        print(beyond, file=sys.stderr)
    return 0


def _varied(params: list[str]) -> list[str]:
    """The fields a study's parameters give more than one value."""
    from qrbench.studies.sweep import grid_points

    points = grid_points(params)
    return [k for k in points[0] if len({p[k] for p in points}) > 1]


def _as_moments(limits: dict[str, float], case: str, section) -> dict[str, float]:
    """The limits with a stress limit as the moment limit Z sigma of the case's ``section``
    (a case without a [section] table is refused)."""
    if "sigma" not in limits:
        return limits
    if section is None:
        raise UsageError(f"--safe-below sigma: {case} has no [section] table (its section "
                         "modulus Z, or c and I), so no stress; limit M instead")  # fmt: skip
    out = {name: limit for name, limit in limits.items() if name != "sigma"}
    out["M"] = min(out.get("M", math.inf), section.Z * limits["sigma"])
    return out


def _limit_unit(name: str, mech) -> str:
    from qrbench.solvers.loads import unit
    from qrbench.solvers.section import STRESS_UNITS

    if name in ("v_tip", "sigma"):
        return mech.length_unit if name == "v_tip" else STRESS_UNITS[mech.units]
    return unit({"M": "M_max"}.get(name, name), mech.units)


def _load_peak(frame, params: list[str], mech) -> str:
    """The largest last-revolution bending moment and joint force among the study's
    completed points whose method reports loads, and where each is; or why there are none."""
    from qrbench.solvers.loads import unit

    if frame.empty or "loads" not in frame:
        return ""
    rows, points = _study_rows(frame, params)
    done = rows[rows["status"] == "completed"]
    loaded = done[done["loads"] == "reported"]
    if loaded.empty:
        return "" if done.empty else "loads: not reported by this method at these settings"
    parts = []
    for column, what, name in (("max_abs_M_max_last_rev", "max |M|", "M_max"),
                               ("max_abs_R_J_last_rev", "max |R_J|", "R_J")):  # fmt: skip
        top = loaded.loc[loaded[column].idxmax()]
        parts.append(f"{what} {top[column]:.4g} {unit(name, mech.units)} at "
                     f"{_at(top, points)}")
    return f"peak loads over the last revolution: {'; '.join(parts)}"


def _beyond_range(frame, params: list[str]) -> str:
    """A warning naming the study's points whose deflection passed the small-deflection
    model's range (``beyond_model_range``), or "" when none did."""
    from qrbench.solvers.driver import SMALL_DEFLECTION

    if frame.empty or "beyond_model_range" not in frame:
        return ""
    rows, points = _study_rows(frame, params)
    mine = rows[rows["status"] != "failed"]
    over = mine[mine["beyond_model_range"].astype(str).str.lower() == "true"]
    if over.empty:
        return ""
    where = ", ".join(_at(r, points, " ") for r in over.head(3).to_dict("records"))
    more = f" and {len(over) - 3} more" if len(over) > 3 else ""
    return (f"qrbench: {len(over)} of {len(mine)} points passed {SMALL_DEFLECTION:.0%} of L, "
            f"beyond the small-deflection model's range ({where}{more}): their numbers are "
            "the linear model's, not the rod's (column beyond_model_range)")


def _peak(frame, params: list[str], unit: str) -> str:
    """The largest last-revolution tip amplitude among the study's completed points, and
    where it is (what a sweep is run to find); at the edge of a swept range, it says the
    peak may lie beyond."""
    rows, points = _study_rows(frame, params)
    done = rows[rows["status"] == "completed"] if not rows.empty else rows
    if done.empty:
        return ""
    top = done.loc[done["max_abs_v_tip_last_rev"].idxmax()]
    names = sorted(points[0])
    at = _at(top, points)
    edges = [n for n in names if len({p[n] for p in points}) > 2
             and top[n] in (min(p[n] for p in points), max(p[n] for p in points))]  # fmt: skip
    beyond = (f"; at the edge of the swept {', '.join(edges)}: the peak may lie beyond"
              if edges else "")  # fmt: skip
    return (f"peak: max |v_tip| over the last revolution {top['max_abs_v_tip_last_rev']:.4g} "
            f"{unit} at {at} (of {len(done)} completed points){beyond}")


def _points_done(frame, params: list[str]) -> str:
    """How many of the points the study asked for are in the file, and how many of those
    failed or diverged (a file may also hold points of an earlier, wider range)."""
    mine, points = _study_rows(frame, params)
    failed = int((mine["status"] != "completed").sum()) if not mine.empty else 0
    return f"{len(mine)} of {len(points)} points ({failed} failed or diverged)"


def _study_rows(frame, params: list[str]):
    """(the file's rows of the points the study asks for, those points): a file may also
    hold points of an earlier, wider range."""
    from qrbench.records.identity import point_key
    from qrbench.studies.sweep import grid_points

    points = grid_points(params)
    if frame.empty:
        return frame, points
    return frame[frame["key"].isin({point_key(p) for p in points})], points


def _at(row, points: list[dict], between: str = ", ") -> str:
    """Where a row's point is: each swept field's value, 'theta_dot = 140'."""
    return between.join(f"{n} = {row[n]:.6g}" for n in sorted(points[0]))


def cmd_floquet(args) -> int:
    from qrbench.reports.charts import draw_chart
    from qrbench.reports.studies import safe_zones
    from qrbench.solvers.mechanism import field_label
    from qrbench.studies.floquet import run_floquet

    check_outputs(Output(args.out, study=True), Output(args.chart),
                  inputs=(case_file(args.case),))  # fmt: skip
    mech = load_case(args.case)
    solver = registry.get(args.solver)()
    solver.parse_grid(args.grid)
    if not isinstance(solver, PeriodicStepper):
        raise UsageError(f"--solver: {args.solver} has no period map (use galerkin or fem)")
    varied = _varied(args.param)  # bad values fail here, before any cluster starts
    if args.safe_below is not None and len(varied) != 1:
        raise UsageError(f"--safe-below: needs a study over one field; this one varies "
                         f"{len(varied)} ({', '.join(varied) or 'none'})")  # fmt: skip
    out = Path(args.out)
    frame = run_floquet(out, args.case, args.solver, args.grid, args.param, args.steps,
                        args.scheduler, args.restart, args.workers)  # fmt: skip
    if args.chart:
        title = f"{mech.name or args.case} {args.solver} {args.grid}: Floquet stability"
        draw_chart(frame, Path(args.chart), title, mech.length_unit, mech, args.safe_below)
    worst = frame["spectral_radius"].max()
    print(f"{_points_done(frame, args.param)} in {out}; largest spectral radius {worst:.6g}")
    if args.safe_below is not None:
        (field,) = varied
        print(f"safe (spectral radius <= 1, periodic max |v_tip| <= {args.safe_below:g} "
              f"{mech.length_unit}) at {field_label(field, mech.units)}: "
              f"{safe_zones(frame, field, args.safe_below)}")  # fmt: skip
    return 0


def cmd_report(args) -> int:
    from qrbench.reports.build import build

    if not (Path(args.out) / "results.csv").exists():
        raise UsageError(f"--out: no results.csv in {args.out} (run `qrbench bench` first)")
    if args.readme and not args.export:
        raise UsageError("--readme: needs --export (the folder of the generated blocks)")
    from qrbench.records.store import load_results, load_search
    from qrbench.reports.quantities import searched_metrics

    searched = load_search(Path(args.out))
    if args.metric not in searched_metrics(searched):
        raise UsageError(f"--metric {args.metric}: the bench in {args.out} searched no run for "
                         f"it (qrbench bench --metric {args.metric} adds it)")  # fmt: skip
    print(build(Path(args.out), Path(args.export) if args.export else None))
    if args.metric != "tip":
        print(_cheapest(load_results(Path(args.out)), searched, Path(args.out), args.metric),
              end="")  # fmt: skip
    if args.readme:
        from qrbench.reports.markdown import splice_readme

        for page in args.readme:
            print(f"{splice_readme(Path(page), Path(args.export))} blocks replaced in {page}")
    return 0
