"""Inverse kinematics: `solve_ik(model, target, q0=None, **options) -> IKResult`.

Modules: targets (PositionTarget, PoseTarget, PointingTarget), residual (task residuals and
exact Jacobians), qp (numpy step and projection QPs), lm (the LM algorithm, numpy), compiled
(the same algorithm in C, csrc/ccik_ik.c), ipopt (CasADi nlpsol reference), solve (solve_ik).
"""

from .result import IKResult
from .solve import solve_ik
from .targets import PointingTarget, PoseTarget, PositionTarget, nearest_rotation

__all__ = ["solve_ik", "IKResult", "PositionTarget", "PoseTarget", "PointingTarget", "nearest_rotation"]
