"""What a solve returns and how a solver refuses: the predicted stability (``Verdict``), the
raw output of a time loop (``Raw``), the ``Solution`` every method returns, and the one-line
``SolverError``."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from qrbench.solvers.loads import Loads


class SolverError(ValueError):
    """Bad grid, option or request; the message is one line for the user."""


@dataclass(frozen=True)
class Verdict:
    """A solver's predicted stability for (mechanism, grid, dt).

    ``criteria`` holds the dimensionless criterion numbers (e.g. ``mu_f``), ``checks`` the
    pass/fail conditions that do not depend on dt (e.g. ``geometry_ok``), ``violated`` one
    line per failed condition, and ``dt_max`` the largest stable time step [s] for the grid
    (``inf`` for an unconditionally stable scheme, 0 when no dt helps).
    """

    stable: bool
    criteria: dict[str, float] = field(default_factory=dict)
    checks: dict[str, bool] = field(default_factory=dict)
    violated: tuple[str, ...] = ()
    dt_max: float = math.inf


@dataclass
class Solution:
    """What every solver returns. Times in s, deflections in the case's length unit.

    ``x_snap``/``v_snap`` (snapshots x nodes) hold v over physical x at ``t_snap`` when
    snapshots were requested. After a divergence the arrays end at the last finite sample.
    """

    t: np.ndarray
    v_tip: np.ndarray
    x1: np.ndarray
    status: str  # "completed", "diverged" or "interrupted"
    t_diverged: float | None
    steps: int
    cpu_s: float
    compile_s: float
    units: str
    setup_s: float = 0.0  # one-off work before the time loop (e.g. modal tables), untimed
    # CPU time [s] of making the snapshots' rod profiles after the solve (not in cpu_s)
    snapshot_s: float = 0.0
    max_abs_v_tip: float = math.nan  # over every step taken, not only the samples
    t_snap: np.ndarray | None = None
    x_snap: np.ndarray | None = None
    v_snap: np.ndarray | None = None
    # max |v_tip| past SMALL_DEFLECTION of L: the linear small-deflection model no longer
    # describes the rod (near a resonance, say), whatever the numbers
    beyond_model_range: bool = False
    # the loads at the samples, asked for with ``loads`` (None: not asked for, or the
    # method reports none), and the CPU time [s] of making them after the solve
    loads: Loads | None = None
    loads_s: float = 0.0

    @property
    def completed(self) -> bool:
        return self.status == "completed"


@dataclass
class Raw:
    """What ``integrate`` hands back: samples at the requested steps, and where it stopped.

    Fields (the first two required):
        v_tip: v(L) [length unit] at each requested sample step (NaN where not reached)
        steps_done: the steps taken (n_steps unless it stopped early)
        diverged: stopped by the divergence rule (a non-finite value or |v| > v_bound) [False]
        x_snap, v_snap: whole-rod profiles (snapshots x points) over physical x, or None
            when there are none or ``snap_state`` carries them for ``Solver.profiles`` [None]
        peak: max |v(L)| over every step taken [NaN: taken from the samples]
        snap_state: the solver's own state at each snapshot step (e.g. modal coordinates),
            from which ``profiles`` makes the whole-rod profiles after the timed solve [None]
    """

    v_tip: np.ndarray
    steps_done: int
    diverged: bool = False
    x_snap: np.ndarray | None = None
    v_snap: np.ndarray | None = None
    peak: float = math.nan
    snap_state: np.ndarray | None = None
