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
        if s0.actuators is None or s1.actuators is None:
            continue
        shared = s0.actuators_shared and s1.actuators_shared
        problems, spans = [], []
        for k in range(1 if shared else ACTUATORS_PER_SECTION):  # one map, or each muscle's own
            a0, a1 = s0.actuators[k], s1.actuators[k]
            j = ACTUATORS_PER_SECTION * i + k
            lo, hi = a0.pressure_limits
            cols = pressures[:, ACTUATORS_PER_SECTION * i:ACTUATORS_PER_SECTION * (i + 1)] if shared \
                else pressures[:, j:j + 1]
            span = float(cols.max() - cols.min())
            if shared:
                label = f"gain[{i}]" if a0.is_affine else f"coefficient[{i}][1]"
            else:
                label = f"muscle_gain[{j}]" if a0.is_affine else f"muscle_coefficient[{j}][1]"
            g0, g1 = _slope(a0), _slope(a1)
            if g0 > 0 and g1 > 0 and not (1.0 / GAIN_FACTOR <= g1 / g0 <= GAIN_FACTOR):
                problems.append(f"{label} moved by a factor {g1 / g0:.3g} from nominal (more than {GAIN_FACTOR:g}×)")
            if hi > lo and span < SPAN_FRACTION * (hi - lo):
                spans.append(f"{span / f:.4g} {unit}, {100 * span / (hi - lo):.0f} % of the limits "
                             f"[{lo / f:g}, {hi / f:g}] {unit}" + ("" if shared else f" (muscle {j})"))
            L0 = s1.rest_length
            lengths = L0 + np.asarray(a1.extension(np.array([lo, hi])), dtype=float)
            if not (np.isfinite(lengths).all() and LENGTH_RATIO[0] * L0 <= lengths.min()
                    and lengths.max() <= LENGTH_RATIO[1] * L0):
                failures.append(f"section {i}{'' if shared else f' muscle {j}'}: [{lengths.min():.4g}, "
                                f"{lengths.max():.4g}] m for L0 = {L0:.4g} m")
        if spans:
            problems.append("its pressures span " + "; ".join(spans))
        if problems:
            notes.append(f"warning: section {i}: {' and '.join(problems)}; {_UNIT_HINT}")
    failure = ""
    if failures:
        failure = (f"the fitted actuator maps take the pressure limits to lengths outside "
                   f"{LENGTH_RATIO[0]:g}–{LENGTH_RATIO[1]:g} L0, not a physical muscle ({'; '.join(failures)}): "
                   f"{_UNIT_HINT}")
    return notes, failure


# Moves from the robot file that no real robot makes, so that a fit reaching them absorbs what the
# model cannot represent (e.g. gravity's sag): a marker offset beyond a tape measure's error (and
# beyond the synthetic generator's 3 cm), a rest length or radius off by tens of per cent. Each
# must also be significant: more than SIGNIFICANCE standard errors.
MARKER_MOVE = 0.04  # [m], per axis
REST_LENGTH_CHANGE = 0.20  # relative
RADIUS_CHANGE = 0.25  # relative
SIGNIFICANCE = 3.0


def implausible_moves(parameters) -> list[str]:
    """One phrase per fitted parameter (ParameterEstimate) that moved implausibly far from the
    robot file's value, naming it with its change and standard error."""
    out = []
    for p in parameters:
        if p.status != "fitted":
            continue
        group = p.name.split("[", 1)[0]
        move = p.fitted - p.nominal
        se = p.standard_error if np.isfinite(p.standard_error) else 0.0
        significant = abs(move) > SIGNIFICANCE * se
        if group == "marker_offset" and abs(move) > MARKER_MOVE and significant:
            out.append(f"{p.name} {move * 1e3:+.1f} mm from the robot file's {p.nominal * 1e3:.1f} mm "
                       f"(standard error {se * 1e3:.2g} mm)")
        elif group in ("rest_length", "radius", "actuator_radius") and p.nominal > 0 and significant and \
                abs(move) > (REST_LENGTH_CHANGE if group == "rest_length" else RADIUS_CHANGE) * p.nominal:
            out.append(f"{p.name} {100 * move / p.nominal:+.0f} % ({p.nominal * 1e3:.4g} → {p.fitted * 1e3:.4g} mm, "
                       f"standard error {se * 1e3:.2g} mm)")
    return out
