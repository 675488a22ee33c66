"""The harness as a user drives it, through ``qrbench`` in subprocesses: a plug-in solver and
a user's case file benchmarked with their own reference; rows recomputed exactly when what
determines them changes (solver code, case values, settings); one writer per folder, no
row lost or measured twice by concurrent benches, no lock left by a killed one; the report;
and ``qrbench compare``."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from conftest import as_at_a_terminal

from qrbench.cases import case_path
from qrbench.harness import matrix

CASE = case_path("S0").read_text().replace("theta_dot = 100.0", "theta_dot = 300.0")


def qrbench(*args, wait=True, **kw):
    cmd = [sys.executable, "-m", "qrbench.cli.main", *args]
    if not wait:
        return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                start_new_session=True, preexec_fn=as_at_a_terminal,
                                **kw)  # fmt: skip
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600, **kw)


def counts(stdout: str) -> tuple[int, int]:
    m = re.search(r"(\d+) runs \((\d+) measured", stdout)
    assert m, stdout
    return int(m.group(1)), int(m.group(2))


@pytest.fixture
def user_case(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(CASE)
    return path


def bench(out, case, *extra):
    done = qrbench("bench", "--quick", "--case", str(case), "--solver", "quasi-static",
                   "--solver", "fem", "--out", str(out), *extra)  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    return done


def results(out) -> pd.DataFrame:
    return pd.read_csv(out / "results.csv", dtype={"grid": str})


def test_a_bench_of_one_case_keeps_the_references_of_the_others_rows(plugin_solver, tmp_path):
    """A bench of S1 alone into a folder holding S0's and L0's rows kept those rows but
    wrote references.json with S1's reference only, so the report lost the other cases'
    reference errors: each case whose rows stay keeps its reference."""
    out = tmp_path / "out"
    cases = []
    for speed in ("300.0", "320.0"):
        cases.append(tmp_path / f"at{speed[:3]}.toml")
        cases[-1].write_text(CASE.replace("theta_dot = 300.0", f"theta_dot = {speed}"))
    for case in cases:
        done = qrbench("bench", "--quick", "--case", str(case), "--solver", "quasi-static",
                       "--out", str(out))  # fmt: skip
        assert done.returncode == 0, done.stderr[-2000:]
    refs = json.loads((out / "references.json").read_text())
    assert set(refs) == set(results(out)["case"]) == {"at300", "at320"}
    assert "at300" in (out / "index.html").read_text().split('id="work-precision"')[1]


def test_plugin_and_case_file_benchmarked_and_recomputed_exactly_when_changed(
    plugin_solver, user_case, tmp_path
):
    out = tmp_path / "out"
    first = bench(out, user_case)
    rows = results(out)
    total, measured = counts(first.stdout)
    assert measured == total == len(rows)
    assert set(rows["case"]) == {"mine"} and set(rows["solver"]) == {"quasi-static", "fem"}
    refs = json.loads((out / "references.json").read_text())
    assert set(refs) == {"mine"} and refs["mine"]["err"] > 0
    plug = rows[rows["solver"] == "quasi-static"]
    assert (plug["err_max_rel"] > 0).all() and (plug["tags"] == "search").all()
    assert (rows["ref_err"] == refs["mine"]["err"]).all()
    page = (out / "index.html").read_text()
    assert "quasi-static" in page and "mine" in page
    # the bench ends with what it found: per target, the cheapest solver of the table
    from qrbench.records.store import load_search
    from qrbench.reports.analysis import time_to_accuracy

    table = time_to_accuracy(rows, load_search(out)).dropna(subset=["cost_s"])
    summary = first.stdout.split("the cheapest run found for each case and target", 1)[1]
    for target, g in table.groupby("target"):
        best = g.sort_values("cost_s").iloc[0]["solver"]
        assert f"mine, {target:.2%}: cheapest {best} (" in summary, summary
    # the sections with rows, findings first; those without named, never shown empty
    for section in ("findings", "work-precision", "time-to-accuracy"):
        assert f'id="{section}"' in page, section
    assert page.index('id="findings"') < page.index('id="work-precision"')
    # its first screen: the cheapest run per target and how sure, the reference's error
    findings = page.split('id="findings"', 1)[1].split('id="work-precision"', 1)[0]
    assert "reference error" in findings and f"{refs['mine']['err']:.1g}" in findings
    assert "<h1>qrbench: 2 methods on" in page and "(no rows)" not in page
    assert 'id="stability"' not in page and "Not in this folder" in page
    import importlib.util  # the peer, not run, is named with whether Exudyn is there

    assert 'id="peer"' not in page  # no section of its own, empty (a plug-in bench kept one)
    peer = ("is installed: qrbench bench --solver exudyn adds it" if
            importlib.util.find_spec("exudyn") else "Exudyn is not installed")  # fmt: skip
    assert "The peer tool (Exudyn) (Exudyn " in page and peer in page
    assert not re.search(r'(src|href)\s*=\s*["\']?(https?:|//)', page)

    # nothing changed: nothing measured, the same rows; --no-report removes the report,
    # which shows the tables the bench replaced, and says how to build it
    again = bench(out, user_case, "--no-report")
    assert counts(again.stdout) == (total, 0)
    assert results(out)["key"].tolist() == rows["key"].tolist()
    assert "report not built (`qrbench report --out" in again.stdout, again.stdout
    assert not (out / "index.html").exists()

    # the plug-in's code changes: its rows and only its rows are measured again
    module = Path(os.environ["PYTHONPATH"]) / "qr_plugin.py"
    module.write_text(module.read_text().replace("GAIN = 1.0", "GAIN = 1.01"))
    edited = bench(out, user_case)
    now = results(out)
    assert "quasi-static" in (out / "index.html").read_text()  # built again
    new_plug = now[now["solver"] == "quasi-static"]
    # measured: the plug-in's rows, all of them new (which points its search visits may
    # differ with measured times); reused: every fem row
    assert counts(edited.stdout) == (len(now), len(new_plug))
    assert not set(new_plug["key"]) & set(rows["key"])  # none of the old rows reported
    assert new_plug["max_abs_v_tip"].max() == pytest.approx(1.01 * plug["max_abs_v_tip"].max())
    fem_rows = now[now["solver"] == "fem"].set_index("key")
    old_fem = rows[rows["solver"] == "fem"].set_index("key")
    assert (fem_rows.loc[old_fem.index, "measured_at"] == old_fem["measured_at"]).all()

    # the settings change (one more target, a larger budget per run): the runs this adds
    # are measured, the ones it shares are not
    full = bench(out, user_case, "--targets", "1e-2,1e-3,3e-4", "--max-run-s", "0.2")
    wider = results(out)
    shared = wider[wider["key"].isin(set(now["key"]))].set_index("key")
    assert counts(full.stdout) == (len(wider), len(wider) - len(shared))
    assert len(wider) > len(now)
    assert (shared["measured_at"] == now.set_index("key").loc[shared.index, "measured_at"]).all()

    # the plug-in declares a searched option: a new code identity and a second option value
    module.write_text(module.read_text().replace("Hints(search_options={})",
                                                 'Hints(search_options={"scale": (1.0, 2.0)})'))
    bench(out, user_case)
    now = results(out)
    assert set(now[now["solver"] == "quasi-static"]["options"].fillna("")) == {"", "scale=2.0"}

    # the case's values change: everything, reference included, is new
    user_case.write_text(CASE.replace("theta_dot = 300.0", "theta_dot = 320.0"))
    moved = bench(out, user_case)
    final = results(out)
    assert counts(moved.stdout)[1] == len(final)
    assert not set(final["key"]) & set(now["key"])
    assert final["case_digest"].nunique() == 1
    assert final["case_digest"].iloc[0] not in set(rows["case_digest"])
    assert len(list((out / "cache").glob("reference_mine_*.npz"))) == 2

    # history keeps every bench's rows; compare reads two folders
    hist = pd.read_parquet(out / "history.parquet")
    assert set(hist["key"]) >= set(rows["key"]) | set(final["key"])
    other = tmp_path / "other"
    bench(other, user_case)
    cmp = qrbench("compare", str(out), str(other))
    assert cmp.returncode == 0, cmp.stderr
    # the search's path depends on measured times, so two benches may evaluate different points
    both = len(set(final["run"]) & set(results(other)["run"]))
    assert both > 0
    assert re.search(rf"{both} runs in both, compared by calibrated times .*: \d+ significant "
                     r"changes \(\d+ slower, \d+ faster", cmp.stdout), cmp.stdout
    assert "mine quasi-static" in cmp.stdout
    label = hist["bench_label"].iloc[-1]
    by_commit = qrbench("compare", label, str(other), "--history", str(out / "history.parquet"))
    assert by_commit.returncode == 0, by_commit.stderr
    bad = qrbench("compare", "nosuchcommit", str(other), "--history", str(out / "history.parquet"))
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1


def test_the_stored_rows_are_the_truth_not_an_edited_table(plugin_solver, user_case, tmp_path):
    """An edit to results.csv or search.csv (a row's error made small, a row deleted) does
    not reach the next bench's tables, its history or the report: they are rebuilt from the
    stored rows (an edited error once replaced the genuine history row)."""
    out = tmp_path / "out"
    bench(out, user_case)
    genuine = results(out)
    assert len(genuine) > 2
    edited = genuine.copy()
    edited.loc[0, "err_max_rel"] = 1e-9
    edited.drop(index=1).to_csv(out / "results.csv", index=False)
    search = pd.read_csv(out / "search.csv")
    search["cost_s"] = 1e-9
    search.to_csv(out / "search.csv", index=False)
    done = qrbench("bench", "--quick", "--solver", "quasi-static", "--out", str(out), "--case",
                   "S0")  # another pair: the first one's rows are carried  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    now = results(out)
    mine = now[now["case"] == "mine"].set_index("key")
    assert mine.index.tolist() == genuine["key"].tolist()
    assert (mine["err_max_rel"] == genuine.set_index("key")["err_max_rel"]).all()
    hist = pd.read_parquet(out / "history.parquet")
    assert not (hist["err_max_rel"] == 1e-9).any()
    assert not (pd.read_csv(out / "search.csv")["cost_s"] == 1e-9).any()
    assert "1e-09" not in (out / "index.html").read_text()


def _children(pid: int) -> set[int]:
    kids = set()
    for task in Path(f"/proc/{pid}/task").glob("*/children"):
        kids |= {int(k) for k in task.read_text().split()}
    return kids


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _bench_with_its_workers(user_case, tmp_path):
    """A bench started in its own session, once its two pool workers run: (proc, pids)."""
    proc = qrbench("bench", "--quick", "--case", str(user_case), "--solver", "quasi-static",
                   "--solver", "fem", "--out", str(tmp_path / "out"), "--workers", "2",
                   wait=False)  # fmt: skip
    deadline = time.time() + 300
    kids: set[int] = set()
    while time.time() < deadline and proc.poll() is None and len(kids) < 2:
        kids = _children(proc.pid)
        time.sleep(0.05)
    assert len(kids) >= 2, "the bench should have started its workers"
    return proc, kids


def _gone(pids: set[int]) -> bool:
    deadline = time.time() + 30
    while time.time() < deadline and any(_alive(k) for k in pids):
        time.sleep(0.1)
    return not any(_alive(k) for k in pids)


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="reads /proc")
def test_bench_workers_die_with_their_parent(plugin_solver, user_case, tmp_path):
    """kill -9 of a bench ends its pool workers too (they once went on measuring and
    writing rows without the folder's lock, then blocked forever)."""
    proc, kids = _bench_with_its_workers(user_case, tmp_path)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert _gone(kids)


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="reads /proc")
def test_ctrl_c_ends_a_bench_at_once_in_one_line_and_its_workers_with_it(plugin_solver,
                                                                         user_case, tmp_path):
    """Ctrl-C (SIGINT to the terminal's process group) of a bench: exit 130, one line, no
    worker's traceback (each printed one), and no worker left running its task."""
    proc, kids = _bench_with_its_workers(user_case, tmp_path)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "Traceback" not in err, err
    assert err.strip().splitlines()[-1] == "qrbench: interrupted"
    assert _gone(kids)


FORK_HOOK_CTRL_C = """
import os, signal
from qrbench.execution.workers import ctrl_c_noted, pool_of

# a Ctrl-C that lands in a fork's hook, as it did in logging's lock release
os.register_at_fork(after_in_parent=lambda: signal.raise_signal(signal.SIGINT))
with ctrl_c_noted():
    pool = pool_of(1, None)
    try:
        pool.submit(abs, -1)
        print("went on")
    except KeyboardInterrupt:
        print("interrupted")
    pool.shutdown(cancel_futures=True)
"""


def test_a_ctrl_c_that_lands_while_a_pool_forks_is_not_lost():
    """Once in a few Ctrl-Cs of a bench its KeyboardInterrupt was raised inside an at-fork
    hook, where Python prints it as ignored and drops it: the bench ran on to its end. Now
    it is noted there and raised after the submit that forked, with nothing printed."""
    done = subprocess.run([sys.executable, "-c", FORK_HOOK_CTRL_C], capture_output=True,
                          text=True, timeout=120)  # fmt: skip
    assert done.stdout.split() == ["interrupted"], done.stdout + done.stderr
    assert "Exception ignored" not in done.stderr, done.stderr


def test_the_command_loads_no_numerical_library_before_its_handling_starts():
    """A Ctrl-C while numpy, numba or scipy loaded (about a second at each start) ended the
    command in an import's traceback: importing qrbench.cli.main loads none of them, the
    command loads them inside its own handling (one line, exit 130)."""
    code = ("import sys, qrbench.cli.main; print(sorted(m for m in ('numpy', 'numba', 'scipy', "
            "'pandas') if m in sys.modules))")  # fmt: skip
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, check=True)  # fmt: skip
    assert done.stdout.strip() == "[]"


