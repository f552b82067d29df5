"""The configurations a comparison runs on, and optional measured tip positions.

A configuration file (problems/octarm_paper.toml is the seed paper's) lists named actuator
pressures (`pressures`, in `pressure_unit`) or actuator lengths (`lengths`, in `length_unit`),
grouped as the columns of the paper's Table III. Values are converted to SI on load: pressures
[Pa], lengths and measured positions [m] in the robot's base frame.
"""

from __future__ import annotations

import csv
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from ..bundled import PROBLEMS_DIR
from ..units import LENGTH_UNITS, PRESSURE_UNITS

PAPER_CONFIGS = PROBLEMS_DIR / "octarm_paper.toml"

_TOP_KEYS = {"name", "description", "robot", "pressure_unit", "length_unit", "muscles", "group", "configuration"}
_GROUP_KEYS = {"name", "title", "description", "control"}
_CONFIG_KEYS = {"name", "group", "pressures", "lengths", "measured_tip"}


class ConfigFileError(ValueError):
    """A configuration or measurement file is malformed; the message names the file and field."""

    def __init__(self, source, field_name: str, problem: str):
        super().__init__(f"{source}: {field_name}: {problem}")


@dataclass(frozen=True)
class Group:
    """A column of Table III: a named set of configurations."""

    name: str
    title: str  # the column heading, e.g. "CFG 2-4"
    description: str = ""
    control: bool = False  # a control case, left out of the "actuated" average


@dataclass(frozen=True)
class Configuration:
    """One named configuration: actuator pressures [Pa] or actuator lengths [m] (exactly one of
    the two; 3 per section, base first)."""

    name: str
    group: str
    pressures: np.ndarray | None  # [Pa]
    pressures_in_unit: np.ndarray | None  # as written in the file, in ConfigurationSet.pressure_unit
    measured_tip: np.ndarray | None = None  # [m], robot base frame
    lengths: np.ndarray | None = None  # [m]
    lengths_in_unit: np.ndarray | None = None  # as written in the file, in ConfigurationSet.length_unit

    @property
    def inputs(self) -> np.ndarray:
        """The values as given: pressures [Pa] or lengths [m]."""
        return self.pressures if self.pressures is not None else self.lengths


@dataclass(frozen=True)
class ConfigurationSet:
    name: str
    configurations: tuple[Configuration, ...]
    groups: tuple[Group, ...]
    pressure_unit: str = "Pa"
    length_unit: str = "m"
    robot: str | None = None  # the robot the file was written for, if it names one
    muscles: tuple[str, ...] = ()
    description: str = ""
    source: str = field(default="<code>", compare=False)

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.configurations]

    def members(self, group: str) -> list[int]:
        """Indices of the configurations in `group`."""
        return [i for i, c in enumerate(self.configurations) if c.group == group]

    def measured(self) -> dict[str, np.ndarray]:
        """Measured tip positions [m] given in the file itself, by configuration name."""
        return {c.name: c.measured_tip for c in self.configurations if c.measured_tip is not None}


def _unit(source, table: dict, data: dict, key: str, default: str) -> str:
    unit = data.get(key, default)
    if unit not in table:
        raise ConfigFileError(source, key, f"unknown unit {unit!r}; known: {', '.join(table)}")
    return unit


def _vector(source, where: str, value, size: int | None) -> np.ndarray:
    try:
        x = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigFileError(source, where, f"must be a list of numbers, got {value!r}") from None
    if x.ndim != 1 or (size is not None and x.size != size):
        raise ConfigFileError(source, where, f"must be a list of {size} numbers, got {value!r}")
    if not np.all(np.isfinite(x)):
        raise ConfigFileError(source, where, f"must be finite, got {value!r}")
    return x


