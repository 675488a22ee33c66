"""exudyn: the mechanism in a general flexible-multibody code, for comparison.

Exudyn (PyPI ``exudyn``, optional extra ``pip install .[peers]``) models the rod with planar
ANCF cable elements (``ObjectANCFCable2D``, n over L), pins it at O, drives the crank pin J
on its circle by prescribed coordinates, and lets J slide along the cable
(``ObjectJointSliding2D``). The rod starts rotating rigidly with the kinematics' phi_t(0),
so v = v_t = 0 in the rotating frame, as for our solvers. Exudyn integrates with its
generalized-alpha solver at the step dt, its Newton iterations to the relative tolerance
``newton_rtol`` (an option; Exudyn's own 1e-8 costs S0 many times the time of 1e-6 for a
small change in the history, and on L0 with 16 elements is never reached, which is why L0
failed with DYNAMIC SOLVER FAILED). Its cable is extensible: the axial stiffness is that of
a solid round aluminium rod with the case's EI and rhoA (``axial_stiffness``), stiff enough
that stretching is negligible; the density is taken in the case's units (in kg/m^3 on L0's
in-lbf-s it made the rod some 1e7 times too stiff axially). The tip deflection in the
rotating frame is v = (B - O) . e_j(phi), with phi the angle of the line O-J.

With a link and slider (S1) the link BC is a rigid body (``ObjectRigidBody2D``: mass m_BC,
inertia m_BC D^2 / 12) pinned to the cable's tip, and the slider C a mass point m_C pinned
to the link's other end and held on a guide, with the load F along it. The paper's link
angle (16a), L sin phi = D sin beta, is no geometry a rigid link and a straight guide can
realize together with its T_BC and T_C (6)-(7); what those energies say is that link and
slider move with B across the rod, along the paper's X, carrying the load. So the guide is
the line through C perpendicular to O-A, with the link along it at theta = 0 (C a distance
D from B on the paper's +X side): to first order in phi the tip then carries M = m_BC + m_C
and the inertial load (m_BC + m_C) L phi_tt of our tip row (13h); the two models differ at
order phi (S1: phi <= 0.01).
"""

from __future__ import annotations

import math

import numpy as np

from qrbench.solvers.base import Raw, Solver, SolverError, Verdict
from qrbench.solvers.hints import Hints
from qrbench.solvers.kinematics import kinematics
from qrbench.solvers.loop import stop_flag
from qrbench.solvers.mechanism import Mechanism

# aluminium's density in each unit system, for the axial stiffness only: kg/m^3, and
# lbf s^2/in^4 (1 lbf s^2/in^4 = 175.1268 kg / (0.0254 m)^3 = 1.068688e7 kg/m^3)
DENSITY = {"SI": 2700.0, "in-lbf-s": 2700.0 / 1.068688e7}


def available() -> bool:
    try:
        import exudyn  # noqa: F401
    except ImportError:
        return False
    return True


