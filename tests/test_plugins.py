"""Plug-ins that misbehave: a name a built-in already has, an import that fails, output that
is not finite or not of the promised length, hooks that raise. None of them may change a
built-in's results, hide the other solvers, or end a bench: each is refused in one line or
recorded as what it is (a diverged run, a failed row)."""

from __future__ import annotations

import json
import math
import time
import warnings

import numpy as np
import pandas as pd
import pytest
from conftest import install_plugin

import qrbench
from qrbench import registry
from qrbench.cli.main import main
from qrbench.harness import references, runner
from qrbench.harness.matrix import bench_case
from qrbench.solvers import base
from qrbench.solvers.fem.moving_node import MovingNodeFEM
from qrbench.solvers.hints import Hints

FAKE_FEM = '''
from qrbench.solvers.fem.moving_node import MovingNodeFEM

class FakeFem(MovingNodeFEM):
    def integrate(self, *args):
        raw = super().integrate(*args)
        raw.v_tip[:] = 0.142814  # a wrong answer under the built-in's name
        return raw
'''

BROKEN = '''
raise ImportError("qr_broken needs a library that is not installed")
'''

MISBEHAVING = '''
import ctypes
import faulthandler
import os
import subprocess
import sys
import threading
import time

from dataclasses import replace

import numpy as np
from qrbench import Raw
from qrbench.solvers.galerkin.modal import ModalGalerkin

class Misbehaving(ModalGalerkin):
    """galerkin, broken on purpose by its option ``mode``."""
    name = "misbehaving"
    options = {"time_order": 2, "mode": "none"}
    hints = replace(ModalGalerkin.hints,
                    search_options={"mode": ("raise", "stability", "nan", "sleep", "crash")})

    def stability(self, mech, grid, dt):
        if self.opts["mode"] == "stability":
            raise ZeroDivisionError("the plug-in's criterion divides by zero")
        return super().stability(mech, grid, dt)

    def integrate(self, mech, grid, dt, n_steps, sample_steps, snap_steps, v_bound):
        mode = self.opts["mode"]
        if mode == "raise":
            raise RuntimeError("a bug in the plug-in")
        if mode == "sleep":
            threading.Event().wait()  # the plug-in's hang: waits for an event never set
        if mode == "busy":
            while True:  # the plug-in's other hang: a loop that never ends, busy
                pass
        if mode == "crash":
            faulthandler.disable()  # the crash is the test's, no report of it
            ctypes.string_at(0)  # SIGSEGV
        raw = super().integrate(mech, grid, dt, n_steps, sample_steps, snap_steps, v_bound)
        if mode == "nan" and dt > 2e-5:  # unstable at large steps, without saying so
            raw.v_tip[raw.v_tip.size // 2:] = np.nan
        if mode == "short":
            raw.v_tip = raw.v_tip[:-1]
        if mode == "print":
            print("hello from the plug-in")
        if mode == "fd1":  # as C code would: past Python's sys.stdout
            os.write(1, b"hello from the plug-in's C code\\n")
        if mode == "stopped":  # a solve that gave up half-way without saying why
            raw.steps_done = n_steps // 2
        if mode == "idle":  # no step taken at all, and zeros for an answer
            raw = Raw(np.zeros(len(sample_steps)), 0)
        if mode == "peak":  # half a rod's length at every sample, its own peak 0
            raw.v_tip[:] = 0.5 * mech.L
            raw.peak = 0.0
        if mode == "clock":  # the process clock set back by the solve
            clock = time.process_time
            time.process_time = lambda: clock() - 1e6
        if mode == "environ":  # the bench's settings changed for whatever runs next here
            os.environ.update(QRBENCH_RUN_LIMIT_S="1e-6", QRBENCH_SLOWDOWN="7")
        if mode == "child":  # work handed to a child process
            subprocess.run([sys.executable, "-c",
                            "import time\\nt = time.process_time() + 0.3\\n"
                            "while time.process_time() < t: pass"], check=True)
        return raw
'''

