"""ccik: kinematics and control of multisection constant-curvature continuum robots.

All quantities are SI: metres, radians, pascals, seconds. See README.md and docs/conventions.md.
"""

from .actuators import AffineActuator, PolynomialActuator
from .errors import CcikError, RobotFileError, SingularConfigurationError
from .model import MODEL_NAMES, Model, make_model
from . import rod_model as _rod_model  # registers "cosserat" with make_model
from .robot import Robot, Section
from .robot_file import bundled_robots, load_robot

__version__ = "0.1.0"

# Names provided by the heavier subpackages, imported on first use so that `import ccik` stays fast.
_LAZY = {
    "solve_ik": "ccik.ik", "IKResult": "ccik.ik", "PositionTarget": "ccik.ik", "PoseTarget": "ccik.ik",
    "PointingTarget": "ccik.ik",
    "ResolvedRateController": "ccik.control", "ControlStep": "ccik.control",
    "track": "ccik.control", "TrackingResult": "ccik.control", "Trajectory": "ccik.control",
    "load_trajectory": "ccik.control",
    "ObstacleAvoidance": "ccik.control", "TipPosition": "ccik.control", "BackbonePoint": "ccik.control",
    "calibrate": "ccik.calibrate", "Measurements": "ccik.calibrate", "load_measurements": "ccik.calibrate",
    "CalibrationResult": "ccik.calibrate",
}


def __getattr__(name):
    import importlib

    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    if name in _SUBPACKAGES:
        return importlib.import_module(f"ccik.{name}")
    raise AttributeError(f"module 'ccik' has no attribute {name!r}")

_SUBPACKAGES = ("codegen", "compare", "ik", "control", "calibrate", "batch")

__all__ = [
    "AffineActuator", "PolynomialActuator", "CcikError", "RobotFileError", "SingularConfigurationError",
    "MODEL_NAMES", "Model", "make_model", "Robot", "Section", "bundled_robots", "load_robot", "__version__",
    *_LAZY, *_SUBPACKAGES,
]


def __dir__():
    return sorted(set(globals()) | set(__all__))
