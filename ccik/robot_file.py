"""Reading robot descriptions from TOML files (problems/robots/*.toml).

A file declares its units (`length_unit`, `pressure_unit`, `angle_unit`); values are converted
to SI on load. Every error names the file and the field.
"""

from __future__ import annotations

import math
import re
import sys
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from .actuators import MAX_COEFFICIENTS, AffineActuator, PolynomialActuator
from .errors import RobotFileError
from .bundled import PROBLEMS_DIR, bundled_names, resolve
from .robot import Robot, Section
from .units import ANGLE_UNITS, LENGTH_UNITS, PRESSURE_UNITS, si_factor

ROBOTS_DIR = PROBLEMS_DIR / "robots"

_TOP_KEYS = {"name", "description", "length_unit", "pressure_unit", "angle_unit", "section", "tendon_routing"}
_SECTION_KEYS = {
    "name", "rest_length", "radius", "offset", "extensible", "length_limits",
    "length_rate_limit", "n_disks", "actuator", "actuators", "bending_stiffness", "linear_weight",
    "actuator_angles", "n_actuators", "tendon_routing",
}
_ACTUATOR_KEYS = {"model", "gain", "coefficients", "reference_pressure", "pressure_limits", "pressure_rate_limit"}


def bundled_robots() -> list[str]:
    """Names of the robots shipped in problems/robots."""
    return bundled_names(ROBOTS_DIR)


