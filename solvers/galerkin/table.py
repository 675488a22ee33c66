"""The Galerkin method's modal table: the quantities of the overhanging-beam modes (``solvers
.overhang``) at a joint position by quadrature (mass and stiffness projections, x1-rates by
central differences), tabulated over the joint's travel on knots refined until a cubic
spline holds each to its tolerance, and the compiled interpolation the time loop reads."""

from __future__ import annotations

import functools

import numba
import numpy as np
from scipy.interpolate import CubicSpline

from qrbench.solvers.jit import JIT
from qrbench.solvers.mechanism import Mechanism
from qrbench.solvers.overhang import modes
from qrbench.solvers.results import SolverError
from qrbench.solvers.tip import reference_mass

QUAD = 48  # Gauss-Legendre points per region for the modal integrals


KNOTS = 41  # table knots over a joint range that is short against L, and more for a long one


DX1 = 1e-6  # relative step of the central difference in x1


MAX_KNOTS = 1700  # the table's knots are refined up to this many


# the spline error each table quantity is held to, relative to its largest entry: H, y1 and
# Gamma come from the x1-rates of the modes and enter multiplied by x1_t
TABLE_TOL = {"Omega2": 1e-5, "G": 1e-5, "a": 1e-5, "y": 1e-5, "H": 2e-4, "y1": 2e-4,
             "Gamma": 2e-4}  # fmt: skip


# |int rhoA Y_i Y_j + M_0 y_i y_j - delta_ij| every mode meets at every knot
ORTHO_TOL = 1e-8


