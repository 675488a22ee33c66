"""The ``qrbench`` command: its grammar and exit codes are in ``cli.args``, the commands in
``cli.run`` (one mechanism, one run) and ``cli.studies`` (benches, scans, sweeps, reports);
here bad input of any kind becomes one line and exit code 2, never a traceback, and Ctrl-C
one line and exit code 130, from the moment the command starts: the commands' modules
(numpy, numba, scipy: seconds of loading) are loaded inside that handling (``_commands``)."""

from __future__ import annotations

import sys

from qrbench.cli.args import EXIT_BAD_INPUT, EXIT_INTERRUPTED, build_parser
from qrbench.execution.workers import ctrl_c_noted
from qrbench.solvers.terminal import Printable, printable


def _commands() -> tuple[dict, tuple[type[Exception], ...]]:
    """The commands by name, and the errors that are bad input."""
    from qrbench.cli.args import UsageError
    from qrbench.cli.run import cmd_cases, cmd_plan, cmd_run, cmd_solvers
    from qrbench.cli.studies import (
        cmd_advise,
        cmd_bench,
        cmd_compare,
        cmd_floquet,
        cmd_report,
        cmd_scan,
        cmd_sweep,
    )
    from qrbench.records.io import DamagedFile
    from qrbench.solvers.base import SolverError
    from qrbench.solvers.mechanism import MechanismError
    from qrbench.timing.protocol import SettingError

    commands = {"cases": cmd_cases, "solvers": cmd_solvers, "plan": cmd_plan, "run": cmd_run,
                "bench": cmd_bench, "report": cmd_report, "sweep": cmd_sweep,
                "floquet": cmd_floquet, "scan": cmd_scan, "compare": cmd_compare,
                "advise": cmd_advise}  # fmt: skip
    return commands, (UsageError, MechanismError, SolverError, DamagedFile, SettingError)


def main(argv: list[str] | None = None) -> int:
    """The command, its output through escaping streams (``solvers.terminal``): no control
    character from an input reaches the terminal, and an error is one line."""
    streams = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = Printable(sys.stdout), Printable(sys.stderr)
    try:
        return _main(argv)
    finally:
        sys.stdout, sys.stderr = streams


def _main(argv: list[str] | None) -> int:
    bad_input: tuple[type[Exception], ...] = ()
    try:
        commands, bad_input = _commands()
        parser = build_parser()
        args = parser.parse_args(argv)
        if args.command is None:  # bare qrbench: what it can do
            parser.print_help()
            return 0
        with ctrl_c_noted():
            return commands[args.command](args)
    except bad_input as exc:
        print(f"qrbench: error: {printable(str(exc))}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:
        getattr(sys.stderr, "raw", sys.stderr).close()  # the reader went away (`| head`)
        return 0
    except KeyboardInterrupt:  # outside a run's loop, which keeps its output itself
        print("qrbench: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"qrbench: error: {printable(f'{where}{exc.strerror or exc}')}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
