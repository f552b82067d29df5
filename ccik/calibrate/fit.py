"""`calibrate`: fit a robot's geometry, actuator maps and measurement frame to measured tips."""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Callable

import numpy as np

from ..inputs import positive_number
from ..robot import Robot
from ..robot_file import load_robot
from . import adequacy as _adequacy
from .blas import single_blas_thread
from .fitted_robot import fitted_robot
from .identifiability import DEFAULT_TOLERANCE, _condition, _reduced, analyse
from .measurement_model import MeasurementFunctions, rotation_matrix
from .measurements import Measurements, load_measurements
from .plausibility import check_actuator_maps, implausible_moves
from .parameters import DEFAULT_PARAMETERS, ParameterLayout, layout_for
from .result import CalibrationResult, ParameterEstimate
from .solver import LOSSES, levenberg_marquardt

# The measurement noise [m] per coordinate assumed when none is given: a typical optical tracker.
# Residuals above 30 times it (10 times a given measurement_noise) fail the fit as not at the
# noise floor; above 10 times the default they are a warning.
DEFAULT_NOISE = 5e-4
# A measurement noise or resolution above this fraction of the arm's length is a unit error.
MAX_NOISE_FRACTION = 0.05


class TooFewSamples(ValueError):
    """Fewer tip coordinates than selected parameters: no fit is possible. `status` is the one a
    result with too few distinct commands carries (for `ccik calibrate --json`)."""

    status = "too_few_distinct_commands"


def calibrate(robot, data, model: str = "allen", parameters=None, **options) -> CalibrationResult:
    with single_blas_thread():  # small dense algebra: extra BLAS threads only wait for cores
        return _calibrate(robot, data, model, parameters, **options)


