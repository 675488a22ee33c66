"""The peer tool (Exudyn), when its optional extra is installed: same interface, same
mechanism, and an answer close to ours."""

from __future__ import annotations

import pytest

from qrbench.core.base import SolverError, get
from qrbench.core.signal import relative_errors
from qrbench.peers.exudyn_ancf import ExudynANCF, axial_stiffness


def test_refuses_what_it_does_not_model(S1, L0):
    with pytest.raises(SolverError, match="free-tip"):
        ExudynANCF().integrate(S1, (4,), 1e-4, 10, None, None, 1.0)
    with pytest.raises(SolverError, match="SI units"):
        ExudynANCF().integrate(L0, (4,), 1e-6, 10, None, None, 1.0)


def test_missing_peer_is_one_clear_error(S0, monkeypatch):
    import qrbench.peers.exudyn_ancf as peer

    monkeypatch.setattr(peer, "available", lambda: False)
    with pytest.raises(SolverError, match="not installed"):
        ExudynANCF().integrate(S0, (4,), 1e-4, 10, None, None, 1.0)


def test_axial_stiffness_is_an_aluminium_rods(S0):
    assert axial_stiffness(S0) == pytest.approx(0.7e11 * S0.rhoA / 2700.0, rel=0.1)


def test_exudyn_model_agrees_with_ours(S0):
    pytest.importorskip("exudyn")
    T = S0.period
    peer = get("exudyn")().solve(S0, "8", 5e-5, T, sample_dt=1e-4)
    ours = get("fem")().solve(S0, "8,6", 5e-6, T, sample_dt=1e-4)
    err = relative_errors(peer.t, peer.v_tip, ours.t, ours.v_tip)[0]
    print(f"exudyn 8 ANCF elements vs fem over one revolution: {err:.4f}")
    assert peer.completed and err < 0.02
