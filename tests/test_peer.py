"""The peers: Exudyn, when its optional extra is installed, and the method of lines on
scipy's integrators (scipy-mol). Same interface, same mechanism, and an answer close to
ours."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from qrbench.harness.matrix import bench_case
from qrbench.peers.exudyn_ancf import ExudynANCF, axial_stiffness
from qrbench.registry import get
from qrbench.solvers.base import SolverError
from qrbench.solvers.signal import relative_errors


def _vs_fem_on_its_grid(case: str, samples: int, **options) -> float:
    """scipy-mol on fem's grid 3,3 against fem itself at a twentieth of the sample interval
    (fourth order in time): the largest tip difference over the samples, relative."""
    c = bench_case(case)
    t_end = samples * c.sample_dt
    fem = get("fem")(time_order=4).solve(c.mech, "3,3", c.sample_dt / 20, t_end,
                                         sample_dt=c.sample_dt)  # fmt: skip
    mol = get("scipy-mol")(**options).solve(c.mech, "3,3", c.sample_dt, t_end,
                                            sample_dt=c.sample_dt)  # fmt: skip
    assert mol.completed and mol.t.size == fem.t.size == samples + 1
    return float(np.max(np.abs(mol.v_tip - fem.v_tip)) / np.max(np.abs(fem.v_tip)))


def test_scipy_mol_converges_to_fem_as_its_tolerance_tightens():
    """The same semi-discretization: Radau's difference from fem falls with rtol (seen:
    3.0e-4, 1.3e-6, 2.2e-7 on S0), down to the 1e-6 fem's own time error allows."""
    errs = [_vs_fem_on_its_grid("S0", 60, method="Radau", rtol=r) for r in (1e-4, 1e-6, 1e-8)]
    print("S0 Radau vs fem 3,3, rtol 1e-4, 1e-6, 1e-8:", ", ".join(f"{e:.2e}" for e in errs))
    assert errs[0] > 10 * errs[1] and errs[1] > errs[2] and errs[2] < 1e-6


@pytest.mark.parametrize("case, method", [("S1", "DOP853"), ("L0", "BDF")])
def test_scipy_mol_integrators_agree_on_every_case(case, method):
    """The tip balance (S1) and the in-lbf-s case (L0) through the other integrators."""
    err = _vs_fem_on_its_grid(case, 30, method=method, rtol=1e-8)
    print(f"{case} {method} vs fem 3,3: {err:.2e}")
    assert err < 1e-5


def test_scipy_mol_refuses_an_integrator_it_does_not_offer():
    with pytest.raises(SolverError, match="method: must be one of Radau, BDF, DOP853"):
        get("scipy-mol")(method="RK23")
    with pytest.raises(SolverError, match="rtol: must lie in"):
        get("scipy-mol")(rtol=0.0)


def test_refuses_what_it_does_not_model(S1):
    with pytest.raises(SolverError, match="does not model structural damping eta"):
        ExudynANCF().solve(dataclasses.replace(S1, eta=1e-5), "4", 1e-4, S1.period)


def test_missing_peer_is_one_clear_error(S0, monkeypatch):
    import qrbench.peers.exudyn_ancf as peer

    monkeypatch.setattr(peer, "available", lambda: False)
    with pytest.raises(SolverError, match="not installed"):
        ExudynANCF().integrate(S0, (4,), 1e-4, 10, None, None, 1.0)


def test_axial_stiffness_is_an_aluminium_rods(S0, L0):
    """In either unit system: on L0 (in-lbf-s) within a factor 2.5 of the case's own steel
    rod, E A = 3e7 psi x 0.4531 in^2 (a density left in kg/m^3 put it 1e7 times off)."""
    assert axial_stiffness(S0) == pytest.approx(0.7e11 * S0.rhoA / 2700.0, rel=0.1)
    assert 1.0 < axial_stiffness(L0) / (3e7 * 0.4531) < 2.5


@pytest.mark.parametrize("case, load, elements, dt, tol", [
    ("S0", 0.0, "8", 5e-5, 0.02),
    # the rigid link and slider as Exudyn bodies (seen: 4e-4), and a load on the slider
    # either way (it moves the largest deflection by 13 %; seen: 6e-4 and 4e-4)
    ("S1", 0.0, "8", 5e-5, 0.005),
    ("S1", 200.0, "8", 5e-5, 0.005),
    ("S1", -200.0, "8", 5e-5, 0.005),
    # L0 in in-lbf-s, with 16 elements: Exudyn's default Newton tolerance fails there
    ("L0", 0.0, "16", 2e-6, 0.01),
])  # fmt: skip
def test_exudyn_model_agrees_with_ours(request, case, load, elements, dt, tol):
    """One revolution to the end, close to fem."""
    pytest.importorskip("exudyn")
    mech = request.getfixturevalue(case)
    if load:
        mech = dataclasses.replace(mech, F=load)
    peer = get("exudyn")().solve(mech, elements, dt, mech.period, sample_dt=1e-4)
    ours = get("fem")().solve(mech, "8,6", min(dt, 5e-6), mech.period, sample_dt=1e-4)
    err = relative_errors(peer.t, peer.v_tip, ours.t, ours.v_tip)[0]
    print(f"{case}: exudyn {elements} ANCF elements vs fem over one revolution: {err:.4f}")
    assert peer.completed and err < tol
