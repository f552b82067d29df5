"""Writing a fitted robot as a TOML robot file in the units of the file it came from."""

from __future__ import annotations

import math
import sys
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from ..units import si_factor


def _source_units(robot) -> dict:
    units = {"length_unit": "m", "pressure_unit": robot.pressure_unit or "Pa", "angle_unit": "rad"}
    try:
        raw = tomllib.loads(Path(robot.source).read_text())
    except (OSError, ValueError):
        return units
    for key in units:
        if isinstance(raw.get(key), str):
            units[key] = raw[key]
    return units


def _num(x: float) -> str:
    return repr(float(x)) if math.isfinite(x) else ("inf" if x > 0 else "-inf")


def _str(s: str) -> str:
    return '"' + str(s).replace("\\", "\\\\").replace('"', '\\"').replace("\n", " ") + '"'


def _rod_options_comment(result) -> list[str]:
    """For a rod calibration, the fitted make_model options that a robot file does not hold:
    gravity's direction in the base frame and the torsional stiffnesses GJ [N·m²]."""
    if result.model != "cosserat":
        return []
    layout = result.layout
    import numpy as np

    from .measurement_model import rod_gravity

    g_base = result.base_pose[:3, :3].T @ rod_gravity(layout, result.theta, result.model_options)
    gj = [result.theta[layout.index(f"torsional_stiffness[{i}]")] * result.theta[layout.index(f"bending_stiffness[{i}]")]
          for i in range(len(result.robot.sections))]
    force = np.array([result.theta[layout.index(f"tip_force[{a}]")] for a in "xyz"])
    return ["# The rod model's fitted options (SI): make_model(robot, 'cosserat', "
            f"gravity_direction=({', '.join(f'{v:.12g}' for v in g_base)}), "
            f"torsional_stiffness=[{', '.join(f'{v:.12g}' for v in gj)}]"
            + (f", tip_force=({', '.join(f'{v:.12g}' for v in force)})" if np.any(force != 0) else "") + ")"]


def robot_toml_text(result) -> str:
    robot = result.robot
    units = _source_units(result.input_robot)
    to_m = si_factor("length", units["length_unit"])
    to_pa = si_factor("pressure", units["pressure_unit"])
    to_rad = si_factor("angle", units["angle_unit"])
    mm = 1e3
    ident = result.identifiability
    T = result.base_pose
    lines = [
        f"# Calibrated by ccik from {' '.join(str(result.data_source).split())} ({result.n_samples} samples, {result.input_kind}),",
        f"# model '{result.model}'{' ' + str(result.model_options) if result.model_options else ''}, loss {result.loss}.",
        f"# Input robot: {result.input_robot.source}.",
        f"# RMS tip error: before {result.rms_before * mm:.4g} mm, after {result.rms_after * mm:.4g} mm "
        f"(max {result.max_after * mm:.4g} mm);",
        (f"# held-out ({result.cv_folds}-fold cross-validated) RMS {result.cv_rms * mm:.4g} mm."
         if result.cv_folds else "# no cross-validation was run."),
        f"# Status: {'ok' if result.ok else 'FAILED'} ({result.message}).",
        f"# Identifiability: {ident.message}",
        "# The measurement frame is not part of the robot: base pose in the measurement frame [m]",
    ]
    lines += [f"#   [{', '.join(f'{v: .9f}' for v in row)}]" for row in T]
    lines += [f"# and marker offset in the tip frame [m]: [{', '.join(f'{v:.9f}' for v in result.marker_offset)}]"]
    lines += _rod_options_comment(result)
    lines += [""]
    lines += [f"name = {_str(robot.name)}"]
    if robot.description:
        lines += [f"description = {_str(robot.description + ' (calibrated)')}"]
    lines += [f"length_unit = {_str(units['length_unit'])}", f"pressure_unit = {_str(units['pressure_unit'])}",
              f"angle_unit = {_str(units['angle_unit'])}"]
    for s in robot.sections:
        limits = [tuple(r) for r in s.length_limits]  # one pair, or one per actuator
        lines += ["", "[[section]]"]
        if s.name:
            lines.append(f"name = {_str(s.name)}")
        radius = (f"[{', '.join(_num(d / to_m) for d in s.actuator_radii)}]" if s.actuator_radii is not None
                  else _num(s.radius / to_m))
        lines += [
            f"rest_length = {_num(s.rest_length / to_m)}",
            f"radius = {radius}",
            f"offset = {_num(s.offset / to_rad)}",
            f"extensible = {'true' if s.extensible else 'false'}",
            "length_limits = " + (f"[{_num(limits[0][0] / to_m)}, {_num(limits[0][1] / to_m)}]"
                                  if all(r == limits[0] for r in limits) else  # per actuator: m pairs
                                  "[" + ", ".join(f"[{_num(lo / to_m)}, {_num(hi / to_m)}]" for lo, hi in limits) + "]"),
        ]
        # the actuator layout (m ≠ 3, angles, routing) as the input file had it
        if s.relative_angles is not None:
            lines.append(f"actuator_angles = [{', '.join(_num(a / to_rad) for a in s.relative_angles)}]")
        elif s.m != 3:
            lines.append(f"n_actuators = {s.m}")
        if s.tendon_routing != "local":
            lines.append(f"tendon_routing = {_str(s.tendon_routing)}")
        if math.isfinite(s.length_rate_limit):
            lines.append(f"length_rate_limit = {_num(s.length_rate_limit / to_m)}")
        if s.n_disks:
            lines.append(f"n_disks = {int(s.n_disks)}")
        # N·length_unit² and N per length_unit of rest length, as robot files declare them
        if s.bending_stiffness is not None:
            lines.append(f"bending_stiffness = {_num(s.bending_stiffness / to_m ** 2)}")
        if s.linear_weight is not None:
            lines.append(f"linear_weight = {_num(s.linear_weight * to_m)}")
        if s.actuators is None:
            continue
        # One shared table, or three per-muscle tables when the muscles' maps differ.
        header = "[section.actuator]" if s.actuators_shared else "[[section.actuators]]"
        for a in s.actuators[:1] if s.actuators_shared else s.actuators:
            lines += [header, f"model = {_str('affine' if a.is_affine else 'polynomial')}"]
            if a.is_affine:
                lines.append(f"gain = {_num(a.gain * to_pa / to_m)}")
            else:
                coeffs = ", ".join(_num(c * to_pa ** (k + 1) / to_m) for k, c in enumerate(a.coefficients))
                lines.append(f"coefficients = [{coeffs}]")
            lines += [
                f"reference_pressure = {_num(a.reference_pressure / to_pa)}",
                f"pressure_limits = [{_num(a.pressure_limits[0] / to_pa)}, {_num(a.pressure_limits[1] / to_pa)}]",
            ]
            if math.isfinite(a.pressure_rate_limit):
                lines.append(f"pressure_rate_limit = {_num(a.pressure_rate_limit / to_pa)}")
    return "\n".join(lines) + "\n"


def write_robot_toml(result, path: Path, overwrite: bool = False) -> Path:
    if path.suffix == "":
        path = path.with_suffix(".toml")
    if (path.exists() or path.is_symlink()) and not overwrite:
        raise ValueError(f"{path} exists; refusing to overwrite it (choose a new file name)")
    from ..outputs import atomic_write_text

    return atomic_write_text(path, robot_toml_text(result), overwrite=overwrite)
