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


def test_exudyn_model_agrees_with_ours(S0):
    pytest.importorskip("exudyn")
    T = S0.period
    peer = get("exudyn")().solve(S0, "8", 5e-5, T, sample_dt=1e-4)
    ours = get("fem")().solve(S0, "8,6", 5e-6, T, sample_dt=1e-4)
    err = relative_errors(peer.t, peer.v_tip, ours.t, ours.v_tip)[0]
    print(f"exudyn 8 ANCF elements vs fem over one revolution: {err:.4f}")
    assert peer.completed and err < 0.02


def test_exudyn_runs_the_large_crank_too(L0):
    """L0 in in-lbf-s, with 16 elements (Exudyn's default Newton tolerance fails there):
    one revolution to the end, within 1 % of fem."""
    pytest.importorskip("exudyn")
    T = L0.period
    peer = get("exudyn")().solve(L0, "16", 2e-6, T, sample_dt=1e-4)
    ours = get("fem")().solve(L0, "8,6", 2e-6, T, sample_dt=1e-4)
    err = relative_errors(peer.t, peer.v_tip, ours.t, ours.v_tip)[0]
    print(f"exudyn 16 ANCF elements vs fem on L0 over one revolution: {err:.4f}")
    assert peer.completed and err < 0.01