def _calibrate(
    robot: Robot,
    data: Measurements,
    model: str = "allen",
    parameters=None,
    *,
    loss: str = "linear",
    loss_scale: float | None = None,
    prior: dict | None = None,
    measurement_noise: float | None = None,
    measurement_resolution: float | None = None,
    orientation_weight: float = 0.1,
    base_pose="auto",
    cv_folds: int = 5,
    max_iterations: int = 100,
    time_limit: float = 60.0,
    identifiability_tolerance: float = DEFAULT_TOLERANCE,
    max_relative_standard_error: float = 0.25,
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
    _assess: bool = True,
    **model_options,
) -> CalibrationResult:
    """Least-squares fit (robot: a Robot, bundled name or TOML path; data: Measurements or a
    CSV/.npz path) of `parameters` (names or groups, see ccik.calibrate.parameters; default:
    geometry, actuator maps, base pose and marker offset) so that `model` reproduces the measured
    tips [m, measurement frame]. Per-muscle maps: "muscles" (or muscle_gain, muscle_coefficient,
    muscle_reference_pressure, or one muscle's, muscle_gain[4]) in place of the section's shared map.

    loss: "linear", "huber" or "soft_l1" on each sample's tip-error norm, with `loss_scale` [m]
    (default: from the residuals of a first linear fit, 2 × their median). prior: {name or group:
    standard deviation [SI]} towards the nominal values, weighed against tip errors of
    `measurement_noise` [m]. base_pose: "auto" (rigid alignment of the nominal tips to the
    measured ones) as the starting guess when the base pose is fitted, and the identity when it
    is not (data in the robot's base frame); "identity"; or a (4, 4) transform of the robot base
    in the measurement frame: the starting guess when fitted, held fixed when base_pose is left
    out of `parameters`. The summary's notes say which. measurement_noise [m] per coordinate
    (default 0.5 mm; above 5 % of the arm's length: ValueError, a unit error): weighs the prior
    and sets the noise floor: a fit whose residuals exceed 10
    times it (30 times the default) returns ok=False, status "residual_above_noise", with the
    reason (the solver converged; the message starts with its stopping reason; tips more than half
    the robot's length off: status "residual_too_large"); when the first fit is
    above 3 times it, the fit restarts with each fitted section offset ψ0 turned by ±120° (a
    muscle-numbering error) and keeps the lowest cost. With
    measured tip_poses the marker frame's orientation error [rad] enters too, weighted by
    orientation_weight [m/rad]; the marker body's orientation in the tip frame (marker_rotation,
    3 rotation-vector parameters) is fitted by default with poses (leave it out of `parameters`
    to hold the marker frame parallel to the tip frame).
    cv_folds: k of the k-fold cross-validated RMS (0 to skip). A parameter is fixed as
    unidentifiable when its column is within identifiability_tolerance of the others' span, or
    when its standard error exceeds max_relative_standard_error times its scale (L0, d, gain,
    the pressure span, 1 rad, a tenth of the robot's length). Model options (order, span, ...)
    go to make_model. Parameters the data cannot separate are fixed at nominal and reported.
    Each fit is bounded by max_iterations and time_limit [s]; a fit that did not converge returns
    with ok=False and the reason.

    Repeated identical commands count once towards the sample minimum, the identifiability
    analysis and the cross-validation folds (split by distinct command); too few distinct
    commands is ok=False (status "too_few_distinct_commands"). Their scatter measures the noise,
    which then replaces the default measurement_noise, unless it is at the measurement floor
    (ccik.calibrate.adequacy.noise_floor: rounding, the data's grid step, or the tracker's
    measurement_resolution [m], its quantisation step): such repeats measure no noise. Whether the model class can explain the
    data is judged without a guessed noise (ccik.calibrate.adequacy: lack of fit against the
    repeats, correlated residuals of neighbouring configurations, cross-validated against
    in-sample RMS): evidence of a model error is ok=False, status "model_inadequate", with the
    evidence and the parameters that moved implausibly far from the robot file (ccik.calibrate.
    plausibility.implausible_moves) in the message; such moves alone are a "warning:" note.

    Actuator maps are checked for the signature of a wrong pressure unit (ccik.calibrate.
    plausibility): a fitted gain (polynomial: c1) more than 2× from nominal, or pressure data
    spanning under 25 % of a section's limits, is a "warning:" note and the fit stays ok (it
    reproduces the data, and a nominal gain can be a rough guess); a fitted map that takes the
    pressure limits to lengths outside 0.5–2 L0 is not a physical muscle, and the saved robot's
    length limits would be that image, so the result is ok=False (status "implausible_robot").
    Length data of an inextensible section must meet l1 + l2 + l3 = 3·L0 on every row (to
    ccik.model.SUM_TOL): a free rest_length there is set from the sums (not fitted), a held one
    must match them; otherwise ValueError naming the section and rows. Every option is checked
    (ValueError naming it).
    """
    t_start = time.perf_counter()
    say = progress or (lambda msg: None)
    if isinstance(robot, (str, Path)):
        robot = load_robot(robot)
    if not isinstance(robot, Robot):
        raise ValueError(f"robot must be a ccik.Robot or a robot name or file, got {type(robot).__name__}")
    if isinstance(data, (str, Path)):
        data = load_measurements(data)
    if not isinstance(data, Measurements):
        raise ValueError(f"data must be a ccik.Measurements or a measurements file, got {type(data).__name__}")
    data.check_for(robot)
    if not isinstance(loss, str) or loss not in LOSSES:
        raise ValueError(f"loss must be one of {', '.join(LOSSES)}, got {loss!r}")
    if loss_scale is not None:
        loss_scale = _number("loss_scale", loss_scale, unit="m")
    if isinstance(cv_folds, bool) or not isinstance(cv_folds, (int, np.integer)) or cv_folds < 0 or cv_folds == 1:
        raise ValueError(f"cv_folds must be 0 (no cross-validation) or an integer ≥ 2, got {cv_folds!r}")
    max_iterations = _number("max_iterations", max_iterations, integer=True)
    time_limit = _number("time_limit", time_limit, unit="s")
    noise_given = measurement_noise is not None
    if measurement_noise is None:
        measurement_noise = DEFAULT_NOISE
    measurement_noise = _number("measurement_noise", measurement_noise, unit="m")
    if measurement_resolution is not None:
        measurement_resolution = _number("measurement_resolution", measurement_resolution, unit="m")
    arm = sum(s.rest_length for s in robot.sections)
    for name, value in (("measurement_noise", measurement_noise), ("measurement_resolution", measurement_resolution)):
        if value is not None and value > MAX_NOISE_FRACTION * arm:  # a unit error (mm given as m), not a tracker
            raise ValueError(f"{name} = {value:g} m is more than {MAX_NOISE_FRACTION:.0%} of the robot's length "
                             f"({arm:.3g} m): it is in metres per coordinate (0.5 mm is 0.0005)")
    orientation_weight = _number("orientation_weight", orientation_weight, unit="m/rad")
    # A tolerance of 0 (or below) would disable the rank test, 1 or more would fix everything.
    identifiability_tolerance = _number("identifiability_tolerance", identifiability_tolerance)
    if identifiability_tolerance >= 1:
        raise ValueError(f"identifiability_tolerance must be below 1 (a relative column distance), "
                         f"got {identifiability_tolerance!r}")
    max_relative_standard_error = _number("max_relative_standard_error", max_relative_standard_error)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if progress is not None and not callable(progress):
        raise ValueError(f"progress must be a callable taking one line of text, or None, got {progress!r}")
    prior = _check_prior(prior)

    if parameters is None and data.tip_poses is not None:
        parameters = DEFAULT_PARAMETERS + ("marker_rotation",)  # the marker body's orientation too
    declared_g = data.gravity_direction if model == "cosserat" else None
    if declared_g is not None:  # gravity known in the measurement frame: the rod's nominal, not fitted
        given = model_options.get("gravity_direction")
        if given is not None and not np.allclose(np.asarray(given, float) / np.linalg.norm(given), declared_g, atol=1e-9):
            raise ValueError(f"gravity_direction: the option {tuple(given)} differs from the measurements' "
                             f"declared {declared_g}: give one")
        model_options = {**model_options, "gravity_direction": declared_g}
    layout = layout_for(robot, data.input_kind, parameters, model=model,
                        gravity_declared=declared_g is not None)  # per-muscle maps where selected
    selected = layout.select(parameters)
    # Length data of an inextensible section fix its L0 (l1 + l2 + l3 = 3·L0 on every row): a
    # free rest_length there is set from the sums, not fitted; off-sum rows are refused.
    free_l0 = {layout.parameters[i].section: int(i) for i in selected if layout.parameters[i].group == "rest_length"}
    from_sums = {free_l0[k]: L0 for k, L0 in data.rest_lengths_from_sums(robot, free_l0).items()}
    for i, L0 in from_sums.items():
        if not layout.lower[i] <= L0 <= layout.upper[i]:
            raise ValueError(f"Measurements: the lengths of section {layout.parameters[i].section} sum to "
                             f"3·{L0:.6g} m, outside the bounds of {layout.names[i]} "
                             f"[{layout.lower[i]:.6g}, {layout.upper[i]:.6g}] m: check the length unit")
    selected = np.array([i for i in selected if i not in from_sums], dtype=int)
    N = len(data)
    if 3 * N <= len(selected):  # nothing to fit: refused, with the status a result would carry
        raise TooFewSamples(
            f"{N} samples give {3 * N} tip coordinates for {len(selected)} parameters: need more than "
            f"{len(selected) // 3} samples (many more for a useful fit), or fewer parameters"
        )
    # Repeated identical commands measure the noise, not the model: they count once towards the
    # sample minimum, the identifiability analysis and the cross-validation folds.
    labels, distinct = _adequacy.command_groups(data.inputs)
    G = len(distinct)
    too_few = (f"{G} distinct commands ({N} samples; repeated commands count once) give {3 * G} distinct tip "
               f"coordinates for {len(selected)} parameters: need more than {len(selected) // 3} distinct commands "
               "(many more for a useful fit), or fewer parameters") if 3 * G <= len(selected) else ""
    # Repeats that scatter at the measurement floor (exact duplicates, a tracker's rounding)
    # measure no noise: the default (or given) noise stays.
    repeat_noise, repeat_dof, _ = _adequacy.measured_noise(data.tip_positions, labels, measurement_resolution)
    noise_measured = not noise_given and repeat_dof > 0
    if noise_measured:  # the data's own noise, in place of the default guess
        measurement_noise = repeat_noise
    functions = MeasurementFunctions(robot, model, model_options, layout)
    rotations = None if data.tip_poses is None else data.tip_poses[:, :3, :3]
    problem = _Problem(functions, layout, data.inputs, data.tip_positions, prior, measurement_noise,
                       rotations, orientation_weight)

    # The measurement frame. A fitted base pose starts from a rigid alignment of the nominal
    # tips to the measured ones ("auto") or from the given transform; a base pose left out of
    # `parameters` is held at the given transform, or the identity (data in the robot's base
    # frame) for "auto"/"identity": never at an alignment the fit cannot correct.
    theta0 = layout.nominal
    fit_position = any(layout.parameters[i].group == "base_position" for i in selected)
    fit_rotation = any(layout.parameters[i].group == "base_rotation" for i in selected)
    R0, t0 = _initial_frame(problem, theta0, base_pose)
    if isinstance(base_pose, str):
        if not fit_rotation:
            R0 = np.eye(3)
        if not fit_position:
            t0 = np.zeros(3)
        if (fit_position or fit_rotation) and base_pose == "auto":
            frame_note = ("base pose fitted, starting from a rigid alignment of the nominal tips to the data "
                          "(the 'nominal' base_position in the table is that alignment's)"
                          + ("" if fit_position and fit_rotation else
                             f"; base {'rotation' if fit_position else 'position'} held at "
                             f"{'identity' if fit_position else 'zero'}"))
        elif fit_position or fit_rotation:
            frame_note = "base pose fitted, starting from the identity"
        else:
            frame_note = "base pose not fitted: held at the identity (data in the robot's base frame)"
    else:
        frame_note = ("base pose fitted, starting from the given base_pose" if fit_position or fit_rotation
                      else "base pose not fitted: held at the given base_pose")
    if fit_position != fit_rotation and not isinstance(base_pose, str):
        frame_note += f" (only base_{'position' if fit_position else 'rotation'} fitted)"
    for k, a in enumerate("xyz"):
        theta0[layout.index(f"base_position[{a}]")] = t0[k]
    reported_nominal = theta0.copy()  # the table's nominal: the input robot's L0, not the sums'
    for i, L0 in from_sums.items():
        theta0[i] = L0
    problem.nominal = theta0.copy()
    problem.rotation_guess = R0
    problem.lower = layout.lower + (theta0 - layout.nominal)  # the base position's box moves with its guess
    problem.upper = layout.upper + (theta0 - layout.nominal)

    y0 = functions.positions(data.inputs, theta0, R0)
    residuals_before = y0 - data.tip_positions
    if not np.isfinite(residuals_before).all():
        raise ValueError(f"model '{model}' is not finite on some samples at the nominal parameters")

    _, J0 = functions.positions_and_jacobian(data.inputs, theta0, R0)
    bad = np.flatnonzero(~np.isfinite(J0).all(axis=(1, 2)))
    if bad.size:
        raise ValueError(
            f"model '{model}': the parameter Jacobian is not finite on {bad.size} of {N} samples (first: sample "
                       f"{bad[0]}): its published formula is singular where a section is exactly straight; use "
                       "'allen' or 'godage', or leave out those samples")
    def choose(theta, loss_now, scale_now, sigma):
        """(kept, report): the rank test, then fixing what is determined only to worse than its
        scale (a standard error above a fraction of it, e.g. L0 against a threshold pressure),
        one at a time, the lowest in priority first, all at θ."""
        J_distinct = problem.jacobian(theta, rows=distinct)  # each distinct command once
        kept, report = analyse(J_distinct, selected, layout, identifiability_tolerance)
        for _ in range(len(kept)):
            worst = _poorly_determined(problem.covariance(theta, kept, loss_now, scale_now, sigma=sigma,
                                                          rows=distinct),
                                       kept, layout, max_relative_standard_error, report, say)
            if worst is None:
                break
            kept = np.array([i for i in kept if i != worst], dtype=int)
        report.rank = len(kept)
        report.condition_number = _condition_of(J_distinct, kept, layout)
        return kept, report

    # Before the fit, with the expected noise, so that a nearly flat direction does not send the
    # first fit wandering along its valley.
    kept, report = choose(theta0, "linear", 1.0, measurement_noise)
    if report.unidentifiable:
        say("at the nominal point: " + report.message)
    iterations = 0
    scale = loss_scale
    fit = problem.fit(kept, theta0, "linear", 1.0, max_iterations, time_limit, say)
    iterations += fit.iterations
    # Multi-start over each section's ψ0 in 120° steps when the first fit is not near the
    # noise floor: a muscle-numbering error is a common local minimum that LM cannot leave.
    restarts = []
    if _noise_per_coordinate(problem.residuals(fit.theta)) > 3.0 * measurement_noise:
        best, best_start = fit, None
        for i in kept:
            if layout.parameters[i].group != "offset":
                continue
            for shift in (2.0 * math.pi / 3.0, -2.0 * math.pi / 3.0):
                start = theta0.copy()
                start[i] += shift
                trial = problem.fit(kept, start, "linear", 1.0, max_iterations, time_limit, lambda m: None)
                iterations += trial.iterations
                if trial.converged and trial.cost < best.cost:
                    best, best_start = trial, (i, shift)
        if best is not fit:
            # A restart that came back to the first fit's offsets (mod 360°) is the same minimum
            # reached a little lower, not a muscle-numbering error: only a kept offset that
            # moved by more than 60° from the first fit's is named.
            moved = [(layout.names[j], math.degrees(_wrapped(best.theta[j] - fit.theta[j]))) for j in kept
                     if layout.parameters[j].group == "offset"
                     and abs(_wrapped(best.theta[j] - fit.theta[j])) > math.pi / 3.0]
            i, shift = best_start
            if moved:
                restarts = [f"{layout.names[i]} {math.degrees(shift):+.0f}° was kept, which moved "
                            + ", ".join(f"{name} by {deg:+.0f}°" for name, deg in moved) + " from the first fit"]
                say(f"a restart with {layout.names[i]} {math.degrees(shift):+.0f}° from nominal reached a lower cost")
            else:
                say(f"a restart with {layout.names[i]} {math.degrees(shift):+.0f}° returned to the first fit's "
                    "offsets at a slightly lower cost")
            fit = best
    if loss != "linear":
        if scale is None:  # from the linear fit, then once more from the robust one
            scale = 2.0 * float(np.median(np.linalg.norm(problem.residuals(fit.theta), axis=1)))
            fit = problem.fit(kept, fit.theta, loss, max(scale, 1e-12), max_iterations, time_limit, say)
            iterations += fit.iterations
            scale = 2.0 * float(np.median(np.linalg.norm(problem.residuals(fit.theta), axis=1)))
        fit = problem.fit(kept, fit.theta, loss, max(scale, 1e-12), max_iterations, time_limit, say)
        iterations += fit.iterations

    # Identifiability again at the solution, from scratch: what the nominal point could not
    # separate may be identifiable where the fit went (and the reverse). Refit until the set
    # of fitted parameters settles (a few rounds at most).
    rounds = 1
    settled = False
    for rounds in range(1, 5):
        kept_new, report = choose(fit.theta, loss, scale or 1.0, None)
        if sorted(kept_new) == sorted(kept):
            settled = True
            break
        theta = fit.theta.copy()
        dropped = sorted(set(kept) - set(kept_new))
        theta[dropped] = theta0[dropped]
        admitted = [layout.names[i] for i in sorted(set(kept_new) - set(kept))]
        say(f"at the solution: {report.message}" + (f" (re-admitted: {', '.join(admitted)})" if admitted else ""))
        kept = np.array(sorted(kept_new), dtype=int)
        fit = problem.fit(kept, theta, loss, scale or 1.0, max_iterations, time_limit, say)
        iterations += fit.iterations
    J = problem.jacobian(fit.theta)
    fit_seconds = time.perf_counter() - t_start

    theta = fit.theta
    residuals_after = problem.residuals(theta)
    se = problem.standard_errors(theta, kept, loss, scale or 1.0)
    estimates = []
    for i, p in enumerate(layout.parameters):
        status = ("fitted" if i in kept else "set from the data: l1 + l2 + l3 = 3·L0" if i in from_sums
                  else "fixed: unidentifiable" if p.name in report.unidentifiable else "not selected")
        nominal = reported_nominal[i]
        change = 100.0 * (theta[i] - nominal) / abs(nominal) if nominal != 0 else float("nan")
        estimates.append(ParameterEstimate(p.name, p.unit, float(nominal), float(theta[i]),
                                           float(se.get(i, float("nan"))), float(change), status))
    width = problem.upper - problem.lower
    at_bound = [layout.names[i] for i in kept
                if theta[i] <= problem.lower[i] + 1e-9 * width[i] or theta[i] >= problem.upper[i] - 1e-9 * width[i]]

    cv_errors, cv_note = None, ""
    if cv_folds and len(kept) == 0:
        cv_note = "nothing was fitted"
    elif cv_folds:
        say(f"{cv_folds}-fold cross-validation")
        cv_errors, cv_note = _cross_validate(
            robot, data, labels, len(kept), cv_folds, seed,
            dict(model=model, parameters=parameters, loss=loss, loss_scale=loss_scale, prior=prior,
                 measurement_noise=measurement_noise if noise_given else None,
                 measurement_resolution=measurement_resolution,
                 orientation_weight=orientation_weight, base_pose=base_pose, cv_folds=0,
                 max_iterations=max_iterations, time_limit=time_limit,
                 identifiability_tolerance=identifiability_tolerance,
                 max_relative_standard_error=max_relative_standard_error, _assess=False, **model_options))
    notes = [frame_note, "identifiability tested at the solution" + (
        f" (fitted set settled after {rounds} re-test{'s' if rounds > 1 else ''})" if settled
        else f" (fitted set still changing after {rounds} rounds: the last refit was not re-tested)")]
    ok = fit.converged and np.isfinite(residuals_after).all()
    message = fit.message
    # A converged fit that fails on its residuals says so in its status: "residual_too_large"
    # (more than half the robot off), "residual_above_noise" (not at the noise floor).
    noise_status = None
    size = sum(s.rest_length for s in robot.sections)
    rms_after = float(np.sqrt(np.mean(np.sum(residuals_after**2, axis=1))))
    if rms_after > 0.5 * size:
        message = (f"{'converged, but ' if ok else message + '; '}the fitted tips are {rms_after:.3g} m off (RMS), "
                   f"more than half the robot's length ({size:.3g} m): check the units and frame of the measurements")
        if ok:
            noise_status = "residual_too_large"
        ok = False
    noise_hat = _noise_per_coordinate(residuals_after)
    structurally_ok = ok  # converged, finite, not off by half the robot: the model's verdict applies
    if restarts:
        notes.append(f"the fit from nominal stopped higher; the restart with {restarts[0]} "
                     "(check the section's muscle numbering)")
    if noise_hat > 10.0 * measurement_noise and not (noise_given or noise_measured) \
            and noise_hat <= 30.0 * measurement_noise:
        notes.append(f"warning: the residuals ({noise_hat * 1e3:.3g} mm per coordinate, robust estimate) are "
                     f"{noise_hat / measurement_noise:.0f} times the default measurement noise "
                     f"({measurement_noise * 1e3:.3g} mm): a model that does not fit these data, or a local minimum; "
                     "give measurement_noise to make this a failure")
    elif noise_hat > 10.0 * measurement_noise:
        message += (f"; the residuals ({noise_hat * 1e3:.3g} mm per coordinate, robust estimate) are "
                    f"{noise_hat / measurement_noise:.0f} times the "
                    + (f"noise measured by repeated commands ({measurement_noise * 1e3:.3g} mm)" if noise_measured
                       else f"expected measurement noise (measurement_noise = {measurement_noise * 1e3:.3g} mm)")
                    + ": the fit is not at the noise floor "
                    "(a local minimum, wrong units or frame, or a model that does not fit these data)")
        if ok:
            noise_status = "residual_above_noise"
        ok = False
    # Can the model class explain the data? Evidence that needs no guessed noise level.
    adequacy = None
    if _assess:
        # A robust loss treats samples beyond 3 × its scale as outliers: so do the tests.
        rows = np.arange(N) if loss == "linear" or not scale else \
            np.flatnonzero(np.linalg.norm(residuals_after, axis=1) <= 3.0 * scale)
        sub_labels = np.unique(labels[rows], return_inverse=True)[1].ravel()
        predicted = residuals_after[rows] + data.tip_positions[rows]
        adequacy = _adequacy.assess(data.tip_positions[rows], residuals_after[rows], predicted, sub_labels, len(kept),
                                    _rms_of_errors(cv_errors), rms_after, cv_folds if cv_errors is not None else 0,
                                    measurement_resolution)
    moved = implausible_moves(estimates)
    status_override = None
    if too_few:
        ok, status_override = False, "too_few_distinct_commands"
        message = too_few + ("; " + message if message else "")
    elif adequacy is not None and adequacy.inadequate and structurally_ok:
        ok, status_override = False, "model_inadequate"
        message = (f"the {model} model cannot explain these data: " + "; ".join(adequacy.evidence)
                   + (f"; the fit absorbed it into implausible parameters: {'; '.join(moved)}" if moved else "")
                   + _suggestion(model) + f" (fit: {message})")
    if status_override == "model_inadequate":  # the verdict replaces the default-noise warning
        notes = [n for n in notes if not n.startswith("warning: the residuals")]
    if moved and status_override != "model_inadequate":
        notes.append("warning: parameters moved implausibly far from the robot file (an effect the model does not "
                     "contain, or a wrong robot file): " + "; ".join(moved))
    if at_bound:
        message += f"; at a physical bound: {', '.join(at_bound)}"
    status = status_override or noise_status or fit.status
    try:
        new_robot = fitted_robot(robot, layout, theta)
    except ValueError as exc:  # e.g. a fitted polynomial map that is not monotone
        ok, new_robot, status = False, None, "invalid_robot"
        message = (f"the fitted values do not make a valid robot: {exc}; constrain the map with a prior "
                   "(prior={'coefficient': σ}) or a lower polynomial order, or fit over the full pressure range")

    if new_robot is not None:
        for i, (s, t) in enumerate(zip(robot.sections, new_robot.sections)):
            L0 = theta[layout.index(f"rest_length[{i}]")]
            if t.rest_length != L0:
                notes.append(f"section {i}: its muscles' fitted thresholds lie outside their pressure limits in "
                             f"the fit's gauge; the fitted robot moves rest_length[{i}] ({L0:.6g} → "
                             f"{t.rest_length:.6g} m) and them together into the limits (the same lengths)")
    if new_robot is not None and data.input_kind == "pressures":
        # A gain far from nominal, or data in a corner of the limits, is a warning (the fit does
        # reproduce the data, and a nominal gain may be a rough guess: started from gains ×0.2 the
        # fit recovers the truth); a map that takes the pressure limits to lengths outside
        # 0.5–2 L0 is not a physical muscle and would be saved as such: not ok.
        map_notes, implausible = check_actuator_maps(robot, new_robot, data.pressures)
        notes += map_notes
        if implausible:
            ok = False
            status = status if status_override else "implausible_robot"
            message += "; " + implausible
    R_fit = R0 @ rotation_matrix([theta[layout.index(f"base_rotation[{a}]")] for a in "xyz"])
    base = np.eye(4)
    base[:3, :3] = R_fit
    base[:3, 3] = [theta[layout.index(f"base_position[{a}]")] for a in "xyz"]
    return CalibrationResult(
        robot=new_robot, input_robot=robot, base_pose=base,
        marker_offset=np.array([theta[layout.index(f"marker_offset[{a}]")] for a in "xyz"]),
        model=model, model_options=dict(model_options), input_kind=data.input_kind,
        parameters=estimates, theta=theta, layout=layout, rotation_guess=R0, functions=functions,
        residuals_before=residuals_before, residuals_after=residuals_after,
        cv_errors=cv_errors, cv_folds=cv_folds if cv_errors is not None else 0, cv_note=cv_note,
        identifiability=report, ok=bool(ok), status=status, message=message, iterations=iterations,
        fit_seconds=fit_seconds, loss=loss, loss_scale=scale, measured=data.tip_positions.copy(),
        data_source=data.source, n_samples=N, notes=notes, n_distinct=G, adequacy=adequacy, implausible=moved,
    )


