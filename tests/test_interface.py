"""The solver interface: registry by entry point (a plugin outside the repo), the shared
driver's Solution, and the CLI's run contract (CSV, JSON, refusals, divergence)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from qrbench import registry
from qrbench.cli.main import main
from qrbench.records.io import atomic_write
from qrbench.solvers import base, driver
from qrbench.solvers.kinematics import kinematics
from qrbench.solvers.overhang import quasi_static

BUILTIN = ("fdm-fixed", "fdm-variable", "fdm-variable-4", "fem", "galerkin", "scipy-mol",
           "exudyn")  # fmt: skip


def test_every_builtin_solver_is_registered_under_its_own_name():
    """Each entry point the distribution declares is one of the project's solvers, found by
    the registry under its name; the optional peer only where it is installed."""
    from importlib.metadata import distribution

    from qrbench.peers.exudyn_ancf import available

    declared = {ep.name for ep in distribution("qrbench").entry_points
                if ep.group == "qrbench.solvers"}  # fmt: skip
    assert declared == set(BUILTIN)
    names = set(registry.available())
    for name in BUILTIN:
        if name == "exudyn" and not available():
            continue
        cls = registry.get(name)
        assert name in names and issubclass(cls, base.Solver) and cls.name == name


def test_a_plugin_outside_the_repo_is_found_and_runs(plugin_solver, S0, tmp_path, capsys):
    assert plugin_solver in registry.available()
    cls = registry.get(plugin_solver)
    sol = cls().solve(S0, "1", 1e-5, S0.period, samples=51)
    assert sol.completed and sol.steps == round(S0.period / 1e-5)
    # uniform samples that end at the last step (6283 = 61 x 103 steps: a stride of 103)
    assert 13 <= sol.t.size <= 101 and np.allclose(np.diff(sol.t), sol.t[1] - sol.t[0])
    assert sol.t[-1] == pytest.approx(sol.steps * 1e-5)
    i = 13
    phi_tt = kinematics(S0, sol.t[i]).phi_tt
    assert sol.v_tip[i] == pytest.approx(quasi_static(S0, sol.x1[i], phi_tt, [S0.L])[0])
    out = tmp_path / "qs.csv"
    rc = main(["run", "--case", "S0", "--solver", plugin_solver, "--grid", "1", "--dt", "1e-5",
               "--revolutions", "1", "--samples", "11", "--out", str(out), "--json"])  # fmt: skip
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["status"] == "completed" and summary["steps"] == sol.steps
    assert list(pd.read_csv(out).columns[:2]) == ["t", "v_tip"]


def test_unknown_solver_and_bad_grid_are_one_line(capsys):
    for args in (["--solver", "nope", "--grid", "3"], ["--solver", "fdm-variable", "--grid", "3"],
                 ["--solver", "fdm-variable", "--grid", "a,b"],
                 ["--solver", "fdm-variable", "--grid", "1,4"]):  # fmt: skip
        rc = main(["run", "--case", "S0", "--dt", "5e-6", *args])
        err = capsys.readouterr().err
        assert rc == 2 and err.count("\n") == 1 and err.startswith("qrbench: error:"), err


@pytest.mark.parametrize(
    "extra, fragment",
    [(["--dt", "-1"], "--dt"), (["--dt", "nan"], "--dt"), (["--set", "zeta=1"], "unknown key"),
     (["--set", "L"], "KEY=VALUE"), (["--set", "theta_dot=fast"], "must be a number"),
     (["--set", "r=0.7"], "r: must be < H"), (["--revolutions", "0"], "--revolutions")],
)  # fmt: skip
def test_bad_cli_input_exits_2(capsys, extra, fragment):
    args = ["run", "--case", "S0", "--solver", "fdm-variable", "--grid", "6,6", "--dt", "5e-6"]
    rc = main(args + extra)
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and fragment in err, err


def test_run_writes_csv_and_json(tmp_path, capsys):
    out, spec = tmp_path / "run.csv", tmp_path / "spec.csv"
    rc = main(["run", "--case", "S0", "--solver", "fdm-variable", "--grid", "6,6",
               "--dt", "5e-6", "--revolutions", "1", "--out", str(out),
               "--spectrum", str(spec), "--json"])  # fmt: skip
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    for key in ("max_abs_v_tip", "cpu_s", "steps", "status", "t_diverged"):
        assert key in summary
    assert summary["status"] == "completed" and summary["t_diverged"] is None
    frame = pd.read_csv(out)
    assert list(frame.columns[:2]) == ["t", "v_tip"] and frame.notna().all().all()
    assert frame.v_tip.abs().max() == pytest.approx(summary["max_abs_v_tip"])
    assert list(pd.read_csv(spec).columns) == ["f_hz", "amplitude"]


def test_predicted_unstable_is_refused_with_criterion_and_neighbours(capsys, tmp_path):
    out = tmp_path / "never.csv"
    rc = main(["run", "--case", "S0", "--solver", "fdm-variable", "--grid", "23,3",
               "--dt", "5e-6", "--out", str(out)])  # fmt: skip
    err = capsys.readouterr().err
    assert rc == 2 and "mu_v1 = 0.5353" in err and "22,3" in err and not out.exists()


def test_forced_divergent_run_exits_3_and_keeps_finite_output(capsys, tmp_path):
    out = tmp_path / "div.csv"
    rc = main(["run", "--case", "S0", "--solver", "fdm-fixed", "--grid", "38", "--dt", "5e-6",
               "--force", "--out", str(out), "--json"])  # fmt: skip
    summary = json.loads(capsys.readouterr().out)
    assert rc == 3 and summary["status"] == "diverged"
    assert 0.0 < summary["t_diverged"] < 5 * 2 * np.pi / 100
    frame = pd.read_csv(out)
    assert np.isfinite(frame.to_numpy()).all() and frame.t.max() <= summary["t_diverged"]


def test_atomic_write_leaves_nothing_when_interrupted(tmp_path):
    target = tmp_path / "x.csv"

    def explode(tmp):
        tmp.write_text("half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(target, explode)
    assert list(tmp_path.iterdir()) == []


def test_console_script_cases_lists_units():
    out = subprocess.run([sys.executable, "-m", "qrbench.cli.main", "cases"], check=True,
                         capture_output=True, text=True).stdout  # fmt: skip
    assert "S0" in out and "L0" in out and "in-lbf-s" in out


@pytest.mark.parametrize(
    "solver, grid", [("fdm-fixed", "24"), ("fdm-variable", "8,6"), ("fdm-variable-4", "8,6"),
                     ("fem", "8,6"),
                     ("scipy-mol", "8,6")]
)  # fmt: skip
def test_snapshots_are_over_physical_x(S1, solver, grid):
    s = registry.get(solver)()
    sol = s.solve(S1, grid, 5e-6, S1.period, samples=101, snapshots=11)
    assert sol.x_snap.shape[0] == sol.v_snap.shape[0] == sol.t_snap.size
    assert 9 <= sol.t_snap.size <= 11  # at most the requested count, uniform in time
    assert np.all(np.diff(sol.x_snap, axis=1) > 0)  # ascending physical positions
    np.testing.assert_allclose(sol.x_snap[:, 0], 0.0, atol=1e-15)
    np.testing.assert_allclose(sol.x_snap[:, -1], S1.L, rtol=1e-12)
    np.testing.assert_allclose(sol.v_snap[:, 0], 0.0, atol=1e-15)  # pinned at O
    # the tip column is v(L) at the same instants as the tip history
    common = np.isin(sol.t, sol.t_snap)
    np.testing.assert_allclose(sol.v_snap[np.isin(sol.t_snap, sol.t), -1], sol.v_tip[common])
    if solver != "fdm-fixed":  # the joint is a node of these grids: v = 0 there
        x1 = kinematics(S1, sol.t_snap).x1
        np.testing.assert_allclose(sol.x_snap[:, 8], x1, rtol=1e-12)
        np.testing.assert_allclose(sol.v_snap[:, 8], 0.0, atol=1e-15)


def test_cli_version_bare_help_and_defaults(capsys):
    import qrbench

    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0
    assert capsys.readouterr().out.strip() == f"qrbench {qrbench.__version__}"
    assert main([]) == 0
    shown = capsys.readouterr().out
    for command in ("cases", "solvers", "plan", "run", "bench", "scan", "compare", "sweep",
                    "floquet", "report"):  # fmt: skip
        assert f"    {command} " in shown, command
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    helptext = capsys.readouterr().out
    assert "(default: 5.0)" in helptext and "(default: 4001)" in helptext
    with pytest.raises(SystemExit):
        main(["sweep", "--help"])
    helptext = " ".join(capsys.readouterr().out.split())
    for option in ("--solver SOLVER a registered", "--grid GRID the solver's", "--dt DT time"):
        assert option in helptext, option


def test_tables_are_csv_or_parquet_and_one_units_vocabulary(tmp_path, capsys):
    args = ["run", "--case", "S0", "--solver", "fem", "--grid", "2,2", "--dt", "1e-4",
            "--revolutions", "1"]  # fmt: skip
    assert main([*args, "--out", str(tmp_path / "x.txt")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and ".csv or .parquet" in err
    assert not (tmp_path / "x.txt").exists()
    assert main([*args, "--out", str(tmp_path / "x.parquet"), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["units"] == "SI" and summary["length_unit"] == "m"
    frame = pd.read_parquet(tmp_path / "x.parquet")
    assert list(frame.columns) == ["t", "v_tip", "x1"]
    assert frame["t"].iloc[-1] == pytest.approx(summary["steps"] * 1e-4)  # ends at the last step
    out = tmp_path / "f.csv"
    assert main(["floquet", "--case", "S0", "--solver", "galerkin", "--grid", "2", "--param",
                 "theta_dot=100:200:100", "--out", str(out)]) == 0  # fmt: skip
    study = pd.read_csv(out)
    assert {"case", "solver", "grid", "dt", "units", "length_unit"} <= set(study.columns)
    assert set(study["status"]) == {"completed"} and set(study["units"]) == {"SI"}


def test_run_plot_and_animation(tmp_path, capsys):
    from PIL import Image

    png, gif = tmp_path / "run.png", tmp_path / "run.gif"
    assert main(["run", "--case", "S1", "--solver", "fem", "--grid", "4,3", "--dt", "1e-4",
                 "--revolutions", "1", "--plot", str(png), "--animate", str(gif),
                 "--frames", "24", "--magnify", "30"]) == 0  # fmt: skip
    with Image.open(png) as im:
        assert im.format == "PNG" and im.size[0] >= 800 and im.size[1] >= 800
    with Image.open(gif) as im:
        assert im.format == "GIF" and im.n_frames == 24 and im.size[0] >= 600
        first = np.asarray(im.convert("RGB"))
        im.seek(12)
        assert (np.asarray(im.convert("RGB")) != first).any(1).any(1).sum() > 20  # it moves
    assert main(["run", "--case", "S0", "--solver", "fem", "--grid", "2,2", "--dt", "1e-4",
                 "--animate", str(tmp_path / "x.mp4")]) == 2  # fmt: skip
    assert "expected a .gif file" in capsys.readouterr().err


def test_the_solve_time_leaves_out_making_the_snapshot_profiles(S0, monkeypatch):
    """Galerkin's profiles need the modes at each snapshot's x1 (a root search each): made
    after the timed solve, their CPU time is ``snapshot_s``, not part of ``cpu_s`` (with
    --animate they once made a 3 ms solve read 1.7 s). A clock that jumps 1 s at each
    modal evaluation shows where they fall."""
    from qrbench.solvers.galerkin import modal as galerkin

    jump = [0.0]
    clock = driver._process_time
    monkeypatch.setattr(driver, "_process_time", lambda: clock() + jump[0])
    modes = galerkin.modes

    def timed_modes(*args, **kw):
        jump[0] += 1.0
        return modes(*args, **kw)

    solver = galerkin.ModalGalerkin()
    solver.solve(S0, "3", 1e-4, 0.01, snapshots=2)  # warm: compiled and tables made
    monkeypatch.setattr(galerkin, "modes", timed_modes)
    sol = solver.solve(S0, "3", 1e-4, 0.05, snapshots=20)
    n = sol.t_snap.size  # about 20: 21 here
    assert 16 <= n <= 25 and np.isfinite(sol.v_snap).all()
    assert sol.cpu_s < 1.0 and n <= sol.snapshot_s < n + 1.0


def test_the_python_api_gives_plan_snapshots_peak_and_a_readable_solver_help(S0):
    """qrbench.plan answers as `qrbench plan` does; a Result carries the snapshots, the peak
    over every step and the snapshot cost; help(qrbench.Solver) names the class data a
    plug-in must set and Raw's fields (it showed truncated annotations)."""
    import pydoc

    import qrbench
    from qrbench.solvers import planner
    from qrbench.solvers.fd.fixed import FixedGrid

    one = qrbench.plan("S0", "fdm-fixed", grid="36")
    assert one["stable"].tolist() == [True]
    assert one["dt"][0] == pytest.approx(planner.largest_dt(FixedGrid(), S0, (36,)), rel=1e-8)
    listed = qrbench.plan(S0, "fdm-fixed", dt=5e-6, max_grid=40)
    assert listed["grid"].tolist() == [str(n) for n in range(5, 41)]
    assert listed[listed["grid"] == "40"]["stable"].tolist() == [False]
    with pytest.raises(qrbench.SolverError, match="give dt"):
        qrbench.plan(S0, "fem")
    res = qrbench.run(S0, "fem", "4,4", 1e-4, revolutions=1, snapshots=5)
    assert res.v_snap.shape == res.x_snap.shape and res.t_snap.size == res.v_snap.shape[0]
    assert res.max_abs_v_tip >= np.abs(res.v_tip).max() and not res.beyond_model_range
    assert {"max_abs_v_tip", "snapshot_s", "beyond_model_range"} <= set(res.metadata)
    text = pydoc.render_doc(qrbench.Solver, renderer=pydoc.plaintext)
    for needed in ("Its class data", "grid_fields", "min_grid", "models_damping", "hints",
                   "Its hooks", "integrate(mech, grid, dt, n_steps"):
        assert needed in text
    assert "steps_done" in pydoc.render_doc(qrbench.Raw, renderer=pydoc.plaintext)


