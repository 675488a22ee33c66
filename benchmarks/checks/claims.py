"""Timing check (``make timing-check``): the claims about timing that no unit test can make,
measured on this machine, in this run, and reported with their numbers.

A unit test's verdict must not depend on how loaded the machine is; these do, by nature, so
they run here, on their own (CI runs this after the test suite, with nothing beside it but
the load a claim declares):

* ``gate``: the timing gate (``qrbench.checks.gate``) fails a tree whose solver does its work twice,
  naming exactly that solver, and passes every unchanged one, with two CPU-bound processes
  beside it;
* ``compare``: two quick benches of the same code show no significant change under
  ``qrbench compare``'s rule, and a 2x slowdown injected into fem (``QRBENCH_SLOWDOWN``) flags
  exactly fem's completed rows;
* ``slowdown``: an injected slowdown of k reads about k in the calibrated ratio;
* ``emulation``: an emulated machine k times slower (``QRBENCH_MACHINE_SLOWDOWN``, whose solves
  and calibration loops are both done k times) reads about k raw and about 1 calibrated:
  the calibration divides out what slows the run and the loop alike. This is the emulation's
  claim; that a real slower CPU slows a run and the loop alike holds only roughly (the
  gate's docstring says why no stored ratio is trusted across CPUs).

Each claim prints one line of numbers and ``ok`` or ``FAILED``; the lines and numbers are
written to ``reports/out/timing-check.json``. Exit 0 when every claim holds, 1 otherwise.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import asdict, dataclass
from importlib.metadata import entry_points
from pathlib import Path

import numpy as np

from qrbench.records.identity import ROOT
from qrbench.records.io import atomic_write
from qrbench.timing.protocol import NOISE

GATE_SOLVERS = ("fdm-fixed", "galerkin")  # a compiled time loop and a small Python-driven one
BENCH = ["--quick", "--case", "S0", "--solver", "fem", "--solver", "fdm-variable"]
SLOWED = "fem"  # the solver compare's claim slows, by SLOWDOWN
SLOWDOWN = 2
HOGS = 2  # CPU-bound processes beside the gate, the load its claim declares
CALIBRATED_BAND = 1.25  # the emulation's calibrated ratio within this factor of 1
CLAIMS = ("gate", "compare", "slowdown", "emulation")


@dataclass
class Claim:
    """One claim's verdict and the numbers it rests on."""

    name: str
    holds: bool
    line: str
    numbers: dict


