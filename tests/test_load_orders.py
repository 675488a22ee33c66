"""Each quantity's observed convergence order per method (docs/MODEL.md, section 10): a
moment from cubic Hermite elements converges at h^2 where the tip converges at h^4, and the
variationally consistent joint force at h^3; the variable grid's one-sided stencils and the
Galerkin modal sums converge at about 2 in every load. The ranges are what the theory
gives, widened for the pre-asymptotic rungs these ladders can afford."""

from __future__ import annotations

from orders import LoadOrder


class TestFEM(LoadOrder):
    solver = "fem"
    ladder = ("4,3", "6,4", "8,6")  # the tip's error at 16,12 reaches the reference's
    steps = 20000  # the time error far below the spatial (Newmark of order 4)
    orders = {"v_tip": (3.5, 5.0), "M_J": (1.8, 2.3), "M_max": (1.8, 2.3), "R_J": (2.6, 3.3),
              "T_A": (2.6, 3.4)}  # fmt: skip


class TestVariableGrid(LoadOrder):
    solver = "fdm-variable"
    ladder = ("12,8", "24,16", "48,32")
    orders = {"M_J": (1.6, 2.3), "R_J": (1.5, 2.3), "T_A": (1.4, 2.3)}


class TestGalerkin(LoadOrder):
    solver = "galerkin"
    ladder = ("4", "8", "16")  # h is 1 / modes
    steps = 20000
    orders = {"M_J": (1.6, 2.3), "R_J": (1.6, 2.3), "T_A": (1.6, 2.3)}
