"""Is a fitted actuator map physical? Warnings for the signature of a pressure-unit mistake.

A file whose pressures are in psi but labelled kPa (or the reverse) is fitted as well as the right
one: the gains absorb the factor. What gives it away is a gain far from nominal, data that use a
small part of the pressure limits, and a fitted map that takes the pressure limits to lengths no
muscle reaches.
"""

from __future__ import annotations

import numpy as np

from ..robot import ACTUATORS_PER_SECTION, Robot
from ..units import PRESSURE_UNITS

# A fitted gain (or a polynomial's slope c1) beyond this factor of nominal, either way, is a warning.
GAIN_FACTOR = 2.0
# Pressure data whose span (per section) is below this fraction of the limits are a warning.
SPAN_FRACTION = 0.25
# A fitted section length at a pressure limit outside [LOWER, UPPER]·L0 is not physical (the same
# box the fit allows L0 itself in, around nominal): such a fit is not ok.
LENGTH_RATIO = (0.5, 2.0)

_UNIT_HINT = ("check the pressure unit of the measurements: a mislabelled unit scales every pressure by the "
              "units' ratio and the fitted gain by its inverse (psi read as kPa: ×6.9)")


def _slope(actuator) -> float:
    """The map's gain [m/Pa] (affine) or first coefficient (polynomial)."""
    return float(actuator.gain) if actuator.is_affine else float(actuator.coefficients[0])


def check_actuator_maps(nominal: Robot, fitted: Robot | None, pressures: np.ndarray) -> tuple[list[str], str]:
    """(warning notes, failure reason or "") of a pressure calibration.

    Notes (the fit stays ok): a section's fitted slope more than GAIN_FACTOR times from nominal,
    or pressure data spanning less than SPAN_FRACTION of its limits. Failure: the fitted map takes
    the section's pressure limits to lengths outside LENGTH_RATIO·L0, which the saved robot's
    length limits would inherit.
    """
    notes, failures = [], []
    if fitted is None:
        return notes, ""
    f = PRESSURE_UNITS.get(nominal.pressure_unit or "Pa", 1.0)
    unit = nominal.pressure_unit or "Pa"
    for i, (s0, s1) in enumerate(zip(nominal.sections, fitted.sections)):
        if s0.actuator is None or s1.actuator is None:
            continue
        lo, hi = s0.actuator.pressure_limits
        cols = pressures[:, ACTUATORS_PER_SECTION * i:ACTUATORS_PER_SECTION * (i + 1)]
        span = float(cols.max() - cols.min())
        problems = []
        label = f"gain[{i}]" if s0.actuator.is_affine else f"coefficient[{i}][1]"
        g0, g1 = _slope(s0.actuator), _slope(s1.actuator)
        if g0 > 0 and g1 > 0 and not (1.0 / GAIN_FACTOR <= g1 / g0 <= GAIN_FACTOR):
            problems.append(f"{label} moved by a factor {g1 / g0:.3g} from nominal (more than {GAIN_FACTOR:g}×)")
        if hi > lo and span < SPAN_FRACTION * (hi - lo):
            problems.append(f"its pressures span {span / f:.4g} {unit}, {100 * span / (hi - lo):.0f} % of the "
                            f"limits [{lo / f:g}, {hi / f:g}] {unit}")
        if problems:
            notes.append(f"warning: section {i}: {' and '.join(problems)}; {_UNIT_HINT}")
        L0 = s1.rest_length
        lengths = L0 + np.asarray(s1.actuator.extension(np.array([lo, hi])), dtype=float)
        if not (np.isfinite(lengths).all() and LENGTH_RATIO[0] * L0 <= lengths.min()
                and lengths.max() <= LENGTH_RATIO[1] * L0):
            failures.append(f"section {i}: [{lengths.min():.4g}, {lengths.max():.4g}] m for L0 = {L0:.4g} m")
    failure = ""
    if failures:
        failure = (f"the fitted actuator maps take the pressure limits to lengths outside "
                   f"{LENGTH_RATIO[0]:g}–{LENGTH_RATIO[1]:g} L0, not a physical muscle ({'; '.join(failures)}): "
                   f"{_UNIT_HINT}")
    return notes, failure