def test_a_link_to_the_folder_replaced_mid_bench_splits_nothing(plugin_solver, user_case,
                                                                tmp_path):
    """The bench's folder is resolved once: repointing the link it was given, once its
    first rows are stored, sends no row to the new target (20 rows once went to the old
    folder and 46 to the new one)."""
    first, second = tmp_path / "a", tmp_path / "b"
    first.mkdir()
    second.mkdir()
    link = tmp_path / "out"
    link.symlink_to(first)
    proc = qrbench("bench", "--quick", "--case", str(user_case), "--solver", "quasi-static",
                   "--solver", "fem", "--out", str(link), wait=False)  # fmt: skip
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None and not list(
            (first / "rows").glob("*.json")):  # fmt: skip
        time.sleep(0.02)
    assert proc.poll() is None, "the bench should still be running"
    link.unlink()
    link.symlink_to(second)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err[-2000:]
    assert not list(second.iterdir())
    rows = pd.read_csv(first / "results.csv")
    assert len(rows) == len(list((first / "rows").glob("*.json"))) > 1


def test_concurrent_benches_lose_and_repeat_nothing_and_a_killed_one_leaves_no_lock(
    plugin_solver, user_case, tmp_path
):
    out = tmp_path / "out"
    args = ("bench", "--quick", "--case", str(user_case), "--solver", "quasi-static",
            "--solver", "fem", "--out", str(out))  # fmt: skip
    a, b = qrbench(*args, wait=False), qrbench(*args, wait=False)
    outs = [p.communicate(timeout=600) for p in (a, b)]
    assert a.returncode == b.returncode == 0, [o[1][-1000:] for o in outs]
    rows = results(out)
    assert rows["key"].is_unique
    measured = [counts(o[0])[1] for o in outs]
    assert sum(measured) == len(rows)  # every row measured exactly once between the two
    assert any("waiting for another qrbench bench" in o[1] for o in outs)

    # a bench killed mid-run (workers included) leaves the folder usable at once
    user_case.write_text(CASE.replace("theta_dot = 300.0", "theta_dot = 310.0"))
    p = qrbench(*args, wait=False)
    deadline = time.time() + 300
    before = len(list((out / "rows").glob("*.json")))
    while len(list((out / "rows").glob("*.json"))) < before + 3 and time.time() < deadline:
        time.sleep(0.2)
    os.killpg(p.pid, signal.SIGKILL)
    p.wait()
    resumed = qrbench(*args, "--no-wait")
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    total, measured = counts(resumed.stdout)
    assert measured < total  # the rows finished before the kill were kept


