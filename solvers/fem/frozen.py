"""The moving-node FEM's matrices as arrays at one kinematic frame, dense or sparse: for the
frozen-joint checks, the top frequency of a grid (the stability verdict, the Floquet step
count) and scipy's method of lines."""

from __future__ import annotations

import math

import numpy as np

from qrbench.solvers.fem.matrices import BW, assemble, constants, free_dofs
from qrbench.solvers.kinematics import frozen_frame, kin_params
from qrbench.solvers.mechanism import Mechanism


def _band_entries(nd: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(row i, band column BW + j - i, dense column j) of every band entry of an nd x nd
    matrix with |i - j| <= BW."""
    rows = np.repeat(np.arange(nd), 2 * BW + 1)
    offsets = np.tile(np.arange(2 * BW + 1), nd)
    cols = rows + offsets - BW
    inside = (cols >= 0) & (cols < nd)
    return rows[inside], offsets[inside], cols[inside]


def band_to_dense(band: np.ndarray) -> np.ndarray:
    """Band storage band[i, BW + j - i] -> dense A[i, j] (scipy-mol's Jacobian takes it often)."""
    i, o, j = _band_entries(band.shape[0])
    A = np.zeros((band.shape[0],) * 2)
    A[i, j] = band[i, o]
    return A


def matrices(grid, kin: np.ndarray, fr, sparse: bool = False):
    """Dense M, D, K of M z_tt + D z_t + K z = f over the free DOFs at the frame ``fr``
    (``kinematics.frame``) of the mechanism's ``kin_params``; ``sparse``: as scipy CSR
    matrices, in memory and time proportional to the elements."""
    n1, n2 = grid
    c1, c2 = constants(n1, n2)
    nd = 2 * (n1 + n2 + 1)
    free = free_dofs(n1, n2)
    zero = np.zeros(nd + 2 * BW)
    out = []
    for weights in ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)):
        S = np.zeros((nd, 2 * BW + 1))
        assemble(c1, c2, n1, n2, kin, fr, *weights, zero, zero, S, np.zeros(nd),
                 np.zeros((9, 4)))  # fmt: skip
        out.append(_band_to_sparse(S)[free][:, free] if sparse else
                   band_to_dense(S)[np.ix_(free, free)])  # fmt: skip
    return out[0], out[1], out[2]


def _band_to_sparse(band: np.ndarray):
    from scipy.sparse import csr_matrix

    i, o, j = _band_entries(band.shape[0])
    return csr_matrix((band[i, o], (i, j)), shape=(band.shape[0],) * 2)


def frozen_matrices(mech: Mechanism, grid, x1: float, tip_mass: float = 0.0,
                    sparse: bool = False):  # fmt: skip
    """Mass and stiffness over the free DOFs with the joint frozen at x1 (rates zero),
    dense or (``sparse``) CSR."""
    M, _, K = matrices(grid, kin_params(mech), frozen_frame(x1, tip_mass), sparse)
    return M, K


DENSE_EIGEN_DOFS = 400  # above this many DOFs the top frequency comes from ARPACK


def omega_max(mech: Mechanism, grid) -> float:
    """The highest natural frequency [rad/s] of the grid with the joint frozen at its mean
    position H: K x = w^2 M x, both symmetric, M positive definite. Dense for small grids;
    beyond DENSE_EIGEN_DOFS by Lanczos on the sparse matrices (a dense eigensolve's time
    and memory grow as the cube and square of the size; ``tests/test_fem.py`` checks that
    the two agree where both run)."""
    if 2 * sum(grid) <= DENSE_EIGEN_DOFS:
        M, K = frozen_matrices(mech, grid, mech.H)
        return math.sqrt(max(np.linalg.eigvals(np.linalg.solve(M, K)).real))
    from scipy.sparse.linalg import eigsh

    M, K = frozen_matrices(mech, grid, mech.H, sparse=True)
    top = eigsh(K.tocsc(), k=1, M=M.tocsc(), which="LA", return_eigenvectors=False)[0]
    return math.sqrt(top)
