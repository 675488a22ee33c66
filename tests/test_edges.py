"""The edges of the command line: files it must not clobber or write wrongly, inputs that
get one line and exit 2 instead of a traceback, damaged stored files named with their path,
and limits on runs that would take hours. Each case asserts the exit code, a single stderr
line without a traceback, and that no existing file changed."""

from __future__ import annotations

import io
import json
import os
import resource
import stat
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from conftest import as_at_a_terminal, package_copy

from qrbench import registry
from qrbench.cases import case_path, load_case
from qrbench.cli.main import main

RUN = ["run", "--case", "S0", "--solver", "fem", "--grid", "2,2", "--dt", "1e-4",
       "--revolutions", "1"]  # fmt: skip


def one_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


def test_a_read_only_file_is_refused_and_kept(tmp_path, capsys):
    ro = tmp_path / "ro.csv"
    ro.write_text("keep\n")
    ro.chmod(0o444)
    assert main([*RUN, "--out", str(ro)]) == 2
    assert "read-only" in one_line(capsys) and ro.read_text() == "keep\n"


def test_a_link_is_followed_and_stays_a_link(tmp_path, capsys):
    target = tmp_path / "target.csv"
    target.write_text("t,v_tip,x1\n0,0,0\n")  # a run's output from before
    link = tmp_path / "link.csv"
    link.symlink_to(target)
    assert main([*RUN, "--out", str(link)]) == 0
    assert link.is_symlink() and len(target.read_text().splitlines()) > 2


def test_a_device_is_written_in_place_not_replaced(tmp_path):
    was_link = os.path.islink("/dev/stdout")
    done = subprocess.run([sys.executable, "-m", "qrbench.cli.main", *RUN, "--out", "/dev/stdout"],
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("t,v_tip,x1") and "completed" in done.stdout
    assert os.path.islink("/dev/stdout") == was_link  # the device entry itself untouched


def test_outputs_take_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        assert main([*RUN, "--out", str(tmp_path / "a.csv")]) == 0
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(tmp_path / "a.csv").st_mode) == 0o644


@pytest.mark.parametrize("extra, fragment", [
    (["--out", "{d}/x.csv", "--spectrum", "{d}/x.csv"], "named for two outputs"),
    (["--out", ""], ".csv or .parquet"),
    (["--out", "{d}/x.txt"], ".csv or .parquet"),
    (["--out", "{d}/afolder.csv"], "afolder.csv: is a folder"),
    (["--out", "{d}/plain.csv/x.csv"], "cannot create files in"),
    (["--set", "units=in-lbf-s"], "--set units"),
])  # fmt: skip
def test_bad_outputs_are_refused_before_the_run(tmp_path, capsys, extra, fragment):
    (tmp_path / "afolder.csv").mkdir()
    (tmp_path / "plain.csv").write_text("keep\n")
    args = [a.replace("{d}", str(tmp_path)) for a in extra]
    assert main([*RUN, *args]) == 2
    err = one_line(capsys)
    assert fragment in err and ".tmp" not in err
    assert (tmp_path / "plain.csv").read_text() == "keep\n"
    assert not (tmp_path / "x.csv").exists()


@pytest.mark.parametrize("args, fragment", [
    (["run", "--case", "S0", "--solver", "fem", "--grid", "2,2", "--dt", "1e-300"], "steps"),
    (["run", "--case", "S0", "--solver", "galerkin", "--grid", "2", "--dt", "1e300"],
     "steps per crank revolution"),
    (["run", "--case", "S0", "--solver", "fem", "--grid", "2,2", "--dt", "1e-4",
      "--revolutions", "1e9"], "more than"),
    (["floquet", "--case", "S0", "--solver", "galerkin", "--grid", "2", "--param",
      "theta_dot=0", "--out", "{d}/f.csv"], "must be > 0"),
    (["floquet", "--case", "S0", "--solver", "galerkin", "--grid", "2", "--param",
      "theta_dot=nan:nan:1", "--out", "{d}/f.csv"], "finite"),
    (["floquet", "--case", "S0", "--solver", "galerkin", "--grid", "2", "--param",
      "theta_dot=100", "--steps", "1", "--out", "{d}/f.csv"], "must be >= 32"),
    (["sweep", "--case", "S0", "--solver", "galerkin", "--grid", "2", "--dt", "5e-5",
      "--param", "theta_dot=100", "--out", "{d}/s.parquet", "--scheduler", "notanaddress"],
     "cannot connect to 'notanaddress'"),
    (["run", "--case", "S0", "--solver", "galerkin", "--grid", "2", "--dt", "1e-7",
      "--revolutions", "3000", "--samples", "2000000000", "--out", "{d}/x.csv"],
     "GB (1884955593 samples"),
    (["run", "--case", "S0", "--solver", "fem", "--grid", "2,2", "--dt", "1e-5", "--frames",
      "1001", "--animate", "{d}/x.gif"], "at most 1000 frames"),
    (["plan", "--case", "S0", "--solver", "fdm-fixed", "--dt", "5e-6", "--max-grid", "3"],
     "below the smallest grid"),
    (["run", "--case", "S0", "--solver", "fem", "--grid", "2,2", "--dt", "1e-4",
      "--revolutions", "1e-9"], "shorter than one step"),
    *[(["run", "--case", "S0", "--solver", "fem", "--grid", "2,2", "--dt", "1e-4", "--set",
        f"{key}={value}"], f"{key}: {value} is outside 1e-50 .. 1e+50 in size")
      for key, value in (("EI", "1e+160"), ("rhoA", "1e-160"), ("EI", "1e+308"),
                         ("m_C", "1e+308"), ("rhoA", "1e+300"))],
    (["plan", "--case", "S0", "--solver", "fdm-variable", "--dt", "5e-6", "--max-grid",
      "100000"], "more than 100000"),
    (["bench", "--quick", "--solver", "scipy-mol", "--case", "S1", "--out", "{d}/b"],
     "nothing to run: the quick matrix has no search target and no fixed run for scipy-mol"),
])  # fmt: skip
def test_inputs_that_once_gave_tracebacks_get_one_line(tmp_path, capsys, args, fragment):
    assert main([a.replace("{d}", str(tmp_path)) for a in args]) == 2
    assert fragment in one_line(capsys)
    assert not list(tmp_path.iterdir())  # nothing written