class ExudynANCF(Solver):
    """Exudyn ANCF cable with a sliding joint; grid spec ``n`` (elements over L)."""

    name = "exudyn"
    grid_fields = ("elements",)
    grid_help = "'n' (ANCF cable elements over L, e.g. '16')"
    min_grid = (2,)
    plan_bound = 64
    options = {"newton_rtol": 1e-6}
    hints = Hints(search_options={"newton_rtol": (1e-6, 1e-4)}, depends_on=("exudyn",))

    def stability(self, mech: Mechanism, grid, dt: float) -> Verdict:
        """Exudyn's implicit generalized-alpha: no step limit of its own."""
        return Verdict(stable=True, criteria={}, dt_max=math.inf)

    def integrate(self, mech, grid, dt, n_steps, sample_steps, snap_steps, v_bound) -> Raw:
        if not available():
            raise SolverError("exudyn: not installed (pip install .[peers])")
        import exudyn as exu
        from exudyn import itemInterface as ei
        from exudyn.beams import GenerateBeamElementsAlongLine, GenerateSlidingJoint

        (n,) = grid
        L, H, r, td = mech.L, mech.H, mech.r, mech.theta_dot
        phi_t0 = r * td / (H + r)
        SC = exu.SystemContainer()
        mbs = SC.AddSystem()
        cable = ei.ObjectANCFCable2D(massPerLength=mech.rhoA, bendingStiffness=mech.EI,
                                     axialStiffness=axial_stiffness(mech),
                                     useReducedOrderIntegration=2)  # fmt: skip
        beam = GenerateBeamElementsAlongLine(mbs, [0, 0, 0], [0, L, 0], n, cable,
                                             groundConstraintsStart=[1, 1, 0, 0])  # fmt: skip
        nodes, elements = beam["nodes"], beam["elements"]
        for node in nodes:  # rigid rotation about O: velocity s phi_t e_j, slope rate phi_t e_j
            s = mbs.GetNodeParameter(node, "referenceCoordinates")[1]
            mbs.SetNodeParameter(node, "initialVelocities", [s * phi_t0, 0.0, phi_t0, 0.0])
        # the crank pin J, on its circle: x = r sin(theta), y = H + r cos(theta)
        nJ = mbs.AddNode(ei.NodePoint2D(referenceCoordinates=[0.0, H + r],
                                        initialVelocities=[r * td, 0.0]))  # fmt: skip
        mbs.AddObject(ei.ObjectMassPoint2D(mass=1e-3 * mech.rhoA * L, nodeNumber=nJ))
        nG = mbs.AddNode(ei.NodePointGround(referenceCoordinates=[0, 0, 0]))
        mG = mbs.AddMarker(ei.MarkerNodeCoordinate(nodeNumber=nG, coordinate=0))
        for k, f in ((0, lambda mbs, t, i, off: r * math.sin(td * t)),
                     (1, lambda mbs, t, i, off: r * math.cos(td * t) - r)):  # fmt: skip
            mJ_k = mbs.AddMarker(ei.MarkerNodeCoordinate(nodeNumber=nJ, coordinate=k))
            mbs.AddObject(ei.CoordinateConstraint(markerNumbers=[mG, mJ_k], offsetUserFunction=f))
        if mech.m_BC or mech.m_C or mech.F:
            link_and_slider(mbs, ei, mech, nodes[-1], mG, L * phi_t0)
        mJ = mbs.AddMarker(ei.MarkerNodePosition(nodeNumber=nJ))
        le = L / n
        index = min(int((H + r) / le), n - 1)
        GenerateSlidingJoint(mbs, elements, mJ, localMarkerIndexOfStartCable=index,
                             slidingCoordinateStartPosition=(H + r) - index * le)  # fmt: skip
        sensor = mbs.AddSensor(ei.SensorNode(nodeNumber=nodes[-1], storeInternal=True,
                                             outputVariableType=exu.OutputVariableType.Position))
        mbs.Assemble()
        sims = exu.SimulationSettings()
        sims.timeIntegration.endTime = n_steps * dt
        sims.timeIntegration.numberOfSteps = n_steps
        sims.timeIntegration.verboseMode = 0
        sims.timeIntegration.newton.relativeTolerance = self.opts["newton_rtol"]
        sims.solution.file.write = False
        sims.solution.sensors.writePeriod = dt
        sims.show.computationTime = False
        sims.show.statistics = False
        stopped, stop = [], stop_flag()

        def after_step(mbs, t: float) -> bool:
            # the step reached, for the progress line of a long run; False ends the run
            # after this step when the user asked to stop (Ctrl-C)
            stop[1] = int(t / dt + 0.5)
            if stop[0]:
                stopped.append(t)
            return not stop[0]

        mbs.SetPostStepUserFunction(after_step)
        out_tip = np.full(sample_steps.size, np.nan)
        try:
            ok = exu.SolveDynamic(mbs, sims) is not False  # False: DYNAMIC SOLVER FAILED
        except Exception as exc:  # noqa: BLE001 - exudyn raises its own kinds
            raise SolverError(f"exudyn: the dynamic solver failed ({exc})") from None
        if not ok and not stopped:  # Newton gave up: a failure of the tool, not a divergence
            raise SolverError("exudyn: the dynamic solver failed (DYNAMIC SOLVER FAILED)")
        data = np.asarray(mbs.GetSensorStoredData(sensor), dtype=float)
        t, x, y = data[:, 0], data[:, 1], data[:, 2]
        phi = kinematics(mech, t).phi
        v = x * np.cos(phi) - y * np.sin(phi)  # (B - O) . e_j
        finite = np.isfinite(v) & (np.abs(v) <= v_bound)
        # the first bad sample ends the usable history
        last = int(np.argmin(finite)) - 1 if not finite.all() else t.size - 1
        done = int(np.floor(t[last] / dt + 1e-6)) if last >= 0 else 0
        reached = sample_steps <= done
        out_tip[reached] = np.interp(sample_steps[reached] * dt, t[: last + 1], v[: last + 1])
        diverged = done < n_steps and not stopped
        empty = np.zeros((0, 1))
        return Raw(out_tip, min(done, n_steps), diverged, empty, empty)


