"""Synthetic measurements for tests and for users without a robot: a perturbed "true" robot,
pressure commands across the workspace, and its tips with Gaussian noise and optional outliers.

The tips are computed by the production forward model (`Model.fk_batch`) of the true robot and
the measurement frame applied in NumPy, independently of the calibration's symbolic measurement
model. `truth_model` / `sag` put the truth outside the fitted model class.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model import make_model
from ..robot import Robot
from .fitted_robot import fitted_robot
from .measurement_model import rotation_matrix
from .measurements import Measurements
from .parameters import layout_for

PSI = 6894.757293168361


@dataclass
class SyntheticData:
    """measurements; truth: {parameter name: true value [SI]}; true_robot, base_pose (4, 4),
    marker_offset (3,); noise (N, 3) [m] added to the tips (outliers included); outliers (N,) bool."""

    measurements: Measurements
    truth: dict
    true_robot: Robot
    base_pose: np.ndarray
    marker_offset: np.ndarray
    noise: np.ndarray
    outliers: np.ndarray
    noise_free_tips: np.ndarray

    @property
    def noise_rms(self) -> float:
        """RMS of the noise itself over the inliers [m] (the noise floor of the tip error)."""
        e = self.noise[~self.outliers]
        return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


def perturbed_parameters(robot: Robot, rng: np.random.Generator, scale: float = 1.0,
                         per_muscle: bool = False) -> dict:
    """True parameter values [SI]: rest lengths ±5 %, radii ±10 %, offsets ±10°, gains ±15 %,
    threshold pressures 1–4 psi, base pose off by up to 3 cm and 5°, marker offset up to 2 cm
    sideways and 1–3 cm along the tip axis (uniform draws; `scale` multiplies every range).
    per_muscle: every muscle its own gain (or coefficients) and threshold (muscle_gain[j], ...)."""
    layout = layout_for(robot, "pressures" if all(s.actuators for s in robot.sections) else "lengths",
                        ("geometry", "muscles") if per_muscle else None)
    truth = {}
    for p in layout.parameters:
        u = rng.uniform(-1.0, 1.0) * scale
        if p.group == "rest_length":
            v = p.nominal * (1 + 0.05 * u)
        elif p.group in ("radius", "actuator_radius"):
            v = p.nominal * (1 + 0.10 * u)
        elif p.group == "offset":
            v = p.nominal + math.radians(10.0) * u
        elif p.group in ("gain", "coefficient", "muscle_gain", "muscle_coefficient"):
            v = p.nominal * (1 + 0.15 * u)
        elif p.group in ("reference_pressure", "muscle_reference_pressure"):
            v = p.nominal + rng.uniform(1.0, 4.0) * PSI * scale
        elif p.group == "base_position":
            v = 0.03 * u
        elif p.group == "base_rotation":
            v = math.radians(5.0) * u
        elif p.group == "marker_rotation":
            v = 0.0  # synthetic poses keep the marker parallel to the tip frame
        else:  # marker_offset
            v = 0.02 * u if p.index < 2 else rng.uniform(0.01, 0.03) * scale
        truth[p.name] = float(v)
    return truth


def sample_pressures(robot: Robot, n: int, rng: np.random.Generator, plane: bool = False,
                     idle_sections=()) -> np.ndarray:
    """(n, 9) pressures [Pa] uniform within each muscle's limits. plane: every section bends in
    the plane of its actuator 1 (muscle 1 alone, or muscles 2 and 3 equally). idle_sections: kept
    at their lowest pressure (never actuated)."""
    lim = robot.pressure_limits
    P = rng.uniform(lim[:, 0], lim[:, 1], size=(n, robot.n_actuators))
    if plane:
        for i in range(robot.n_sections):
            a = rng.uniform(lim[3 * i, 0], lim[3 * i, 1], size=n)
            one = rng.random(n) < 0.5
            P[:, 3 * i] = np.where(one, a, lim[3 * i, 0])
            P[:, 3 * i + 1] = P[:, 3 * i + 2] = np.where(one, lim[3 * i, 0], a)
    for i in idle_sections:
        P[:, 3 * i: 3 * i + 3] = lim[3 * i, 0]
    return P


def synthetic_measurements(
    robot: Robot,
    n_samples: int = 60,
    noise: float = 5e-4,
    seed: int = 0,
    outlier_fraction: float = 0.0,
    outlier_size: tuple[float, float] = (0.01, 0.05),
    truth: dict | None = None,
    plane: bool = False,
    idle_sections=(),
    truth_model: str = "allen",
    truth_options: dict | None = None,
    sag: float = 0.0,
    pressures: np.ndarray | None = None,
    per_muscle: bool = False,
) -> SyntheticData:
    """Measurements of a perturbed `robot` (see perturbed_parameters; or `truth`), noise [m] per
    axis (Gaussian), outliers displaced by outlier_size [m] in a random direction. sag [1/m]: a
    gravity-like droop of the tip by sag·(horizontal reach)² along the base's −z, outside every
    constant-curvature model. per_muscle: the truth gives each muscle its own map (drawn, or
    the muscle_* entries of `truth`; a muscle without its own entry has its section's value).
    A length-driven robot's truth has no rest_length entries: its lengths define the arcs and
    its rest lengths stay the robot file's (the data cannot carry another)."""
    rng = np.random.default_rng(seed)
    truth = dict(truth) if truth is not None else perturbed_parameters(robot, rng, per_muscle=per_muscle)
    by_pressure = all(s.actuators is not None for s in robot.sections)
    per_muscle = per_muscle or any(name.startswith("muscle_") for name in truth)
    layout = layout_for(robot, "pressures" if by_pressure else "lengths", ("geometry", "muscles") if per_muscle else None)
    if per_muscle:  # a muscle-level value not given is its section's, where that is given
        for p in layout.parameters:
            section_name = p.name.replace("muscle_", "", 1).replace(f"[{p.actuator}]", f"[{p.section}]", 1)
            if p.actuator >= 0 and p.name not in truth and section_name in truth:
                truth[p.name] = truth[section_name]
    theta = np.array([truth.get(name, p.nominal) for name, p in zip(layout.names, layout.parameters)])
    if by_pressure:
        true_robot = fitted_robot(robot, layout, theta)
        P = sample_pressures(robot, n_samples, rng, plane, idle_sections) if pressures is None else np.asarray(pressures, float)
        Q = np.array([true_robot.lengths_from_pressures(p) if _in_limits(true_robot, p) else _lengths(true_robot, p)
                      for p in P])
    else:
        # A length-driven robot: the commanded lengths are the inputs; the truth keeps each
        # section's limits (an inextensible section's rest length is its fixed length).
        true_robot = _length_truth(robot, layout, theta)
        Q = sample_lengths(true_robot, n_samples, rng)
        P = Q
        # Length data cannot carry a rest length: the arc of a section is its lengths' mean
        # (an inextensible section's sums fix L0 at the robot file's), so no true value exists.
        truth = {k: v for k, v in truth.items() if not k.startswith("rest_length[")}
    T = make_model(true_robot, truth_model, **(truth_options or {})).fk_batch(Q, allow_outside_limits=True)
    marker = np.array([truth[f"marker_offset[{a}]"] for a in "xyz"])
    local = T[:, :3, 3] + T[:, :3, :3] @ marker
    if sag:
        local[:, 2] -= sag * (local[:, 0] ** 2 + local[:, 1] ** 2)
    R = rotation_matrix([truth[f"base_rotation[{a}]"] for a in "xyz"])
    t = np.array([truth[f"base_position[{a}]"] for a in "xyz"])
    clean = local @ R.T + t
    eps = rng.normal(0.0, noise, size=clean.shape)
    outliers = np.zeros(n_samples, dtype=bool)
    if outlier_fraction > 0:
        k = int(round(outlier_fraction * n_samples))
        idx = rng.choice(n_samples, size=k, replace=False)
        outliers[idx] = True
        direction = rng.normal(size=(k, 3))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        eps[idx] += direction * rng.uniform(*outlier_size, size=(k, 1))
    base = np.eye(4)
    base[:3, :3], base[:3, 3] = R, t
    kind = {"pressures": P} if by_pressure else {"lengths": P}
    return SyntheticData(Measurements(**kind, tip_positions=clean + eps, source=f"synthetic(seed={seed})"),
                         truth, true_robot, base, marker, eps, outliers, clean)


def sample_lengths(robot: Robot, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, n_actuators) actuator lengths [m] uniform within each section's length limits; an
    inextensible section's three lengths sum to 3·L0 (its backbone length is fixed). A robot of
    another layout (m ≠ 3, angles, radii, routing): the lengths of random arcs, consistent with
    its rows (Robot.random_arc_lengths)."""
    if not robot.standard_layout:
        return np.array([robot.random_arc_lengths(rng) for _ in range(n)])
    rows = np.empty((n, robot.n_actuators))
    for i, s in enumerate(robot.sections):
        lim = np.asarray(s.length_limits, float)
        L0 = s.rest_length
        if getattr(s, "extensible", True):
            rows[:, 3 * i: 3 * i + 3] = rng.uniform(lim[:, 0], lim[:, 1], size=(n, 3))
            continue
        half = 0.5 * min(float(np.min(L0 - lim[:, 0])), float(np.min(lim[:, 1] - L0)))
        a = rng.uniform(-half, half, size=(n, 2))
        rows[:, 3 * i: 3 * i + 3] = L0 + np.column_stack([a[:, 0], a[:, 1], -a[:, 0] - a[:, 1]])
    return rows


def _length_truth(robot, layout, theta) -> Robot:
    import dataclasses

    value = dict(zip(layout.names, theta))
    sections = []
    for i, s in enumerate(robot.sections):
        if s.standard_layout:
            radius = dict(radius=float(value[f"radius[{i}]"]))
        else:
            start = robot.section_slice(i).start
            radii = tuple(float(value[f"actuator_radius[{start + k}]"]) for k in range(s.m))
            radius = dict(radius=float(np.mean(radii)), actuator_radii=radii)
        sections.append(dataclasses.replace(  # the rest length stays: the lengths define the arcs
            s, offset=float(value[f"offset[{i}]"]), **radius))
    return dataclasses.replace(robot, sections=tuple(sections))


def _in_limits(robot, p) -> bool:
    lim = robot.pressure_limits
    return bool(np.all((p >= lim[:, 0]) & (p <= lim[:, 1])))


def _lengths(robot, p):
    return np.array([L0 + float(a.extension(x)) for L0, a, x in zip(robot.rest_lengths, robot.actuators, p)])
