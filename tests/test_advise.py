"""``qrbench advise``: the recommended run meets the tolerance when repeated with
``qrbench run``, the budget bounds the searches' CPU time, and bad input is one line."""

from __future__ import annotations

import json
import time

import numpy as np
import pandas as pd
import pytest

from qrbench import api
from qrbench.cli.main import main
from qrbench.harness.advice import MAX_RUN_S, run_cap
from qrbench.harness.matrix import bench_case
from qrbench.harness.references import reference
from qrbench.harness.runner import bench_folder
from qrbench.solvers.signal import relative_errors
from qrbench.timing.protocol import CALIBRATION_S, MAX_REPEATS, protocol_cost


def test_the_recommended_run_meets_the_tolerance_when_repeated(tmp_path, capsys):
    """A case file of the test's own (S0 at 120 rad/s with a 2 kg slider): the advice's
    run, repeated with ``qrbench run``, is within the tolerance of the case's reference."""
    case = tmp_path / "mine.toml"
    assert main(["cases", "--copy", "S0", str(case)]) == 0
    text = case.read_text().replace("theta_dot = 100.0", "theta_dot = 120.0")
    case.write_text(text.replace("m_BC = 0.0 ", "m_BC = 2.0 "))
    out = tmp_path / "out"
    capsys.readouterr()
    assert main(["advise", "--case", str(case), "--tol", "1e-3", "--solver", "fem",
                 "--solver", "galerkin", "--budget-s", "60", "--out", str(out),
                 "--json"]) == 0  # fmt: skip
    adv = json.loads(capsys.readouterr().out)
    best = adv["ranked"][0]
    assert adv["advice"].startswith(f"use {best['solver']} {best['grid']}")
    assert [r["cpu_s"] for r in adv["ranked"]] == sorted(r["cpu_s"] for r in adv["ranked"])
    assert all(r["error"] <= 1e-3 for r in adv["ranked"])
    assert adv["spent_s"] <= 1.2 * 60
    sets = [x for o in best["options"].split(",") if o for x in ("--set", o)]
    assert main(["run", "--case", str(case), "--solver", best["solver"], "--grid",
                 best["grid"], "--dt", repr(best["dt"]), "--out", str(tmp_path / "best.csv"),
                 *sets]) == 0  # fmt: skip
    run = pd.read_csv(tmp_path / "best.csv")
    ref = np.load(next((out / "cache").glob("reference_mine_*.npz")))
    assert relative_errors(run["t"], run["v_tip"], ref["t"], ref["v"])[0] <= 1e-3


@pytest.mark.parametrize("budget", [6.0, 15.0])
def test_the_budget_bounds_the_searches(tmp_path, budget):
    """At a tolerance no search reaches cheaply (just above the smallest error S0's
    reference judges, every built-in method), the call's own CPU time, less the reference
    made before and the estimates after, stays within 20 % of the budget (a few seconds:
    each chain's first run, unpredicted, may cost up to about a second)."""
    from qrbench.harness.references import FLOOR

    out = bench_folder(tmp_path / "out")
    tol = 1.2 * FLOOR * reference(bench_case("S0"), out)["err"]
    start = time.process_time()
    adv = api.advise("S0", tol, out, budget_s=budget)
    used = time.process_time() - start - adv.estimate_s
    print(f"budget {budget} s: spent {adv.spent_s:.2f} s, call {used:.2f} s", adv.searched)
    assert adv.spent_s <= 1.2 * budget
    assert used <= 1.2 * budget
    assert any("of its" in line for line in adv.searched)


def test_a_run_is_capped_so_that_its_timing_fits_what_is_left():
    floor, full = protocol_cost(1e-6), protocol_cost(MAX_RUN_S)
    # below the floor no run fits (even the shortest takes its batches and calibrations);
    # from the full protocol of the dearest run allowed on, that run is the cap; between,
    # the dearest run whose protocol fits
    lefts = (floor / 2, floor * 1.5, 0.3, 1.0, 5.0, full, 1e9)
    for left in lefts:
        cap = run_cap(left)
        if left < floor:
            assert cap == 0.0, (left, cap)
        elif left >= full:
            assert cap == MAX_RUN_S, (left, cap)
        else:
            assert protocol_cost(cap) <= left < protocol_cost(cap * 1.01), (left, cap)
    assert {left < floor for left in lefts} == {left >= full for left in lefts} == {True, False}
    assert run_cap(0.0) == 0.0
    # short: 15 samples and the calibrations before them
    assert protocol_cost(1e-3) == pytest.approx(MAX_REPEATS * 1e-3 + (MAX_REPEATS + 1) *
                                                CALIBRATION_S)  # fmt: skip


