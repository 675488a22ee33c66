"""qrbench: the command line over the cases, the planner, every registered solver and the
benchmark harness.

Exit codes: 0 success, 2 bad input or a run refused as predicted unstable, 3 a run that
diverged (its output up to the divergence is still written), 130 a run stopped by Ctrl-C
(its output so far is written).

This module is the command line's grammar (its docstring is ``qrbench --help``'s text):
every subcommand and option with its checks (a bad value is one line, exit 2) and the exit
codes; ``outputs`` checks the paths a command will write.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from qrbench.records.io import is_special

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


def _path(text: str) -> str:
    """A file or folder path, not empty (an empty --out once meant the current folder)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("an empty path; give a file or folder name")
    return text


def _table_file(text: str) -> str:
    """An output table: FILE.csv or FILE.parquet, nothing else (a device or pipe such as
    /dev/stdout gets CSV)."""
    if text and is_special(Path(text)):
        return text
    if Path(text).suffix not in (".csv", ".parquet"):
        raise argparse.ArgumentTypeError(f"{text!r}: a table is written as .csv or .parquet")
    return text


def _parsed(text: str, kind: type, what: str):
    """``kind(text)``, or one line saying the text is not ``what``."""
    try:
        return kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None


def _positive_float(text: str) -> float:
    value = _parsed(text, float, "a number")
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text!r}")
    return value


def _positive_int(text: str) -> int:
    value = _parsed(text, int, "an integer")
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
    return value


MAX_FRAMES = 1000  # a GIF of more is tens of megabytes and minutes of drawing


def _frames(text: str) -> int:
    value = _positive_int(text)
    if value > MAX_FRAMES:
        raise argparse.ArgumentTypeError(f"at most {MAX_FRAMES} frames, got {text!r}")
    return value


def _limit(text: str) -> tuple[str, float]:
    """'M=5e3' -> ('M', 5000.0): a quantity of ``sweep.LIMITED`` and its positive limit."""
    from qrbench.studies.sweep import LIMITED

    name, sep, value = text.partition("=")
    if not sep or name not in LIMITED:
        raise argparse.ArgumentTypeError(f"expected NAME=LIMIT with NAME one of "
                                         f"{', '.join(LIMITED)}, got {text!r}")  # fmt: skip
    return name, _positive_float(value)


def _targets(text: str) -> tuple[float, ...]:
    values = tuple(_positive_float(t) for t in text.split(",") if t.strip())
    if not values or any(v >= 1.0 for v in values):
        raise argparse.ArgumentTypeError(f"expected errors below 1 such as 1e-2,1e-3, got {text!r}")
    return values


