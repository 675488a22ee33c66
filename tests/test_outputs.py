"""No output path resolves onto an input of its command, and none replaces a file qrbench did
not write: each such command is refused in one line (exit 2) before any work, the file left
as it was; a file qrbench wrote there before (a table with the same header, or a file with
its mark) is replaced as always."""

from __future__ import annotations

import subprocess
import sys

import pandas as pd
import pytest
from PIL import Image

from qrbench.cases import case_path
from qrbench.cli.run import SPECTRUM_COLUMNS, TRACE_COLUMNS
from qrbench.records.io import MARK, written_by_qrbench

RUN = ["--grid", "2", "--solver", "galerkin", "--dt", "5e-5", "--revolutions", "1"]


def qrbench(*args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "qrbench.cli.main", *args], capture_output=True,
                          text=True, timeout=300, cwd=cwd)  # fmt: skip


def refused(done: subprocess.CompletedProcess, *said: str) -> None:
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr, done.stderr
    for text in said:
        assert text in done.stderr, done.stderr


@pytest.fixture
def victim(tmp_path):
    """A user's case file."""
    path = tmp_path / "victim.toml"
    path.write_text(case_path("S0").read_text())
    return path


def test_an_output_linked_to_the_case_file_is_refused(victim, tmp_path):
    before = victim.read_bytes()
    link = tmp_path / "v.csv"
    link.symlink_to(victim)
    refused(qrbench("run", "--case", str(victim), *RUN, "--out", str(link)),
            "an input of this command")
    refused(qrbench("advise", "--case", str(victim), "--tol", "1e-2", "--solver", "galerkin",
                    "--out", str(tmp_path / "b"), "--export", str(victim)),
            "an input of this command")  # fmt: skip
    refused(qrbench("sweep", "--case", str(victim), "--solver", "galerkin", "--grid", "2",
                    "--dt", "5e-5", "--param", "theta_dot=100:110:2", "--out", str(link)),
            "an input of this command")  # fmt: skip
    assert victim.read_bytes() == before and not (tmp_path / "b").exists()


@pytest.mark.parametrize("flag", ["--out", "--spectrum", "--plot"])
def test_a_users_file_is_refused_and_one_qrbench_wrote_replaced(tmp_path, flag):
    suffix = ".png" if flag == "--plot" else ".csv"
    mine = tmp_path / f"mine{suffix}"
    if flag == "--plot":
        Image.new("RGB", (4, 4)).save(mine)
    else:
        pd.DataFrame({"t": [0.0], "v_tip": [1.0], "note": ["my data"]}).to_csv(mine, index=False)
    before = mine.read_bytes()
    refused(qrbench("run", "--case", "S0", *RUN, flag, str(mine)), "not written by qrbench")
    assert mine.read_bytes() == before
    ours = tmp_path / f"ours{suffix}"
    for _ in range(2):  # the second run replaces what the first wrote
        done = qrbench("run", "--case", "S0", *RUN, flag, str(ours))
        assert done.returncode == 0, done.stderr
    columns = {"--out": TRACE_COLUMNS, "--spectrum": SPECTRUM_COLUMNS, "--plot": None}[flag]
    assert written_by_qrbench(ours, columns)


def test_an_export_over_a_bench_table_or_a_users_note_is_refused(tmp_path):
    table = tmp_path / "results.csv"
    table.write_text("key,run\nabc,S0 fem\n")
    note = tmp_path / "my_note.txt"
    note.write_text("# my notes\n")
    for target in (table, note):
        before = target.read_bytes()
        refused(qrbench("scan", "--case", "S0", "--solver", "galerkin", "--target", "1e-2",
                        "--out", str(tmp_path / "b"), "--export", str(target)),
                "not written by qrbench")  # fmt: skip
        assert target.read_bytes() == before
    assert not (tmp_path / "b").exists()  # refused before any work


def test_an_advise_export_replaces_its_own_markdown(tmp_path):
    export = tmp_path / "advise.md"
    for _ in range(2):
        done = qrbench("advise", "--case", "S0", "--tol", "1e-2", "--solver", "galerkin",
                       "--out", str(tmp_path / "b"), "--export", str(export))  # fmt: skip
        assert done.returncode == 0, done.stderr
    assert export.read_text().startswith(f"<!-- {MARK} -->\n")


def test_a_users_page_in_a_bench_folder_is_kept(tmp_path):
    out = tmp_path / "b"
    out.mkdir()
    page = out / "index.html"
    page.write_text("<html>my page</html>\n")
    bench = ["bench", "--quick", "--case", "S0", "--solver", "galerkin", "--out", str(out)]
    done = qrbench(*bench, "--no-report")  # makes no report: the page stays
    assert done.returncode == 0, done.stderr
    assert page.read_text() == "<html>my page</html>\n"
    refused(qrbench(*bench), "index.html", "not written by qrbench")
    refused(qrbench("report", "--out", str(out)), "index.html", "not written by qrbench")
    assert page.read_text() == "<html>my page</html>\n"
    page.unlink()
    for _ in range(2):  # a report of its own is replaced, by report and by bench
        assert qrbench("report", "--out", str(out)).returncode == 0
    assert qrbench(*bench).returncode == 0 and written_by_qrbench(page)


def test_a_restart_never_replaces_a_file_that_holds_no_study(tmp_path):
    mine = tmp_path / "mydata.csv"
    mine.write_text("theta_dot,amplitude\n100,0.1\n")
    before = mine.read_bytes()
    sweep = ["sweep", "--case", "S0", "--solver", "galerkin", "--grid", "2", "--dt", "5e-5",
             "--param", "theta_dot=100:110:2", "--revolutions", "1", "--out", str(mine)]
    refused(qrbench(*sweep), "holds no study of qrbench")
    refused(qrbench(*sweep, "--restart"), "holds no study of qrbench")
    assert mine.read_bytes() == before


def test_a_report_export_replaces_no_users_file_and_writes_none_before_checking(tmp_path):
    out = tmp_path / "b"
    done = qrbench("bench", "--quick", "--case", "S0", "--solver", "galerkin", "--out",
                   str(out), "--no-report")  # fmt: skip
    assert done.returncode == 0, done.stderr
    folder = tmp_path / "figures"
    folder.mkdir()
    (folder / "conclusions.md").write_text("my conclusions\n")
    refused(qrbench("report", "--out", str(out), "--export", str(folder)), "conclusions.md",
            "not written by qrbench")
    assert sorted(p.name for p in folder.iterdir()) == ["conclusions.md"]
    (folder / "conclusions.md").unlink()
    for _ in range(2):
        done = qrbench("report", "--out", str(out), "--export", str(folder))
        assert done.returncode == 0, done.stderr
    assert all(written_by_qrbench(p) for p in folder.iterdir())
