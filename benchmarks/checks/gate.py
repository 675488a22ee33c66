"""Timing gate (``make bench-check``): the change against its base, on this machine, in this
run, as ``asv continuous`` compares two commits.

Each solver's representative run (``[representative]`` of ``matrix.toml``) is timed in two
processes: the head (this environment's qrbench, or a source tree given by ``--head``) and
the base (a commit, by default the last landed main that ``benchmarks/checks/gate.toml`` records,
installed from git into ``reports/out/gate/<commit>``). The two are timed in turn, a few
solves each, in order ABBA, in several fresh pairs of processes, each pair pinned to one
core and the pairs taking the cores in turn; a solver whose minimum CPU
time on the head is more than ``timing.NOISE`` times that on the base fails the gate (the
factor beyond which ``qrbench compare`` calls a change significant).

Why not a stored baseline: a solver's time relative to any calibration loop is a property of
the processor (cache sizes, vector units, branch behaviour differ per loop), so ratios
written on one CPU failed on another with no change (an AMD EPYC read ratios well above
those of the machine that wrote them). Timing both versions in alternation cancels the
processor and a neighbour's load alike; process CPU time leaves out the time a loaded
machine keeps a side waiting, and fresh pairs average out one process's memory layout, which
alone moves a compiled loop's speed by up to a third.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from qrbench.harness.matrix import representative
from qrbench.records.identity import ROOT, git
from qrbench.records.io import atomic_write
from qrbench.timing.protocol import NOISE

GATE = Path(__file__).resolve().with_name("gate.toml")  # the checkout's file, not its link
WORKER = Path(__file__).resolve().with_name("gate_worker.py")
PAIRS = 3  # fresh (head, base) process pairs
ROUNDS = 8  # ABBA rounds per solver and pair
CHUNK = 3  # solves timed per side and round
PERIODS = 5  # revolutions of each representative run
# the sides' compiled loops and BLAS on one thread each, as in the bench's workers
ONE_THREAD = {k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                               "NUMBA_NUM_THREADS")}  # fmt: skip


class GateError(Exception):
    """A gate that cannot be run as asked (no such commit, an install that fails): one line."""


@dataclass
class Side:
    """A version of qrbench to time: ``site`` is put first on the worker's ``sys.path``
    (None: this environment's own install)."""

    label: str
    site: Path | None = None


@dataclass
class Timings:
    """One solver's CPU times [s] on each side, or why it was not compared."""

    head: list[float] = field(default_factory=list)
    base: list[float] = field(default_factory=list)
    skipped: str = ""

    @property
    def ratio(self) -> float:
        return min(self.head) / min(self.base)


def recorded_base(path: Path = GATE) -> str:
    """The base commit ``path`` records; GateError, one line, for a file that cannot say."""
    try:
        doc = tomllib.loads(path.read_text())
    except OSError as exc:
        raise GateError(f"bench-check: {path}: cannot read ({exc.strerror})") from None
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise GateError(f"bench-check: {path}: not a TOML file ({exc})") from None
    base = doc.get("base")
    if not isinstance(base, str) or not base.strip():
        raise GateError(f"bench-check: {path}: needs base = \"<commit>\" (got {base!r}; "
                        "`make bench-base` writes HEAD there)")  # fmt: skip
    return base


def record_base(rev: str, path: Path = GATE) -> str:
    """Write ``rev``'s commit into ``path`` as ``base`` (its other lines, the comments, kept;
    the line added where there was none)."""
    sha = _commit(rev)
    try:
        lines = path.read_text().splitlines() if path.exists() else []
    except (OSError, UnicodeDecodeError) as exc:
        raise GateError(f"bench-check: {path}: cannot read ({exc})") from None
    line = f'base = "{sha}"'
    kept = [line if old.startswith("base = ") else old for old in lines]
    text = "\n".join(kept if line in kept else [*kept, line]) + "\n"
    atomic_write(path, lambda tmp: tmp.write_text(text))
    return sha


def _commit(rev: str) -> str:
    sha = git("rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}")
    if not sha:
        raise GateError(f"bench-check: {rev!r} is no commit of the checkout at {ROOT} "
                        "(a shallow clone lacks older commits: git fetch --unshallow)")  # fmt: skip
    return sha


def _install(tree: Path, target: Path) -> Path:
    """pip-install the source tree into the folder ``target`` (built in a temporary folder
    beside it, then renamed: an interrupted install is never taken for a finished one)."""
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    done = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                           "--no-warn-script-location", "--target", str(tmp), str(tree)],
                          capture_output=True, text=True)  # fmt: skip
    if done.returncode != 0:
        shutil.rmtree(tmp, ignore_errors=True)
        last = (done.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise GateError(f"bench-check: installing {tree} failed: {last}")
    try:
        tmp.rename(target)
    except OSError:  # another check installed the same commit meanwhile
        shutil.rmtree(tmp, ignore_errors=True)
    return target


def commit_side(rev: str, cache: Path) -> Side:
    """A commit of the checkout, installed once into ``cache/<sha>`` (a commit's content
    never changes, so the folder is keyed by it)."""
    sha = _commit(rev)
    target = cache / sha
    if not target.exists():
        with tempfile.TemporaryDirectory() as src:
            tar = Path(src) / "tree.tar"
            git("archive", "--format=tar", "-o", str(tar), sha)
            with tarfile.open(tar) as archive:
                archive.extractall(Path(src) / "tree", filter="data")
            _install(Path(src) / "tree", target)
    return Side(f"{sha[:10]}", target)


def tree_side(tree: Path, scratch: Path) -> Side:
    """A source tree (a folder with the project's pyproject.toml), installed afresh."""
    if not (tree / "pyproject.toml").is_file():
        raise GateError(f"bench-check: {tree} is no source tree (no pyproject.toml)")
    with tempfile.TemporaryDirectory() as src:
        shutil.copytree(tree, src, dirs_exist_ok=True,
                        ignore=shutil.ignore_patterns(".venv", ".git", "out", "__pycache__",
                                                      "*.egg-info", "build"))  # fmt: skip
        site = _install(Path(src), Path(tempfile.mkdtemp(dir=scratch)) / "site")
    return Side(str(tree), site)


def resolve_side(spec: str, cache: Path, scratch: Path) -> Side:
    return tree_side(Path(spec), scratch) if Path(spec).is_dir() else commit_side(spec, cache)


class Worker:
    """A ``gate_worker.py`` process of one side; ``ask`` sends a request, returns the answer."""

    def __init__(self, side: Side, log: Path, core: int | None = None):
        env = {**os.environ, **ONE_THREAD}
        if side.site is not None:
            env["PYTHONPATH"] = os.pathsep.join([str(side.site), env.get("PYTHONPATH", "")])
        self.side, self.log = side, log
        with open(log, "w") as err:
            self.proc = subprocess.Popen([sys.executable, "-P", str(WORKER)], env=env,
                                         stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                         stderr=err, text=True, cwd=log.parent)  # fmt: skip
        if core is not None:
            os.sched_setaffinity(self.proc.pid, {core})
        module = Path(self.read()["qrbench"]).resolve()
        if side.site is not None and side.site.resolve() not in module.parents:
            raise GateError(f"bench-check: the {side.label} side imported {module}, "
                            f"not its install in {side.site}")  # fmt: skip

    def send(self, request: dict) -> None:
        assert self.proc.stdin is not None  # started with stdin=PIPE
        self.proc.stdin.write(json.dumps(request) + "\n")
        self.proc.stdin.flush()

    def read(self) -> dict:
        assert self.proc.stdout is not None  # and stdout=PIPE
        line = self.proc.stdout.readline()
        if not line:
            lines = self.log.read_text().strip().splitlines() or ["(no output)"]
            raise GateError(f"bench-check: the {self.side.label} side died: {lines[-1]}")
        return json.loads(line)

    def ask(self, request: dict) -> dict:
        self.send(request)
        return self.read()

    def close(self) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        self.proc.wait()


def time_sides(head: Side, base: Side, runs: dict, pairs: int = PAIRS, rounds: int = ROUNDS,
               chunk: int = CHUNK) -> dict[str, Timings]:  # fmt: skip
    """Each run's CPU times on both sides: ``pairs`` fresh process pairs, each pinned to one
    core, and in each, per solver, ``rounds`` rounds of ``chunk`` solves a side, the order
    alternating ABBA."""
    found = {name: Timings() for name in runs}
    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else [None]
    with tempfile.TemporaryDirectory() as logs:
        for pair in range(pairs):
            # both sides of a pair on one core, the pairs taking the cores in turn: the cores
            # of a virtual machine can run at different speeds, which timed one side on each
            # would take for a change of the code
            core = cores[pair % len(cores)]
            workers = [Worker(side, Path(logs) / f"{pair}-{which}.log", core)
                       for which, side in (("head", head), ("base", base))]  # fmt: skip
            try:
                for name, run in runs.items():
                    request = {"prepare": [name, run.case, run.grid, run.dt, PERIODS]}
                    for w in workers:  # both compile at once
                        w.send(request)
                    answers = [w.read() for w in workers]
                    failed = [f"{w.side.label}: {a['error']}" for w, a in zip(workers, answers,
                              strict=True) if "error" in a]  # fmt: skip
                    if failed:
                        found[name].skipped = "; ".join(failed)
                        continue
                    for r in range(rounds):
                        for w in workers if r % 4 in (0, 3) else workers[::-1]:
                            times = w.ask({"time": name, "n": chunk})["cpu_s"]
                            (found[name].head if w.side is head else found[name].base).extend(
                                times)
            finally:
                for w in workers:
                    w.close()
    return found


def verdicts(found: dict[str, Timings], threshold: float = NOISE) -> tuple[list[str], list]:
    """The table's lines and the solvers that fail (head more than ``threshold`` times the
    base's minimum)."""
    lines, failed = [], []
    for name, t in found.items():
        if t.skipped:
            lines.append(f"{name:14} not compared ({t.skipped})")
            continue
        slower = t.ratio > threshold
        failed += [name] if slower else []
        lines.append(f"{name:14} head {1e3 * min(t.head):8.3f} ms  base {1e3 * min(t.base):8.3f}"
                     f" ms  x{t.ratio:5.2f}  {'SLOWER' if slower else 'ok'}")  # fmt: skip
    return lines, failed


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1, got {text!r}")
    return value


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", help="a commit, or a source tree (default: gate.toml's)")
    parser.add_argument("--head", help="a source tree (default: this environment's qrbench)")
    parser.add_argument("--solver", action="append", help="check only these (repeatable)")
    parser.add_argument("--pairs", type=_positive_int, default=PAIRS,
                        help="fresh process pairs")
    parser.add_argument("--gate", type=Path, default=GATE,
                        help="the file recording the base commit "
                             "(default: benchmarks/checks/gate.toml)")
    parser.add_argument("--record-base", metavar="REV",
                        help="write REV's commit into gate.toml as the base, and stop")
    args = parser.parse_args(argv)
    try:
        if args.record_base:
            print(f"bench-check: base {record_base(args.record_base, args.gate)} written to "
                  f"{args.gate}")
            return 0
        runs = {n: r for n, r in representative().items()
                if args.solver is None or n in args.solver}  # fmt: skip
        if args.solver and set(args.solver) - set(runs):
            raise GateError(f"bench-check: no representative run for "
                            f"{', '.join(sorted(set(args.solver) - set(runs)))}")  # fmt: skip
        with tempfile.TemporaryDirectory() as scratch:
            cache = ROOT / "reports" / "out" / "gate"
            base = resolve_side(args.base or recorded_base(args.gate), cache, Path(scratch))
            head = tree_side(Path(args.head), Path(scratch)) if args.head else Side(
                f"{ROOT} as installed")
            print(f"bench-check: head {head.label}, base {base.label}; {args.pairs} fresh "
                  f"pairs of processes, {ROUNDS} rounds of {CHUNK} solves a side")  # fmt: skip
            lines, failed = verdicts(time_sides(head, base, runs, pairs=args.pairs))
    except GateError as exc:
        print(exc, file=sys.stderr)
        return 2
    print("\n".join(lines))
    if failed:
        print(f"bench-check: {', '.join(failed)} more than {NOISE:g}x slower than base "
              f"{base.label}", file=sys.stderr)  # fmt: skip
        return 1
    print(f"bench-check: every solver within {NOISE:g}x of base {base.label}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