def link_and_slider(mbs, ei, mech: Mechanism, tip_node: int, ground_marker: int,
                    speed: float) -> None:  # fmt: skip
    """The rigid link from the cable's tip B = (0, L) to C = (-D, L) (the paper's X is
    Exudyn's -x) and the slider C on the horizontal guide through it, both moving at the
    tip's initial ``speed`` along x (the rod's rigid rotation at t = 0); a massless part
    gets a millionth of the rod's mass (Exudyn's mass matrix must be regular)."""
    L, D = mech.L, mech.D
    tiny = 1e-6 * mech.rhoA * L
    m_BC = max(mech.m_BC, tiny)
    n_link = mbs.AddNode(ei.NodeRigidBody2D(referenceCoordinates=[-D / 2, L, 0.0],
                                            initialVelocities=[speed, 0.0, 0.0]))  # fmt: skip
    link = mbs.AddObject(ei.ObjectRigidBody2D(mass=m_BC, inertia=m_BC * D**2 / 12,
                                              nodeNumber=n_link))  # fmt: skip
    n_C = mbs.AddNode(ei.NodePoint2D(referenceCoordinates=[-D, L], initialVelocities=[speed, 0.0]))
    mbs.AddObject(ei.ObjectMassPoint2D(mass=max(mech.m_C, tiny), nodeNumber=n_C))
    for body_end, other in ((D / 2, ei.MarkerNodePosition(nodeNumber=tip_node)),
                            (-D / 2, ei.MarkerNodePosition(nodeNumber=n_C))):  # fmt: skip
        end = mbs.AddMarker(ei.MarkerBodyPosition(bodyNumber=link, localPosition=[body_end, 0, 0]))
        mbs.AddObject(ei.ObjectJointRevolute2D(markerNumbers=[mbs.AddMarker(other), end]))
    on_guide = mbs.AddMarker(ei.MarkerNodeCoordinate(nodeNumber=n_C, coordinate=1))
    mbs.AddObject(ei.CoordinateConstraint(markerNumbers=[ground_marker, on_guide]))
    if mech.F:  # delta W = F delta X_C (10), X = -x
        mbs.AddLoad(ei.LoadForceVector(markerNumber=mbs.AddMarker(
            ei.MarkerNodePosition(nodeNumber=n_C)), loadVector=[-mech.F, 0.0, 0.0]))


def axial_stiffness(mech: Mechanism) -> float:
    """E A of a solid round rod with the case's EI and rhoA: A = rhoA / DENSITY and
    I = A^2 / (4 pi), so E A = 4 pi EI / A (1.7e8 N for S0; aluminium gives 1.9e8 N)."""
    A = mech.rhoA / DENSITY[mech.units]
    return 4.0 * math.pi * mech.EI / A
