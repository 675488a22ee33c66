"""Structural damping (Mechanism eta, c: Kelvin-Voigt EI (v_xxxx + eta v_txxxx) and external
c v_t): the free decay of each mode against zeta_k = eta omega_k / 2 + c / (2 rhoA omega_k),
the Floquet map with damping, and one line for the methods that do not model it yet."""

from __future__ import annotations

import numpy as np
import pytest

from qrbench.cli import main
from qrbench.core import floquet
from qrbench.core.base import SolverError, get

ETA, C = 1e-5, 60.0  # about 1 % of critical on S0's first two modes


def decay_ratio(t, q, omega):
    """zeta from the envelope of a free decay: the fitted log slope of its peaks / omega."""
    peaks = np.nonzero((q[1:-1] > q[:-2]) & (q[1:-1] >= q[2:]))[0] + 1
    slope = np.polyfit(t[peaks], np.log(q[peaks]), 1)[0]
    return -slope / omega


@pytest.mark.parametrize("mode", [0, 1])
def test_galerkin_free_decay_is_the_closed_form(S0, mode):
    mech = S0.with_(eta=ETA, c=C)
    g = get("galerkin")(time_order=4)
    n = 3
    omega = np.sqrt(g.table(mech, n).at(mech.H)["Omega2"])[mode]
    zeta = ETA * omega / 2 + C / (2 * mech.rhoA * omega)
    dt = 2 * np.pi / omega / 200
    steps = round(30 * 2 * np.pi / omega / dt)  # 30 periods of the mode
    state = np.zeros(2 * n)
    state[mode] = 1e-4
    samples = np.arange(steps + 1, dtype=np.int64)
    _, tip, diverged = g.advance(mech, str(n), dt, steps, state, samples, frozen_x1=mech.H)
    found = decay_ratio(samples * dt, np.abs(tip), omega)
    print(f"mode {mode + 1}: zeta {found:.5f} against {zeta:.5f}")
    assert not diverged and abs(found / zeta - 1.0) < 0.01


def test_damping_makes_every_floquet_multiplier_decay_and_the_run_settle(S0):
    """With damping the period map contracts (spectral radius < 1 by the damping of the
    slowest mode over a period), and a long run settles on the periodic response that
    shooting gives."""
    mech = S0.with_(eta=ETA, c=C)
    g = get("galerkin")()
    pm = floquet.period_map(g, mech, "2", 400)
    undamped = floquet.period_map(g, S0, "2", 400).spectral_radius
    assert undamped == pytest.approx(1.0, abs=1e-9)
    assert pm.spectral_radius < 0.9  # zeta 0.9 % at omega_1 = 858 rad/s over 62.8 ms: 0.61
    _, periodic = floquet.periodic_tip(g, mech, "2", pm)
    revs = 30
    samples = np.arange(revs * 400 - 400, revs * 400 + 1, dtype=np.int64)
    _, tip, _ = g.advance(mech, "2", pm.dt, revs * 400, np.zeros(4), samples)
    assert np.abs(tip - periodic).max() < 1e-3 * np.abs(periodic).max()


@pytest.mark.parametrize("name, grid", [("fem", "3,3"), ("fdm-fixed", "36"),
                                        ("fdm-variable", "14,14")])  # fmt: skip
def test_methods_without_damping_refuse_it(S0, capsys, name, grid):
    with pytest.raises(SolverError, match="does not model structural damping"):
        get(name)().solve(S0.with_(c=C), grid, 5e-6, 0.01)
    assert main(["run", "--case", "S0", "--solver", name, "--grid", grid, "--dt", "5e-6",
                 "--set", f"eta={ETA}", "--revolutions", "0.1"]) == 2  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "does not model structural damping" in err


def test_negative_damping_is_refused(S0):
    with pytest.raises(ValueError, match="eta: must be >= 0"):
        S0.with_(eta=-1e-6)


def test_the_curvature_rate_table_is_consistent(S0):
    """Gamma_ij = int EI Y_i'' dY_j''/dx1: since int EI Y_i'' Y_j'' = omega_i^2 delta_ij for
    every x1, Gamma + Gamma^T is diagonal, d(omega^2)/dx1; and int EI Y''^2 is omega^2."""
    from qrbench.core import galerkin

    d = 1e-4 * S0.L
    q = galerkin.modal_quantities(S0, S0.H, 4)
    rate = (galerkin.modal_quantities(S0, S0.H + d, 4)["Omega2"]
            - galerkin.modal_quantities(S0, S0.H - d, 4)["Omega2"]) / (2 * d)  # fmt: skip
    sym = q["Gamma"] + q["Gamma"].T
    np.testing.assert_allclose(sym, np.diag(rate), atol=1e-4 * np.abs(rate).max())
