"""``make timing-check``'s verdicts from given numbers (the numbers themselves are the
machine's, measured by the check in CI on its own): each claim holds exactly where its
numbers say so, the exit code and the JSON follow, and a gate's table is read as
``qrbench.checks.gate`` prints it."""

from __future__ import annotations

import contextlib
import json
import subprocess

import pytest

from qrbench.checks import claims as timing_check
from qrbench.checks import gate as check


def fake_timed(raw_k: float, calibrated_k: float, injected_k: float):
    """``_timed`` whose slowed runs read ``raw_k`` raw and ``calibrated_k`` calibrated (the
    machine emulation) or ``injected_k`` calibrated (an injected slowdown)."""

    def timed(solver_name, grid, dt, env):
        slow = env.get("QRBENCH_MACHINE_SLOWDOWN", "1") != "1"
        injected = "=" in env.get("QRBENCH_SLOWDOWN", "1")
        raw = raw_k if slow else 1.0
        cal = calibrated_k if slow else injected_k if injected else 1.0
        return {"cpu_s_min": 1e-3 * raw, "cpu_ratio": 0.5 * cal}

    return timed


@pytest.mark.parametrize(("raw_k", "calibrated_k", "injected_k", "holding"), [
    (2.0, 1.0, 3.0, {"slowdown", "emulation"}),
    (2.0, 1.4, 3.0, {"slowdown"}),  # the calibration failed to divide the slowdown out
    (1.0, 1.0, 3.0, {"slowdown"}),  # the emulation slowed nothing
    (2.0, 1.0, 1.2, {"emulation"}),  # the injected slowdown did not show
])  # fmt: skip
def test_each_claim_holds_exactly_where_its_numbers_say(monkeypatch, tmp_path, capsys, raw_k,
                                                        calibrated_k, injected_k, holding):
    monkeypatch.setattr(timing_check, "_timed", fake_timed(raw_k, calibrated_k, injected_k))
    out = tmp_path / "check.json"
    code = timing_check.main(["--only", "slowdown", "--only", "emulation", "--json", str(out)])
    claims = json.loads(out.read_text())
    assert {c["name"] for c in claims if c["holds"]} == holding
    assert code == (0 if holding == {"slowdown", "emulation"} else 1)
    printed = capsys.readouterr()
    assert printed.out.count("FAILED") == 2 - len(holding)
    assert f"{len(holding)} of 2 claims hold" in printed.out + printed.err


@pytest.mark.parametrize(("head", "flagged", "holds"), [
    ({"fdm-fixed": 2.0, "galerkin": 1.0}, ["fdm-fixed"], True),
    ({"fdm-fixed": 1.1, "galerkin": 1.0}, [], False),  # the slowdown went unseen
    ({"fdm-fixed": 2.0, "galerkin": 1.7}, ["fdm-fixed", "galerkin"], False),  # a false alarm
])  # fmt: skip
def test_the_gate_claim_reads_the_gates_own_table(monkeypatch, tmp_path, head, flagged, holds):
    found = {n: check.Timings(head=[1e-3 * k], base=[1e-3]) for n, k in head.items()}
    lines, failed = check.verdicts(found)

    def run(cmd, **kwargs):
        assert "--head" in cmd  # the gate times the slowed copy against the base
        return subprocess.CompletedProcess(cmd, 1 if failed else 0, "\n".join(lines), "")

    monkeypatch.setattr(timing_check.subprocess, "run", run)
    monkeypatch.setattr(timing_check, "load", lambda n: contextlib.nullcontext())
    claim = timing_check.gate_claim("fdm-fixed", tmp_path)
    assert claim.holds is holds and claim.numbers["flagged"] == flagged
    assert claim.numbers["ratios"] == pytest.approx(head, rel=0.01)


def test_the_copy_it_gates_solves_twice(tmp_path):
    tree = timing_check.slowed_tree(tmp_path, "galerkin")
    text = (tree / "solvers" / "galerkin" / "modal.py").read_text()
    assert text.rstrip().endswith(".solve = _solve_twice") and (tree / "pyproject.toml").is_file()


def test_bad_trials_is_one_line(capsys):
    assert timing_check.main(["--trials", "0"]) == 2
    assert capsys.readouterr().err.count("\n") == 1


@pytest.mark.parametrize(("args", "gate", "said"), [
    (["--pairs", "0"], None, "--pairs: must be a whole number >= 1"),
    (["--pairs", "-1"], None, "--pairs: must be a whole number >= 1"),
    ([], b"base = \x00\xff garbage", "not a TOML file"),
    ([], b"\x89PNG\r\n\x1a\n\x00\x00", "not a TOML file"),
    ([], "missing", "cannot read"),
    ([], b"base = 123\n", "needs base = \"<commit>\" (got 123"),
    ([], b"# no base here\n", "needs base = \"<commit>\" (got None"),
])  # fmt: skip
def test_the_gate_refuses_what_it_cannot_run_in_one_line(tmp_path, capsys, args, gate, said):
    path = tmp_path / "gate.toml"
    if isinstance(gate, bytes):
        path.write_bytes(gate)
    with pytest.raises(SystemExit) if args else contextlib.nullcontext():
        code = check.main([*args, "--gate", str(path)])
        assert code == 2
    err = capsys.readouterr().err
    assert said in err and "Traceback" not in err, err
    assert err.strip().splitlines()[-1].count(said) == 1


def test_recording_a_base_keeps_the_comments_and_adds_a_missing_line(tmp_path):
    path = tmp_path / "gate.toml"
    path.write_text("# the base\n")
    sha = check.record_base("HEAD", path)
    assert path.read_text() == f'# the base\nbase = "{sha}"\n' and check.recorded_base(path) == sha
    check.record_base("HEAD", path)
    assert path.read_text().count("base = ") == 1
