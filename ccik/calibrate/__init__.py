"""Calibration: identify a robot's geometry, actuator maps and measurement frame from measured
tips (`calibrate`), with identifiability, standard errors and cross-validation.

    data = ccik.load_measurements("tips.csv")        # or ccik.Measurements(pressures=..., tip_positions=...)
    result = ccik.calibrate(robot, data, model="allen")
    print(result.summary()); result.save("fitted.toml"); result.plot("calibration.png")
"""

from .adequacy import Adequacy
from .fit import calibrate
from .measurements import Measurements, load_measurements, write_measurements_csv
from .parameters import DEFAULT_PARAMETERS, GROUPS, layout_for
from .result import CalibrationResult, ParameterEstimate
from .synthetic import SyntheticData, synthetic_measurements

__all__ = ["calibrate", "Adequacy", "Measurements", "load_measurements", "write_measurements_csv", "CalibrationResult",
           "ParameterEstimate", "SyntheticData", "synthetic_measurements", "layout_for", "DEFAULT_PARAMETERS",
           "GROUPS"]


# `ccik.calibrate` names both this package and the function: once the package is imported,
# Python binds the package to `ccik.calibrate`, so the package itself forwards calls.
import sys as _sys
import types as _types


class _CallablePackage(_types.ModuleType):
    def __call__(self, *args, **kwargs) -> CalibrationResult:
        """ccik.calibrate(robot, data, model="allen", parameters=None, **options): see calibrate."""
        return calibrate(*args, **kwargs)


_sys.modules[__name__].__class__ = _CallablePackage