def load_configurations(path: str | Path = PAPER_CONFIGS) -> ConfigurationSet:
    """Read a configuration file (TOML). Raises ConfigFileError naming the file and field."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise ValueError(f"cannot read configuration file {path}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigFileError(path, "<syntax>", f"not valid TOML: {exc}") from None
    return configurations_from_dict(data, source=str(path))


def configurations_from_dict(data: dict, source: str = "<dict>") -> ConfigurationSet:
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise ConfigFileError(source, sorted(unknown)[0], f"unknown field (allowed: {', '.join(sorted(_TOP_KEYS))})")
    p_unit = _unit(source, PRESSURE_UNITS, data, "pressure_unit", "Pa")
    l_unit = _unit(source, LENGTH_UNITS, data, "length_unit", "m")
    groups = []
    for k, g in enumerate(data.get("group", [])):
        where = f"group[{k}]"
        if not isinstance(g, dict) or "name" not in g:
            raise ConfigFileError(source, where, "needs a name")
        bad = set(g) - _GROUP_KEYS
        if bad:
            raise ConfigFileError(source, f"{where}.{sorted(bad)[0]}", "unknown field")
        groups.append(Group(str(g["name"]), str(g.get("title", g["name"])), str(g.get("description", "")),
                            bool(g.get("control", False))))
    names = [g.name for g in groups]
    if len(set(names)) != len(names):
        raise ConfigFileError(source, "group", "group names must be unique")
    raw = data.get("configuration", [])
    if not raw:
        raise ConfigFileError(source, "configuration", "no configurations")
    configs, seen, n, declared = [], set(), None, bool(groups)
    for k, c in enumerate(raw):
        where = f"configuration[{k}]"
        if not isinstance(c, dict) or "name" not in c or (("pressures" in c) == ("lengths" in c)):
            raise ConfigFileError(source, where, "needs a name and either pressures (in pressure_unit) or "
                                                 "lengths (actuator lengths, in length_unit), not both")
        bad = set(c) - _CONFIG_KEYS
        if bad:
            raise ConfigFileError(source, f"{where}.{sorted(bad)[0]}", "unknown field")
        name = str(c["name"])
        if name in seen:
            raise ConfigFileError(source, where, f"duplicate configuration name {name!r}")
        seen.add(name)
        key = "pressures" if "pressures" in c else "lengths"
        p = _vector(source, f"{name}.{key}", c[key], n)
        n = p.size
        if key == "lengths" and np.any(p <= 0):
            raise ConfigFileError(source, f"{name}.lengths", f"actuator lengths must be positive, got {c[key]!r}")
        group = str(c.get("group", "all"))
        if group not in names:
            if declared:
                raise ConfigFileError(source, f"{name}.group", f"unknown group {group!r} (groups: {', '.join(names)})")
            groups.append(Group(group, group))  # no groups declared: one per name used
            names.append(group)
        tip = None
        if "measured_tip" in c:
            tip = _vector(source, f"{name}.measured_tip", c["measured_tip"], 3) * LENGTH_UNITS[l_unit]
        if key == "pressures":
            configs.append(Configuration(name, group, p * PRESSURE_UNITS[p_unit], p, tip))
        else:
            configs.append(Configuration(name, group, None, None, tip, p * LENGTH_UNITS[l_unit], p))
    muscles = tuple(str(m) for m in data.get("muscles", ()))
    if muscles and len(muscles) != n:
        raise ConfigFileError(source, "muscles", f"has {len(muscles)} names for {n} actuators")
    return ConfigurationSet(
        name=str(data.get("name", Path(source).stem)), configurations=tuple(configs), groups=tuple(groups),
        pressure_unit=p_unit, length_unit=l_unit, robot=data.get("robot"), muscles=muscles,
        description=str(data.get("description", "")), source=source,
    )


def load_measured(path: str | Path, names=None) -> dict[str, np.ndarray]:
    """Measured tip positions [m] by configuration name, from CSV or TOML.

    CSV: a header row with `configuration, x, y, z` and optionally `unit` (default m), one row
    per configuration. TOML: `length_unit = "cm"` (default m) and `[[measurement]]` tables with
    `configuration` and `tip = [x, y, z]`. Positions are in the robot's base frame. `names`, if
    given, are the known configuration names; an unknown one is an error.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ValueError(f"cannot read measured-data file {path}: {exc.strerror}") from None
    out: dict[str, np.ndarray] = {}
    if path.suffix.lower() == ".toml":
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigFileError(path, "<syntax>", f"not valid TOML: {exc}") from None
        unit = _unit(path, LENGTH_UNITS, data, "length_unit", "m")
        rows = data.get("measurement", [])
        for k, row in enumerate(rows):
            if not isinstance(row, dict) or "configuration" not in row or "tip" not in row:
                raise ConfigFileError(path, f"measurement[{k}]", "needs configuration and tip")
            _add(out, path, str(row["configuration"]), _vector(path, f"measurement[{k}].tip", row["tip"], 3)
                 * LENGTH_UNITS[unit])
    else:
        # comment lines become blank ones, which csv skips, so reader.line_num stays the file's line
        lines = ["" if line.lstrip().startswith("#") else line for line in text.splitlines()]
        skipped = next((i for i, line in enumerate(lines) if line.strip()), len(lines))  # before the header
        reader = csv.DictReader(lines[skipped:])
        fields = [f.strip().lower() for f in (reader.fieldnames or [])]
        if not {"configuration", "x", "y", "z"} <= set(fields):
            raise ConfigFileError(path, "header", f"needs columns configuration,x,y,z[,unit]; got {reader.fieldnames}")
        for row in reader:
            k = reader.line_num + skipped
            row = {key.strip().lower(): (v or "").strip() for key, v in row.items() if key is not None}
            unit = row.get("unit") or "m"
            if unit not in LENGTH_UNITS:
                raise ConfigFileError(path, f"line {k}: unit", f"unknown unit {unit!r}; known: {', '.join(LENGTH_UNITS)}")
            try:
                tip = np.array([float(row[a]) for a in "xyz"])
            except ValueError:
                raise ConfigFileError(path, f"line {k}", f"x, y, z must be numbers, got {row}") from None
            if not np.all(np.isfinite(tip)):
                raise ConfigFileError(path, f"line {k}", "x, y, z must be finite")
            _add(out, path, row["configuration"], tip * LENGTH_UNITS[unit])
    if not out:
        raise ConfigFileError(path, "<file>", "no measurements")
    if names is not None:
        unknown = [n for n in out if n not in set(names)]
        if unknown:
            raise ConfigFileError(path, unknown[0], f"unknown configuration (known: {', '.join(names)})")
    return out


def _add(out: dict, path, name: str, tip: np.ndarray):
    if name in out:
        raise ConfigFileError(path, name, "measured twice")
    out[name] = tip


def input_text(config: Configuration, configs: ConfigurationSet) -> str:
    """A configuration's pressures or lengths as given, in the file's unit."""
    if config.pressures is not None:
        return pressure_text(config.pressures_in_unit, configs.pressure_unit, configs.muscles)
    return pressure_text(config.lengths_in_unit, configs.length_unit, configs.muscles)


def pressure_text(values, unit: str, muscles=()) -> str:
    """'Base 22/0/78, Mid 0/78/78, Tip 22/78/0 psi' style summary of one configuration."""
    values = np.asarray(values, dtype=float)
    groups = [values[i : i + 3] for i in range(0, values.size, 3)]
    labels = [m.split()[0] for m in muscles[::3]] if len(muscles) == values.size else [f"S{i + 1}" for i in range(len(groups))]
    fmt = lambda v: f"{v:g}" if math.isfinite(v) else str(v)  # noqa: E731
    return ", ".join(f"{lab} {'/'.join(fmt(v) for v in g)}" for lab, g in zip(labels, groups)) + f" {unit}"
