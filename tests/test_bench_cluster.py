"""``qrbench bench --scheduler``: the bench's tasks on a Dask scheduler and two workers
started here on loopback write the rows a local bench writes, each with its calibration
ratio and worker; a worker killed mid-bench loses and duplicates no row; with one worker
emulating a machine twice as slow (QRBENCH_MACHINE_SLOWDOWN=2) the search chooses the
same runs and writes the same rows."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from conftest import loopback_cluster, package_copy, seeded

# the paper's two grids on S0: their fixed runs (Tables 1 and 2) and their searches
BENCH = ["--quick", "--case", "S0", "--solver", "fdm-fixed", "--solver", "fdm-variable"]


def dask_cluster(tmp_path: Path, slowed: tuple[int, ...] = ()):
    """Two workers on loopback, those numbered in ``slowed`` emulating a machine twice as
    slow."""
    return loopback_cluster(tmp_path, 2, lambda i: {"QRBENCH_MACHINE_SLOWDOWN":
                                                    "2" if i in slowed else "1"})


def bench(out: Path, *extra: str, wait: bool = True):
    run = subprocess.Popen([sys.executable, "-m", "qrbench.cli.main", "bench", *BENCH, "--out",
                            str(out), "--no-report", *extra], stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)  # fmt: skip
    if not wait:
        return run
    _, err = run.communicate(timeout=600)
    assert run.returncode == 0, err
    return rows(out)


def rows(out: Path) -> pd.DataFrame:
    return pd.read_csv(out / "results.csv").set_index("key").sort_index()


def chosen(out: Path) -> pd.DataFrame:
    s = pd.read_csv(out / "search.csv")
    return s.set_index(["case", "solver", "options", "metric", "target"]).sort_index()[["grid",
                                                                                         "dt"]]


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    """The local bench: its folder (whose reference the others reuse) and rows."""
    out = tmp_path_factory.mktemp("local") / "out"
    return out, bench(out)


@pytest.fixture(scope="module")
def on_cluster(tmp_path_factory, local):
    tmp = tmp_path_factory.mktemp("cluster")
    with dask_cluster(tmp) as (address, _):
        return tmp / "out", bench(seeded(tmp / "out", local[0]), "--scheduler", address)


def same_rows(got: pd.DataFrame, local: pd.DataFrame) -> None:
    """The same row keys as the local bench's (the search evaluates runs by their errors and
    step counts, never by measured times: ``qrbench.harness.search``), with the same statuses and
    errors (to 1e-6 relative, far below any difference the search tells apart)."""
    assert sorted(got.index) == sorted(local.index)
    assert (got["status"] == local.loc[got.index, "status"]).all()
    pd.testing.assert_series_equal(got["err_max_rel"], local.loc[got.index, "err_max_rel"],
                                   rtol=1e-6)  # fmt: skip


def test_a_bench_on_a_cluster_writes_the_rows_a_local_bench_writes(local, on_cluster):
    _, remote = on_cluster
    local = local[1]
    same_rows(remote, local)
    timed = remote[remote["status"] != "failed"]
    assert timed["cpu_ratio"].map(math.isfinite).all() and (timed["cal_s_min"] > 0).all()
    assert timed["worker"].str.startswith("tcp://127.0.0.1:").all()
    assert timed["worker"].nunique() == 2  # both workers took tasks
    assert local["worker"].str.contains(" pid ").all()


def test_a_worker_killed_mid_bench_loses_and_duplicates_no_row(tmp_path, local):
    local_out, local = local
    out = seeded(tmp_path / "out", local_out)
    with dask_cluster(tmp_path) as (address, workers):
        run = bench(out, "--scheduler", address, wait=False)
        deadline = time.monotonic() + 300
        while len(list((out / "rows").glob("*.json"))) < 3:  # the bench's own progress
            assert run.poll() is None and time.monotonic() < deadline, run.stderr.read()
            time.sleep(0.05)
        os.killpg(workers[0].pid, signal.SIGKILL)
        _, err = run.communicate(timeout=600)
        assert run.returncode == 0, err
    got = rows(out)
    assert got.index.is_unique
    same_rows(got, local)
    manifest = json.loads((out / "manifest.json").read_text())
    assert not [s for s in manifest["search"] if "lost" in str(s.get("reason", ""))]
    stored = {p.stem for p in (out / "rows").glob("*.json")}
    assert stored == set(got.index)  # the killed worker's finished rows are all there


def test_a_worker_twice_as_slow_changes_no_choice(tmp_path, on_cluster):
    """The search chooses its runs by errors and step counts, never by a worker's speed, so a
    worker emulating a slower machine changes no choice; its rows say it was slowed. (How
    its calibrated times compare is a timing claim: ``make timing-check``'s emulation.)"""
    unslowed_out, unslowed = on_cluster
    out = seeded(tmp_path / "out", unslowed_out)
    with dask_cluster(tmp_path, slowed=(1,)) as (address, _):
        mixed = bench(out, "--scheduler", address)
    slow = mixed["machine"].str.endswith("slowed x2")  # the slowed worker's rows say so
    assert slow.any() and not slow.all()
    assert (mixed.loc[slow, "worker"] != mixed.loc[~slow, "worker"].iloc[0]).all()
    pd.testing.assert_frame_equal(chosen(out), chosen(unslowed_out))
    same_rows(mixed, unslowed)


def test_a_scheduler_without_workers_is_said_and_then_one_line(tmp_path):
    """A bench sent to a scheduler with no workers once waited silently for ever: it says it
    waits, and after QRBENCH_NO_WORKER_S one line ends it, nothing measured."""
    with loopback_cluster(tmp_path, 0) as (address, _):
        done = subprocess.run([sys.executable, "-m", "qrbench.cli.main", "bench", *BENCH, "--out",
                               str(tmp_path / "out"), "--no-report", "--scheduler", address],
                              capture_output=True, text=True, timeout=300,
                              env={**os.environ, "QRBENCH_NO_WORKER_S": "3"})  # fmt: skip
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert "has no Dask worker yet; waiting up to 3 s" in lines[0], lines
    assert lines[-1].startswith("qrbench: error: --scheduler: no Dask worker joined"), lines
    assert len(lines) == 2 and not list((tmp_path / "out").glob("rows/*.json"))


def test_a_worker_running_other_code_is_refused_in_one_line(tmp_path):
    """A long-lived worker started from another checkout (here: a copy whose timing protocol
    takes four repeats, not three) would write rows of its code under keys of its own: the
    bench refuses it before any work, naming the worker and what differs."""
    import re

    other = package_copy(tmp_path / "other")
    timing = other / "qrbench" / "timing" / "protocol.py"
    text, count = re.subn(r"^MIN_REPEATS, MAX_REPEATS, MIN_TOTAL_S = 3,",
                          "MIN_REPEATS, MAX_REPEATS, MIN_TOTAL_S = 4,", timing.read_text(),
                          flags=re.M)  # fmt: skip
    assert count == 1
    timing.write_text(text)
    with loopback_cluster(tmp_path, 1, lambda i: {"PYTHONPATH": str(other)}) as (address, _):
        done = subprocess.run([sys.executable, "-m", "qrbench.cli.main", "bench", *BENCH, "--out",
                               str(tmp_path / "out"), "--no-report", "--scheduler", address],
                              capture_output=True, text=True, timeout=300)  # fmt: skip
    assert done.returncode == 2, done.stderr
    last = done.stderr.strip().splitlines()[-1]
    assert "runs other qrbench code than this client (protocol differs)" in last, last
    assert not list((tmp_path / "out").glob("rows/*.json"))


def test_a_scheduler_killed_mid_bench_ends_it_in_one_line(tmp_path):
    """Dask's client logged a 35-line "distributed.client - ERROR" traceback before the
    bench's own line when the scheduler died: only the bench's line remains, after its
    progress."""
    import psutil

    with loopback_cluster(tmp_path, 1) as (address, _):
        port = address.rsplit(":", 1)[1]
        scheduler = next(p for p in psutil.process_iter(["cmdline"])
                         if "scheduler" in (p.info["cmdline"] or []) and port in
                         (p.info["cmdline"] or []))  # fmt: skip
        out = tmp_path / "out"
        run = bench(out, "--scheduler", address, wait=False)
        while not list((out / "rows").glob("*.json")):  # the bench's own progress
            assert run.poll() is None, run.communicate()[1]
            time.sleep(0.05)
        scheduler.kill()
        _, err = run.communicate(timeout=300)
    assert run.returncode != 0, err
    assert "Traceback" not in err and "distributed.client - ERROR" not in err, err
    lines = [line for line in err.strip().splitlines() if not line.startswith("bench ")]
    assert len(lines) == 1 and lines[0].startswith("qrbench: "), err