def test_a_bench_folder_is_resolved_once_and_must_be_a_folder(tmp_path, capsys):
    """The bench resolves its folder at the start (a link replaced mid-bench once split
    the rows between two folders); a file, or a folder holding a table that no bench
    wrote, is refused in one line."""
    from qrbench.harness.runner import bench_folder

    target = tmp_path / "a"
    target.mkdir()
    link = tmp_path / "link"
    link.symlink_to(target)
    assert bench_folder(link) == target.resolve()
    (tmp_path / "plain").write_text("keep\n")
    assert main(["bench", "--quick", "--out", str(tmp_path / "plain")]) == 2
    assert "is a file; a bench writes a folder" in one_line(capsys)
    (target / "results.parquet").write_text("a sweep's\n")
    assert main(["bench", "--quick", "--out", str(link)]) == 2
    assert "was not written by a bench" in one_line(capsys)
    assert (tmp_path / "plain").read_text() == "keep\n"


@pytest.mark.parametrize("kind, fragment", [
    ("fifo", "not a regular file"), ("zero", "not a regular file"),
    ("huge", "bytes; a case file has at most 65536"),
])  # fmt: skip
def test_a_case_file_that_is_no_file_or_too_big_is_one_line_at_once(tmp_path, capsys, kind,
                                                                    fragment):
    """A FIFO named x.toml (once blocked forever), a link to /dev/zero (once read until
    memory ran out) and 2 million keys (once a minute to refuse) each end in one line."""
    case = tmp_path / "x.toml"
    if kind == "fifo":
        os.mkfifo(case)
    elif kind == "zero":
        case.symlink_to("/dev/zero")
    else:
        case.write_text("[mechanism]\n" + "".join(f"k{i} = {i}\n" for i in range(2_000_000)))
    assert main(["run", "--case", str(case), "--solver", "fem", "--grid", "2,2", "--dt",
                 "1e-4"]) == 2  # fmt: skip
    assert fragment in one_line(capsys)


@pytest.mark.parametrize("args, fragment", [
    (["floquet", "--case", "S0", "--solver", "galerkin", "--grid", "2", "--param",
      "theta_dot=100", "--steps", "2000000000", "--out", "{d}/f.csv"], "must be <= 1000000"),
    (["run", "--case", "S0", "--solver", "fdm-fixed", "--grid", "99999999999999999999", "--dt",
      "1e-6"], "must be <= 1000000 for any solver, got 99999999999999999999"),
    (["run", "--case", "S0", "--solver", "fdm-fixed", "--grid", "1000000000", "--dt", "1e-6",
      "--force"], "must be <= 1000000 for any solver, got 1000000000"),
    # one past the limit reads as such (it once said "must be <= 1e+06, got 1e+06")
    (["run", "--case", "S0", "--solver", "fdm-fixed", "--grid", "1000001", "--dt", "1e-6",
      "--force"], "must be <= 1000000 for any solver, got 1000001"),
])  # fmt: skip
def test_sizes_no_machine_holds_are_one_line(tmp_path, capsys, args, fragment):
    assert main([a.replace("{d}", str(tmp_path)) for a in args]) == 2
    assert fragment in one_line(capsys)
    assert not list(tmp_path.iterdir())


