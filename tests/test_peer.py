"""The peer tool (Exudyn), when its optional extra is installed: same interface, same
mechanism, and an answer close to ours."""

from __future__ import annotations

import pytest

from qrbench.core.base import SolverError, get
from qrbench.core.signal import relative_errors
from qrbench.peers.exudyn_ancf import ExudynANCF, axial_stiffness


def test_refuses_what_it_does_not_model(S1):
    with pytest.raises(SolverError, match="free-tip"):
        ExudynANCF().integrate(S1, (4,), 1e-4, 10, None, None, 1.0)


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


@pytest.mark.parametrize("case, elements, dt, tol", [
    ("S0", "8", 5e-5, 0.02),
    # L0 in in-lbf-s, with 16 elements: Exudyn's default Newton tolerance fails there
    ("L0", "16", 2e-6, 0.01),
])  # fmt: skip
def test_exudyn_model_agrees_with_ours(request, case, elements, dt, tol):
    """One revolution to the end, close to fem."""
    pytest.importorskip("exudyn")
    mech = request.getfixturevalue(case)
    peer = get("exudyn")().solve(mech, elements, dt, mech.period, sample_dt=1e-4)
    ours = get("fem")().solve(mech, "8,6", min(dt, 5e-6), mech.period, sample_dt=1e-4)
    err = relative_errors(peer.t, peer.v_tip, ours.t, ours.v_tip)[0]
    print(f"{case}: exudyn {elements} ANCF elements vs fem over one revolution: {err:.4f}")
    assert peer.completed and err < tol