@contextlib.contextmanager
def load(n: int):
    """``n`` CPU-bound processes for the duration of the block."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        yield
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()


def slowed_tree(dest: Path, solver: str) -> Path:
    """A copy of the source tree in ``dest`` whose ``solver`` solves twice per call."""
    for part in ("pyproject.toml", "README.md", "solvers", "benchmarks", "reports"):
        src = ROOT / part
        if src.is_dir():
            shutil.copytree(src, dest / part, ignore=shutil.ignore_patterns("__pycache__", "out"))
        else:
            shutil.copy(src, dest / part)
    module, cls = entry_points(group="qrbench.solvers")[solver].value.split(":")
    source = Path(str(importlib.import_module(module).__file__)).resolve().relative_to(ROOT)
    with open(dest / source, "a") as f:
        f.write(f"\n\n_solve_once = {cls}.solve\n\n\n"
                "def _solve_twice(self, *args, **kwargs):\n"
                "    _solve_once(self, *args, **kwargs)\n"
                "    return _solve_once(self, *args, **kwargs)\n\n\n"
                f"{cls}.solve = _solve_twice\n")  # fmt: skip
    return dest


def gate_claim(slowed: str, scratch: Path) -> Claim:
    """The gate on a tree with ``slowed`` doing its work twice, under ``HOGS`` processes."""
    tree = slowed_tree(Path(tempfile.mkdtemp(dir=scratch)), slowed)
    solvers = [a for s in GATE_SOLVERS for a in ("--solver", s)]
    with load(HOGS):
        done = subprocess.run([sys.executable, "-m", "qrbench.checks.gate", *solvers, "--head",
                               str(tree)], cwd=ROOT, capture_output=True, text=True)  # fmt: skip
    rows = [line.split() for line in done.stdout.splitlines() if line.split()
            and line.split()[0] in GATE_SOLVERS]  # fmt: skip
    ratios = {r[0]: float(r[-2].lstrip("x")) for r in rows if r[-1] in ("ok", "SLOWER")}
    flagged = sorted(r[0] for r in rows if r[-1] == "SLOWER")
    holds = done.returncode == 1 and flagged == [slowed] and len(ratios) == len(GATE_SOLVERS)
    line = (f"gate, {slowed} slowed x2 beside {HOGS} busy processes: "
            + ", ".join(f"{n} x{r:.2f}" for n, r in ratios.items())
            + f"; flagged {', '.join(flagged) or 'none'} (exactly {slowed} expected)")
    if not ratios:
        line += f"; the gate said: {(done.stderr.strip().splitlines() or ['nothing'])[-1]}"
    return Claim("gate", holds, line, {"slowed": slowed, "ratios": ratios,
                                       "flagged": flagged})  # fmt: skip


def _bench(out: Path, env: dict | None = None) -> None:
    done = subprocess.run([sys.executable, "-m", "qrbench.cli.main", "bench", *BENCH, "--out",
                           str(out), "--no-report"], capture_output=True, text=True,
                          env={**os.environ, **(env or {})})  # fmt: skip
    if done.returncode != 0:
        raise RuntimeError(f"timing-check: the bench into {out} failed: "
                           f"{(done.stderr.strip().splitlines() or ['(no output)'])[-1]}")


def _ratios(table) -> tuple[float, float]:
    """The smallest and largest calibrated ratio of the completed runs of a compare table."""
    r = table["ratio"][np.isfinite(table["ratio"])]
    return (float(r.min()), float(r.max())) if len(r) else (math.nan, math.nan)


def compare_claims(scratch: Path) -> list[Claim]:
    """Three quick benches: two of the same code, one with ``SLOWED`` slowed ``SLOWDOWN``x."""
    import pandas as pd

    from qrbench.checks.compare import compare

    a, b, slow = scratch / "a", scratch / "b", scratch / "slow"
    _bench(a)
    for out, env in ((b, None), (slow, {"QRBENCH_SLOWDOWN": f"{SLOWED}={SLOWDOWN}"})):
        shutil.copytree(a / "cache", out / "cache")  # the references, keyed: reused
        _bench(out, env)

    def completed(x: Path, y: Path):
        table = compare(pd.read_csv(x / "results.csv"), pd.read_csv(y / "results.csv"))
        return table[(table["status_old"] == "completed") & (table["status_new"] == "completed")]

    same = completed(a, b)
    changed = int((same["mark"] != " ").sum())
    lo, hi = _ratios(same)
    claims = [Claim("compare", changed == 0 and len(same) > 20,
                    f"compare, two benches of the same code: {changed} significant changes in "
                    f"{len(same)} completed runs (calibrated ratios x{lo:.2f} to x{hi:.2f}; "
                    f"significant means beyond x{NOISE:g} and outside both spreads)",
                    {"runs": len(same), "significant": changed, "ratio_min": lo,
                     "ratio_max": hi})]  # fmt: skip
    slowed = completed(a, slow)
    solver = slowed["run"].str.split().str[1]
    mine, others = slowed[solver == SLOWED], slowed[solver != SLOWED]
    hit, stray = int((mine["mark"] == "+").sum()), int((others["mark"] != " ").sum())
    mlo, mhi = _ratios(mine)
    claims.append(Claim("compare", hit == len(mine) > 5 and stray == 0 and len(others) > 5,
                        f"compare, {SLOWED} slowed x{SLOWDOWN}: {hit} of its {len(mine)} runs "
                        f"flagged (x{mlo:.2f} to x{mhi:.2f}), {stray} of the {len(others)} "
                        "others",
                        {"slowed_runs": len(mine), "flagged": hit, "others": len(others),
                         "others_flagged": stray, "ratio_min": mlo,
                         "ratio_max": mhi}))  # fmt: skip
    return claims


def _timed(solver_name: str, grid: tuple, dt: float, env: dict):
    """The bench's timing of one S0 run with ``env`` set for its duration."""
    from qrbench import registry
    from qrbench.harness.matrix import bench_case
    from qrbench.timing import protocol as timing

    case, solver = bench_case("S0"), registry.solver_for(solver_name, ())
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        _, t = timing.timed_solves(solver, case.mech, grid, dt, case.t_end, case.sample_dt)
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k)
            else:
                os.environ[k] = v
    return t.columns()