calibrate.__doc__ = _calibrate.__doc__


def _suggestion(model: str) -> str:
    """The rod model as the next candidate for any other model (it is not in the registry of the
    four constant-curvature models, ccik.models.MODELS: make_model dispatches it by name)."""
    from ..model import ALL_MODEL_NAMES, ROD_MODEL

    if ROD_MODEL in ALL_MODEL_NAMES and model != ROD_MODEL:
        return ("; a constant-curvature model has no gravity sag or non-uniform bending: try model='cosserat' "
                "(`--model cosserat`, the static rod with its own weight) and compare the cross-validated RMS")
    return ""


def _rms_of_errors(errors) -> float:
    """RMS [m] of per-sample held-out errors (NaN when absent)."""
    if errors is None or not np.isfinite(errors).any():
        return float("nan")
    return float(np.sqrt(np.nanmean(np.asarray(errors) ** 2)))


def _cross_validate(robot, data, labels, n_fitted, k, seed, options):
    """Held-out tip errors [m] (N,) of k complete calibrations, each on the other folds only:
    from nominal, with its own initial frame, identifiability, restarts and robust scale, so
    the held-out error is not borrowed from the full-data fit. Folds split the distinct commands
    (labels (N,)): every repeat of a command is in the same fold. (errors, note)."""
    N = len(data)
    G = int(labels.max()) + 1
    if G < k or 3 * (G - G // k - 1) <= n_fitted:
        return None, (f"too few distinct commands ({G} of {N} samples) for {k}-fold cross-validation of "
                      f"{n_fitted} parameters")
    errors = np.full(N, np.nan)
    failed = 0
    for fold in group_folds(labels, k, seed):
        train = np.setdiff1d(np.arange(N), fold)
        try:
            sub = _calibrate(robot, data.subset(train), **options)
        except ValueError:
            failed += 1
            continue
        failed += not sub.ok
        errors[fold] = np.linalg.norm(sub.predict(data.inputs[fold]) - data.tip_positions[fold], axis=1)
    note = f"{failed} of {k} cross-validation fits failed or did not converge" if failed else ""
    return errors, note


def group_folds(labels: np.ndarray, k: int, seed: int = 0) -> list[np.ndarray]:
    """k folds (sample indices, sorted) that split the distinct commands `labels` (N,) at random
    (seeded): every repeat of a command lies in the same fold, so no fold is tested on a
    command it was trained on."""
    labels = np.asarray(labels)
    order = np.random.default_rng(seed).permutation(int(labels.max()) + 1)
    return [np.flatnonzero(np.isin(labels, groups)) for groups in np.array_split(order, k)]


def _number(name: str, value, **kw):
    """ccik.inputs.positive_number, refusing strings too (an option is a number, not text)."""
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    return positive_number(name, value, **kw)


def _wrapped(angle: float) -> float:
    """`angle` [rad] wrapped to [-π, π)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def _check_prior(prior) -> dict | None:
    """prior as {name or group: standard deviation [SI]} (positive, finite), or ValueError
    naming the entry; names are checked against the robot's parameters later."""
    if prior is None:
        return None
    if not isinstance(prior, dict):
        raise ValueError(f"prior must be a dict {{parameter name or group: standard deviation [SI]}}, "
                         f"got {type(prior).__name__} {prior!r}")
    checked = {}
    for key, sigma in prior.items():
        if not isinstance(key, str):
            raise ValueError(f"prior: keys must be parameter names or groups, got {key!r}")
        checked[key] = _number(f"prior[{key!r}]", sigma)
    return checked


def _noise_per_coordinate(residuals) -> float:
    """Robust estimate [m] of the residuals' standard deviation per coordinate (1.4826 × MAD
    about zero), insensitive to a few outliers."""
    r = np.asarray(residuals, dtype=float).ravel()
    return float(1.4826 * np.median(np.abs(r))) if r.size else 0.0


def _condition_of(J, kept, layout) -> float:
    """Condition number of the unit-column Jacobian of the fitted parameters."""
    return _condition(_reduced(J * layout.scales)[:, kept])


def _poorly_determined(cov, kept, layout, threshold, report, say) -> int | None:
    """The lowest-priority parameter whose scaled standard error exceeds `threshold` (recorded in
    the report with its most correlated partners), or None."""
    if cov is None:
        return None
    rel = np.sqrt(np.maximum(np.diag(cov), 0.0))
    poor = [int(kept[k]) for k in np.flatnonzero(rel > layout.fix_thresholds(kept, threshold))]
    if not poor:
        return None
    worst = layout.priority(poor)[-1]
    k = list(kept).index(worst)
    corr = cov[k] / np.maximum(rel[k] * rel, 1e-300)
    name = layout.names[worst]
    report.unidentifiable.append(name)
    report.confounded_with[name] = [layout.names[kept[j]] for j in np.argsort(-np.abs(corr))
                                    if j != k and abs(corr[j]) > 0.9][:4]
    report.poorly_determined[name] = float(rel[k])
    say(f"{name} is determined only to {rel[k]:.3g} times its scale: fixed at nominal")
    return worst


class _Fit:
    def __init__(self, theta, result):
        self.theta = theta
        self.converged = result.converged
        self.status = result.status
        self.message = result.message
        self.iterations = result.iterations
        self.cost = result.cost


class _Problem:
    """The residuals of one data set for a choice of free parameters, in scaled coordinates."""

    def __init__(self, functions: MeasurementFunctions, layout: ParameterLayout, inputs, tips, prior, noise,
                 rotations=None, orientation_weight: float = 0.1):
        self.functions, self.layout = functions, layout
        self.inputs, self.tips = inputs, tips
        # Measured marker orientations (N, 3, 3), if poses were given: 3 more residuals per sample,
        # the rotation error [rad] times orientation_weight [m/rad].
        self.rotations, self.orientation_weight = rotations, orientation_weight
        self.group = 3 if rotations is None else 6
        self.nominal = layout.nominal
        self.rotation_guess = np.eye(3)
        self.scales = layout.scales
        self.prior_sigma = {}
        for key, sigma in (prior or {}).items():
            sigma = float(sigma)
            if not (math.isfinite(sigma) and sigma > 0):
                raise ValueError(f"prior[{key!r}] must be a positive standard deviation, got {sigma}")
            for i in layout.select([key]):
                self.prior_sigma[int(i)] = sigma
        self.prior_indices = sorted(self.prior_sigma)
        self.noise = noise
        self.lower, self.upper = layout.lower, layout.upper

    def jacobian(self, theta, rows=None) -> np.ndarray:
        """(group·N + n_prior, P): the data Jacobian [m/SI] (orientation rows included) of the
        samples `rows` (default all) and the prior's rows in the same units, for the
        identifiability analysis."""
        U, Y = (self.inputs, self.tips) if rows is None else (self.inputs[rows], self.tips[rows])
        Rm = None if self.rotations is None else self.rotations if rows is None else self.rotations[rows]
        _, J = self._data_rows(U, Y, Rm, theta)
        return self.with_prior_rows(J)

    def _data_rows(self, U, Y, Rm, theta):
        """(r (N, group), J (N, group, P)) of the data at θ [SI]."""
        y, J = self.functions.positions_and_jacobian(U, theta, self.rotation_guess)
        if Rm is None:
            return y - Y, J
        R, dR = self.functions.orientations_and_jacobian(U, theta, self.rotation_guess)
        w = self.orientation_weight
        M = np.einsum("nji,njk->nik", Rm, R)  # R_measuredᵀ R_predicted
        e = 0.5 * np.stack([M[:, 2, 1] - M[:, 1, 2], M[:, 0, 2] - M[:, 2, 0], M[:, 1, 0] - M[:, 0, 1]], axis=1)
        dM = np.einsum("nji,njkp->nikp", Rm, dR)
        de = 0.5 * np.stack([dM[:, 2, 1] - dM[:, 1, 2], dM[:, 0, 2] - dM[:, 2, 0], dM[:, 1, 0] - dM[:, 0, 1]], axis=1)
        return np.concatenate([y - Y, w * e], axis=1), np.concatenate([J, w * de], axis=1)

    def with_prior_rows(self, J: np.ndarray) -> np.ndarray:
        """(rows + n_prior, P): a data Jacobian [m/SI] and the prior's rows in the same units."""
        J = J.reshape(-1, J.shape[-1])
        if not self.prior_indices:
            return J
        rows = np.zeros((len(self.prior_indices), J.shape[1]))
        for r, i in enumerate(self.prior_indices):
            rows[r, i] = self.noise / self.prior_sigma[i]
        return np.vstack([J, rows])

    def residuals(self, theta, rows=None) -> np.ndarray:
        U = self.inputs if rows is None else self.inputs[rows]
        Y = self.tips if rows is None else self.tips[rows]
        return self.functions.positions(U, theta, self.rotation_guess) - Y

    def _fun(self, kept, theta_base, rows):
        U = self.inputs if rows is None else self.inputs[rows]
        Y = self.tips if rows is None else self.tips[rows]
        Rm = None if self.rotations is None else self.rotations if rows is None else self.rotations[rows]
        s = self.scales[kept]
        prior = [(k, i) for k, i in enumerate(kept) if i in self.prior_sigma]

        def theta_of(x):
            theta = theta_base.copy()
            theta[kept] = self.nominal[kept] + s * x
            return theta

        def fun(x):
            theta = theta_of(x)
            r, J = self._data_rows(U, Y, Rm, theta)
            r = r.ravel()
            Jx = J.reshape(r.size, -1)[:, kept] * s
            if prior:
                w = np.array([self.noise / self.prior_sigma[i] for _, i in prior])
                rp = w * np.array([theta[i] - self.nominal[i] for _, i in prior])
                Jp = np.zeros((len(prior), len(kept)))
                for row, (k, _) in enumerate(prior):
                    Jp[row, k] = w[row] * s[k]
                r, Jx = np.concatenate([r, rp]), np.vstack([Jx, Jp])
            return r, Jx

        return fun, theta_of, U.shape[0]

    def fit(self, kept, theta_start, loss, scale, max_iterations, time_limit, say, rows=None) -> _Fit:
        if len(kept) == 0:  # every selected parameter was fixed: nothing is left to fit
            from .solver import SolverResult

            return _Fit(theta_start.copy(), SolverResult(np.zeros(0), float("nan"), 0, 0, False, "unidentifiable",
                                                         "no selected parameter can be identified from these data"))
        fun, theta_of, n = self._fun(kept, theta_start, rows)
        s = self.scales[kept]
        x0 = (theta_start[kept] - self.nominal[kept]) / s
        lo = (self.lower[kept] - self.nominal[kept]) / s
        hi = (self.upper[kept] - self.nominal[kept]) / s
        report = None if rows is not None else (lambda it, cost: say(f"iteration {it}: cost {cost:.6g}"))
        result = levenberg_marquardt(fun, x0, lo, hi, self.group, n, loss, scale, max_iterations, time_limit,
                                     progress=report)
        return _Fit(theta_of(result.x), result)

    def standard_errors(self, theta, kept, loss, scale) -> dict[int, float]:
        """{index: standard error [SI]} from the Jacobian and the residual variance (weighted by
        the robust loss's weights at the solution)."""
        cov = self.covariance(theta, kept, loss, scale)
        if cov is None:
            return {}
        se = np.sqrt(np.maximum(np.diag(cov), 0.0)) * self.scales[kept]
        return {int(i): float(v) for i, v in zip(kept, se)}

    def covariance(self, theta, kept, loss, scale, sigma: float | None = None, rows=None) -> np.ndarray | None:
        """Covariance of the scaled free parameters (θ − nominal)/scale, or None without
        degrees of freedom. sigma [m]: the noise per coordinate, for σ²·(JᵀWJ)⁻¹ before a fit.
        Without it, the robust (sandwich) covariance A⁻¹BA⁻¹ at the solution: A = Σ wᵢJᵢᵀJᵢ (the
        IRLS weights wᵢ of the loss) and B = Σ wᵢ²(Jᵢᵀrᵢ)(Jᵢᵀrᵢ)ᵀ over samples, so position and
        orientation rows each count with their own scatter and down-weighted outliers do not
        inflate it; scaled by m/(m − P) for the degrees of freedom. rows: the samples (default all)."""
        fun, _, n = self._fun(kept, theta, rows)
        x = (theta[kept] - self.nominal[kept]) / self.scales[kept]
        r, J = fun(x)
        from .solver import robust_rho

        g = self.group
        _, drho = robust_rho((r[: g * n].reshape(n, g) ** 2).sum(axis=1), loss, scale)
        w = np.concatenate([np.repeat(drho, g), np.ones(r.size - g * n)])
        dof = g * n - len(kept)
        if dof <= 0:
            return None
        A = J.T @ (J * w[:, None])
        Ainv = np.linalg.pinv(A)
        if sigma is not None:
            return Ainv * sigma**2
        Jd = J[: g * n].reshape(n, g, -1)
        grad = np.einsum("ngk,ng->nk", Jd, r[: g * n].reshape(n, g)) * drho[:, None]
        B = grad.T @ grad
        if r.size > g * n:  # prior rows: pseudo-observations with the noise's variance
            Jp = J[g * n:]
            B += Jp.T @ Jp * self.noise**2
        return Ainv @ B @ Ainv * (g * n / dof)


def _initial_frame(problem: _Problem, theta, base_pose):
    """(R, t): the initial base pose in the measurement frame."""
    if isinstance(base_pose, str):
        if base_pose == "identity":
            return np.eye(3), np.zeros(3)
        if base_pose != "auto":
            raise ValueError(f"base_pose must be 'auto', 'identity' or a (4, 4) transform, got {base_pose!r}")
        tips = problem.functions.positions(problem.inputs, theta, np.eye(3))
        return _rigid_alignment(tips, problem.tips)
    T = np.asarray(base_pose, dtype=float)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise ValueError(f"base_pose must be a finite (4, 4) transform, got shape {T.shape}")
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise ValueError("base_pose: its rotation block is not a rotation matrix")
    return R.copy(), T[:3, 3].copy()


def _rigid_alignment(a: np.ndarray, b: np.ndarray):
    """(R, t) minimising Σ‖R aᵢ + t − bᵢ‖² (Kabsch); identity rotation when a is degenerate."""
    ca_, cb = a.mean(axis=0), b.mean(axis=0)
    if a.shape[0] < 3:
        return np.eye(3), cb - ca_
    H = (a - ca_).T @ (b - cb)
    U, S, Vt = np.linalg.svd(H)
    if S[1] <= 1e-9 * max(S[0], 1e-300):  # collinear tips: the rotation is not determined
        return np.eye(3), cb - ca_
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0])
    R = Vt.T @ D @ U.T
    return R, cb - R @ ca_