def load_robot(name_or_path: str | Path) -> Robot:
    """Load a bundled robot by name ("octarm", "tdcr2") or a TOML file by path."""
    if not isinstance(name_or_path, (str, Path)):
        raise ValueError(f"load_robot needs a robot name or a path, got {type(name_or_path).__name__}")
    if not str(name_or_path).strip():
        raise ValueError("load_robot needs a robot name or a path, got an empty string")
    path = resolve(name_or_path, ROBOTS_DIR, "robot")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ValueError(f"cannot read robot file {path}: {exc.strerror}") from None
    try:
        text = raw.decode("utf-8").removeprefix("\ufeff")  # a byte-order mark is not an error
    except UnicodeDecodeError as exc:
        raise RobotFileError(str(path), "<encoding>",
                             f"not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise RobotFileError(str(path), "<syntax>", f"not valid TOML: {exc}") from None
    return robot_from_dict(data, source=str(path))


# The unit each field is given in (a field not listed here is unitless).
_LENGTH_FIELDS = ("rest_length", "radius", "length_limits", "length_rate_limit", "bending_stiffness",
                  "linear_weight")
# Mechanics (the rod model's): forces are in newtons, lengths in the file's length_unit, so
# bending_stiffness is N·length_unit² and linear_weight is N per length_unit (of rest length).
_PRESSURE_FIELDS = ("pressure_limits", "reference_pressure", "pressure_rate_limit", "gain", "coefficients")


def robot_from_dict(data: dict, source: str = "<dict>") -> Robot:
    """Build a Robot from the parsed contents of a robot file."""
    fail = lambda field, problem: RobotFileError(source, field, problem)  # noqa: E731
    _reject_unknown(data, _TOP_KEYS, "", fail)
    for key in ("name", "description"):
        if key in data and not isinstance(data[key], str):
            raise fail(key, f"must be a string, got {data[key]!r}")

    raw_sections = data.get("section")
    if raw_sections is None:
        raise fail("section", "missing: a robot needs at least one [[section]] table")
    if not isinstance(raw_sections, list) or not all(isinstance(t, dict) for t in raw_sections):
        raise fail("section", f"must be an array of [[section]] tables, got {raw_sections!r}")
    if not raw_sections:
        raise fail("section", "empty: a robot needs at least one [[section]] table")
    for i, raw in enumerate(raw_sections):
        _reject_unknown(raw, _SECTION_KEYS, f"section[{i}].", fail)
        if "actuator" in raw:
            _reject_unknown(raw["actuator"], _ACTUATOR_KEYS, f"section[{i}].actuator.", fail)
        if "actuators" in raw:
            if "actuator" in raw:
                raise fail(f"section[{i}].actuators", "give either one [section.actuator] table (shared by the "
                                                      "three muscles) or three [[section.actuators]] tables "
                                                      "(one per muscle), not both")
            tables = raw["actuators"]
            m = _count(raw)
            if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
                raise fail(f"section[{i}].actuators", f"must be {m} [[section.actuators]] tables (one per muscle), "
                                                      f"got {tables!r}")
            if len(tables) != m:
                raise fail(f"section[{i}].actuators", f"needs exactly {m} [[section.actuators]] tables "
                                                      f"(one per muscle, as the section has {m} actuators), "
                                                      f"got {len(tables)}")
            for k, t in enumerate(tables):
                _reject_unknown(t, _ACTUATOR_KEYS, f"section[{i}].actuators[{k}].", fail)

    # A quantity without a declared unit is refused: silently taking 60 as radians, 6 as Pa or
    # 200 as metres gives a plausible-looking wrong robot.
    units = {}
    for kind, table in (("length", LENGTH_UNITS), ("pressure", PRESSURE_UNITS), ("angle", ANGLE_UNITS)):
        key = f"{kind}_unit"
        if key not in data:
            user = _first_use(raw_sections, kind)
            if user is not None:
                raise fail(key, f"missing: {user} is {'an' if kind == 'angle' else 'a'} {kind}; declare its unit, e.g. {key} = "
                                f"\"{next(iter(table))}\" (one of {', '.join(table)})")
            units[kind] = None
            continue
        unit = data[key]
        if not isinstance(unit, str):
            raise fail(key, f"must be a string naming a unit ({', '.join(table)}), got {unit!r}")
        try:
            units[kind] = si_factor(kind, unit)
        except KeyError as exc:
            raise fail(key, str(exc.args[0])) from None
    to_m, to_pa, to_rad = units["length"], units["pressure"], units["angle"]
    routing = data.get("tendon_routing", "local")
    if routing not in ("local", "base"):
        raise fail("tendon_routing", f"must be \"local\" or \"base\", got {routing!r}")

    sections = [_section(raw, f"section[{i}]", i, to_m, to_pa, to_rad, fail, routing)
                for i, raw in enumerate(raw_sections)]
    try:
        return Robot(
            sections=sections,
            name=data.get("name", Path(source).stem),
            description=data.get("description", ""),
            pressure_unit=data.get("pressure_unit", "Pa"),
            source=source,
            length_unit=data.get("length_unit", "m"),
        )
    except ValueError as exc:
        field = _leading_field(exc, {"name", "description", "pressure_unit"}) or "<robot>"
        routed = re.match(r"length_limits of section (\d+)", str(exc))
        if routed:
            field = f"section[{routed.group(1)}].length_limits"
        raise fail(field, str(exc)) from None


def _first_use(raw_sections, kind: str) -> str | None:
    """'section[i].field' of the first value given in `kind` units, or None."""
    for i, raw in enumerate(raw_sections):
        if kind == "length":
            for key in _LENGTH_FIELDS:
                if key in raw:
                    return f"section[{i}].{key}"
            for where, act in _actuator_tables(raw, i):
                if "gain" in act or "coefficients" in act:
                    return f"{where}.{'gain' if 'gain' in act else 'coefficients'}"
        elif kind == "pressure":
            for where, act in _actuator_tables(raw, i):
                for key in _PRESSURE_FIELDS:
                    if key in act:
                        return f"{where}.{key}"
        else:
            for key in ("offset", "actuator_angles"):
                if key in raw:
                    return f"section[{i}].{key}"
    return None


def _count(raw) -> int:
    """The section's number of actuators as the file states it (n_actuators, actuator_angles or
    a radius list), 3 by default; the Section checks that they agree."""
    if isinstance(raw.get("n_actuators"), int) and not isinstance(raw.get("n_actuators"), bool):
        return raw["n_actuators"]
    for key in ("actuator_angles", "radius"):
        if isinstance(raw.get(key), list):
            return len(raw[key])
    return 3


def _actuator_tables(raw, i) -> list:
    """[(where, table)] of a section's actuator tables: the shared one or the per-muscle ones."""
    if isinstance(raw.get("actuator"), dict):
        return [(f"section[{i}].actuator", raw["actuator"])]
    tables = raw.get("actuators")
    if isinstance(tables, list):
        return [(f"section[{i}].actuators[{k}]", t) for k, t in enumerate(tables) if isinstance(t, dict)]
    return []


def _leading_field(exc: Exception, fields) -> str | None:
    """The field a model-side ValueError is about: its message starts with the field's name."""
    word = str(exc).split(" ", 1)[0].rstrip(":")
    return word if word in fields else None


def _section(raw, where, index, to_m, to_pa, to_rad, fail, routing="local"):
    for key in ("rest_length", "radius"):
        if key not in raw:
            raise fail(f"{where}.{key}", "missing")
        values = raw[key] if key == "radius" and isinstance(raw[key], list) else [raw[key]]
        if not values:
            raise fail(f"{where}.{key}", "an empty list")
        for k, v in enumerate(values):
            field = f"{where}.{key}" + (f"[{k}]" if isinstance(raw[key], list) else "")
            value = _number(v, field, fail)
            if not (math.isfinite(value) and value > 0):
                raise fail(field, f"must be positive and finite, got {v}")
    m = _count(raw)
    angles = raw.get("actuator_angles")
    if angles is not None:
        if not isinstance(angles, list):
            raise fail(f"{where}.actuator_angles", f"must be a list of angles, got {angles!r}")
        angles = tuple(_number(a, f"{where}.actuator_angles[{k}]", fail) * (to_rad if to_rad is not None else 1.0)
                       for k, a in enumerate(angles))
    n_act = raw.get("n_actuators")
    if n_act is not None and (not isinstance(n_act, int) or isinstance(n_act, bool) or n_act < 3):
        raise fail(f"{where}.n_actuators", f"must be an integer ≥ 3, got {n_act!r}")
    section_routing = raw.get("tendon_routing", routing)
    if section_routing not in ("local", "base"):
        raise fail(f"{where}.tendon_routing", f"must be \"local\" or \"base\", got {section_routing!r}")
    name = raw.get("name", f"section{index}")
    if not isinstance(name, str):
        raise fail(f"{where}.name", f"must be a string, got {name!r}")
    offset = _number(raw.get("offset", 0.0), f"{where}.offset", fail)
    if not math.isfinite(offset):
        raise fail(f"{where}.offset", f"must be finite, got {offset}")
    actuator = None
    if "actuator" in raw:
        actuator = _actuator(raw["actuator"], f"{where}.actuator", to_m, to_pa, fail)
    elif "actuators" in raw:  # per muscle (checked to be three tables above)
        actuator = tuple(_actuator(t, f"{where}.actuators[{k}]", to_m, to_pa, fail)
                         for k, t in enumerate(raw["actuators"]))
    limits = raw.get("length_limits")
    if limits is not None:
        if isinstance(limits, list) and limits and all(isinstance(v, list) for v in limits):
            if len(limits) != m:
                raise fail(f"{where}.length_limits", f"must be [min, max] or {m} such pairs (one per actuator), "
                                                     f"got {len(limits)} pairs")
            limits = tuple(_limits(v, f"{where}.length_limits[{k}]", fail, scale=to_m) for k, v in enumerate(limits))
        else:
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
    mechanics = {}
    for key, power in (("bending_stiffness", 2), ("linear_weight", -1)):
        if key in raw:
            value = _number(raw[key], f"{where}.{key}", fail)
            if not (math.isfinite(value) and (value > 0 if power == 2 else value >= 0)):
                raise fail(f"{where}.{key}", f"must be {'positive' if power == 2 else 'non-negative'} and finite "
                                             f"(N·length_unit² for bending_stiffness, N/length_unit for "
                                             f"linear_weight), got {raw[key]}")
            mechanics[key] = value * to_m ** power
    try:
        return Section(
            **mechanics,
            rest_length=raw["rest_length"] * to_m,
            radius=[r * to_m for r in raw["radius"]] if isinstance(raw["radius"], list) else raw["radius"] * to_m,
            relative_angles=angles,
            n_actuators=n_act,
            tendon_routing=section_routing,
            offset=offset * (to_rad if to_rad is not None else 1.0),
            extensible=extensible,
            length_limits=limits,
            actuator=actuator,
            length_rate_limit=rate * to_m,
            n_disks=n_disks,
            name=name,
        )
    except ValueError as exc:
        field = _leading_field(exc, _SECTION_KEYS) or "<section>"
        if field == "<section>" and str(exc).startswith("tendon_routing"):
            field = "tendon_routing"
        if field == "actuator" and "actuators" in raw:
            field = "actuators"
        raise fail(f"{where}.{field}", str(exc)) from None


def _reject_unknown(table, allowed, prefix, fail):
    if not isinstance(table, dict):
        raise fail(prefix.rstrip(".") or "<top>", f"must be a table, got {table!r}")
    for key in table:
        if key not in allowed:
            raise fail(prefix + key, f"unknown field (allowed: {', '.join(sorted(allowed))})")


def _number(value, field, fail) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise fail(field, f"must be a number, got {value!r}")
    try:
        value = float(value)
    except OverflowError:  # a TOML integer beyond float range
        raise fail(field, f"too large, got {value}") from None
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
    model = raw.get("model", "affine")
    if model not in ("affine", "polynomial"):
        raise fail(f"{where}.model", f"unknown actuator model {model!r} (known: affine, polynomial)")
    unused = "coefficients" if model == "affine" else "gain"
    if unused in raw:
        raise fail(f"{where}.{unused}", f"not used by model = \"{model}\" "
                                        f"({'gain' if model == 'affine' else 'coefficients'} is); remove it")
    if "pressure_limits" not in raw:
        raise fail(f"{where}.pressure_limits", "missing")
    p_lim = _limits(raw["pressure_limits"], f"{where}.pressure_limits", fail, scale=to_pa)
    p0 = _number(raw.get("reference_pressure", 0.0), f"{where}.reference_pressure", fail) * to_pa
    if not (math.isfinite(p0) and p_lim[0] <= p0 <= p_lim[1]):
        given = f"got {raw['reference_pressure']}" if "reference_pressure" in raw else "not given, so 0"
        raise fail(f"{where}.reference_pressure",
                   f"must be finite and within pressure_limits {raw['pressure_limits']}, {given}: it is the "
                   "pressure at which the actuator has the section's rest length")
    rate = _number(raw.get("pressure_rate_limit", math.inf), f"{where}.pressure_rate_limit", fail)
    if not rate > 0:
        raise fail(f"{where}.pressure_rate_limit", f"must be positive, got {rate}")
    rate *= to_pa
    try:
        if model == "affine":
            if "gain" not in raw:
                raise fail(f"{where}.gain", "missing (length per pressure unit)")
            gain = _number(raw["gain"], f"{where}.gain", fail) * to_m / to_pa
            if not (math.isfinite(gain) and gain != 0):
                raise fail(f"{where}.gain", f"must be non-zero and finite (positive: an extending muscle, "
                                            f"negative: a contracting one), got {raw['gain']}")
            return AffineActuator(gain=gain, pressure_limits=p_lim, reference_pressure=p0, pressure_rate_limit=rate)
        coeffs = raw.get("coefficients")
        if not isinstance(coeffs, list) or not coeffs:
            raise fail(f"{where}.coefficients", "missing: a list c_1..c_K of length_unit/pressure_unit^k")
        if len(coeffs) > MAX_COEFFICIENTS:
            raise fail(f"{where}.coefficients", f"at most {MAX_COEFFICIENTS} coefficients, got {len(coeffs)}")
        si = []
        for k, c in enumerate(coeffs):
            value = _number(c, f"{where}.coefficients[{k}]", fail) * to_m / to_pa ** (k + 1)
            if not math.isfinite(value) or (value == 0.0 and c != 0):
                raise fail(f"{where}.coefficients[{k}]", f"{c} is out of floating-point range in SI units")
            si.append(value)
        return PolynomialActuator(coefficients=tuple(si), pressure_limits=p_lim, reference_pressure=p0,
                                  pressure_rate_limit=rate)
    except ValueError as exc:
        if isinstance(exc, RobotFileError):
            raise
        raise fail(f"{where}.{_leading_field(exc, _ACTUATOR_KEYS) or 'model'}", str(exc)) from None
