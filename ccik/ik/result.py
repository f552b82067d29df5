"""`IKResult`: what `solve_ik` returns."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class IKResult:
    """Outcome of `solve_ik`. q is always within every limit of the robot, also when
    success is False (then it is the closest point found to the target).

    q: actuator lengths [m], (n,).
    pressures: actuator pressures [Pa] at q, (n,), or None unless every section has a pressure model
        (a robot that mixes pressure-driven and length-driven sections gets None).
    success: position_error ≤ tol_position and (for pose/pointing targets) orientation_error ≤
        tol_orientation.
    position_error: |p(q) − p*| [m] (NaN if the model is undefined at q, see status).
    orientation_error: geodesic angle between tip and target rotation [rad] for pose targets, the
        angle between tip and target z axes for pointing targets, None for position targets.
    iterations: LM (or IPOPT) iterations summed over all starts.
    restarts: starts after the first (0 if the first start succeeded).
    time_s: wall time of the call [s].
    status: human-readable outcome.
    solver: "lm" (compiled C or numpy fallback, see `backend`) or "ipopt".
    """

    q: np.ndarray
    pressures: np.ndarray | None
    success: bool
    position_error: float
    orientation_error: float | None
    iterations: int
    restarts: int
    time_s: float
    status: str
    solver: str = "lm"
    backend: str = ""