def slowdown_claim(k: int = 3) -> Claim:
    """galerkin's solves done ``k`` times: the calibrated ratio reads about ``k``."""
    plain = _timed("galerkin", (2,), 5e-5, {"QRBENCH_SLOWDOWN": "1"})
    slowed = _timed("galerkin", (2,), 5e-5, {"QRBENCH_SLOWDOWN": f"galerkin={k}"})
    ratio = slowed["cpu_ratio"] / plain["cpu_ratio"]
    return Claim("slowdown", k / NOISE < ratio < k * NOISE,
                 f"slowdown, galerkin's solves done {k} times: calibrated x{ratio:.2f} "
                 f"(within x{NOISE:g} of {k} expected)", {"k": k, "ratio": ratio})


def emulation_claim(k: int = 2) -> Claim:
    """A machine ``k`` times slower, emulated: raw about ``k``, calibrated about 1."""
    a = _timed("fem", (3, 3), 1e-4, {"QRBENCH_MACHINE_SLOWDOWN": "1"})
    b = _timed("fem", (3, 3), 1e-4, {"QRBENCH_MACHINE_SLOWDOWN": str(k)})
    raw, cal = b["cpu_s_min"] / a["cpu_s_min"], b["cpu_ratio"] / a["cpu_ratio"]
    holds = 1 / CALIBRATED_BAND < cal < CALIBRATED_BAND and k / NOISE < raw < k * NOISE
    return Claim("emulation", holds,
                 f"emulation, a machine {k} times slower: raw x{raw:.2f} (about {k} "
                 f"expected), calibrated x{cal:.2f} (within x{CALIBRATED_BAND:g} of 1 "
                 "expected)", {"k": k, "raw": raw, "calibrated": cal})  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", action="append", choices=CLAIMS,
                        help="check only these claims (repeatable; default: all)")
    parser.add_argument("--trials", type=int, default=1,
                        help="gate runs per slowed solver; above 1, each solver is slowed in "
                             "turn (default 1: fdm-fixed only)")  # fmt: skip
    parser.add_argument("--json", type=Path, default=ROOT / "reports" / "out" / "timing-check.json",
                        help="where to write the claims and numbers")
    args = parser.parse_args(argv)
    if args.trials < 1:
        print(f"timing-check: --trials must be at least 1, got {args.trials}", file=sys.stderr)
        return 2
    only = args.only or CLAIMS
    claims: list[Claim] = []

    def report(new: list[Claim]) -> None:
        for c in new:
            print(f"{'ok    ' if c.holds else 'FAILED'} {c.line}", flush=True)
        claims.extend(new)

    with tempfile.TemporaryDirectory() as scratch:
        try:
            if "gate" in only:
                for slowed in GATE_SOLVERS if args.trials > 1 else GATE_SOLVERS[:1]:
                    for _ in range(args.trials):
                        report([gate_claim(slowed, Path(scratch))])
            if "compare" in only:
                report(compare_claims(Path(scratch)))
            if "slowdown" in only:
                report([slowdown_claim()])
            if "emulation" in only:
                report([emulation_claim()])
        except RuntimeError as exc:
            print(exc, file=sys.stderr)
            return 1
    args.json.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps([asdict(c) for c in claims], indent=1)
    atomic_write(args.json, lambda tmp: tmp.write_text(text + "\n"))
    failed = [c for c in claims if not c.holds]
    print(f"timing-check: {len(claims) - len(failed)} of {len(claims)} claims hold "
          f"(numbers in {args.json})", file=sys.stderr if failed else sys.stdout)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
