"""Accuracy on named configurations: each model's tip against the exact arc, against the other
models, and against measured tips, summarised in the layout of the seed's Table III.

All positions are tip positions [m] in the robot's base frame; distances are Euclidean [m].
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import combinations

import numpy as np

from ..errors import SingularConfigurationError
from ..model import Model
from ..robot import ACTUATORS_PER_SECTION, Robot
from .configs import ConfigurationSet

TOTAL = "Total"
ACTUATED = "Total w/o control"  # every configuration outside the control groups


@dataclass
class AccuracyResult:
    """Tip positions and distances on a ConfigurationSet (rows follow `configurations`)."""

    configurations: list[str]
    lengths: np.ndarray  # (m, n) actuator lengths [m]
    exact_tips: np.ndarray  # (m, 3) exact constant-curvature arc, 50-digit reference [m]
    tips: dict[str, np.ndarray]  # model label → (m, 3) [m]
    from_exact: dict[str, np.ndarray]  # model label → (m,) distance from the exact arc [m]
    pairwise: dict[str, np.ndarray]  # "A vs B" → (m,) distance between the two models' tips [m]
    table_exact: dict[str, dict[str, float]]  # model → Table III column → mean distance [m]
    jones_straight_sections: list[list[str]] = field(default_factory=list)  # per configuration
    jones_jacobian: list[str] = field(default_factory=list)  # per configuration: "ok" or the error


def tip_positions(model: Model, lengths: np.ndarray) -> np.ndarray:
    """(m, 3) tip positions [m] for (m, n) actuator lengths, through the compiled path."""
    return np.array([model.fk(q, allow_outside_limits=True)[:3, 3] for q in lengths])


def exact_tip_positions(robot: Robot, lengths: np.ndarray) -> np.ndarray:
    """(m, 3) tip positions [m] of the exact arc (ccik.truth.exact_arc, 50 digits, independent code)."""
    from ..truth import exact_arc

    return np.array([exact_arc.to_numpy(exact_arc.tip_pose(q, robot.geometry))[:3, 3] for q in lengths])


def table3(errors: np.ndarray, configs: ConfigurationSet, rows: list[int] | None = None) -> dict[str, float]:
    """Table III for one model: the mean of `errors` [m] over each group, over all configurations
    (Total) and over the non-control ones (Actuated).

    rows: indices into configs.configurations that `errors` belongs to (default: all). A group
    with no row gets NaN.
    """
    errors = np.asarray(errors, dtype=float)
    rows = list(range(len(configs.configurations))) if rows is None else list(rows)
    if errors.shape != (len(rows),):
        raise ValueError(f"errors must have shape ({len(rows)},), got {errors.shape}")
    group_of = [configs.configurations[i].group for i in rows]
    control = {g.name for g in configs.groups if g.control}
    out = {}
    for g in configs.groups:
        sel = [k for k, name in enumerate(group_of) if name == g.name]
        out[g.title] = float(np.mean(errors[sel])) if sel else float("nan")
    out[TOTAL] = float(np.mean(errors)) if len(rows) else float("nan")
    if control:
        sel = [k for k, name in enumerate(group_of) if name not in control]
        out[ACTUATED] = float(np.mean(errors[sel])) if sel else float("nan")
    return out


def table3_columns(configs: ConfigurationSet) -> list[str]:
    cols = [g.title for g in configs.groups] + [TOTAL]
    return cols + [ACTUATED] if any(g.control for g in configs.groups) else cols


def jones_straight_sections(robot: Robot, q: np.ndarray) -> list[str]:
    """Sections whose three lengths are exactly equal: there Jones's published formula is 0/0
    and ccik's jones model substitutes the exact straight limit (a translation by the length)."""
    out = []
    for i, s in enumerate(robot.sections):
        l1, l2, l3 = q[ACTUATORS_PER_SECTION * i : ACTUATORS_PER_SECTION * (i + 1)]
        if l1 == l2 == l3:
            out.append(s.name or f"section {i}")
    return out