def build_parser() -> argparse.ArgumentParser:
    from qrbench import __version__

    head, codes = __doc__.split("\n\n")[:2]
    parser = _Parser(prog="qrbench", description=head.replace("\n", " "), epilog=codes.strip())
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
        p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override a mechanism field or set a solver option (repeatable)")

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
    run.add_argument("--loads", action="store_true", help="also the loads at every sample: "
                     "the bending moment at the joint and its largest along the rod, the "
                     "forces of the pin O, the joint and the link on the rod (docs/MODEL.md, "
                     "section 10), as columns of --out and peaks in the summary")  # fmt: skip
    run.add_argument("--estimate-error", action="store_true", help="also estimate the run's "
                     "relative max error of v_tip from the method's own refinement (extra "
                     "runs at 2 dt, dt/2 and a coarser and a finer grid: a few times the "
                     "run's cost, printed)")  # fmt: skip
    run.add_argument("--force", action="store_true", help="run even if predicted unstable or "
                     "longer than the work limit (steps x unknowns)")  # fmt: skip
    bench = sub.add_parser("bench", help="the benchmark matrix and frontier searches, then "
                           "the report")  # fmt: skip
    bench.add_argument("--out", default=DEFAULT_OUT, type=_path, help=f"output folder, {WHERE}")
    bench.add_argument("--quick", action="store_true", help="the reduced matrix and search")
    bench.add_argument("--case", action="append", metavar="NAME|FILE.toml",
                       help="take part: a built-in case or a case file (repeatable; "
                       "default S0, S1, L0)")  # fmt: skip
    bench.add_argument("--solver", action="append", metavar="NAME",
                       help="take part: a registered solver, plug-ins included (repeatable; "
                       "default the built-in ones)")  # fmt: skip
    bench.add_argument("--targets", type=_targets, metavar="E1,E2,...",
                       help="relative maximum errors the search aims at (default: those of "
                       "benchmarks/harness/matrix.toml, 1e-2,1e-3,1e-4; --quick 1e-2,1e-3)")
    bench.add_argument("--max-run-s", type=_positive_float, metavar="S",
                       help="CPU budget of one searched run [s] (default 2; --quick 0.05)")
    bench.add_argument("--workers", type=_positive_int,
                       help="worker processes (default: one per core)")
    bench.add_argument("--scheduler", metavar="ADDRESS",
                       help="run the tasks on this Dask scheduler's workers (default: "
                       "DASK_SCHEDULER_ADDRESS, else this machine's worker processes); the "
                       "workers must see --out")  # fmt: skip
    bench.add_argument("--refresh", action="store_true",
                       help="measure everything again, references and studies included")
    bench.add_argument("--no-wait", action="store_true",
                       help="refuse, instead of waiting, when another bench writes --out")
    bench.add_argument("--no-report", action="store_true",
                       help="write the rows and tables only: no index.html (an older one, "
                       "which would not show these rows, is removed); `qrbench report` "
                       "builds it later")  # fmt: skip
    bench.add_argument("--metric", choices=("moment", "joint_force"), action="append", default=[],
                       help="search for this quantity's error too: the joint moment M_J or force "
                       "R_J (repeatable; the full matrix searches both, --quick the tip alone)")

    adv = sub.add_parser("advise", help="which solver and settings meet a tolerance on a "
                         "case most cheaply: the frontier search, ranked")  # fmt: skip
    adv.add_argument("--case", required=True, metavar="NAME|FILE.toml",
                     help="a built-in case or a case file")
    adv.add_argument("--tol", type=_positive_float, required=True,
                     help="relative maximum error of v_tip to meet, e.g. 1e-3")
    adv.add_argument("--solver", action="append", metavar="NAME",
                     help="take part (repeatable; default: every built-in method, no peer)")
    adv.add_argument("--budget-s", type=_positive_float, help="CPU seconds the searches may "
                     "take in all (default: no bound; the reference and estimates are extra)")
    adv.add_argument("--out", default=DEFAULT_OUT, type=_path,
                     help=f"output folder, its rows shared with qrbench bench and reused; {WHERE}")
    adv.add_argument("--json", action="store_true", help="print the ranked table as JSON")
    adv.add_argument("--export", metavar="FILE", type=_path,
                     help="also write the command and what it printed as a Markdown code block "
                          "into FILE (the README's example)")  # fmt: skip
    scan = sub.add_parser("scan", help="check the frontier search against a dense scan of "
                          "grid x dt")  # fmt: skip
    scan.add_argument("--case", action="append", required=True,
                      help="S0, S1, L0 or a case FILE.toml (repeatable)")
    scan.add_argument("--solver", action="append", required=True,
                      help="a registered solver name (repeatable: every case x solver)")
    scan.add_argument("--export", metavar="FILE", type=_path,
                      help="also write the lines as a Markdown list into FILE")
    scan.add_argument("--target", type=_positive_float, default=1e-3,
                      help="relative maximum error to reach")
    scan.add_argument("--out", default=DEFAULT_OUT, type=_path,
                      help=f"output folder, its rows shared with qrbench bench; {WHERE}")
    scan.add_argument("--max-run-s", type=_positive_float, default=2.0,
                      help="CPU budget of one run [s]")

    comp = sub.add_parser("compare", help="CPU-time ratios and error changes between two "
                          "benches")  # fmt: skip
    comp.add_argument("old", help="output folder, results file, or commit in --history")
    comp.add_argument("new", help="output folder, results file, or commit in --history")
    comp.add_argument("--history", default=f"{DEFAULT_OUT}/history.parquet", type=_path,
                      help="history table for commits (the bench's "
                      f"history.parquet; {WHERE})")  # fmt: skip
    comp.add_argument("--factor", type=_positive_float, default=None,
                      help="a change is significant beyond this ratio (or its inverse) and "
                      "outside both spreads (default 1.5: two benches of the same code differ "
                      "up to about that)")  # fmt: skip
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
    sweep.add_argument("--chart", type=_suffixed(".png"), metavar="FILE.png",
                       help="chart FILE.png of the largest tip deflection over the swept "
                            "fields, and below it the largest moment and joint force")
    sweep.add_argument("--safe-below", type=_limit, action="append", metavar="NAME=LIMIT",
                       help="a limit on the last revolution's largest v_tip [length], M (the "
                            "moment along the rod) [force length], sigma (its stress, by the "
                            "case's [section]) or R_J (the joint force) [force] (repeatable): "
                            "print where the swept field keeps each under its limit")

    flo = sub.add_parser("floquet", help="Floquet multipliers and the periodic response")
    study(flo)
    flo.add_argument("--steps", type=_at_least(32, MAX_PERIOD_STEPS),
                     help="Newmark steps per crank period (default: enough to resolve the top "
                     f"retained mode, at least 200; at most {MAX_PERIOD_STEPS})")
    flo.add_argument("--chart", type=_suffixed(".png"), metavar="FILE.png",
                     help="stability chart FILE.png")
    flo.add_argument("--safe-below", type=_positive_float, metavar="V",
                     help="the largest periodic tip amplitude allowed [the case's length "
                          "unit]: print where the swept field keeps the response stable and "
                          "under it (a study over one field)")  # fmt: skip

    report = sub.add_parser("report", help="rebuild the HTML report from stored results")
    report.add_argument("--out", default=DEFAULT_OUT, type=_path,
                        help=f"folder with results.csv; {WHERE}")
    report.add_argument("--export", type=_path, help="also write the README's figures, tables and "
                        "conclusions into this folder")  # fmt: skip
    report.add_argument("--readme", type=_path, action="append",
                        help="with --export: replace this Markdown file's generated blocks "
                             "(<!-- qrbench:NAME --> ... <!-- /qrbench:NAME -->) by them "
                             "(repeatable: the README and the docs pages)")
    report.add_argument("--metric", choices=("tip", "moment", "joint_force"), default="tip",
                        help="print the cheapest run per case and target for this quantity's "
                             "error: the tip deflection, the joint moment M_J or the joint "
                             "force R_J (the report shows each the bench searched)")
    return parser