def test_a_response_beyond_the_small_deflection_range_is_flagged(capsys):
    """At the first resonance (theta_dot = 858 rad/s on S0) the tip reaches 16 % of L: the
    run completes, and says the linear model no longer describes the rod; over 50
    revolutions it passes L, and says the growth is the rod's, not the scheme's."""
    args = ["run", "--case", "S0", "--solver", "galerkin", "--grid", "2", "--dt", "2e-5",
            "--set", "theta_dot=858"]  # fmt: skip
    assert main([*args, "--json"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["beyond_model_range"] is True
    assert "16% of L, beyond the small-deflection model's range (10% of L)" in err
    assert main([*args, "--revolutions", "50"]) == 3
    assert "the growth is the rod's own response" in capsys.readouterr().err
    assert main(["run", "--case", "S0", "--solver", "galerkin", "--grid", "2", "--dt", "2e-5",
                 "--json"]) == 0  # fmt: skip
    out, err = capsys.readouterr()
    assert json.loads(out)["beyond_model_range"] is False and "beyond" not in err


@pytest.mark.parametrize("solver, grid", [("fem", "4,3"), ("galerkin", "4"),
                                          ("fdm-variable", "4,3")])
def test_a_divergence_at_the_first_step_reports_the_bound_it_passed(capsys, solver, grid):
    """A load past the model diverges at the first step: the peak is at least the bound
    it passed (L), beyond the model's range, never the 0 of a run that had no sample yet."""
    args = ["run", "--case", "S0", "--solver", solver, "--grid", grid, "--dt", "1e-4",
            "--revolutions", "1", "--set", "F=1e40"]  # fmt: skip
    assert main([*args, "--json"]) == 3
    report = json.loads(capsys.readouterr().out)
    assert report["steps"] == 1 and report["max_abs_v_tip"] >= 1.0  # S0's L = 1 m
    assert report["beyond_model_range"] is True
    assert main(args) == 3
    assert "diverged at t = 0.0001 s, 1 steps, max |v_tip| >= 1 m" in capsys.readouterr().out


def test_sample_times_past_the_end_are_named_as_such(S0):
    """t_eval beyond t_end is refused as outside the run (it was called "not a whole number
    of steps")."""
    from qrbench.solvers import base

    with pytest.raises(base.SolverError, match=r"must lie within \[0, t_end"):
        registry.get("fem")().solve(S0, "2,2", 1e-4, 0.01, t_eval=np.array([0.0, 0.02]))


ROW = {"run": "S0 fem 2,2 0.0001", "case": "S0", "solver": "fem", "grid": "2,2", "dt": 1e-4,
       "status": "completed", "cpu_s_min": 1e-3, "err_max_rel": 1e-2}


@pytest.mark.parametrize("drop", ["cpu_s_min", "status", "case"])
def test_a_table_that_is_no_results_table_is_one_line(tmp_path, capsys, drop):
    """compare and report name a results table without the columns every one has (they
    ended in KeyError), and compare says why nothing matched instead of 'ratio nan'."""
    bad = tmp_path / "bad.csv"
    pd.DataFrame([ROW]).drop(columns=drop).to_csv(bad, index=False)
    good = tmp_path / "good.csv"
    pd.DataFrame([ROW]).to_csv(good, index=False)
    assert main(["compare", str(good), str(bad)]) == 2
    assert f"not a results table (no column {drop!r})" in one_line(capsys)
    folder = tmp_path / "out"
    folder.mkdir()
    bad.rename(folder / "results.csv")
    assert main(["report", "--out", str(folder)]) == 2
    assert "not a results table" in one_line(capsys)
    other = tmp_path / "other.csv"
    pd.DataFrame([{**ROW, "case": "S1", "run": "S1 fem 2,2 0.0001"}]).to_csv(other, index=False)
    assert main(["compare", str(good), str(other)]) == 0
    assert "0 runs in both:" in (out := capsys.readouterr().out) and "holds cases S1" in out


def test_a_damaged_history_is_named_before_the_bench_works(tmp_path, capsys):
    """A damaged history.parquet stops a bench at its start (it was found only after the
    whole bench ran and had rewritten results.csv)."""
    (tmp_path / "rows").mkdir()
    (tmp_path / "history.parquet").write_bytes(b"PAR1 not really")
    (tmp_path / "results.csv").write_text("keep\n")
    assert main(["bench", "--quick", "--case", "S0", "--solver", "galerkin", "--out",
                 str(tmp_path)]) == 2  # fmt: skip
    assert "history.parquet: damaged" in one_line(capsys)
    assert not (tmp_path / "cache").exists() and (tmp_path / "results.csv").read_text() == "keep\n"


@pytest.mark.parametrize("solver, grid, dt", [("fem", "2,2", 5e-5), ("galerkin", "2", 5e-5)])
def test_the_same_problem_in_other_units_gives_the_same_answer(S1, solver, grid, dt):
    """EI, rhoA and the masses scaled by one factor are the same problem: the tip history
    is the same up to round-off at 1e-45 and 1e45 (fem gave 0 m at 1e160 and diverged at
    1e-160; such sizes are now refused)."""
    import qrbench

    tips = []
    for k in (1.0, 1e-45, 1e45):
        mech = S1.with_(EI=S1.EI * k, rhoA=S1.rhoA * k, m_BC=S1.m_BC * k, m_C=S1.m_C * k)
        tips.append(qrbench.run(mech, solver, grid, dt).v_tip)
    assert np.max(np.abs(tips[0])) > 1e-3
    for other in tips[1:]:
        assert np.max(np.abs(other - tips[0])) < 1e-9 * np.max(np.abs(tips[0]))


@pytest.mark.parametrize("solver, grid, dt", [("fem", "2,2", 5e-5), ("galerkin", "2", 5e-5)])
def test_the_same_problem_in_other_length_units_gives_the_same_answer(S1, solver, grid, dt):
    """A length unit of u metres: lengths / u, EI / u^3, rhoA u, F / u (mass and time
    kept), and the tip in u. fem's slope scaling was formed as 1 + (s - 1): at lengths of
    1e-13 it kept three digits of s and the tip was off by 1e-6 of its peak."""
    import qrbench

    base = S1.with_(F=100.0)
    tips = []
    for u in (1.0, 1e13, 1e-13):
        mech = base.with_(L=base.L / u, H=base.H / u, r=base.r / u, D=base.D / u,
                          EI=base.EI / u**3, rhoA=base.rhoA * u, F=base.F / u)  # fmt: skip
        tips.append(qrbench.run(mech, solver, grid, dt).v_tip * u)
    assert np.max(np.abs(tips[0])) > 1e-3
    for other in tips[1:]:
        assert np.max(np.abs(other - tips[0])) < 1e-9 * np.max(np.abs(tips[0]))


def test_plan_runs_its_eigensolves_on_one_blas_thread(monkeypatch, capsys):
    """plan's many small eigensolves run on one BLAS thread (a thread per core spun against
    the machine's other work: `plan --solver fdm-variable-4 --max-grid 40` took minutes)."""
    from threadpoolctl import threadpool_info

    from qrbench.solvers import planner

    seen = []
    real = planner.plan
    monkeypatch.setattr(planner, "plan", lambda *a, **k: seen.extend(
        p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas") or real(*a, **k))
    assert main(["plan", "--case", "S0", "--solver", "fdm-variable-4", "--dt", "5e-6",
                 "--max-grid", "7"]) == 0  # fmt: skip
    assert seen and set(seen) == {1}


def test_a_binary_case_file_is_one_line(tmp_path, capsys):
    case = tmp_path / "bin.toml"
    case.write_bytes(bytes(range(256)))
    assert main(["run", "--case", str(case), "--solver", "fem", "--grid", "2,2", "--dt",
                 "1e-4"]) == 2  # fmt: skip
    assert "not a text file" in one_line(capsys)


def test_a_spectrum_of_too_few_samples_is_skipped_and_the_run_reported(tmp_path, capsys):
    out, spec = tmp_path / "h.csv", tmp_path / "s.csv"
    rc = main(["run", "--case", "S0", "--solver", "fdm-fixed", "--grid", "38", "--dt", "5e-6",
               "--force", "--samples", "2", "--out", str(out), "--spectrum", str(spec)])
    assert rc == 3
    captured = capsys.readouterr()
    assert "diverged" in captured.out and "too few for a spectrum" in captured.err
    assert out.exists() and not spec.exists()


def test_damaged_stored_files_are_named_and_never_half_read(tmp_path, capsys):
    results = tmp_path / "results.csv"
    for text in ("", "garbage\x00\x01", "key,case\nabc,S0\ndef,S"):  # empty, binary, cut short
        results.write_text(text)
        assert main(["report", "--out", str(tmp_path)]) == 2
        err = one_line(capsys)
        assert str(results) in err and "damaged" in err
    pd.DataFrame([{"key": "a", **ROW}]).to_csv(results, index=False)  # a whole results table
    (tmp_path / "references.json").write_text("{not json")
    assert main(["report", "--out", str(tmp_path)]) == 2
    assert "references.json: damaged" in one_line(capsys)
    sweep = tmp_path / "s.parquet"
    pd.DataFrame({"key": ["x"], "status": ["completed"]}).to_parquet(sweep)
    sweep.write_bytes(sweep.read_bytes()[:40])
    assert main(["sweep", "--case", "S0", "--solver", "galerkin", "--grid", "2", "--dt",
                 "5e-5", "--param", "theta_dot=100", "--out", str(sweep)]) == 2  # fmt: skip
    assert "s.parquet: damaged" in one_line(capsys)


def test_a_damaged_cache_entry_is_made_again_and_said(tmp_path, capsys):
    from qrbench.records import store

    path = tmp_path / "cache" / "x.npz"
    store.save_npz(path, a=np.arange(3))
    path.write_bytes(path.read_bytes()[:20])
    assert store.load_npz(path) is None
    assert "damaged cache entry" in capsys.readouterr().err


def test_no_writable_numba_cache_falls_back_with_one_warning(monkeypatch, capsys):
    import numba

    from qrbench.solvers import jit

    monkeypatch.setattr(jit, "_writable", lambda folder: False)
    monkeypatch.setattr(numba.config, "CACHE_DIR", "")
    assert not jit.cache_usable()  # then nothing is cached, and numba raises nowhere
    monkeypatch.setitem(jit.JIT, "cache", False)
    jit.prepare_cache.__wrapped__()
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "warning" in err


def test_importing_the_library_changes_no_file_and_a_solver_refreshes_the_cache(tmp_path):
    """Importing solvers/jit.py hashed every source and deleted numba's cache files (an
    import's side effect). The cache is made current when a solver is made, before any of
    its compiled code loads: stale files outlive the imports and go with the first solver."""
    package_copy(tmp_path)
    caches = [tmp_path / "qrbench" / "solvers" / d / "__pycache__" for d in ("", "fd", "fem")]
    for cache in caches:
        cache.mkdir()
        (cache / "stale.nbi").write_text("a stale index")
    code = ("import pathlib, sys; from qrbench.solvers.fd.fixed import FixedGrid; "
            "from qrbench.solvers.fem.moving_node import MovingNodeFEM; "
            "caches = [pathlib.Path(p) for p in sys.argv[1:]]; "
            "print(all((c / 'stale.nbi').exists() for c in caches)); FixedGrid(); "
            "print(any((c / 'stale.nbi').exists() for c in caches))")
    done = subprocess.run([sys.executable, "-c", code, *map(str, caches)], cwd=tmp_path,
                          env={**os.environ, "PYTHONPATH": str(tmp_path)}, capture_output=True,
                          text=True, timeout=300)  # fmt: skip
    assert done.stdout.split() == ["True", "False"], done.stdout + done.stderr


def test_a_cache_outside_the_sources_goes_when_another_file_changes(tmp_path):
    """With NUMBA_CACHE_DIR set numba caches away from the sources, where the one stamp
    beside them did not look: after an edit of newmark.py's predictor, which galerkin's
    loop calls from another file, the loop still loaded its old machine code and gave the
    old tip (1.5e-4 m where the edited code gives 0.15 m over a revolution)."""
    package_copy(tmp_path)
    code = ("import qrbench; m = qrbench.load_case('S0'); "
            "s = qrbench.available_solvers()['galerkin']().solve(m, '2', 5e-5, m.period, "
            "samples=11); print(s.v_tip.tobytes().hex())")

    def tip(cache: str) -> str:
        env = {**os.environ, "PYTHONPATH": str(tmp_path), "NUMBA_CACHE_DIR": str(tmp_path / cache)}
        done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                              capture_output=True, text=True, timeout=300)  # fmt: skip
        assert done.returncode == 0, done.stderr[-2000:]
        return done.stdout

    before = tip("cache")
    newmark = tmp_path / "qrbench" / "solvers" / "newmark.py"
    text = newmark.read_text()
    assert "h1 = 0.5 * dt" in text
    newmark.write_text(text.replace("h1 = 0.5 * dt", "h1 = 0.75 * dt", 1))
    after = tip("cache")
    assert after != before
    assert after == tip("empty cache")


def test_a_solver_without_profiles_asked_for_snapshots(plugin_solver, S0):

    sol = registry.get(plugin_solver)().solve(S0, "1", 1e-4, S0.period, snapshots=5)
    assert sol.completed and sol.t_snap.size == 0


def test_the_case_file_is_untouched_by_a_run(tmp_path, capsys):
    before = case_path("S0").read_bytes()
    assert main([*RUN, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["status"] == "completed"
    assert case_path("S0").read_bytes() == before


def test_plan_json_is_valid_json_with_null_for_no_step_limit(capsys):
    assert main(["plan", "--case", "S0", "--solver", "fem", "--dt", "5e-5", "--grid", "3,3",
                 "--json"]) == 0  # fmt: skip
    rows = json.loads(capsys.readouterr().out)
    assert rows[0]["dt_max"] is None and rows[0]["stable"] is True


def test_an_injected_slowdown_counts_in_the_recorded_time(monkeypatch):
    """QRBENCH_SLOWDOWN=galerkin=3 does each of galerkin's timed solves three times and
    records their CPU time as one sample; another solver's factor does nothing here. Work
    is counted, not timed (what the slowdown reads in seconds is ``make timing-check``'s)."""
    from qrbench.harness.matrix import bench_case
    from qrbench.timing import protocol as timing

    case = bench_case("S0")
    solver = registry.solver_for("galerkin", ())
    monkeypatch.setattr(timing, "MIN_TOTAL_S", 0.0)
    solve, seen = solver.solve, []

    def counted(*args, **kwargs):
        sol = solve(*args, **kwargs)
        sol.cpu_s = 1e-3  # each solve reads one millisecond
        seen.append(1)
        return sol

    monkeypatch.setattr(solver, "solve", counted)
    for factors, k in (("1", 1), ("fem=5,galerkin=3", 3), ("fem=3", 1)):
        monkeypatch.setenv("QRBENCH_SLOWDOWN", factors)
        seen.clear()
        _, t = timing.timed_solves(solver, case.mech, (2,), 5e-5, case.t_end, case.sample_dt)
        # every sample is a batch of k-fold solves, each of 1 ms
        assert t.samples == pytest.approx([k * 1e-3] * len(t.samples)), factors
        assert len(seen) % k == 0 and len(seen) >= k * t.batch * len(t.samples), factors


def test_an_emulated_slower_machine_does_the_run_and_its_calibration_twice(monkeypatch):
    """QRBENCH_MACHINE_SLOWDOWN=2 emulates a machine twice as slow by doing every timed solve
    and every calibration loop twice: counted here; what that reads in calibrated seconds is
    ``make timing-check``'s emulation claim."""
    from qrbench.harness.matrix import bench_case
    from qrbench.timing import calibration
    from qrbench.timing import protocol as timing

    case = bench_case("S0")
    solver = registry.solver_for("fem", ())
    monkeypatch.setattr(timing, "MIN_TOTAL_S", 0.0)
    # the work done, counted: raw CPU times of two measurements depend on the minute they
    # ran in and on what else the machine runs
    calls = {"solve": 0, "loop": 0}
    solve, loop = solver.solve, calibration._stencil_loop

    def counted(what, fn):
        def call(*args, **kwargs):
            calls[what] += 1
            return fn(*args, **kwargs)
        return call

    monkeypatch.setattr(solver, "solve", counted("solve", solve))
    monkeypatch.setattr(calibration, "_stencil_loop", counted("loop", loop))
    timings, work = {}, {}
    for slowdown in ("1", "2"):
        monkeypatch.setenv("QRBENCH_MACHINE_SLOWDOWN", slowdown)
        before = dict(calls)
        _, t = timing.timed_solves(solver, case.mech, (3, 3), 1e-4, case.t_end, case.sample_dt)
        timings[slowdown] = t.columns()
        work[slowdown] = {k: calls[k] - before[k] for k in calls}
    a, b = timings["1"], timings["2"]
    # every solve and every timed calibration loop done twice (the loop's one untimed
    # warm-up call aside), the samples as many
    assert a["repeats"] == b["repeats"] and work["1"]["solve"] >= a["repeats"]
    assert work["2"]["solve"] == 2 * work["1"]["solve"], work
    assert work["2"]["loop"] - 1 == 2 * (work["1"]["loop"] - 1), work


def test_a_run_shorter_than_the_batch_is_timed_in_batches(monkeypatch):
    from qrbench.harness.matrix import bench_case
    from qrbench.timing import protocol as timing

    case = bench_case("S0")
    solver = registry.solver_for("galerkin", ())
    _, t = timing.timed_solves(solver, case.mech, (1,), 5e-4, case.t_end / 5, case.sample_dt)
    # sized on a solve before the samples: this machine's speed may flip by about 1.7x
    # between them (in CI a batch of 19 sized on 40 us then ran at 26 us a solve)
    assert t.batch > 1 and t.batch * float(np.median(t.samples)) >= 0.5 * timing.BATCH_S
    assert len(t.calibrations) == len(t.samples) >= timing.MIN_REPEATS


@pytest.mark.parametrize("args", [
    ["fdm-fixed", "--grid", "200", "--dt", "1e-7", "--revolutions", "400", "--force"],
    # a time loop in Python (scipy's integrator stepped by the peer)
    ["scipy-mol", "--grid", "12,8", "--dt", "1e-4", "--revolutions", "100", "--set",
     "method=DOP853", "--set", "rtol=1e-10"],
])  # fmt: skip
def test_ctrl_c_stops_a_long_run_within_two_seconds_with_its_output(tmp_path, args):
    """A run of a minute or more (fixed grid, 400 revolutions at a tiny step; scipy-mol,
    100 revolutions at a tight tolerance) gets SIGINT once its progress line says its loop
    is under way; it ends within 2 s of its own CPU time, exit 130, with a valid partial
    CSV."""
    import signal

    out = tmp_path / "part.csv"
    cmd = [sys.executable, "-m", "qrbench.cli.main", "run", "--case", "S0", "--solver", *args,
           "--out", str(out)]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=as_at_a_terminal)  # fmt: skip
    # wait for the run's own word that its loop is under way: its first progress line
    seen = []
    for line in proc.stderr:
        if line.startswith("run: "):
            break
        seen.append(line)
    assert line.startswith("run: ") and proc.poll() is None, seen
    done = int(line.split()[1].split("/")[0])
    # the run's own CPU time from the signal to its exit: a loaded machine stretches the
    # wall time of the same work (it was 11.6 s with four CPU-bound processes beside it)
    ticks = os.sysconf("SC_CLK_TCK")
    fields = open(f"/proc/{proc.pid}/stat").read().rsplit(")", 1)[1].split()
    at_signal = (int(fields[11]) + int(fields[12])) / ticks  # utime + stime so far
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    total = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    assert total - at_signal < 2.0
    assert proc.returncode == 130, stderr
    assert "interrupted" in stdout and "Traceback" not in stderr
    frame = pd.read_csv(out)
    assert list(frame.columns) == ["t", "v_tip", "x1"] and len(frame) >= 2
    # every sample up to where the progress line said the loop was, and none past the end
    dt = float(args[args.index("--dt") + 1])
    interval = frame["t"].iloc[1] - frame["t"].iloc[0]
    assert frame["t"].iloc[-1] >= done * dt - interval
    assert np.isfinite(frame.to_numpy()).all() and frame["t"].is_monotonic_increasing


def test_few_samples_of_a_long_run_take_no_memory():
    """The sample stride is a divisor of the step count found among its divisors: the list
    of candidate strides it once built took 8 GB for 2 samples of 6e7 steps."""
    code = (
        "import resource; resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))\n"
        "from qrbench.solvers.driver import even_steps\n"
        "print(even_steps(2_000_000_000, 2).tolist(), even_steps(1_999_999_973, 11)[:2].tolist())"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-300:]
    assert out.stdout.split() == ["[0,", "2000000000]", "[0,", "199999998]"]


def test_the_samples_asked_for_are_what_a_run_gives_within_a_quarter():
    """--samples 777 gave 378 samples (a stride up to four times the asked one was taken
    to keep the samples uniform); now the count is within a factor 1.25 of the request, the
    samples are uniform but for a shorter last interval, and end at the last step (where
    the stride is at least 4 steps: a whole stride of 1 to 3 steps cannot hit every count)."""
    from qrbench.solvers.driver import even_steps

    for n in range(1000, 20000, 397):
        for count in (2, 51, 777, 4001):
            steps = even_steps(n, count)
            gaps = np.diff(steps)
            assert steps[0] == 0 and steps[-1] == n
            assert (gaps[:-1] == gaps[0]).all() and 0 < gaps[-1] <= gaps[0]
            if n >= 4 * (count - 1):  # below, whole strides of 1 to 3 steps decide the count
                assert count / 1.25 - 1 <= steps.size <= 1.25 * count + 1, (n, count, steps.size)


def test_a_divergence_verdict_does_not_depend_on_the_samples_asked_for(S0):
    """Just above its step limit fdm-variable-4 diverges, at the same step whatever the
    samples (the interior nodes were checked only at sample steps: with 11 samples the run
    'completed' at 0.095 m, with 101 it diverged)."""

    solver = registry.get("fdm-variable-4")()
    dt = 1.01 * solver.stability(S0, (8, 8), 1e-6).dt_max
    runs = [solver.solve(S0, "8,8", dt, 5 * S0.period, samples=k) for k in (2, 11, 101)]
    assert {r.status for r in runs} == {"diverged"}
    assert len({r.t_diverged for r in runs}) == 1


def test_the_peak_is_taken_over_every_step_not_the_samples(S0):

    for name, grid, dt in (("fem", "3,3", 5e-5), ("galerkin", "2", 5e-5),
                           ("fdm-fixed", "36", 5e-6)):  # fmt: skip
        solver = registry.get(name)()
        dense = solver.solve(S0, grid, dt, 5 * S0.period, samples=4001)
        two = solver.solve(S0, grid, dt, 5 * S0.period, samples=2)
        assert two.t.size <= 3
        assert two.max_abs_v_tip == pytest.approx(dense.max_abs_v_tip, rel=1e-12)
        assert two.max_abs_v_tip >= np.max(np.abs(dense.v_tip))


@pytest.mark.parametrize("name, grid", [("fem", (3, 3)), ("galerkin", (2,)),
                                        ("scipy-mol", (3, 3))])  # fmt: skip
def test_one_divergence_rule_the_solvers_bound(S0, name, grid):
    """fem, galerkin and scipy-mol stop where the finite differences do: at |v(L)| beyond
    the solver's divergence bound (fem and galerkin once compared with L whatever the
    bound; scipy-mol's integrator stops at the event)."""

    solver = registry.get(name)()

    class Tight(type(solver)):
        def divergence_bound(self, mech):
            return 1e-5  # below the S0 response's 1.6e-4

    sol = Tight().solve(S0, grid, 5e-5, S0.period)
    assert sol.status == "diverged" and sol.t_diverged < 0.5 * S0.period


def test_galerkin_refuses_modes_its_tables_cannot_resolve(capsys, monkeypatch):
    """The limit on the number of modes is computed, not a constant: a table that the
    refinement cannot resolve within its knot budget, and modes that are no longer
    orthonormal (here made so on purpose past the fifth), are refused in one line naming
    the measured cause."""
    from qrbench.solvers import overhang
    from qrbench.solvers.galerkin import table as galerkin_table

    args = ["run", "--case", "S0", "--solver", "galerkin", "--grid", "8", "--dt", "5e-5"]
    monkeypatch.setattr(galerkin_table, "MAX_KNOTS", 90)  # one refinement (43 to 85 knots) allowed
    monkeypatch.setitem(galerkin_table.TABLE_TOL, "G", 1e-10)
    assert main(args) == 2
    assert "x1-table of G is resolved to" in one_line(capsys)
    monkeypatch.undo()
    modes = overhang.modes

    def skewed(*a, **k):  # mode 6 and up pick up a part of mode 1
        out = modes(*a, **k)
        out[1][5:] += 1e-6 * out[1][0]
        return out

    monkeypatch.setattr(galerkin_table, "modes", skewed)
    assert main(args) == 2
    assert "mode 6 departs from orthonormality" in one_line(capsys)




def test_a_solver_that_reports_no_steps_still_shows_it_is_under_way(plugin_solver, monkeypatch,
                                                                    capsys):
    """A long run of a solver that writes no step count into STOP[1] (Exudyn did not) gets
    a progress line saying none is known yet; the first line of such a run once divided by
    zero in the waiting thread, which aborted the interpreter while Exudyn's thread ran."""
    import threading

    import qr_plugin

    from qrbench.solvers import driver

    shown = threading.Event()

    class Log(io.StringIO):
        def write(self, text):
            if "steps" in text:
                shown.set()
            return super().write(text)

    log = Log()
    monkeypatch.setattr(driver, "PROGRESS_AFTER_S", 0.0)
    monkeypatch.setattr(sys, "stderr", log)
    plain = qr_plugin.QuasiStatic.integrate

    def integrate(self, *args):  # the timed run (not the warm-up) waits for its progress
        if args[3] > 2:
            assert shown.wait(60), "no progress line in 60 s"
        return plain(self, *args)

    monkeypatch.setattr(qr_plugin.QuasiStatic, "integrate", integrate)
    assert main(["run", "--case", "S0", "--solver", plugin_solver, "--grid", "1", "--dt",
                 "1e-4", "--revolutions", "1"]) == 0  # fmt: skip
    first = log.getvalue().splitlines()[0]
    assert first.startswith("run: 0/") and "none done yet" in first, first


def test_an_exudyn_run_shows_its_steps_and_stops_on_ctrl_c(tmp_path):
    """Exudyn's run reports the step it is at (a post-step function) and ends at the next
    step on Ctrl-C with what it computed, exit 130, instead of running to the end."""
    pytest.importorskip("exudyn")
    import signal

    code = ("import sys; import qrbench.solvers.driver as d; d.PROGRESS_AFTER_S = 0.0; "
            "from qrbench.cli.main import main; sys.exit(main(sys.argv[1:]))")  # fmt: skip
    run = subprocess.Popen(
        [sys.executable, "-c", code, "run", "--case", "L0", "--solver", "exudyn", "--grid",
         "16", "--dt", "2e-6", "--revolutions", "5", "--out", str(tmp_path / "x.csv"),
         "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=as_at_a_terminal)  # fmt: skip
    while True:  # the run's own progress lines, until one counts steps done
        line = run.stderr.readline()
        assert line, "the run ended without a progress line"
        done = line.split()[1].split("/")[0] if line.startswith("run:") else "0"
        if int(done) > 0:
            break
    run.send_signal(signal.SIGINT)
    out, err = run.communicate(timeout=120)
    assert run.returncode == 130, err
    result = json.loads(out)
    assert result["status"] == "interrupted" and 0 < result["steps"] < 174533
    assert "Traceback" not in err and "FATAL" not in err


def test_plan_without_a_step_gives_the_largest_stable_one_and_what_a_step_resolves(capsys):
    """plan --grid without --dt: an explicit grid's verdict just below its largest stable
    step; an implicit method's at the step that follows the three lowest modes to 2 %,
    with each mode's omega dt; and a fem grid of 2000,2000 answers (it once took more than
    10 minutes). Without --grid, --dt is asked for in one line."""
    from qrbench.solvers import planner
    from qrbench.solvers.fd.fixed import FixedGrid

    S0 = load_case("S0")
    assert main(["plan", "--case", "S0", "--solver", "fdm-fixed", "--grid", "36"]) == 0
    out = capsys.readouterr().out.splitlines()
    dt_max = planner.largest_dt(FixedGrid(), S0, (36,))
    assert f"dt = {dt_max:.4g} s (no --dt: just below the largest stable step)" in out[0]
    assert out[2].split()[:2] == ["36", "yes"]
    assert main(["plan", "--case", "S0", "--solver", "fem", "--grid", "14,14"]) == 0
    out = capsys.readouterr().out.splitlines()
    mode3 = next(line.split() for line in out if line.split()[:1] == ["3"])
    assert float(mode3[2]) == pytest.approx(planner.RESOLVED_OMEGA_DT, rel=1e-3)
    assert "not followed in time" in out[-1]
    assert main(["plan", "--case", "S0", "--solver", "fem", "--dt", "5e-5", "--grid",
                 "2000,2000"]) == 0  # fmt: skip
    assert capsys.readouterr().out.splitlines()[2].split()[:2] == ["2000,2000", "yes"]
    assert main(["plan", "--case", "S0", "--solver", "fem"]) == 2
    assert "give --dt" in one_line(capsys)


def test_a_magnification_past_what_can_be_drawn_is_one_line(tmp_path, capsys):
    """--magnify 1e300 ended in Agg's OverflowError after the run; past MAX_DRAWN rod
    lengths it is one line naming the largest magnification this run can draw, and no
    animation is written."""
    gif = tmp_path / "a.gif"
    args = ["run", "--case", "S0", "--solver", "galerkin", "--grid", "2", "--dt", "5e-5",
            "--revolutions", "0.2", "--frames", "4", "--animate", str(gif)]  # fmt: skip
    assert main([*args, "--magnify", "1e300"]) == 2
    err = one_line(capsys)
    assert "at most 10 L is drawn (--magnify <= " in err and not gif.exists()
    assert main([*args, "--magnify", "100"]) == 0 and gif.exists()


@pytest.mark.parametrize("args, fragment", [
    (["bench", "--quick", "--case", "S0", "--solver", "galerkin", "--out", ""], "an empty path"),
    (["report", "--out", " "], "an empty path"),
    (["floquet", "--case", "S0", "--solver", "galerkin", "--grid", "2", "--param",
      "theta_dot=100", "--out", "{d}/f.csv", "--chart", "{d}/x.jpg"], "expected a .png file"),
])  # fmt: skip
def test_an_empty_path_or_a_chart_of_another_format_is_one_line(tmp_path, capsys, monkeypatch,
                                                                args, fragment):
    monkeypatch.chdir(tmp_path)  # an empty --out once meant the current folder
    assert main([a.replace("{d}", str(tmp_path)) for a in args]) == 2
    assert fragment in one_line(capsys)
    assert not list(tmp_path.iterdir())


def test_a_case_file_with_a_byte_order_mark_is_read(tmp_path, capsys):
    from qrbench.cases import case_path

    case = tmp_path / "bom.toml"
    case.write_bytes(b"\xef\xbb\xbf" + case_path("S0").read_bytes())
    assert main(["run", "--case", str(case), "--solver", "galerkin", "--grid", "2", "--dt",
                 "5e-5", "--revolutions", "0.1"]) == 0  # fmt: skip


def test_a_compared_table_with_a_run_twice_is_one_line(tmp_path, capsys):
    from qrbench.checks.compare import CompareError
    from qrbench.checks.compare import main as compare_main

    row = {"run": "S0 fem 3,2 1e-4", "case": "S0", "solver": "fem", "grid": "3,2", "dt": 1e-4,
           "options": "", "status": "completed", "cpu_s_min": 1e-3, "err_max_rel": 1e-3}
    one = tmp_path / "one.csv"
    pd.DataFrame([row]).to_csv(one, index=False)
    twice = tmp_path / "twice.csv"
    pd.DataFrame([row, {**row, "cpu_s_min": 5e-3}]).to_csv(twice, index=False)
    assert compare_main(str(one), str(one), tmp_path / "h.parquet").startswith("  ")
    with pytest.raises(CompareError, match="1 runs appear in more than one row"):
        compare_main(str(one), str(twice), tmp_path / "h.parquet")


def test_plan_refuses_damping_the_solver_does_not_model_as_run_does(capsys):
    args = ["--case", "S0", "--solver", "fdm-variable-4", "--grid", "8,8", "--set", "eta=2e-5"]
    assert main(["plan", *args]) == 2
    assert "does not model structural damping eta" in one_line(capsys)
    assert main(["run", *args, "--dt", "1e-6"]) == 2
    assert "does not model structural damping eta" in one_line(capsys)


def test_plans_default_step_is_one_it_calls_stable(capsys):
    """fem 4,3 at time_order=4 with eta = 1e-3: the damped composition is stable only below
    about 5.3e-8 s or above 3e-3 s, and the step that follows the three lowest modes
    (6.75e-5 s) lies between: the default step is the largest stable one below it."""
    from qrbench import load_case, registry
    from qrbench.solvers import planner

    mech = load_case("S0").with_(eta=1e-3)
    solver = registry.get("fem")(time_order=4)
    dt, why = planner.default_step(solver, mech, (4, 3))
    assert solver.stability(mech, (4, 3), dt).stable and "which is not stable" in why
    assert not solver.stability(mech, (4, 3), 1.01 * dt).stable  # the largest, to 1 %
    assert main(["plan", "--case", "S0", "--solver", "fem", "--grid", "4,3", "--set",
                 "eta=1e-3", "--set", "time_order=4", "--json"]) == 0  # fmt: skip
    assert json.loads(capsys.readouterr().out)[0]["stable"] is True


def test_compare_heads_two_benches_of_one_commit_by_their_folders(tmp_path):
    from qrbench.checks.compare import main as compare_main

    row = {"run": "S0 fem 3,2 1e-4", "case": "S0", "solver": "fem", "grid": "3,2", "dt": 1e-4,
           "options": "", "status": "completed", "cpu_s_min": 1e-3, "err_max_rel": 1e-3,
           "commit": "71dd30fdd6aaaa", "dirty": True}
    for name in ("mine", "mine2"):
        (tmp_path / name).mkdir()
        pd.DataFrame([row]).to_csv(tmp_path / name / "results.csv", index=False)
    head = compare_main(str(tmp_path / "mine"), str(tmp_path / "mine2"),
                        tmp_path / "h.parquet").splitlines()[1]
    assert f"[{tmp_path / 'mine'}]" in head and f"[{tmp_path / 'mine2'}]" in head, head
    assert "71dd30fdd6" not in head


@pytest.mark.parametrize(("variable", "value"), [
    ("QRBENCH_MACHINE_SLOWDOWN", "x"), ("QRBENCH_MACHINE_SLOWDOWN", "0"),
    ("QRBENCH_SLOWDOWN", "fem=0"), ("QRBENCH_RUN_LIMIT_S", "-1"),
])  # fmt: skip
def test_a_malformed_setting_is_one_line_before_any_work(monkeypatch, tmp_path, capsys,
                                                        variable, value):
    """Each environment variable of the docs' table (reference/contract.md): one line and
    exit 2 before the bench makes its folder (QRBENCH_MACHINE_SLOWDOWN=0 was read as 1, and
    "x" raised in every worker)."""
    monkeypatch.setenv(variable, value)
    out = tmp_path / "out"
    assert main(["bench", "--quick", "--case", "S0", "--solver", "galerkin", "--out",
                 str(out)]) == 2  # fmt: skip
    assert variable in one_line(capsys) and not out.exists()
