"""Floquet multipliers and the periodic response by shooting, against closed forms and
against long time-domain runs."""

from __future__ import annotations

import numpy as np
import pytest

from qrbench.registry import get
from qrbench.solvers import floquet, overhang
from qrbench.solvers.base import SolverError

UNSTABLE_TD = 1719.4  # S0 inside the principal parametric resonance 2 omega_1 (galerkin, 2)


def test_frozen_joint_multipliers_are_the_closed_form_rotations(S0):
    g = get("galerkin")()
    w = overhang.frequencies(S0, S0.H, 3)
    for steps, tol_continuous in ((400, False), (8000, True)):
        pm = floquet.period_map(g, S0, "3", steps, frozen_x1=S0.H)
        T, dt = S0.period, S0.period / steps
        angles = np.sort(np.abs(np.angle(pm.multipliers)))[::2]  # one of each conjugate pair
        assert np.allclose(np.abs(pm.multipliers), 1.0, atol=1e-9)  # conservative
        # Newmark's average acceleration turns omega into 2 arctan(omega dt / 2) / dt
        discrete = np.angle(np.exp(1j * steps * 2 * np.arctan(w * dt / 2)))
        np.testing.assert_allclose(angles, np.sort(np.abs(discrete)), atol=1e-7)
        if tol_continuous:
            # against exp(i omega T) itself, within Newmark's phase lag steps (omega dt)^3 / 12
            exact = np.abs(np.angle(np.exp(1j * w * T)))
            lag = steps * (w * dt) ** 3 / 12
            order = np.argsort(exact)
            assert np.all(np.abs(angles - exact[order]) <= 1.2 * lag[order] + 1e-9)


