"""Resolved-rate control over actuator lengths and trajectory tracking.

- `ResolvedRateController(model, dt, **options).step(q, reference) -> ControlStep`
  (QP: ccik.control.formulation; limits: ccik.control.limits; solvers: ccik.control.qp).
- `Trajectory`, `load_trajectory(name_or_path)` (problems/trajectories/*.toml).
- `track(model, trajectory, controller, plant=None) -> TrackingResult` (.ok, .verdict; an
  out-of-reach trajectory raises `UnreachableTrajectoryError` before the run).
"""

from .controller import ControlStep, ResolvedRateController
from .limits import (LengthBounds, LengthRateLimit, Limit, LimitSet, LinearConstraint, PressureBounds,
                     PressureRateLimit, SumConstraint, robot_limits)
from .reference import Reference

__all__ = [
    "ResolvedRateController", "ControlStep", "Reference", "Limit", "LimitSet", "LengthBounds",
    "PressureBounds", "LengthRateLimit", "PressureRateLimit", "SumConstraint", "LinearConstraint",
    "robot_limits", "track", "TrackingResult", "UnreachableTrajectoryError", "Trajectory", "load_trajectory", "bundled_trajectories",
    "make_plant",
]


def __getattr__(name):
    if name in ("Trajectory", "load_trajectory", "bundled_trajectories"):
        from . import trajectory
        return getattr(trajectory, name)
    if name in ("track", "TrackingResult", "UnreachableTrajectoryError"):
        from . import tracking
        return getattr(tracking, name)
    if name == "make_plant":
        from . import plant
        return plant.make_plant
    raise AttributeError(f"module 'ccik.control' has no attribute {name!r}")
