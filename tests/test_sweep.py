"""Sweeps on dask.distributed: a LocalCluster sweep killed part-way and resumed, every point
exactly once; the same sweep against a separately started scheduler and worker."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from qrbench import sweep

BIN = Path(sys.executable).parent
ARGS = ["--case", "S0", "--solver", "fem", "--grid", "8,6", "--dt", "2e-6",
        "--param", "theta_dot=60:170:10"]  # fmt: skip
POINTS = 12


def qrbench(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "qrbench.cli", *args],
                            start_new_session=True, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)  # fmt: skip


def test_param_parsing():
    assert sweep.parse_param("theta_dot=20:400:2")[1].size == 191
    assert len(sweep.grid_points(["theta_dot=1:3:1", "r=0.001:0.002:0.001"])) == 6
    for bad in ("speed=1:2:1", "theta_dot=5:1:1", "theta_dot=1:2:0", "theta_dot"):
        with pytest.raises(sweep.SweepError):
            sweep.parse_param(bad)


def test_failed_point_is_a_row_with_its_reason():
    row = sweep.run_point("S0", "fem", "3,3", 5e-5, 1.0, {"r": 0.7})  # r >= H: invalid case
    assert row["status"] == "failed" and "r: must be < H" in row["reason"]


def test_killed_sweep_resumes_without_recomputing(tmp_path):
    out = tmp_path / "sweep.parquet"
    proc = qrbench("sweep", *ARGS, "--out", str(out))
    deadline = time.time() + 120
    rows = 0
    while time.time() < deadline and proc.poll() is None:
        if out.exists():
            rows = len(pd.read_parquet(out))
            if rows >= 2:
                break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    first = pd.read_parquet(out)
    assert 1 <= len(first) < POINTS, "the sweep should have been stopped part-way"
    done = qrbench("sweep", *ARGS, "--out", str(out))
    _, err = done.communicate(timeout=300)
    assert done.returncode == 0, err
    frame = pd.read_parquet(out)
    assert len(frame) == POINTS and frame["key"].is_unique
    assert set(frame["status"]) == {"completed"}
    kept = frame.set_index("key").loc[first["key"], "cpu_s"].to_numpy()
    assert (kept == first["cpu_s"].to_numpy()).all()  # finished points were not rerun
    for col in ("theta_dot", "max_abs_v_tip_last_rev", "rms_v_tip_last_rev", "f1_hz", "a1"):
        assert frame[col].notna().all(), col


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_sweep_on_a_separately_started_cluster(tmp_path):
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = [subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port",
                               str(port), "--no-dashboard"], start_new_session=True,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]  # fmt: skip
    try:
        time.sleep(2.0)
        procs.append(subprocess.Popen([str(BIN / "dask"), "worker", address, "--nworkers", "1",
                                       "--nthreads", "1", "--no-dashboard"],
                                      start_new_session=True, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL))  # fmt: skip
        out = tmp_path / "remote.parquet"
        args = ["--case", "S0", "--solver", "galerkin", "--grid", "2", "--dt", "5e-5",
                "--param", "theta_dot=80:120:10", "--revolutions", "2"]  # fmt: skip
        run = qrbench("sweep", *args, "--out", str(out), "--scheduler", address)
        _, err = run.communicate(timeout=300)
        assert run.returncode == 0, err
        frame = pd.read_parquet(out)
        assert len(frame) == 5 and set(frame["status"]) == {"completed"}
    finally:
        for p in procs[::-1]:
            os.killpg(p.pid, signal.SIGTERM)
            p.wait(timeout=30)
