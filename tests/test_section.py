"""The rod's section (docs/MODEL.md, section 10): a case file's optional [section] turns the
moments into outer-fibre stresses and a margin against an allowable stress, in ``run``'s
table and summary and in a sweep's safe band; without it there are moments only."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from qrbench.cases import case_path, load_case
from qrbench.cli.main import main
from qrbench.records.identity import case_digest
from qrbench.solvers.mechanism import MechanismError
from qrbench.solvers.section import Section, load_section

SECTION = "\n[section]\nc = 0.025\nsigma_allow = 150e6\n"


@pytest.fixture
def sectioned(tmp_path):
    """S1 with E and I, and a section by its outer fibre's distance and an allowable."""
    text = case_path("S1").read_text()
    path = tmp_path / "mine.toml"
    path.write_text(text + SECTION)
    return path


def test_a_section_by_its_modulus_or_its_fibre_distance_and_every_fault_in_one_line(
        sectioned, tmp_path):  # fmt: skip
    section = load_section(sectioned)
    assert section.Z == pytest.approx(0.5208e-6 / 0.025) and section.sigma_allow == 150e6
    assert section.margin(1e3) == pytest.approx(150e6 / (1e3 / section.Z) - 1.0)
    assert Section.from_dict({"Z": 2e-5}).margin(1e3) is None  # no allowable: no margin
    assert load_section(case_path("S1")) is None
    # the section changes no dynamics: the case's identity is the same with it
    assert case_digest(load_case(str(sectioned))) == case_digest(load_case("S1"))
    for table, said in (({"Z": 1e-5, "c": 0.01}, "give either Z or c"),
                        ({"c": 0.01}, "section.c: needs I"),
                        ({"Z": -1.0}, "section.Z: must be a positive finite number"),
                        ({"sigma_allow": 1e8}, "section: needs Z, or c with I"),
                        ({"Z": 1e-5, "S": 1.0}, "section.S: unknown key")):  # fmt: skip
        with pytest.raises(MechanismError, match=said):
            Section.from_dict(table)


def test_run_gives_the_stresses_and_the_margin_of_a_case_with_a_section(sectioned, tmp_path,
                                                                         capsys):  # fmt: skip
    """sigma_J and sigma_max are M_J / Z and M_max / Z in every row; the summary's largest
    stress and margin follow from the largest moment; the JSON carries both."""
    out = tmp_path / "r.csv"
    args = ["run", "--case", str(sectioned), "--solver", "fem", "--grid", "6,4", "--dt", "5e-5",
            "--revolutions", "1", "--loads", "--out", str(out)]
    assert main(args) == 0
    line = capsys.readouterr().out.splitlines()[-1]
    table, Z = pd.read_csv(out), load_section(sectioned).Z
    # the table holds 10 digits (%.10g)
    assert np.allclose(table["sigma_J"], table["M_J"] / Z, rtol=1e-8, atol=0.0)
    assert np.allclose(table["sigma_max"], table["M_max"] / Z, rtol=1e-8, atol=0.0)
    peak = table["M_max"].abs().max() / Z
    assert f"max |sigma| {peak:.6g} Pa (margin {150e6 / peak - 1.0:+.3g} against" in line
    assert main([*args, "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["max_abs_sigma"] == pytest.approx(peak, rel=1e-9)
    assert summary["sigma_margin"] == pytest.approx(150e6 / peak - 1.0, rel=1e-9)
    assert main(args[:-3] + ["--out", str(out)]) == 0  # the table without loads replaces it
    assert list(pd.read_csv(out).columns) == ["t", "v_tip", "x1"]


def test_a_bad_section_is_one_line_before_the_run(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(case_path("S1").read_text() + "\n[section]\nc = 0.01\nZ = 1e-5\n")
    assert main(["run", "--case", str(path), "--solver", "fem", "--grid", "6,4", "--dt",
                 "5e-5", "--loads"]) == 2  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "section: give either Z or c" in err[0], err


def test_a_sweeps_stress_limit_is_the_moment_limit_of_its_section(sectioned, tmp_path, capsys):
    """``--safe-below sigma=S`` gives the band of the moment limit Z S over the sweep's rows;
    a case without a section is refused in one line, before any point runs."""
    from qrbench.reports.studies import sweep_safe_zones

    out = tmp_path / "s.csv"
    args = ["sweep", "--case", str(sectioned), "--solver", "fem", "--grid", "4,3", "--dt",
            "5e-5", "--revolutions", "1", "--param", "theta_dot=60:140:40", "--out", str(out),
            "--workers", "1"]  # fmt: skip
    assert main([*args, "--safe-below", "sigma=1.5e7"]) == 0
    by_stress = capsys.readouterr().out.strip().splitlines()[-1]
    band = sweep_safe_zones(pd.read_csv(out), "theta_dot", {"M": 1.5e7 * load_section(sectioned).Z})
    assert band not in ("none", "60-140")  # the limit falls inside the range
    assert by_stress == ("safe (completed, last revolution's sigma <= 1.5e+07 Pa) at "
                         f"theta_dot [rad/s]: {band}")  # fmt: skip
    plain = ["S1" if a == str(sectioned) else str(tmp_path / "t.csv") if a == str(out) else a
             for a in args]
    assert main([*plain, "--safe-below", "sigma=1.5e7"]) == 2
    assert "--safe-below sigma: S1 has no [section] table" in capsys.readouterr().err
    assert not (tmp_path / "t.csv").exists()
