"""Structural damping (Mechanism eta, c: Kelvin-Voigt EI (v_xxxx + eta v_txxxx) and external
c v_t): the free decay of each mode against zeta_k = eta omega_k / 2 + c / (2 rhoA omega_k),
the Floquet map with damping, galerkin against fem, and one line for what a method does not
model (fem: the Kelvin-Voigt term of moving nodes; the finite differences: both)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sl

from qrbench.cli import main
from qrbench.core import fem, floquet
from qrbench.core.base import SolverError, get
from qrbench.core.signal import relative_errors

ETA, C = 1e-5, 60.0  # about 1 % of critical on S0's first two modes


def decay_ratio(t, q, omega):
    """zeta from the envelope of a free decay: the fitted log slope of its peaks / omega."""
    peaks = np.nonzero((q[1:-1] > q[:-2]) & (q[1:-1] >= q[2:]))[0] + 1
    slope = np.polyfit(t[peaks], np.log(q[peaks]), 1)[0]
    return -slope / omega


def frozen_modes(name, mech, n):
    """(omega, mode shapes as states) of the frozen semi-discrete system, lowest first."""
    if name == "galerkin":
        omega = np.sqrt(get("galerkin")().table(mech, int(n)).at(mech.H)["Omega2"])
        return omega, np.eye(int(n))
    M, K = fem.frozen_matrices(mech, fem.MovingNodeFEM.parse_grid(n), mech.H)
    w2, V = sl.eigh(K, M)
    return np.sqrt(w2), V


@pytest.mark.parametrize("mode", [0, 1])
@pytest.mark.parametrize("name, grid, damping", [
    ("galerkin", "3", {"eta": ETA, "c": C}), ("galerkin", "3", {"eta": ETA}),
    ("fem", "6,4", {"c": C}),
])  # fmt: skip
def test_free_decay_is_the_closed_form(S0, name, grid, damping, mode):
    mech = S0.with_(**damping)
    omega, shapes = frozen_modes(name, mech, grid)
    omega = omega[mode]
    zeta = mech.eta * omega / 2 + mech.c / (2 * mech.rhoA * omega)
    dt = 2 * np.pi / omega / 200
    steps = round(30 * 2 * np.pi / omega / dt)  # 30 periods of the mode
    state = np.r_[1e-4 * shapes[:, mode], np.zeros(shapes.shape[0])]
    samples = np.arange(steps + 1, dtype=np.int64)
    s = get(name)(time_order=4)
    _, tip, diverged = s.advance(mech, grid, dt, steps, state, samples, frozen_x1=mech.H)
    found = decay_ratio(samples * dt, np.abs(tip), omega)
    print(f"{name} {damping} mode {mode + 1}: zeta {found:.6f} against {zeta:.6f}")
    assert not diverged and abs(found / zeta - 1.0) < 0.01


def test_galerkin_and_fem_agree_with_external_damping(S0):
    """The moving basis' and the moving nodes' damping terms, against each other: as close
    as without damping (about 1e-4 for these grids), while damping moves the response by
    about 7 %."""
    mech = S0.with_(c=C)
    T = 5 * S0.period
    runs = {(name, m.c): get(name)(time_order=4).solve(m, grid, 5e-6, T, samples=2001)
            for name, grid in (("galerkin", "6"), ("fem", "8,6")) for m in (mech, S0)}

    def err(a, b):
        return relative_errors(a.t, a.v_tip, b.t, b.v_tip)[0]
    damped = err(runs["galerkin", C], runs["fem", C])
    plain = err(runs["galerkin", 0.0], runs["fem", 0.0])
    moved = err(runs["galerkin", C], runs["galerkin", 0.0])
    print(f"galerkin vs fem: {damped:.2e} damped, {plain:.2e} undamped; damping moves {moved:.3f}")
    assert damped < 2 * plain and moved > 0.02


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


@pytest.mark.parametrize("name, grid, field", [
    ("fem", "3,3", "eta"), ("fdm-fixed", "36", "c"), ("fdm-variable", "14,14", "eta"),
])  # fmt: skip
def test_methods_refuse_the_damping_they_do_not_model(S0, capsys, name, grid, field):
    with pytest.raises(SolverError, match=f"does not model structural damping {field}"):
        get(name)().solve(S0.with_(**{field: 1e-5}), grid, 5e-6, 0.01)
    assert main(["run", "--case", "S0", "--solver", name, "--grid", grid, "--dt", "5e-6",
                 "--set", f"{field}=1e-5", "--revolutions", "0.1"]) == 2  # fmt: skip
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
