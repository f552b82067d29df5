"""ccik: kinematics and control of multisection constant-curvature continuum robots.

All quantities are SI: metres, radians, pascals, seconds. See README.md and docs/conventions.md.
"""

from .actuators import AffineActuator, PolynomialActuator
from .errors import CcikError, RobotFileError, SingularConfigurationError
from .model import MODEL_NAMES, Model, make_model
from .robot import Robot, Section
from .robot_file import bundled_robots, load_robot

__version__ = "0.1.0"

__all__ = [
    "AffineActuator", "PolynomialActuator", "CcikError", "RobotFileError", "SingularConfigurationError",
    "MODEL_NAMES", "Model", "make_model", "Robot", "Section", "bundled_robots", "load_robot",
]
