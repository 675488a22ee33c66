"""``qrbench bench --scheduler``: the bench's tasks on a Dask scheduler and two workers
started here on loopback write the rows a local bench writes, each with its calibration
ratio and worker; a worker killed mid-bench loses and duplicates no row; with one worker
emulating a machine twice as slow (QRBENCH_MACHINE_SLOWDOWN=2) the search chooses the
same runs and ranks the methods alike, the same runs' calibrated times agreeing within 20 %
while their raw CPU times differ about 2x."""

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
from conftest import loopback_cluster, seeded

from qrbench.matrix import Run, bench_case
from qrbench.timing import NOISE

BIN = Path(sys.executable).parent
# the paper's two grids on S0: their fixed runs (Tables 1 and 2) and their searches
BENCH = ["--quick", "--case", "S0", "--solver", "fdm-fixed", "--solver", "fdm-variable"]


def dask_cluster(tmp_path: Path, slowed: tuple[int, ...] = ()):
    """Two workers on loopback, those numbered in ``slowed`` emulating a machine twice as
    slow."""
    return loopback_cluster(tmp_path, 2, lambda i: {"QRBENCH_MACHINE_SLOWDOWN":
                                                    "2" if i in slowed else "1"})


def bench(out: Path, *extra: str, wait: bool = True):
    run = subprocess.Popen([sys.executable, "-m", "qrbench.cli", "bench", *BENCH, "--out",
                            str(out), *extra], stdout=subprocess.PIPE,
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
    return s.set_index(["case", "solver", "options", "target"]).sort_index()[["grid", "dt"]]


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
    """The fixed runs' keys are the local bench's; a search's path depends on measured
    costs, which differ between any two benches (local or not) in a close call, so of its
    rows nine in ten at least are shared; every shared row has the same status and
    errors."""
    paper = local["tags"].str.contains("paper")
    assert sorted(got.index[got["tags"].str.contains("paper")]) == sorted(local.index[paper])
    shared = got.index.intersection(local.index)
    assert len(shared) >= 0.9 * max(len(got), len(local)), (len(shared), len(got), len(local))
    assert (got.loc[shared, "status"] == local.loc[shared, "status"]).all()
    pd.testing.assert_series_equal(got.loc[shared, "err_max_rel"],
                                   local.loc[shared, "err_max_rel"], rtol=1e-12)  # fmt: skip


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


def test_a_worker_twice_as_slow_changes_no_choice_and_no_ratio(tmp_path, on_cluster):
    from distributed import Client

    from qrbench.identity import run_key
    from qrbench.references import reference
    from qrbench.runs import measure

    unslowed_out, unslowed = on_cluster
    out = seeded(tmp_path / "out", unslowed_out)
    with dask_cluster(tmp_path, slowed=(1,)) as (address, _):
        mixed = bench(out, "--scheduler", address)
        # the same runs timed on each worker
        case = bench_case("S0")
        ref = reference(case, out)
        runs = [Run("S0", "fem", "4,4", 1e-4), Run("S0", "galerkin", "4", 5e-5),
                Run("S0", "fdm-variable", "8,6", 2e-5)]  # fmt: skip
        with Client(address, timeout="30s") as client:
            by_worker = {}
            for addr, info in client.scheduler_info()["workers"].items():
                futures = [client.submit(measure, case, r, run_key(case, r),
                                         tmp_path / info["name"], ref, workers=[addr],
                                         pure=False) for r in runs]  # fmt: skip
                by_worker[info["name"]] = client.gather(futures)
    assert mixed["machine"].nunique() == 2  # the slowed worker's rows say so
    pd.testing.assert_frame_equal(chosen(out), chosen(unslowed_out))
    # the methods' ranking: every pair the unslowed bench tells apart (beyond timing.NOISE;
    # closer ones are a tie, either order) in the same order
    cost = {}
    for name, where in (("mixed", out), ("unslowed", unslowed_out)):
        s = pd.read_csv(where / "search.csv")
        cost[name] = s.groupby(["target", "solver"])["cost_s"].min()
    for (target, a), ca in cost["unslowed"].items():
        for (t, b), cb in cost["unslowed"].items():
            if t == target and ca * NOISE < cb:
                assert cost["mixed"][(t, a)] < cost["mixed"][(t, b)], (target, a, b)
    raw = [b["cpu_s_min"] / a["cpu_s_min"] for a, b in zip(by_worker["w0"], by_worker["w1"],
                                                            strict=True)]  # fmt: skip
    ratio = [b["cpu_ratio"] / a["cpu_ratio"] for a, b in zip(by_worker["w0"], by_worker["w1"],
                                                              strict=True)]  # fmt: skip
    lines = [f"{a['run']}: raw x{r:.2f}, calibrated x{q:.2f}"
             for a, r, q in zip(by_worker["w0"], raw, ratio, strict=True)]  # fmt: skip
    print("\n".join(lines))
    # each worker process's memory layout moves one run's speed by up to about 1.3x (see
    # timing.NOISE), which no calibration sees: over the runs the ratios agree within 20 %
    gmean = math.exp(sum(math.log(q) for q in ratio) / len(ratio))
    # and the VM's cores flip between two speeds (about 1.7x apart) from one moment to the
    # next, which raw times show and calibrated ones do not: raw about 2x over the runs
    graw = math.exp(sum(math.log(r) for r in raw) / len(raw))
    assert all(1 / 1.35 < q < 1.35 for q in ratio) and 1 / 1.2 < gmean < 1.2, lines
    assert 1.4 < graw < 2.9, lines
