"""Resolved-rate control over actuator lengths and trajectory tracking.

- `ResolvedRateController(model, dt, **options).step(q, reference) -> ControlStep`: the tip
  task, then the posture (limits: ccik.control.limits; Python solvers: ccik.control.qp).
- `ResolvedRateController(model, dt, tasks=[...], constraints=[...])` -> TaskStep: tasks as
  objects (ccik.control.tasks), configuration-dependent limits such as `ObstacleAvoidance`
  (ccik.control.obstacles). Every controller is one assembled statement of its stages
  (ccik.control.assemble) and the lexicographic stage driver (ccik.control.stages).
- `Trajectory`, `load_trajectory(name_or_path)` (problems/trajectories/*.toml).
- `track(model, trajectory, controller, plant=None) -> TrackingResult` (.ok, .verdict; an
  out-of-reach trajectory raises `UnreachableTrajectoryError` before the run).
"""

from .controller import ResolvedRateController
from .step import ControlStep, TaskStep
from .limits import (LengthBounds, LengthRateLimit, Limit, LimitSet, LinearConstraint, PressureBounds,
                     PressureRateLimit, SumConstraint, robot_limits)
from .reference import Reference
from .assemble import ConfigurationLimit
from .obstacles import ObstacleAvoidance
from .obstacle_scene import ObstacleScene, load_obstacle_scene, load_obstacles
from .tasks import ActuatorEffort, BackbonePoint, Posture, Task, TipPointing, TipPose, TipPosition

__all__ = [
    "ResolvedRateController", "ControlStep", "TaskStep", "Reference", "Limit", "LimitSet", "LengthBounds",
    "PressureBounds", "LengthRateLimit", "PressureRateLimit", "SumConstraint", "LinearConstraint",
    "robot_limits", "track", "TrackingResult", "UnreachableTrajectoryError", "Trajectory", "load_trajectory", "bundled_trajectories",
    "make_plant", "Task", "TipPosition", "TipPose", "TipPointing", "BackbonePoint", "Posture", "ActuatorEffort",
    "ConfigurationLimit", "ObstacleAvoidance", "ObstacleScene", "load_obstacle_scene", "load_obstacles",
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