@functools.cache
def _gauss_legendre(points: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on [-1, 1], computed once: a table evaluates
    thousands of joint positions."""
    g, w = np.polynomial.legendre.leggauss(points)
    g.flags.writeable = w.flags.writeable = False
    return g, w


def quadrature(mech: Mechanism, x1: float):
    """Points and weights over [0, L], Gauss-Legendre in each region, then the tip itself
    with weight 0 (so Y(L) comes out of the same evaluation)."""
    g, w = _gauss_legendre(QUAD)
    x = np.r_[0.5 * x1 * (g + 1), x1 + 0.5 * (mech.L - x1) * (g + 1), mech.L]
    wt = np.r_[0.5 * x1 * w, 0.5 * (mech.L - x1) * w, 0.0]
    return x, wt


def modal_quantities(mech: Mechanism, x1: float, count: int) -> dict[str, np.ndarray]:
    """Omega^2, G, H, a, y, y1 and Gamma at one joint position (see the module
    docstring), and ``ortho``: mode i's largest departure from orthonormality against modes
    0..i, by the same quadrature."""
    x, w = quadrature(mech, x1)
    m0 = reference_mass(mech)
    omega, Y, Yxx = modes(mech, x1, count, x, w, m0, curvature=True)
    h = DX1 * mech.L
    # the shapes at x1 +- h, evaluated at the same physical points x, normalized with the
    # quadrature of their own regions
    def shifted(x1s):
        xs, ws = quadrature(mech, x1s)
        _, Ys, Ysxx = modes(mech, x1s, count, np.r_[xs, x], np.r_[ws, np.zeros(x.size)], m0,
                            curvature=True, near=np.sqrt(omega / mech.a))  # fmt: skip
        return Ys[:, xs.size :], Ysxx[:, xs.size :]

    (Yp, Yp_xx), (Ym, Ym_xx) = shifted(x1 + h), shifted(x1 - h)
    dY, dYxx = (Yp - Ym) / (2.0 * h), (Yp_xx - Ym_xx) / (2.0 * h)
    rw = mech.rhoA * w
    gram = (Y * rw) @ Y.T + m0 * np.outer(Y[:, -1], Y[:, -1])
    return {
        "Omega2": omega**2,
        "G": (Y * rw) @ dY.T,
        "H": (dY * rw) @ dY.T,
        "a": Y @ (rw * x),
        "y": Y[:, -1],
        "y1": dY[:, -1],
        "Gamma": (Yxx * mech.EI * w) @ dYxx.T,
        "ortho": np.tril(np.abs(gram - np.eye(count))).max(axis=1),
    }


# the packed order of a table row: the two whose x1-derivative the equations use first
NAMES = ("G", "y1", "Omega2", "H", "a", "y", "Gamma")


MATRICES = ("G", "H", "Gamma")  # n x n; the others are one value per mode


@numba.njit(**JIT)
def offsets(n):
    """Where each of NAMES starts in a packed row for n modes (G, y1, Omega2, H, a, y,
    Gamma); the first n^2 + n entries are those whose x1-derivative is needed."""
    o_y1 = n * n
    o_om = o_y1 + n
    o_h = o_om + n
    o_a = o_h + n * n
    o_y = o_a + n
    return 0, o_y1, o_om, o_h, o_a, o_y, o_y + n


def packed(n: int) -> dict[str, slice]:
    """Where each of NAMES lies in a packed row for n modes (``offsets``, as slices)."""
    starts = (*offsets(n), 3 * n * n + 4 * n)
    return {k: slice(starts[i], starts[i + 1]) for i, k in enumerate(NAMES)}


class ModalTable:
    """The modal quantities on uniform knots over the joint's range, as cubic splines packed
    for the loop: coefficient array (4, knots - 1, Q) over a grid from ``lo`` with step
    ``dx``.

    The knots follow the modes: starting from KNOTS (more for a long stroke), the spacing is
    halved until the spline through every other knot, compared at the knots it skips,
    shows the table's own error (1/16 of that difference, the spline being fourth-order)
    below TABLE_TOL of each quantity's size; a table that stays unresolved at MAX_KNOTS, or
    modes that are no longer orthonormal to ORTHO_TOL, are refused (SolverError) with the
    measured cause."""

    def __init__(self, mech: Mechanism, count: int, knots: int | None = None):
        lo, hi = mech.H - mech.r, mech.H + mech.r
        if knots is None:
            knots = KNOTS + int(200 * (hi - lo) / mech.L)
        knots |= 1  # odd: every other knot spans the range (the resolution estimate)
        self.count, self.length = count, mech.L
        self.tip_mass = reference_mass(mech)
        rows = [modal_quantities(mech, x1, count) for x1 in np.linspace(lo, hi, knots)]
        while True:
            ortho = np.max([r["ortho"] for r in rows], axis=0)
            if ortho.max() > ORTHO_TOL:
                good = int(np.argmax(ortho > ORTHO_TOL))
                raise SolverError(
                    f"galerkin: {count} modes: mode {good + 1} departs from orthonormality "
                    f"by {ortho[good]:.1e} (> {ORTHO_TOL:g}) on this rod; at most {good} "
                    "modes resolve")  # fmt: skip
            self.knots = np.linspace(lo, hi, len(rows))
            self.flat = np.array([np.concatenate([r[k].ravel() for k in NAMES]) for r in rows])
            worst, error = self._resolution()
            if error <= 1.0:
                break
            if 2 * len(rows) - 1 > MAX_KNOTS:
                raise SolverError(
                    f"galerkin: {count} modes: the x1-table of {worst} is resolved to "
                    f"{error * TABLE_TOL[worst]:.1e} of its size (> {TABLE_TOL[worst]:g}) "
                    f"at {len(rows)} knots; fewer modes resolve")  # fmt: skip
            mids = 0.5 * (self.knots[:-1] + self.knots[1:])
            new = [modal_quantities(mech, x1, count) for x1 in mids]
            rows = [r for pair in zip(rows, new, strict=False) for r in pair] + rows[-1:]
        self.spline = CubicSpline(self.knots, self.flat, axis=0)
        self.coef = np.ascontiguousarray(self.spline.c)
        self.lo, self.dx = lo, self.knots[1] - self.knots[0]

    def _resolution(self) -> tuple[str, float]:
        """The quantity with the largest estimated spline error, and that error over its
        tolerance (<= 1: resolved)."""
        coarse = CubicSpline(self.knots[::2], self.flat[::2], axis=0)(self.knots[1::2])
        est = np.abs(coarse - self.flat[1::2]).max(axis=0) / 16.0
        parts = {k: (est[part].max(), np.abs(self.flat[:, part]).max())
                 for k, part in packed(self.count).items()}  # fmt: skip
        # a quantity that vanishes (G of one free-tip mode, its round-off aside) is held to
        # 1e-4 of the size its units give it (from the rod's length and the modes' own
        # quantities): the central difference in x1 leaves round-off of about 1e-11 there
        L, y, om2 = self.length, parts["y"][1], parts["Omega2"][1]
        natural = {"G": 1.0 / L, "H": 1.0 / L**2, "y1": y / L, "Gamma": om2 / L}
        worst, error = "", 0.0
        for k, (e, size) in parts.items():
            part = e / (max(size, 1e-4 * natural.get(k, 0.0), 1e-300) * TABLE_TOL[k])
            if part > error:
                worst, error = k, part
        return worst, error

    def at(self, x1: float) -> dict[str, np.ndarray]:
        """The interpolated quantities at x1 (for tests and snapshots)."""
        values, n = self.spline(x1), self.count
        return {k: values[part].reshape((n, n) if k in MATRICES else n)
                for k, part in packed(n).items()}  # fmt: skip


@numba.njit(**JIT)
def interpolate(coef, lo, dx, x1, n_val, n_der, val, der):
    """The values at x1 of the first ``n_val`` packed splines, and the x1-derivatives of the
    first ``n_der``."""
    i = min(max(int((x1 - lo) / dx), 0), coef.shape[1] - 1)
    u = x1 - (lo + i * dx)
    for q in range(n_val):
        c0, c1, c2, c3 = coef[0, i, q], coef[1, i, q], coef[2, i, q], coef[3, i, q]
        val[q] = ((c0 * u + c1) * u + c2) * u + c3
        if q < n_der:
            der[q] = (3.0 * c0 * u + 2.0 * c1) * u + c2
