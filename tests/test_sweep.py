"""Sweeps on dask.distributed: a LocalCluster sweep killed part-way and resumed, every point
exactly once; the same sweep against a separately started scheduler and worker."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import as_at_a_terminal, loopback_cluster

from qrbench.cases import case_path, load_case
from qrbench.execution import cluster
from qrbench.records import identity
from qrbench.studies import sweep

ARGS = ["--case", "S0", "--solver", "fem", "--grid", "8,6", "--dt", "2e-6",
        "--param", "theta_dot=60:170:10"]  # fmt: skip
POINTS = 12


def qrbench(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "qrbench.cli.main", *args],
                            start_new_session=True, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=as_at_a_terminal,
                            **kw)  # fmt: skip


def test_param_parsing():
    assert sweep.parse_param("theta_dot=20:400:2")[1].size == 191
    assert len(sweep.grid_points(["theta_dot=1:3:1", "r=0.001:0.002:0.001"])) == 6
    for bad in ("speed=1:2:1", "theta_dot=5:1:1", "theta_dot=1:2:0", "theta_dot"):
        with pytest.raises(sweep.SweepError):
            sweep.parse_param(bad)


def test_failed_point_is_a_row_with_its_reason():
    row = sweep.run_point("S0", load_case("S0"), "fem", "3,3", 5e-5, 1.0,
                          {"r": 0.7})  # r >= H: invalid case
    assert row["status"] == "failed" and "r: must be < H" in row["reason"]


def test_a_points_load_peaks_are_its_last_revolutions_and_a_method_without_says_so():
    """A sweep reports each point's largest loads over its last revolution, sampled at
    LOAD_SAMPLES_PER_REV: they match the same run's loads at every step of that revolution
    to within that sampling, not the first revolution's (the start-up transient's joint
    force is another). fdm-fixed reports none: "not reported", and no peak."""
    from qrbench.registry import solver_for
    from qrbench.solvers.loads import peaks

    mech, dt = load_case("S1"), 5e-5
    row = sweep.run_point("S1", mech, "fem", "6,4", dt, 2.0, {"theta_dot": 100.0})
    assert row["status"] == "completed" and row["loads"] == "reported"
    T = mech.period
    dense = solver_for("fem", ()).solve(mech, "6,4", dt, 2 * T, samples=2, loads=np.arange(
        round(T / dt), round(2 * T / dt) + 1) * dt).loads  # fmt: skip
    for name, value in peaks(dense).items():
        if name != "x_M_max":
            assert 0.99 * value <= row[f"{name}_last_rev"] <= value, name
    first = solver_for("fem", ()).solve(mech, "6,4", dt, T, samples=401, loads=True).loads
    assert abs(peaks(first)["max_abs_R_J"] / row["max_abs_R_J_last_rev"] - 1.0) > 0.05
    fixed = sweep.run_point("S1", mech, "fdm-fixed", "24", 2e-6, 1.0, {"theta_dot": 100.0})
    assert fixed["loads"] == "not reported" and "max_abs_M_J_last_rev" not in fixed


def test_a_sweeps_safe_band_holds_every_limit_and_no_unreported_load():
    """``sweep --safe-below``: the band is where every limit holds at a completed point; a
    point without loads is safe by no load limit, and one that diverged by none."""
    from qrbench.reports.studies import sweep_safe_zones

    frame = pd.DataFrame({"theta_dot": [10.0, 20.0, 30.0, 40.0, 50.0, 60.0],
                          "status": ["completed"] * 4 + ["diverged", "completed"],
                          "max_abs_v_tip_last_rev": [1e-3, 2e-3, 3e-3, 1e-3, 1e-3, 1e-3],
                          "max_abs_M_max_last_rev": [1.0, 2.0, 9.0, 1.0, 1.0, np.nan],
                          "max_abs_R_J_last_rev": [5.0, 5.0, 5.0, 50.0, 5.0, np.nan]})
    assert sweep_safe_zones(frame, "theta_dot", {"v_tip": 2.5e-3}) == "10-20, 40, 60"
    assert sweep_safe_zones(frame, "theta_dot", {"v_tip": 2.5e-3, "M": 5.0}) == "10-20, 40"
    assert sweep_safe_zones(frame, "theta_dot", {"M": 5.0, "R_J": 10.0}) == "10-20"
    assert sweep_safe_zones(frame.drop(columns="max_abs_R_J_last_rev"), "theta_dot",
                            {"R_J": 10.0}) == "none"  # fmt: skip


def test_point_keys_are_exact_and_the_cap_counts_every_axis():
    """Points 1e-13 apart are distinct points (keys once rounded to 12 decimals merged 861
    points into 738 on resume); the cap on points is on the study, not per axis."""
    pts = sweep.grid_points(["eta=0:4e-12:1e-13", "theta_dot=100:300:10"])
    assert len(pts) == 41 * 21 == len({identity.point_key(p) for p in pts})
    assert identity.point_key({"eta": 1e-13}) != identity.point_key({"eta": 2e-13})
    with pytest.raises(sweep.SweepError, match="100 x 1001 x 1001 = 100200100 points"):
        sweep.grid_points(["r=0.001:0.1:0.001", "eta=0:1e-4:1e-7", "theta_dot=1:1001:1"])


def test_a_sweep_uses_the_case_file_as_it_was_when_it_started(tmp_path, monkeypatch):
    """The case file is read once: its values travel with the tasks, so editing the file
    during a sweep changes no point (a sweep once read it at every point and mixed two
    rods under one case digest)."""
    case = tmp_path / "rod.toml"
    text = case_path("S0").read_text()
    case.write_text(text)
    asked = {}
    monkeypatch.setattr(sweep, "run_study",
                        lambda out, task, points, study, *rest: asked.update(task=task,
                                                                             points=points))
    sweep.run_sweep(tmp_path / "s.csv", str(case), "galerkin", "2", 5e-5, 1.0,
                    ["theta_dot=100:110:10"])  # fmt: skip
    case.write_text(text.replace("E = 0.7e11", "E = 1.4e11"))  # edited meanwhile
    rows = asked["task"](asked["points"])
    fresh = sweep.run_point("S0", load_case("S0"), "galerkin", "2", 5e-5, 1.0,
                            asked["points"][0])  # fmt: skip
    assert rows[0]["max_abs_v_tip_last_rev"] == fresh["max_abs_v_tip_last_rev"]
    assert rows[0]["case_digest"] == rows[1]["case_digest"]


def killed_then_resumed(command: str, args: list[str], out: Path, read):
    """Run ``qrbench command``, SIGKILL it once 2 rows are in ``out``, run it again to the
    end: (the rows at the kill, the rows at the end), every point once, all completed."""
    # the reader's first call imports its engine (pyarrow: about a second), long enough for
    # every point to finish before the rows are first counted: made beforehand
    warm = out.with_name("warm" + out.suffix)
    frame = pd.DataFrame({"key": ["k"]})
    if warm.suffix == ".parquet":
        frame.to_parquet(warm)
    else:
        frame.to_csv(warm, index=False)
    read(warm)
    proc = qrbench(command, *args, "--out", str(out))
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if out.exists() and len(read(out)) >= 2:
            break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    first = read(out)
    assert 1 <= len(first) < POINTS, "the study should have been stopped part-way"
    done = qrbench(command, *args, "--out", str(out))
    _, err = done.communicate(timeout=300)
    assert done.returncode == 0, err
    frame = read(out)
    assert len(frame) == POINTS and frame["key"].is_unique
    assert set(frame["status"]) == {"completed"}
    return first, frame


def test_killed_sweep_resumes_without_recomputing(tmp_path):
    first, frame = killed_then_resumed("sweep", ARGS, tmp_path / "sweep.parquet",
                                       pd.read_parquet)  # fmt: skip
    kept = frame.set_index("key").loc[first["key"], "cpu_s"].to_numpy()
    assert (kept == first["cpu_s"].to_numpy()).all()  # finished points were not rerun
    for col in ("theta_dot", "max_abs_v_tip_last_rev", "rms_v_tip_last_rev", "f1_hz", "a1"):
        assert frame[col].notna().all(), col


def test_sweep_on_a_separately_started_cluster(tmp_path):
    with loopback_cluster(tmp_path, workers=1) as (address, _):
        out = tmp_path / "remote.parquet"
        args = ["--case", "S0", "--solver", "galerkin", "--grid", "2", "--dt", "5e-5",
                "--param", "theta_dot=80:120:10", "--revolutions", "2"]  # fmt: skip
        run = qrbench("sweep", *args, "--out", str(out), "--scheduler", address)
        _, err = run.communicate(timeout=300)
        assert run.returncode == 0, err
        frame = pd.read_parquet(out)
        assert len(frame) == 5 and set(frame["status"]) == {"completed"}


def test_a_sweep_on_a_cluster_without_workers_ends_with_its_points_failed(tmp_path):
    """A cluster with no worker (all lost, or none started) fails the points left after
    QRBENCH_NO_WORKER_S seconds, each with the reason (it waited forever at 'workers: 0')."""
    with loopback_cluster(tmp_path, workers=0) as (address, _):
        out = tmp_path / "none.parquet"
        run = qrbench("sweep", *SMALL, "--out", str(out), "--scheduler", address,
                      env={**os.environ, "QRBENCH_NO_WORKER_S": "2"})  # fmt: skip
        stdout, err = run.communicate(timeout=120)
        assert run.returncode == 0, err
        frame = pd.read_parquet(out)
        assert len(frame) == 3 and set(frame["status"]) == {"failed"}
        assert frame["reason"].str.contains("no Dask worker for 2 s").all()
        assert "3 of 3 points (3 failed or diverged)" in stdout


SMALL = ["--case", "S0", "--solver", "galerkin", "--grid", "2", "--dt", "5e-5",
         "--param", "theta_dot=80:120:20", "--revolutions", "1"]  # fmt: skip


def _set(args, flag, value):
    out = list(args)
    out[out.index(flag) + 1] = value
    return out


@pytest.fixture(scope="module")
def small_sweep(tmp_path_factory):
    """A finished sweep of SMALL, which each study below tries to resume."""
    from qrbench.cli.main import main

    out = tmp_path_factory.mktemp("small") / "s.parquet"
    assert main(["sweep", *SMALL, "--out", str(out)]) == 0
    return out


@pytest.mark.parametrize("flag, value, field", [
    ("--case", "S1", "case_digest"), ("--solver", "fem", "solver"), ("--grid", "3", "grid"),
    ("--dt", "1e-4", "dt"), ("--revolutions", "2", "revolutions"),
    ("--param", "r=0.005:0.006:0.001", "swept"),
])  # fmt: skip
def test_resuming_another_study_is_refused(small_sweep, tmp_path, capsys, flag, value, field):
    from qrbench.cli.main import main

    out = tmp_path / "s.parquet"
    out.write_bytes(small_sweep.read_bytes())
    before = out.read_bytes()
    capsys.readouterr()
    changed = _set(SMALL, flag, value)
    if flag == "--solver":
        changed = _set(changed, "--grid", "3,3")
    assert main(["sweep", *changed, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "holds another study" in err and field in err, err
    assert out.read_bytes() == before  # the file is untouched
    if field == "dt":
        assert main(["sweep", *changed, "--out", str(out), "--restart"]) == 0
        frame = pd.read_parquet(out)
        assert len(frame) == 3 and set(frame["dt"]) == {1e-4}


def test_two_concurrent_sweeps_on_one_file_lose_no_row(tmp_path):
    out = tmp_path / "both.parquet"
    first = qrbench("sweep", *ARGS, "--out", str(out))
    time.sleep(0.5)
    second = qrbench("sweep", *ARGS, "--out", str(out))
    results = [p.communicate(timeout=300) for p in (first, second)]
    assert first.returncode == 0 and second.returncode == 0, results
    frame = pd.read_parquet(out)
    assert len(frame) == POINTS and frame["key"].is_unique
    assert any("waiting for another qrbench study" in err for _, err in results)


def test_a_sweep_waits_for_a_bench_of_its_folder_and_keeps_off_its_tables(tmp_path, capsys):
    """A sweep into a folder a bench is writing waits for the bench (the folder's lock,
    shared among sweeps), and never takes the name of a bench table there (a sweep writing
    B/results.parquet during a bench of B once lost its rows to the bench)."""
    from qrbench.cli.main import main
    from qrbench.records.store import exclusive

    (tmp_path / "rows").mkdir()  # a bench folder
    assert main(["sweep", *SMALL, "--out", str(tmp_path / "results.parquet")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is a table of the bench in" in err, err
    out = tmp_path / "s.parquet"
    with exclusive(tmp_path):  # as a bench of this folder holds it
        proc = qrbench("sweep", *SMALL, "--out", str(out))
        line = proc.stderr.readline()
        while line and "waiting for another qrbench" not in line:
            line = proc.stderr.readline()
        assert "waiting for another qrbench bench or study" in line
        assert not out.exists()
    _, rest = proc.communicate(timeout=300)
    assert proc.returncode == 0, rest
    assert len(pd.read_parquet(out)) == 3


def test_the_sweep_cluster_refuses_a_client_without_its_credentials():
    """The LocalCluster a sweep starts speaks TLS with credentials of its own: another local
    process cannot run code on its workers, over plain TCP or TLS (it once could)."""
    from dask.distributed import Client

    client = cluster.client_for(None, workers=1)
    try:
        address = client.scheduler.address
        assert address.startswith("tls://") and client.submit(sum, [1, 2]).result() == 3
        for intruder in (address.replace("tls://", "tcp://"), address):
            with pytest.raises(Exception):  # noqa: B017 - refused, whichever way it says so
                Client(intruder, timeout="3s").run(os.getpid)
    finally:
        cluster.close_quietly(client)


def _fails_the_first_time(marker: str, points: list[dict]) -> list[dict]:
    rows = []
    for p in points:
        seen = f"{marker}{p['theta_dot']}"
        first = not os.path.exists(seen)
        open(seen, "a").close()
        rows.append({"key": identity.point_key(p), **p, "status": "failed" if first else
                     "completed", "reason": "a lost worker" if first else ""})  # fmt: skip
    return rows


def test_failed_points_are_run_again_on_resume(tmp_path):
    """A resumed study runs its failed points again (only --restart used to); what
    completed is kept."""
    import functools

    out = tmp_path / "s.csv"
    points = sweep.grid_points(["theta_dot=100:120:10"])
    task = functools.partial(_fails_the_first_time, str(tmp_path / "marker"))
    first = sweep.run_study(out, task, points, {}, workers=1)
    assert set(first["status"]) == {"failed"}
    again = sweep.run_study(out, task, points, {}, workers=1)
    assert len(again) == 3 and set(again["status"]) == {"completed"}
    assert set(sweep.read_rows(out)["status"]) == {"completed"}


class _Garbage:
    """A TCP server that answers every connection with bytes no Dask peer sends."""

    def __new__(cls, address, _handler):
        import socketserver

        class Handler(socketserver.BaseRequestHandler):
            def handle(self):
                self.request.sendall(bytes(range(256)) * 64)

        return socketserver.ThreadingTCPServer(address, Handler)


@pytest.mark.parametrize("kind", ["http", "garbage"])
def test_a_scheduler_address_that_is_no_dask_scheduler_is_one_line(tmp_path, kind):
    """--scheduler at an HTTP server's port, or one that answers garbage, ends in one line
    within the connect timeout (the first hung for minutes, the client's handshake having
    no limit; the second asked for 3 EiB)."""
    import http.server
    import threading

    make = http.server.ThreadingHTTPServer if kind == "http" else _Garbage
    server = make(("127.0.0.1", 0), http.server.BaseHTTPRequestHandler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        address = f"tcp://127.0.0.1:{server.server_address[1]}"
        done = subprocess.run([sys.executable, "-m", "qrbench.cli.main", "sweep", *SMALL, "--out",
                               str(tmp_path / "s.parquet"), "--scheduler", address],
                              capture_output=True, text=True, timeout=120)  # fmt: skip
    finally:
        server.shutdown()
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert f"cannot connect to {address!r} within 5s" in done.stderr or (
        kind == "garbage" and "not as a Dask scheduler" in done.stderr)
    assert not (tmp_path / "s.parquet").exists()


def test_a_local_cluster_that_cannot_start_is_one_line(tmp_path, capsys, monkeypatch):
    """Workers killed while the LocalCluster starts ended the sweep in a traceback
    ('RuntimeError: Nanny failed to start'); it is one line, nothing written."""
    import dask.distributed

    from qrbench.cli.main import main

    def dies(*args, **kwargs):
        raise RuntimeError("Nanny failed to start.")

    monkeypatch.setattr(dask.distributed, "LocalCluster", dies)
    assert main(["sweep", *SMALL, "--out", str(tmp_path / "s.parquet")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "could not start a local Dask cluster" in err, err
    assert not (tmp_path / "s.parquet").exists()


def test_ctrl_c_of_a_sweep_is_one_line_with_its_rows_kept(tmp_path):
    """Ctrl-C (SIGINT to the terminal's process group) once rows are written: exit 130 and
    one line, no worker's traceback or warning (each worker printed a KeyboardInterrupt
    traceback), and the finished points stay in the file."""
    out = tmp_path / "s.parquet"
    proc = qrbench("sweep", *ARGS, "--out", str(out))
    line = proc.stderr.readline()
    while line and "points," not in line:
        line = proc.stderr.readline()
    assert "points," in line, "the sweep should report its progress"
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err.strip().splitlines() == ["qrbench: interrupted"], err
    assert 1 <= len(pd.read_parquet(out)) < POINTS


def test_a_worker_builds_its_tables_once(tmp_path):
    """One solver instance per worker: the galerkin tables (about 0.3 s) are built by the
    first point a worker runs, not by every point; setup and compile seconds are rows."""
    from qrbench.cli.main import main

    out = tmp_path / "once.parquet"
    args = _set(_set(SMALL, "--param", "theta_dot=60:200:10"), "--revolutions", "0.5")
    assert main(["sweep", *args, "--out", str(out), "--workers", "2"]) == 0
    frame = pd.read_parquet(out)
    assert len(frame) == 15 and frame["setup_s"].notna().all()
    assert (frame["setup_s"] > 0.05).sum() <= 2  # at most once per worker
    assert "compile_s" in frame


FLOQUET = ["--case", "S0", "--solver", "fem", "--grid", "2,2", "--steps", "40000",
           "--param", "theta_dot=60:170:10"]  # fmt: skip


def test_killed_floquet_study_resumes_every_point_once(tmp_path):
    first, frame = killed_then_resumed("floquet", FLOQUET, tmp_path / "floquet.csv",
                                       pd.read_csv)  # fmt: skip
    kept = frame.set_index("key").loc[first["key"], "spectral_radius"].to_numpy()
    assert (kept == first["spectral_radius"].to_numpy()).all()


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_the_same_study_resumes_from_either_table_and_names_its_peak(tmp_path, capsys, suffix):
    """A rerun of the same sweep reuses its rows: a CSV gives back revolutions 2.0 as the
    integer 2, and the rerun was refused as another study. The summary names the peak and
    says when it lies at the edge of the swept range."""
    from qrbench.cli.main import main

    out = tmp_path / f"s{suffix}"
    args = [*_set(SMALL, "--revolutions", "2"), "--out", str(out)]
    assert main(["sweep", *args]) == 0
    first = capsys.readouterr().out
    assert "peak: max |v_tip| over the last revolution" in first
    frame = sweep.read_rows(out)
    top = frame.loc[frame["max_abs_v_tip_last_rev"].idxmax()]
    assert f"at theta_dot = {top['theta_dot']:.6g}" in first
    before = out.read_bytes()
    assert main(["sweep", *args]) == 0
    assert "3 of 3 points" in capsys.readouterr().out and out.read_bytes() == before


def test_distributeds_early_cancel_error_is_dropped_and_nothing_else():
    """Ctrl-C before distributed's sync() has a future makes its cancel callback read the
    unassigned ``future`` (seen in CI: the NameError's traceback above 'qrbench:
    interrupted'); the client's filter drops exactly that record."""
    import logging

    from qrbench.execution.cluster import early_cancel

    def sync():  # the shape of distributed.utils.sync: cancel before the future exists
        future: object

        def cancel():
            return future  # noqa: F821 - unassigned, as in distributed

        return cancel

    def record(exc):
        return logging.LogRecord("tornado.application", logging.ERROR, __file__, 1,
                                 "Exception in callback", None, (type(exc), exc, None))  # fmt: skip

    try:
        sync()()
    except NameError as exc:
        early = exc
    assert not early_cancel(record(early))
    assert early_cancel(record(NameError("name 'other' is not defined")))
    assert early_cancel(record(RuntimeError("'future' went wrong")))
    assert early_cancel(logging.LogRecord("x", logging.ERROR, __file__, 1, "plain", None, None))


def test_points_beyond_the_models_range_are_flagged_and_said(tmp_path):
    """A slider load of 1e5 N deflects S0's rod by about 29 % of L, one of 1e3 N by 0.3 %:
    the row says which passed the small-deflection range, and the sweep warns of them."""
    out = tmp_path / "s.csv"
    done = subprocess.run([sys.executable, "-m", "qrbench.cli.main", "sweep", "--case", "S0",
                           "--solver", "galerkin", "--grid", "2", "--dt", "5e-5", "--param",
                           "F=1000:100000:99000", "--revolutions", "1", "--out", str(out),
                           "--workers", "1"], capture_output=True, text=True,
                          timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    rows = pd.read_csv(out).set_index("F")
    assert rows["beyond_model_range"].tolist() == [False, True]
    assert rows.loc[1e5, "max_abs_v_tip"] > 0.1 * load_case("S0").L > rows.loc[1e3,
                                                                                "max_abs_v_tip"]
    said = [line for line in done.stderr.splitlines() if "beyond the small-deflection" in line]
    assert len(said) == 1 and "1 of 2 points" in said[0] and "F = 100000" in said[0], said


def test_the_sweep_chart_draws_every_completed_point_and_crosses_the_others():
    """``qrbench sweep --chart``: a sweep wrote a table only. The chart draws both peaks of
    every completed point against the swept field, a red cross at each diverged or failed
    one, and over the crank speed the case's operating speed and omega_1."""
    from qrbench.cases import load_case
    from qrbench.reports.charts import sweep_figure
    from qrbench.solvers.overhang import first_frequency

    mech = load_case("S0")
    speeds = np.arange(50.0, 1001.0, 50.0)
    status = np.where(speeds == 500.0, "diverged", "completed")
    frame = pd.DataFrame({"theta_dot": speeds, "status": status, "units": "SI",
                          "max_abs_v_tip": speeds * 1e-5, "max_abs_v_tip_last_rev": speeds * 9e-6,
                          "loads": np.where(speeds == 900.0, "not reported", "reported"),
                          "max_abs_M_max_last_rev": speeds * 2.0,
                          "max_abs_R_J_last_rev": speeds * 3.0})  # fmt: skip
    fig = sweep_figure(frame, "S0", "m", mech)
    ax, moment, force = fig.axes
    lines = {line.get_label(): line for line in ax.get_lines()}
    for name in ("max |v_tip|, whole run", "max |v_tip|, last revolution"):
        assert list(lines[name].get_xdata()) == [s for s in speeds if s != 500.0]
    assert list(lines["diverged or failed"].get_xdata()) == [500.0]
    assert lines["operating speed, 100 rad/s"].get_xdata()[0] == mech.theta_dot
    assert lines[f"omega_1, {first_frequency(mech):.4g} rad/s"].get_xdata()[0] == \
        first_frequency(mech)
    assert force.get_xlabel() == "theta_dot [rad/s]"
    assert moment.get_ylabel() == "max |M| along the rod [N m]"
    assert force.get_ylabel() == "max |R_J| at the joint [N]"
    loaded = [s for s in speeds if s not in (500.0, 900.0)]
    for panel, factor in ((moment, 2.0), (force, 3.0)):
        (line,) = [ln for ln in panel.get_lines() if "last revolution" in ln.get_label()]
        assert list(line.get_xdata()) == loaded
        assert list(line.get_ydata()) == [factor * s for s in loaded]
    from qrbench.solvers.section import Section

    figure = sweep_figure(frame, "S0", "m", mech, Section(Z=2e-5))
    figure.canvas.draw()  # a secondary axis takes its limits when drawn
    with_stress = figure.axes[1]
    (stress,) = with_stress.child_axes  # the moment panel's right-hand axis
    assert stress.get_ylabel() == "max |sigma| = M / Z [Pa]"
    assert np.allclose(stress.get_ylim(), np.array(with_stress.get_ylim()) / 2e-5)
    assert not moment.child_axes  # no section: moments only
    two = frame.assign(r=np.where(speeds < 500.0, 0.01, 0.02))  # over two fields: the map only
    assert len(sweep_figure(two, "S0", "m", mech).axes) == 2  # the map and its colour bar


def test_sweep_prints_its_peak_loads_and_the_safe_band_and_refuses_a_bad_limit(tmp_path, capsys):
    """``qrbench sweep --safe-below M=..`` prints the peak loads and the band the file's rows
    give; a limit on no known quantity, or a band over two fields, is one line and exit 2."""
    from qrbench.cli.main import main
    from qrbench.reports.studies import sweep_safe_zones

    out = tmp_path / "s.csv"
    args = ["sweep", "--case", "S0", "--solver", "fem", "--grid", "4,3", "--dt", "5e-5",
            "--revolutions", "1", "--param", "theta_dot=60:140:40", "--out", str(out),
            "--workers", "1"]  # fmt: skip
    assert main([*args, "--safe-below", "M=40", "--safe-below", "v_tip=1"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    frame = pd.read_csv(out)
    top = frame.loc[frame["max_abs_M_max_last_rev"].idxmax()]
    assert lines[-2].startswith(f"peak loads over the last revolution: max |M| "
                                f"{top['max_abs_M_max_last_rev']:.4g} N m at theta_dot = "
                                f"{top['theta_dot']:g}")  # fmt: skip
    band = sweep_safe_zones(frame, "theta_dot", {"M": 40.0, "v_tip": 1.0})
    assert band not in ("none", "60-140")  # the limit falls inside the range
    assert lines[-1] == ("safe (completed, last revolution's M <= 40 N m, v_tip <= 1 m) at "
                         f"theta_dot [rad/s]: {band}")  # fmt: skip
    assert main([*args, "--safe-below", "tau=1"]) == 2
    assert "expected NAME=LIMIT with NAME one of v_tip, M, R_J, sigma, got 'tau=1'" in \
        capsys.readouterr().err
    assert main([*args, "--param", "r=0.005:0.006:0.001", "--safe-below", "M=1"]) == 2
    assert "needs a sweep over one field; this one varies 2" in capsys.readouterr().err