def test_unstable_point_grows_at_the_predicted_rate(S0):
    g = get("galerkin")()
    mech = S0.with_(theta_dot=UNSTABLE_TD)
    steps = 400
    pm = floquet.period_map(g, mech, "2", steps)
    rho = pm.spectral_radius
    assert rho > 1.01
    revs = 150
    samples = np.arange(0, revs * steps + 1, dtype=np.int64)
    _, tip, diverged = g.advance(mech, "2", pm.dt, revs * steps, np.zeros(g.state_size("2")),
                                 samples)  # fmt: skip
    assert not diverged
    peaks = np.abs(tip[1:]).reshape(revs, steps).max(axis=1)
    late = np.arange(revs // 2, revs)
    rate = np.exp(np.polyfit(late, np.log(peaks[late]), 1)[0])
    print(f"predicted multiplier {rho:.5f}, observed growth per revolution {rate:.5f}")
    assert abs(np.log(rate) / np.log(rho) - 1.0) < 0.10


@pytest.mark.parametrize("solver, grid", [("galerkin", "4"), ("fem", "3,3")])
def test_stable_point_and_shooting(S0, solver, grid):
    s = get(solver)()
    pm = floquet.period_map(s, S0, grid, 400)
    assert pm.spectral_radius < 1.0 + 1e-6
    t, tip = floquet.periodic_tip(s, S0, grid, pm, revolutions=10)
    per = tip[1:].reshape(10, 400)
    drift = np.abs(per - per[0]).max() / np.abs(per[0]).max()
    print(f"{solver}: periodic response repeats to {drift:.1e} over 10 revolutions")
    assert drift < 1e-6
    # and it is the steady state the start-up run settles around: same amplitude scale
    run = s.solve(S0, grid, pm.dt, 5 * S0.period, samples=2001)
    assert 0.5 < np.abs(per[0]).max() / np.abs(run.v_tip).max() < 1.5


def test_solvers_without_a_period_map_are_refused(S0):
    with pytest.raises(SolverError, match="no period map"):
        floquet.period_map(get("fdm-fixed")(), S0, "36", 100)


def test_stable_point_stays_bounded_over_a_long_run(S0):
    g = get("galerkin")()
    pm = floquet.period_map(g, S0, "2", 400)
    assert pm.spectral_radius < 1.0 + 1e-9
    revs = 100
    samples = np.arange(0, revs * 400 + 1, dtype=np.int64)
    _, tip, diverged = g.advance(S0, "2", pm.dt, revs * 400, np.zeros(4), samples)
    peaks = np.abs(tip[1:]).reshape(revs, 400).max(axis=1)
    assert not diverged and peaks[-10:].max() < 1.3 * peaks[:10].max()


def test_the_chart_joins_points_in_swept_order_with_units_and_a_readable_radius():
    """Rows in the order they finished (a CSV written by several workers) drew a zig-zag;
    the axis said theta_dot without its unit; radii 1e-8 from 1 drew 9-decimal ticks."""
    import pandas as pd

    from qrbench.reports.charts import chart_figure

    speeds = np.array([160.0, 20.0, 340.0, 90.0, 500.0, 250.0])
    frame = pd.DataFrame({"theta_dot": speeds, "spectral_radius": 1.0 + 1e-8 * np.sin(speeds),
                          "periodic_max_abs_v_tip": 1e-4 * (1 + speeds / 100),
                          "units": "SI"})  # fmt: skip
    fig = chart_figure(frame, "test", "m")
    top, bottom = fig.axes[:2]
    for ax in (top, bottom):
        assert np.all(np.diff(ax.lines[0].get_xdata()) > 0)
    assert bottom.get_xlabel() == "theta_dot [rad/s]"
    assert top.get_ylim() == pytest.approx((0.99, 1.01))


def test_a_swept_value_that_makes_the_mechanism_invalid_is_a_failed_row(tmp_path):
    """r = 0.7 puts S0's crank pin past H: that point logged a worker's "Compute Failed"
    traceback, and its batch's rows said only that the worker failed."""
    import subprocess
    import sys

    import pandas as pd

    out = tmp_path / "f.csv"
    done = subprocess.run([sys.executable, "-m", "qrbench.cli.main", "floquet", "--case", "S0",
                           "--solver", "galerkin", "--grid", "2", "--param", "r=0.1:0.7:0.3",
                           "--out", str(out), "--workers", "1"], capture_output=True,
                          text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr and "Compute Failed" not in done.stderr, done.stderr
    rows = pd.read_csv(out).set_index("r")
    assert rows.loc[0.7, "status"] == "failed"
    assert rows.loc[0.7, "reason"].startswith("MechanismError: r: must be < H")
    assert (rows.loc[[0.1, 0.4], "status"] == "completed").all()


def test_the_safe_crank_speeds_are_those_stable_and_under_the_limit(tmp_path, capsys):
    """A designer's answer from a Floquet study: the swept values where the point completed,
    no multiplier grows and the periodic amplitude stays under the limit, against a brute
    force over random studies; and from ``qrbench floquet --safe-below`` on S0, where the
    amplitude grows with the crank speed below omega_1 (so the safe speeds are those up to
    the limit's crossing)."""
    import pandas as pd

    from qrbench.cli.main import main
    from qrbench.reports.studies import safe_zones

    rng = np.random.default_rng(3)
    for _ in range(200):
        n = int(rng.integers(1, 12))
        frame = pd.DataFrame({"theta_dot": rng.permutation(np.arange(n) * 10.0 + 20.0),
                              "status": rng.choice(["completed", "diverged"], n, p=[0.9, 0.1]),
                              "spectral_radius": rng.choice([1.0, 1.02], n, p=[0.8, 0.2]),
                              "periodic_max_abs_v_tip": rng.uniform(0.0, 2.0, n)})
        ok = frame.sort_values("theta_dot")
        good = [x for x, s, r, a in ok[["theta_dot", "status", "spectral_radius",
                                         "periodic_max_abs_v_tip"]].itertuples(index=False)
                if s == "completed" and r <= 1.0 and a <= 1.0]  # fmt: skip
        spans = safe_zones(frame, "theta_dot", 1.0)
        listed = [] if spans == "none" else [
            x for item in spans.split(", ") for lo, _, hi in [item.partition("-")]
            for x in ok["theta_dot"] if float(lo) <= x <= float(hi or lo)]  # fmt: skip
        assert listed == good, (spans, good)

    out = tmp_path / "f.csv"
    assert main(["floquet", "--case", "S0", "--solver", "galerkin", "--grid", "2", "--param",
                 "theta_dot=100:400:100", "--out", str(out), "--safe-below", "1e-3"]) == 0
    study = pd.read_csv(out).sort_values("theta_dot")
    line = capsys.readouterr().out.strip().splitlines()[-1]
    under = study[study["periodic_max_abs_v_tip"] <= 1e-3]["theta_dot"]
    assert 0 < len(under) < len(study)  # the limit falls inside the range
    assert line.endswith(f"theta_dot [rad/s]: {under.min():g}-{under.max():g}") or \
        (len(under) == 1 and line.endswith(f": {under.min():g}")), line
    assert main(["floquet", "--case", "S0", "--solver", "galerkin", "--grid", "2", "--param",
                 "theta_dot=100:200:100", "--param", "r=0.005:0.006:0.001", "--out",
                 str(tmp_path / "g.csv"), "--safe-below", "1e-3"]) == 2  # fmt: skip
    assert "needs a study over one field; this one varies 2 (theta_dot, r)" in \
        capsys.readouterr().err
