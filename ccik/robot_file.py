"""Reading robot descriptions from TOML files (problems/robots/*.toml).

A file declares its units (`length_unit`, `pressure_unit`, `angle_unit`); values are converted
to SI on load. Every error names the file and the field.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from .actuators import AffineActuator, PolynomialActuator
from .errors import RobotFileError
from .problems import PROBLEMS_DIR, bundled_names, resolve
from .robot import Robot, Section
from .units import si_factor

ROBOTS_DIR = PROBLEMS_DIR / "robots"

_TOP_KEYS = {"name", "description", "length_unit", "pressure_unit", "angle_unit", "section"}
_SECTION_KEYS = {
    "name", "rest_length", "radius", "offset", "extensible", "length_limits",
    "length_rate_limit", "n_disks", "actuator",
}
_ACTUATOR_KEYS = {"model", "gain", "coefficients", "reference_pressure", "pressure_limits", "pressure_rate_limit"}


def bundled_robots() -> list[str]:
    """Names of the robots shipped in problems/robots."""
    return bundled_names(ROBOTS_DIR)


def load_robot(name_or_path: str | Path) -> Robot:
    """Load a bundled robot by name ("octarm", "tdcr2") or a TOML file by path."""
    path = resolve(name_or_path, ROBOTS_DIR, "robot")
    try:
        text = path.read_text()
    except OSError as exc:
        raise ValueError(f"cannot read robot file {path}: {exc.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise RobotFileError(str(path), "<syntax>", f"not valid TOML: {exc}") from None
    return robot_from_dict(data, source=str(path))


def robot_from_dict(data: dict, source: str = "<dict>") -> Robot:
    """Build a Robot from the parsed contents of a robot file."""
    fail = lambda field, problem: RobotFileError(source, field, problem)  # noqa: E731
    _reject_unknown(data, _TOP_KEYS, "", fail)

    units = {}
    for kind, default in (("length", "m"), ("pressure", "Pa"), ("angle", "rad")):
        unit = data.get(f"{kind}_unit", default)
        try:
            units[kind] = si_factor(kind, unit)
        except KeyError as exc:
            raise fail(f"{kind}_unit", str(exc.args[0])) from None
    to_m, to_pa, to_rad = units["length"], units["pressure"], units["angle"]

    raw_sections = data.get("section")
    if not isinstance(raw_sections, list) or not raw_sections:
        raise fail("section", "missing: a robot needs at least one [[section]] table")

    sections = []
    for i, raw in enumerate(raw_sections):
        where = f"section[{i}]"
        _reject_unknown(raw, _SECTION_KEYS, where + ".", fail)
        for key in ("rest_length", "radius"):
            if key not in raw:
                raise fail(f"{where}.{key}", "missing")
            value = _number(raw[key], f"{where}.{key}", fail)
            if not value > 0:
                raise fail(f"{where}.{key}", f"must be positive, got {raw[key]}")
        actuator = None
        if "actuator" in raw:
            actuator = _actuator(raw["actuator"], f"{where}.actuator", to_m, to_pa, fail)
        limits = raw.get("length_limits")
        if limits is not None:
            limits = _limits(limits, f"{where}.length_limits", fail, scale=to_m)
        extensible = raw.get("extensible", True)
        if not isinstance(extensible, bool):
            raise fail(f"{where}.extensible", f"must be true or false, got {extensible!r}")
        rate = _number(raw.get("length_rate_limit", math.inf), f"{where}.length_rate_limit", fail)
        if not rate > 0:
            raise fail(f"{where}.length_rate_limit", f"must be positive, got {rate}")
        n_disks = raw.get("n_disks", 0)
        if not isinstance(n_disks, int) or isinstance(n_disks, bool) or n_disks < 0:
            raise fail(f"{where}.n_disks", f"must be a non-negative integer, got {n_disks!r}")
        try:
            sections.append(
                Section(
                    rest_length=raw["rest_length"] * to_m,
                    radius=raw["radius"] * to_m,
                    offset=_number(raw.get("offset", 0.0), f"{where}.offset", fail) * to_rad,
                    extensible=extensible,
                    length_limits=limits,
                    actuator=actuator,
                    length_rate_limit=rate * to_m,
                    n_disks=n_disks,
                    name=str(raw.get("name", f"section{i}")),
                )
            )
        except ValueError as exc:
            field = str(exc).split(" ", 1)[0]
            field = field if field in _SECTION_KEYS else "<section>"
            raise fail(f"{where}.{field}", str(exc)) from None
    return Robot(
        sections=sections,
        name=str(data.get("name", Path(source).stem)),
        description=str(data.get("description", "")),
        pressure_unit=data.get("pressure_unit", "Pa"),
        source=source,
    )


def _reject_unknown(table, allowed, prefix, fail):
    if not isinstance(table, dict):
        raise fail(prefix.rstrip(".") or "<top>", "must be a table")
    for key in table:
        if key not in allowed:
            raise fail(prefix + key, f"unknown field (allowed: {', '.join(sorted(allowed))})")


def _number(value, field, fail) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise fail(field, f"must be a number, got {value!r}")
    value = float(value)
    if math.isnan(value):
        raise fail(field, "must not be NaN")
    return value


def _limits(value, field, fail, scale):
    if not isinstance(value, list) or len(value) != 2:
        raise fail(field, f"must be [min, max], got {value!r}")
    lo, hi = (_number(v, field, fail) * scale for v in value)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise fail(field, "must be finite")
    if not lo < hi:
        raise fail(field, f"needs min < max, got {value}")
    return lo, hi


def _actuator(raw, where, to_m, to_pa, fail):
    _reject_unknown(raw, _ACTUATOR_KEYS, where + ".", fail)
    model = raw.get("model", "affine")
    if "pressure_limits" not in raw:
        raise fail(f"{where}.pressure_limits", "missing")
    p_lim = _limits(raw["pressure_limits"], f"{where}.pressure_limits", fail, scale=to_pa)
    p0 = _number(raw.get("reference_pressure", 0.0), f"{where}.reference_pressure", fail) * to_pa
    rate = _number(raw.get("pressure_rate_limit", math.inf), f"{where}.pressure_rate_limit", fail)
    if not rate > 0:
        raise fail(f"{where}.pressure_rate_limit", f"must be positive, got {rate}")
    rate *= to_pa
    try:
        if model == "affine":
            if "gain" not in raw:
                raise fail(f"{where}.gain", "missing (length per pressure unit)")
            gain = _number(raw["gain"], f"{where}.gain", fail) * to_m / to_pa
            if not gain > 0:
                raise fail(f"{where}.gain", f"must be positive (extensor muscle), got {raw['gain']}")
            return AffineActuator(gain=gain, pressure_limits=p_lim, reference_pressure=p0, pressure_rate_limit=rate)
        if model == "polynomial":
            coeffs = raw.get("coefficients")
            if not isinstance(coeffs, list) or not coeffs:
                raise fail(f"{where}.coefficients", "missing: a list c_1..c_K of length_unit/pressure_unit^k")
            coeffs = [
                _number(c, f"{where}.coefficients[{k}]", fail) * to_m / to_pa ** (k + 1) for k, c in enumerate(coeffs)
            ]
            return PolynomialActuator(coefficients=tuple(coeffs), pressure_limits=p_lim, reference_pressure=p0,
                                      pressure_rate_limit=rate)
    except ValueError as exc:
        if isinstance(exc, RobotFileError):
            raise
        raise fail(f"{where}.model", str(exc)) from None
    raise fail(f"{where}.model", f"unknown actuator model '{model}' (known: affine, polynomial)")