@pytest.mark.parametrize("case", ["S0", "S1", "L0"])
def test_the_crank_is_seen_in_the_animation_whatever_its_size(case):
    """The crank drawn at least 15 pixels long in some view of the animation: at the rod's
    scale S0's and S1's (r = 0.6 % of L) took 3 pixels, hidden under the pin."""
    from qrbench.cases import load_case
    from qrbench.pictures import mechanism_frames, pose, stage

    mech = load_case(case)
    sol = registry.get("fem")().solve(mech, "4,3", mech.period / 400, mech.period, snapshots=5)
    frames, _ = mechanism_frames(mech, sol)
    fig, views, moving, clock = stage(mech, frames, case)
    pose(mech, frames[2], moving, clock)
    fig.canvas.draw()
    longest = 0.0
    for view, (crank, *_rest) in zip(views, moving, strict=True):
        ends = view.transData.transform(np.column_stack(crank.get_data()))
        longest = max(longest, float(np.hypot(*(ends[1] - ends[0]))))
    assert longest >= 15.0, longest


def test_result_plot_keeps_its_labels_in_the_figure_and_its_legend_off_the_data(S0, tmp_path):
    """The README's API figure cut its x label and put the legend over a peak."""
    import qrbench

    res = qrbench.run(S0, "galerkin", "3", 1e-4, revolutions=1)
    ax = res.plot()
    fig = ax.figure
    fig.savefig(tmp_path / "r.png")
    renderer = fig.canvas.get_renderer()
    box, legend = ax.get_window_extent(renderer), ax.get_legend().get_window_extent(renderer)
    assert not box.overlaps(legend)
    figure = fig.bbox
    for text in (ax.xaxis.label, ax.yaxis.label, *ax.get_legend().get_texts()):
        extent = text.get_window_extent(renderer)
        assert figure.x0 <= extent.x0 and extent.x1 <= figure.x1
        assert figure.y0 <= extent.y0 and extent.y1 <= figure.y1


def test_a_results_repr_says_how_the_run_ended():
    """repr(Result) showed the run's labels and neither its status nor its peak."""
    import qrbench

    res = qrbench.run("S0", "galerkin", "2", 5e-5, revolutions=0.25)
    text = repr(res)
    assert text.startswith("<Result S0 galerkin 2 time_order=2 dt=5e-05 s: completed, ")
    assert f"{res.steps} steps" in text and f"{res.max_abs_v_tip:.6g} m" in text
    assert "\n" not in text and "array" not in text
