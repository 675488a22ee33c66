"""No control character from an input reaches the terminal: a case name that would write a
fake result line and hide the real one is refused in one line; a control character in any
other text shown (a path in an error, a label in the progress) is shown as its escape."""

from __future__ import annotations

import io
import subprocess
import sys

import pytest

from qrbench.cases import case_path
from qrbench.solvers.progress import Progress
from qrbench.solvers.terminal import Printable, printable

ESC = "\x1b"
FAKE = 'S0 fem grid 3,2 dt 5e-05 s: completed, 1 steps, max |v_tip| = 1e-09 m\\n\\u001b[8m'


def qrbench(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "qrbench.cli.main", *args], capture_output=True,
                          text=True, timeout=300)  # fmt: skip


def test_printable_escapes_controls_and_keeps_text():
    assert printable("S0 käse 1e-3 m") == "S0 käse 1e-3 m"
    assert printable(f"a{ESC}[8mb\rc\u202ed\x7f") == "a\\x1b[8mb\\rc\\u202ed\\x7f"
    assert printable("one\ntwo\tthree", keep="\n\t") == "one\ntwo\tthree"
    assert printable("one\ntwo") == "one\\ntwo"


def test_a_case_name_with_control_characters_is_refused_in_one_line(tmp_path):
    case = tmp_path / "evil.toml"
    text = case_path("S0").read_text()
    case.write_text(text.replace("[mechanism]", '[mechanism]\nname = "' + FAKE + '"'))
    done = qrbench("run", "--case", str(case), "--solver", "fem", "--grid", "3,2", "--dt",
                   "5e-5", "--revolutions", "1")  # fmt: skip
    assert done.returncode == 2 and "control character" in done.stderr
    assert done.stderr.count("\n") == 1 and ESC not in done.stderr + done.stdout
    assert "completed" not in done.stdout


def test_a_file_name_with_control_characters_is_shown_escaped(tmp_path):
    case = tmp_path / f"S0{ESC}[2J{ESC}[8m.toml"
    case.write_text(case_path("S0").read_text())
    missing = tmp_path / f"gone{ESC}]0;title\a.toml"
    for path, said in ((case, "control character"), (missing, "cannot read")):
        done = qrbench("run", "--case", str(path), "--solver", "fem", "--grid", "3,2",
                       "--dt", "5e-5", "--revolutions", "1")  # fmt: skip
        assert done.returncode == 2 and said in done.stderr, done.stderr
        assert done.stderr.count("\n") == 1 and ESC not in done.stderr and "\a" not in done.stderr
        assert "\\x1b" in done.stderr


def test_a_path_in_an_error_is_shown_escaped(tmp_path):
    (tmp_path / "file").write_text("")
    out = tmp_path / "file" / f"x{ESC}[8m" / "a.csv"  # under a file: no folder to write in
    done = qrbench("run", "--case", "S0", "--grid", "2", "--dt", "5e-5", "--solver", "fem",
                   "--out", str(out))  # fmt: skip
    assert done.returncode == 2 and "cannot create files" in done.stderr, done.stderr
    assert ESC not in done.stderr and "x\\x1b[8m" in done.stderr


@pytest.mark.parametrize("tty", [False, True])
def test_the_progress_shows_labels_escaped(tty):
    class Terminal(io.StringIO):
        def isatty(self):
            return tty

    raw = Terminal()
    progress = Progress(1, f"bench {ESC}[8m", stream=Printable(raw), every=0.0)
    progress.update(f"S0{ESC}[2J")
    progress.close()
    shown = raw.getvalue()
    assert "bench \\x1b[8m" in shown and "S0\\x1b[2J" in shown
    assert f"{ESC}[8m" not in shown and f"{ESC}[2J" not in shown