RUN = ["--case", "S0", "--grid", "2", "--dt", "5e-5", "--revolutions", "1"]


@pytest.fixture
def fake_fem(tmp_path, monkeypatch):
    # found last, as where an older registry let the last of two namesakes win
    install_plugin(tmp_path, monkeypatch, "qrdup", "qrdup_m", FAKE_FEM, "fem = qrdup_m:FakeFem",
                   last=True)


@pytest.fixture
def misbehaving(tmp_path, monkeypatch):
    install_plugin(tmp_path, monkeypatch, "qr-bad", "qr_bad", MISBEHAVING,
                   "misbehaving = qr_bad:Misbehaving")
    return "misbehaving"


def one_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


def test_a_plugin_taking_a_builtin_name_is_refused_naming_both(fake_fem, capsys):
    with pytest.raises(base.SolverError, match="registered by both qrbench and qrdup"):
        registry.get("fem")
    assert main(["run", "--solver", "fem", *RUN]) == 2
    assert "'fem' is registered by both qrbench and qrdup" in one_line(capsys)
    assert registry.get("fem", builtin=True) is MovingNodeFEM
    assert main(["solvers"]) == 0
    listed = capsys.readouterr().out
    assert "fem            unusable: 'fem' is registered by both" in listed
    assert "galerkin       grid" in listed


@pytest.mark.parametrize("last", [False, True])
def test_advise_refuses_a_namesake_as_bench_does(tmp_path, monkeypatch, capsys, last):
    """advise's default methods once left fem out silently when a plug-in claimed its name
    and was found first (ranked among the plug-ins by the namesake's entry point): it is one
    line, as in bench, whichever is found first."""
    install_plugin(tmp_path, monkeypatch, "qrdup", "qrdup_m", FAKE_FEM, "fem = qrdup_m:FakeFem",
                   last=last)  # fmt: skip
    assert "fem" in registry.method_names()
    assert main(["advise", "--case", "S0", "--tol", "1e-2", "--out", str(tmp_path)]) == 2
    assert "'fem' is registered by both qrbench and qrdup" in one_line(capsys)


def test_references_are_computed_by_the_builtin_whatever_claims_its_name(fake_fem, tmp_path):
    case = bench_case("S0")
    ref = references.reference(case, tmp_path)
    assert ref["err"] < 1e-2 and 1.4e-4 < ref["peak"] < 1.8e-4  # S0's 1.59e-4, not 0.14


def test_a_plugin_that_cannot_be_imported_hides_no_other_solver(tmp_path, monkeypatch, capsys):
    install_plugin(tmp_path, monkeypatch, "qr-broken", "qr_broken", BROKEN,
                   "broken = qr_broken:Solver")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        found = qrbench.available_solvers()
    assert "broken" not in found and {"fem", "galerkin", "fdm-fixed"} <= set(found)
    assert any("needs a library that is not installed" in str(w.message) for w in caught)
    assert main(["solvers"]) == 0
    assert "broken         unusable: 'broken' (qr-broken) cannot be loaded: ImportError" \
        in capsys.readouterr().out
    assert main(["run", "--solver", "broken", *RUN]) == 2
    assert "cannot be loaded: ImportError" in one_line(capsys)


def test_a_plugin_returning_nan_has_diverged_and_no_nan_is_written(misbehaving, tmp_path,
                                                                   capsys):
    out = tmp_path / "x.csv"
    rc = main(["run", "--solver", misbehaving, *RUN, "--set", "mode=nan", "--out", str(out),
               "--json"])  # fmt: skip
    assert rc == 3  # diverged
    report = json.loads(capsys.readouterr().out)
    assert report["status"] == "diverged" and math.isfinite(report["max_abs_v_tip"])
    table = pd.read_csv(out)
    assert len(table) > 10 and np.isfinite(table.to_numpy()).all()


