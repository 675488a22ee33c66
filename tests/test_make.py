"""What ``make bench`` writes: only under reports/out (its README example too), so it leaves
the checkout as it was; ``make readme`` is the one target that brings its numbers into the
committed files."""

from __future__ import annotations

import re
import shlex
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
WRITES = ("--out", "--export", "--benchmark-json")


def planned(target: str) -> list[list[str]]:
    """The commands ``make -n target`` would run, joined across continued lines."""
    done = subprocess.run(["make", "-n", target], cwd=ROOT, capture_output=True, text=True,
                          timeout=60, check=True)  # fmt: skip
    text = re.sub(r"\\\n\s*", " ", done.stdout)
    return [shlex.split(line) for line in text.splitlines() if line.strip()]


def test_make_bench_writes_only_under_reports_out():
    written = []
    for argv in planned("bench"):
        for i, arg in enumerate(argv):
            name, _, value = arg.partition("=")
            if name in WRITES:
                written.append(value or argv[i + 1])
    assert len(written) >= 4, written  # the bench, advise's folder and example, the speed json
    assert all(Path(w).parts[:2] == ("reports", "out") for w in written), written