def test_bad_input_is_one_line(capsys):
    assert main(["advise", "--case", "S0", "--tol", "0"]) == 2
    assert main(["advise", "--case", "S0", "--tol", "1e-3", "--solver", "nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("qrbench: ") for line in err)


def test_a_tolerance_no_run_can_claim_is_refused_at_once(tmp_path, capsys):
    """--tol 1e-9 ran on (and with a budget said "give a larger --budget-s") although no run
    claims an error below ten times the reference's own: one line, before any search."""
    start = time.process_time()
    assert main(["advise", "--case", "S0", "--tol", "1e-9", "--solver", "galerkin", "--out",
                 str(tmp_path)]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert "below what S0's reference can judge" in err and err.count("\n") == 1, err
    assert not list(tmp_path.glob("rows/*.json"))  # no search ran
    assert time.process_time() - start < 120


def test_the_methods_that_met_nothing_are_named(tmp_path, capsys, monkeypatch):
    """The ranking holds the methods that met the tolerance; the others were left out
    silently (fdm-fixed): they are named, in the text and in the JSON."""
    from qrbench.harness import advice

    real = advice._search_chain

    def none_for_fdm_fixed(case, name, opts, out, tol, share, found, searched):
        if name == "fdm-fixed":
            searched.append("fdm-fixed: 0 runs (stubbed)")
            return 0.0
        return real(case, name, opts, out, tol, share, found, searched)

    monkeypatch.setattr(advice, "_search_chain", none_for_fdm_fixed)
    args = ["advise", "--case", "S0", "--tol", "1e-2", "--solver", "galerkin", "--solver",
            "fdm-fixed", "--out", str(tmp_path)]  # fmt: skip
    assert main(args) == 0
    assert "met no run at 0.01: fdm-fixed" in capsys.readouterr().out
    assert main([*args, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["unreached"] == ["fdm-fixed"]


SPINNING = '''
from qrbench.solvers.galerkin.modal import ModalGalerkin

class Spinning(ModalGalerkin):
    """galerkin whose solve never returns and keeps a core busy."""
    name = "ev-spin"

    def integrate(self, *args):
        while True:
            pass
'''


def test_a_run_that_never_returns_stops_at_its_chains_part(tmp_path, monkeypatch):
    """A plug-in's solve that spins forever ran to the per-run limit and took the budget of
    the methods after it ("galerkin: not searched"): it is stopped where its chain's part
    of the budget is spent, stores no row, and galerkin still finds its run."""
    from conftest import install_plugin

    install_plugin(tmp_path, monkeypatch, "qr-spin", "qr_spin", SPINNING,
                   "ev-spin = qr_spin:Spinning")
    monkeypatch.setenv("QRBENCH_RUN_LIMIT_S", "60")  # the limit that held it, far past budget
    out = bench_folder(tmp_path / "out")
    reference(bench_case("S0"), out)
    budget = 6.0
    start = time.process_time()
    adv = api.advise("S0", 1e-2, out, solvers=["ev-spin", "galerkin"], budget_s=budget)
    used = time.process_time() - start - adv.estimate_s
    print(adv.searched, f"call {used:.2f} s")
    assert used <= 1.2 * budget
    spun = [line for line in adv.searched if line.startswith("ev-spin")]
    assert spun and all(line.endswith("was stopped") for line in spun), adv.searched
    assert all(u.startswith("ev-spin") for u in adv.unreached)
    assert set(adv.table["solver"]) == {"galerkin"}
    rows = [json.loads(p.read_text()) for p in (out / "rows").glob("*.json")]
    assert not [r for r in rows if r["solver"] == "ev-spin"]