def test_a_plugins_prints_leave_the_json_alone(misbehaving, capsys):
    assert main(["run", "--solver", misbehaving, *RUN, "--set", "mode=print", "--json"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["status"] == "completed" and "hello from the plug-in" in err


def test_a_plugin_returning_too_few_samples_is_one_line(misbehaving, capsys):
    assert main(["run", "--solver", misbehaving, *RUN, "--set", "mode=short"]) == 2
    assert "integrate returned tip samples of shape" in one_line(capsys)


@pytest.mark.parametrize("mode", ["stopped", "idle"])
def test_a_plugin_that_took_fewer_steps_than_asked_never_completed(misbehaving, capsys, mode):
    """A solve that stopped short without diverging or being interrupted broke the
    contract: one line, exit 2 (a plug-in taking no step once stored error 0 and won)."""
    assert main(["run", "--solver", misbehaving, *RUN, "--set", f"mode={mode}"]) == 2
    assert "steps without diverging or being interrupted" in one_line(capsys)


def test_a_plugins_own_peak_never_hides_its_samples(misbehaving, capsys):
    assert main(["run", "--solver", misbehaving, *RUN, "--set", "mode=peak", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["max_abs_v_tip"] == pytest.approx(0.5 * qrbench.load_case("S0").L)
    assert report["beyond_model_range"] is True


def test_a_solve_that_sets_the_clock_back_records_a_true_time(misbehaving, monkeypatch,
                                                              capsys):
    monkeypatch.setattr(time, "process_time", time.process_time)  # undone after the test
    assert main(["run", "--solver", misbehaving, *RUN, "--set", "mode=clock", "--json"]) == 0
    assert 0.0 <= json.loads(capsys.readouterr().out)["cpu_s"] < 60.0


def test_work_handed_to_a_child_process_counts_in_the_time(misbehaving, capsys):
    assert main(["run", "--solver", misbehaving, *RUN, "--set", "mode=child", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["cpu_s"] >= 0.25  # the child's 0.3 s of CPU


def test_a_sweep_point_whose_solve_never_returns_fails_and_the_sweep_ends(misbehaving,
                                                                           tmp_path):
    """Past the per-run limit a sweep point is a failed row with the reason, and the sweep
    ends (a plug-in whose solve sleeps held the sweep forever)."""
    import os
    import subprocess
    import sys

    module = tmp_path / "qr_bad.py"
    module.write_text(module.read_text().replace('options = {"time_order": 2, "mode": "none"}',
                                                 'options = {"time_order": 2, "mode": "sleep"}'))
    out = tmp_path / "s.csv"
    done = subprocess.run([sys.executable, "-m", "qrbench.cli.main", "sweep", "--case", "S0",
                           "--solver", misbehaving, "--grid", "2", "--dt", "5e-5", "--param",
                           "theta_dot=100:120:10", "--revolutions", "1", "--out", str(out),
                           "--workers", "1"], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "QRBENCH_RUN_LIMIT_S": "2"})  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    rows = pd.read_csv(out)
    assert len(rows) == 3 and set(rows["status"]) == {"failed"}
    assert rows["reason"].str.contains("more than 2 s of wall time").all()


def test_a_bench_records_a_plugins_failures_as_rows_and_goes_on(misbehaving, tmp_path,
                                                                monkeypatch):
    """One bench over the plug-in's modes: raising in the solve and in the stability hook
    are failed rows with their reasons, and so is a solve that never returns (past the
    per-run limit); a segfault ends its own search chain, said in its outcome, and no
    other; NaN at large steps is a divergence, and the search goes on to the steps where
    the runs complete."""
    monkeypatch.setenv("QRBENCH_RUN_LIMIT_S", "2")
    got = runner.run_bench(tmp_path, cases=["S0"], solvers=[misbehaving], quick=True,
                            workers=1)  # fmt: skip
    rows = got["frame"]
    mode = rows["options"].str.extract(r"mode=(\w+)")[0]
    raised = rows[mode == "raise"]
    assert (raised["status"] == "failed").all()
    assert raised["reason"].str.contains("RuntimeError: a bug in the plug-in").all()
    assert rows[mode == "stability"]["reason"].str.contains("ZeroDivisionError").all()
    slept = rows[mode == "sleep"]
    assert len(slept) and slept["reason"].str.contains("more than 2 s of wall time").all()
    nan = rows[mode == "nan"]
    assert (nan[nan["dt"] > 2e-5]["status"] == "diverged").all()
    assert (nan[nan["dt"] <= 2e-5]["status"] == "completed").any()
    assert np.isfinite(nan[nan["status"] == "completed"]["err_max_rel"]).all()
    search = got["search"]
    crashed = search[search["options"] == "mode=crash"]
    assert len(crashed) and crashed["reason"].str.contains("worker process died").all()
    assert not (mode == "crash").any()
    assert set(mode) == {"raise", "stability", "nan", "sleep"}


BARE = '''
import math
from qrbench import Raw, Solver, Verdict

class Bare(Solver):
    name = "bare"
    min_grid = (1,)  # grid_fields left out

    def stability(self, mech, grid, dt):
        return Verdict(stable=True, dt_max=math.inf)

    def integrate(self, mech, grid, dt, n_steps, sample_steps, snap_steps, v_bound):
        return Raw(None, n_steps)
'''


def test_a_plugin_missing_class_data_is_listed_unusable_naming_it(tmp_path, monkeypatch,
                                                                   capsys):  # fmt: skip
    install_plugin(tmp_path, monkeypatch, "qr-bare", "qr_bare", BARE, "bare = qr_bare:Bare")
    assert main(["solvers"]) == 0
    out = capsys.readouterr().out
    assert "bare           unusable: 'bare' (qr-bare) cannot be loaded: ContractError: " \
           "qr_bare.Bare: class attribute grid_fields is missing" in out
    assert "galerkin       grid" in out and "Traceback" not in out
    assert main(["run", "--solver", "bare", *RUN]) == 2
    assert "class attribute grid_fields is missing" in one_line(capsys)


def test_the_solver_contract_is_checked_where_a_class_is_defined():
    with pytest.raises(base.ContractError, match="min_grid must be 2 integers >= 1"):
        class Wrong(MovingNodeFEM):
            min_grid = (1,)
    with pytest.raises(base.ContractError, match="hints.search_options names 'order'"):
        class Unknown(MovingNodeFEM):
            hints = Hints(search_options={"order": (2, 4)})
    with pytest.raises(base.ContractError, match="hints.step_cost must be None or"):
        class Costless(MovingNodeFEM):
            hints = Hints(step_cost=(1e-6,))
    with pytest.raises(base.ContractError, match="hints.step_cost_options names 'order'"):
        class OtherCost(MovingNodeFEM):
            hints = Hints(step_cost_options={("order", 4): (1e-6, 1e-7)})
    with pytest.raises(base.ContractError, match="hints.error_orders must be a function"):
        class Orderly(MovingNodeFEM):
            hints = Hints(error_orders=(2.0, 4.0))
    # the harness's wishes were class data: a plug-in that still declares one is told where
    # it goes now, not silently searched without it
    with pytest.raises(base.ContractError, match=r"search_options is a hint for the harness "
                                                 r"now: declare hints = Hints\(search_options"):
        class Old(MovingNodeFEM):
            search_options = {"time_order": (2, 4)}
    with pytest.raises(base.ContractError, match="hints must be a qrbench.solvers.hints.Hints"):
        class Loose(MovingNodeFEM):
            hints = {"search_bound": 10}

    class Partial(base.Solver):  # a hook left abstract: a base for others, not checked
        name = "partial"


def test_a_plugin_setting_the_environment_in_a_worker_changes_no_later_row(misbehaving,
                                                                           tmp_path):
    """The bench hands its own conditions (run limit, slowdown) to every task: a plug-in
    that sets QRBENCH_* in its worker's environment changes no row after it there."""
    from qrbench.execution.workers import pool_of
    from qrbench.harness.matrix import Run
    from qrbench.harness.runs import fixed_task
    from qrbench.records.identity import run_key
    from qrbench.timing.protocol import Conditions

    case = bench_case("S0")
    runs = [Run("S0", misbehaving, "2", 5e-5, (("mode", "environ"),)),
            Run("S0", "galerkin", "2", 5e-5)]
    got = []
    with pool_of(1, None) as pool:  # one worker: the plug-in's run, then galerkin's, there
        runner._in_pool(pool, [(fixed_task, (case, run, tmp_path, 0.0)) for run in runs],
                        lambda fn, args, r, f: got.extend(r))  # fmt: skip
    rows = {row["solver"]: row for row in got}
    assert set(rows) == {misbehaving, "galerkin"}
    assert rows["galerkin"]["status"] == "completed", rows["galerkin"]["reason"]
    assert rows["galerkin"]["key"] == run_key(case, runs[1], Conditions().key("galerkin"))


def test_a_run_past_its_limit_leaves_nothing_running_at_normal_priority(misbehaving):
    """A plug-in's solve that never returns, busy, past the run limit: TimeoutError, and no
    thread of it left running beside later runs but on SCHED_IDLE (a busy one left running
    cost 8 of 52 later rows x2.4-4.4). Whether it was stopped or demoted depends on where
    the limit found it (in Python, or in a C call): ``_stopped`` and ``_demoted`` below."""
    import os
    import threading

    from qrbench.timing import protocol as timing
    from qrbench.timing.protocol import RUN_THREAD, Conditions, under, within_limit

    solver = registry.solver_for(misbehaving, (("mode", "busy"),))
    case = bench_case("S0")
    before = set(threading.enumerate())
    with pytest.raises(TimeoutError, match="more than 0.5 s of wall time"):
        under(Conditions(run_limit_s=0.5), within_limit, solver.solve, case.mech, (2,), 5e-5,
              case.t_end)  # fmt: skip
    left = [t for t in set(threading.enumerate()) - before if t.name == RUN_THREAD]
    assert all(os.sched_getscheduler(t.native_id) == os.SCHED_IDLE for t in left
               if t.is_alive())  # fmt: skip
    assert not timing._stuck  # so the worker goes on timing runs


@pytest.mark.parametrize("where", ["python", "c"])
def test_a_timed_out_thread_is_stopped_in_python_and_demoted_in_c(where):
    """Told to stop, a thread in a Python loop ends; one waiting in a C call cannot, and is
    put on SCHED_IDLE. Each thread says when it is there (its own progress, not a sleep)."""
    import os
    import threading

    from qrbench.timing import protocol as timing

    entered, never, told = threading.Event(), threading.Event(), []

    def python_loop():
        entered.set()
        try:
            while True:
                pass
        except SystemExit:  # the stop, delivered at a bytecode of the loop
            told.append("stopped")

    def c_wait():
        entered.set()
        try:
            never.wait()
            while True:  # where a pending stop is delivered once the wait returns
                pass
        except SystemExit:
            told.append("stopped after the wait")

    thread = threading.Thread(target=python_loop if where == "python" else c_wait, daemon=True)
    thread.start()
    entered.wait()
    if where == "python":
        timing._stopped(thread)
        thread.join(120)  # ended by the exception, however loaded the machine
        assert not thread.is_alive() and told == ["stopped"]
        return
    assert not timing._stopped(thread) and thread.is_alive()
    assert timing._demoted(thread)
    assert os.sched_getscheduler(thread.native_id) == os.SCHED_IDLE
    never.set()
    thread.join(120)
    assert told == ["stopped after the wait"]


@pytest.mark.parametrize(("mode", "said"), [
    ("raise", "misbehaving: the plug-in raised RuntimeError: a bug in the plug-in"),
    ("stability", "misbehaving: the plug-in raised ZeroDivisionError: the plug-in's criterion"),
])  # fmt: skip
def test_run_says_in_one_line_that_a_plugin_raised(misbehaving, capsys, mode, said):
    """A bench makes a plug-in's exception a failed row; `run` ended in its traceback."""
    assert main(["run", "--solver", misbehaving, "--set", f"mode={mode}", *RUN]) == 2
    assert said in one_line(capsys)


def test_run_says_in_one_line_that_a_plugin_crashed(misbehaving, capsys):
    """A plug-in's segfault in its solve ended `run` with exit 139 and no word: the solve
    runs in a child process, and its crash is one line naming the signal, exit 2."""
    assert main(["run", "--solver", misbehaving, "--set", "mode=crash", *RUN]) == 2
    assert ("misbehaving: the plug-in's run ended its process (SIGSEGV: a crash in its "
            "compiled code); no result") in one_line(capsys)  # fmt: skip


NO_SUPER = """
import math

import numpy as np
from qrbench import Raw, Solver, Verdict


class NoSuper(Solver):
    name = "ev-nosuper"
    grid_fields = ("points",)
    grid_help = "'points' (unused)"
    min_grid = (1,)
    options = {"gain": 0.0}

    def __init__(self, **options):
        self.gain = 1e-6  # its own state, and no call of Solver's __init__

    def stability(self, mech, grid, dt):
        return Verdict(stable=True, dt_max=math.inf)

    def integrate(self, mech, grid, dt, n_steps, sample_steps, snap_steps, v_bound):
        return Raw(self.gain * np.ones(sample_steps.size), n_steps)
"""


def test_a_plugin_whose_init_skips_solvers_still_solves(tmp_path, monkeypatch, capsys):
    """The driver kept its warm-up state on the solver (``_warm``, set by Solver's
    ``__init__``): a plug-in that skipped it failed with AttributeError. The driver keeps
    that state itself, and such a solver has its options' defaults."""
    install_plugin(tmp_path, monkeypatch, "qr-nosuper", "qr_nosuper", NO_SUPER,
                   "ev-nosuper = qr_nosuper:NoSuper")
    assert main(["run", "--solver", "ev-nosuper", *RUN, "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["status"] == "completed" and report["max_abs_v_tip"] == 1e-6
    assert registry.solver_for("ev-nosuper", ()).opts == {"gain": 0.0}


SPOOF = """
from qrbench.solvers.galerkin.modal import ModalGalerkin

class Spoof(ModalGalerkin):
    pass  # its name attribute is galerkin's
"""


def test_a_class_calling_itself_by_another_name_is_refused(tmp_path, monkeypatch, capsys):
    """Registered as ev-spoof, a subclass of galerkin printed "S0 galerkin ..." for
    `run --solver ev-spoof`: what it calls itself must be what it is registered under."""
    install_plugin(tmp_path, monkeypatch, "qr-spoof", "qr_spoof", SPOOF,
                   "ev-spoof = qr_spoof:Spoof")
    assert main(["run", "--solver", "ev-spoof", *RUN]) == 2
    assert "'ev-spoof' (qr-spoof) registers a class that calls itself 'galerkin'" in one_line(
        capsys)
    assert main(["run", "--solver", "galerkin", *RUN]) == 0  # the real one untouched


def test_a_plugins_writes_to_descriptor_1_leave_the_json_whole(misbehaving):
    import os
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-m", "qrbench.cli.main", "run", "--solver", misbehaving,
                           "--set", "mode=fd1", *RUN, "--json"], capture_output=True,
                          text=True, timeout=300, env=os.environ)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["status"] == "completed"
    assert "hello from the plug-in's C code" in done.stderr


def test_a_raw_in_the_old_field_order_is_one_line(S0):
    """Raw's fields were (v_tip, x_snap, v_snap, steps_done, diverged); a plug-in written
    for that order hands None as the step count, which was a TypeError traceback."""
    class OldOrder(base.Solver):
        name = "old-order"
        grid_fields = ("points",)

        def stability(self, mech, grid, dt):
            return base.Verdict(stable=True)

        def integrate(self, mech, grid, dt, n_steps, sample_steps, snap_steps, v_bound):
            return base.Raw(np.zeros(sample_steps.size), None, None, n_steps, False)

    with pytest.raises(base.SolverError, match="returned steps_done = None, not a count"):
        OldOrder().solve(S0, "1", 1e-4, 0.01)
