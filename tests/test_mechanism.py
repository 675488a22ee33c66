"""Case files: the built-in cases load, and every rule of the model gets one clear line and
exit code 2 from the CLI, never a traceback."""

from __future__ import annotations

import math
import re

import pytest

from qrbench.cases import BUILTIN, load_case
from qrbench.cli.main import main
from qrbench.solvers.mechanism import Mechanism, MechanismError

GOOD = {
    "units": '"SI"', "L": "1.0", "H": "0.59997", "r": "0.0059997", "D": "1.2",
    "EI": "36456.0", "rhoA": "7.15", "theta_dot": "100.0",
}  # fmt: skip


def write_case(tmp_path, **changes):
    fields = {**GOOD, **changes}
    lines = [f"{k} = {v}" for k, v in fields.items() if v is not None]
    path = tmp_path / "case.toml"
    path.write_text("[mechanism]\n" + "\n".join(lines) + "\n")
    return path


def test_builtin_cases_match_the_paper():
    S0, S1, L0 = (load_case(n) for n in BUILTIN)
    assert S0.EI == pytest.approx(0.7e11 * 0.5208e-6)
    assert S0.a == pytest.approx(71.4055, abs=5e-5)  # docs/MODEL.md
    assert S0.r / S0.H == pytest.approx(0.01)
    assert (S0.m_BC, S0.m_C, S1.m_BC, S1.m_C) == (0.0, 0.0, 8.58, 0.5)
    assert L0.rhoA == pytest.approx(0.000725 * 0.4531)
    assert (L0.units, L0.length_unit, L0.theta_dot) == ("in-lbf-s", "in", 90.0)


def test_mechanism_is_immutable(S0):
    with pytest.raises(AttributeError):
        S0.L = 2.0
    assert S0.with_(theta_dot=50.0).theta_dot == 50.0 and S0.theta_dot == 100.0


BAD = [
    ({"L": "0.0"}, "L: must be > 0"),
    ({"L": "-1.0"}, "L: must be > 0"),
    ({"H": "0.0"}, "H: must be > 0"),
    ({"r": "-0.1"}, "r: must be > 0"),
    ({"D": "0.0"}, "D: must be > 0"),
    ({"EI": "-5.0"}, "EI: must be > 0"),
    ({"rhoA": "0.0"}, "rhoA: must be > 0"),
    ({"m_BC": "-1.0"}, "m_BC: must be >= 0"),
    ({"m_C": "-0.5"}, "m_C: must be >= 0"),
    ({"EI": "nan"}, "EI: must be finite"),
    ({"theta_dot": "inf"}, "theta_dot: must be finite"),
    ({"r": "0.7"}, "r: must be < H"),
    ({"H": "0.995", "r": "0.0099"}, "H + r: must be < L"),
    ({"D": "0.00001"}, "D: must be >= L(1 - cos phi_max)"),
    ({"colour": '"red"'}, "colour: unknown key"),
    ({"L": '"long"'}, "L: must be a number"),
    ({"m_C": "true"}, "m_C: must be a number"),
    ({"units": "3"}, "units: must be a string"),
    ({"units": '"furlongs"'}, "units: must be one of"),
    ({"EI": None}, "EI: missing"),
    ({"E": "7e10"}, "EI: give either EI or E and I"),
]


@pytest.mark.parametrize("changes, message", BAD, ids=[m.split(":")[0] + str(i)
                                                       for i, (_, m) in enumerate(BAD)])
def test_bad_case_exits_2_with_one_line(tmp_path, capsys, changes, message):
    path = write_case(tmp_path, **changes)
    with pytest.raises(MechanismError, match=re.escape(message)):
        Mechanism.from_toml(path)
    rc = main(["run", "--case", str(path), "--solver", "fdm-variable", "--grid", "6,6",
               "--dt", "5e-6"])  # fmt: skip
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and message in err and "Traceback" not in err


def test_e_and_i_or_rho_and_a_combine(tmp_path):
    path = write_case(tmp_path, EI=None, E="0.7e11", I="0.5208e-6")
    assert Mechanism.from_toml(path).EI == pytest.approx(36456.0)


def test_file_problems_are_one_line(tmp_path, capsys):
    bad = tmp_path / "broken.toml"
    bad.write_text("[mechanism\nL = 1")
    for case in (str(bad), str(tmp_path / "missing.toml"), "S9"):
        rc = main(["plan", "--case", case, "--solver", "fdm-fixed", "--dt", "5e-6"])
        err = capsys.readouterr().err
        assert rc == 2 and err.count("\n") == 1, err


def test_d_rule_uses_the_largest_swing():
    m = load_case("L0")
    reach = m.L * (1.0 - math.cos(math.asin(m.r / m.H)))
    assert reach == pytest.approx(0.684, abs=1e-3)
    with pytest.raises(MechanismError, match="D: must be"):
        m.with_(D=0.99 * reach)