def test_no_wait_refuses_a_busy_folder_in_one_line(tmp_path):
    from qrbench.records.store import BusyError, exclusive

    with exclusive(tmp_path):
        done = qrbench("bench", "--quick", "--case", "S0", "--solver", "galerkin", "--out",
                       str(tmp_path), "--no-wait")  # fmt: skip
        assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
        assert "another qrbench bench" in done.stderr
        with pytest.raises(BusyError):
            with exclusive(tmp_path, wait=False):
                pass


def test_the_matrix_is_consistent():
    full = {r.setting for r in matrix.fixed_runs()}
    quick = {r.setting for r in matrix.fixed_runs(quick=True)}
    assert quick and quick < full
    named = [r for runs in matrix.figures().values() for r in runs]
    named += [*matrix.spectra().values(), *matrix.paper_cpu(), *matrix.representative().values()]
    for run in named:
        assert run.setting in full, run.setting
    for run in matrix.fixed_runs():
        case = matrix.bench_case(run.case)
        d = case.sample_dt / run.dt
        assert abs(d - round(d)) < 1e-9, run.setting  # every step divides the sample interval
    assert [matrix.bench_case(c).sample_dt for c in ("S0", "S1", "L0")] == [5e-4, 5e-4, 2e-4]


def _blas_threads(_) -> list[int]:
    from threadpoolctl import threadpool_info

    return [pool["num_threads"] for pool in threadpool_info()]


def test_bench_workers_run_one_blas_thread_on_their_core():
    """A worker forked from a process whose BLAS has a thread per core, pinned to one core,
    keeps one BLAS thread (two on one core made a scipy-mol run 120 times dearer)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    from qrbench.execution import workers

    ctx = mp.get_context("fork")
    cores = ctx.Manager().Queue()
    cores.put(0)
    with ProcessPoolExecutor(1, mp_context=ctx, initializer=workers.pin,
                             initargs=(cores, None, os.getpid())) as pool:  # fmt: skip
        threads = pool.submit(_blas_threads, None).result()
    assert threads and all(n == 1 for n in threads)