def compare_accuracy(robot: Robot, configs: ConfigurationSet, models: dict[str, Model],
                     lengths: np.ndarray) -> AccuracyResult:
    """Every model's tip on every configuration, against the exact arc and each other."""
    exact = exact_tip_positions(robot, lengths)
    tips = {label: tip_positions(m, lengths) for label, m in models.items()}
    from_exact = {label: np.linalg.norm(t - exact, axis=1) for label, t in tips.items()}
    pairwise = {f"{a} vs {b}": np.linalg.norm(tips[a] - tips[b], axis=1) for a, b in combinations(tips, 2)}
    result = AccuracyResult(
        configurations=configs.names, lengths=lengths, exact_tips=exact, tips=tips, from_exact=from_exact,
        pairwise=pairwise, table_exact={label: table3(e, configs) for label, e in from_exact.items()},
    )
    jones = next((m for m in models.values() if m.name == "jones"), None)
    for q in lengths:
        result.jones_straight_sections.append(jones_straight_sections(robot, q))
        if jones is not None:
            try:
                jones.jacobian(q, allow_outside_limits=True)
                result.jones_jacobian.append("ok")
            except SingularConfigurationError as exc:
                result.jones_jacobian.append(f"SingularConfigurationError: {exc.what} at section {exc.section}")
    return result


@dataclass
class MeasuredResult:
    """Euclidean errors of each model against measured tips, as in the seed's Table III."""

    configurations: list[str]  # the configurations that have a measurement, in file order
    measured_tips: np.ndarray  # (k, 3) [m]
    errors: dict[str, np.ndarray]  # model → (k,) [m]
    table: dict[str, dict[str, float]]  # model → Table III column → mean error [m]
    missing: list[str]  # configurations without a measurement
    warnings: list[str] = field(default_factory=list)  # implausible measurements (units, frame)


def compare_measured(accuracy: AccuracyResult, configs: ConfigurationSet,
                     measured: dict[str, np.ndarray], robot_length: float | None = None) -> MeasuredResult:
    """Errors ‖p_model − p_measured‖ [m] per configuration and their Table III means.

    The seed: "the errors are calculated as the euclidean error with respect to the manual
    measurements recorded for each configuration", averaged per column. robot_length [m] (the
    sum of the rest lengths), if given: a measured tip further than half of it from every
    model's prediction is named in `warnings` (as calibrate's "check units" test): no
    constant-curvature model is that wrong, a unit or frame is.
    """
    rows = [i for i, name in enumerate(configs.names) if name in measured]
    if not rows:
        raise ValueError("no measured tip matches a configuration name")
    tips = np.array([measured[configs.names[i]] for i in rows])
    errors = {label: np.linalg.norm(t[rows] - tips, axis=1) for label, t in accuracy.tips.items()}
    names = [configs.names[i] for i in rows]
    warnings = []
    if robot_length is not None and errors:
        nearest = np.min(np.array(list(errors.values())), axis=0)
        far = np.flatnonzero(nearest > 0.5 * robot_length)
        if far.size:
            predicted = np.median(np.array([np.linalg.norm(t[rows], axis=1) for t in accuracy.tips.values()]), axis=0)
            sizes = np.linalg.norm(tips, axis=1)
            ok = (sizes > 0) & (predicted > 0)
            ratio = float(np.median(predicted[ok] / sizes[ok])) if ok.any() else float("nan")
            listed = ", ".join(names[k] for k in far[:6]) + (", ..." if far.size > 6 else "")
            warnings.append(
                f"warning: {far.size} of {len(names)} measured tips ({listed}) are up to {nearest[far].max():.3g} m "
                f"from every model's prediction, more than half the robot's length ({robot_length:.3g} m)"
                + (f"; the predicted tips are about {ratio:.3g}× as far from the base as the measured ones"
                   if np.isfinite(ratio) else "")
                + ": check the measured file's length unit (CSV: the unit column, default m; TOML: length_unit) "
                "and that the tips are in the robot's base frame")
    return MeasuredResult(
        configurations=names, measured_tips=tips, errors=errors,
        table={label: table3(e, configs, rows) for label, e in errors.items()},
        missing=[n for n in configs.names if n not in measured], warnings=warnings,
    )
