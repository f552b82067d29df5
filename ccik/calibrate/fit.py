"""`calibrate`: fit a robot's geometry, actuator maps and measurement frame to measured tips."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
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
from .parameters import DEFAULT_PARAMETERS, ParameterLayout, layout_for
from .plausibility import check_actuator_maps, implausible_moves
from .problem import CalibrationProblem
from .result import CalibrationResult, ParameterEstimate
from .solver import LOSSES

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
    """`calibrate` in the calling thread's BLAS setting (cross-validation calls it per fold)."""
    t_start = time.perf_counter()
    say = progress or (lambda msg: None)
    robot, data = _robot_and_data(robot, data)
    opts = _checked_options(
        robot, data, model, parameters, model_options, loss=loss, loss_scale=loss_scale, prior=prior,
        measurement_noise=measurement_noise, measurement_resolution=measurement_resolution,
        orientation_weight=orientation_weight, base_pose=base_pose, cv_folds=cv_folds,
        max_iterations=max_iterations, time_limit=time_limit, identifiability_tolerance=identifiability_tolerance,
        max_relative_standard_error=max_relative_standard_error, seed=seed, progress=progress, assess=_assess)
    setup = _set_up(robot, data, opts)
    problem, layout = setup.problem, setup.layout
    R0, theta0, reported_nominal, frame_note = _measurement_frame(setup, opts.base_pose)
    residuals_before = _checked_nominal(setup, data, opts.model, theta0, R0)

    # Before the fit, with the expected noise, so that a nearly flat direction does not send the
    # first fit wandering along its valley.
    kept, report = _choose_parameters(setup, opts, theta0, "linear", 1.0, setup.noise, say)
    if report.unidentifiable:
        say("at the nominal point: " + report.message)
    fit, iterations, restarts = _fit_with_restarts(setup, opts, theta0, kept, say)
    fit, scale, n = _robust_refit(setup, opts, fit, kept, say)
    iterations += n
    fit, kept, report, rounds, settled, n = _settle_fitted_set(setup, opts, fit, kept, theta0, scale, say)
    iterations += n
    fit_seconds = time.perf_counter() - t_start

    theta = fit.theta
    residuals_after = problem.residuals(theta)
    estimates, at_bound = _estimates(setup, theta, kept, report, reported_nominal, opts.loss, scale)
    cv_errors, cv_note = _cross_validation(robot, data, setup, opts, kept, say)
    notes = [frame_note, "identifiability tested at the solution" + (
        f" (fitted set settled after {rounds} re-test{'s' if rounds > 1 else ''})" if settled
        else f" (fitted set still changing after {rounds} rounds: the last refit was not re-tested)")]
    if restarts:
        notes.append(f"the fit from nominal stopped higher; the restart with {restarts[0]} "
                     "(check the section's muscle numbering)")
    verdict = _verdict(robot, data, setup, opts, fit, residuals_after, scale, kept, report, estimates, cv_errors,
                       notes)
    message = verdict.message
    if at_bound:
        message += f"; at a physical bound: {', '.join(at_bound)}"
    new_robot, ok, status, message = _fitted_robot_checks(robot, data, layout, theta, verdict, message, notes)
    R_fit = R0 @ rotation_matrix([theta[layout.index(f"base_rotation[{a}]")] for a in "xyz"])
    base = np.eye(4)
    base[:3, :3] = R_fit
    base[:3, 3] = [theta[layout.index(f"base_position[{a}]")] for a in "xyz"]
    return CalibrationResult(
        robot=new_robot, input_robot=robot, base_pose=base,
        marker_offset=np.array([theta[layout.index(f"marker_offset[{a}]")] for a in "xyz"]),
        model=opts.model, model_options=dict(opts.model_options), input_kind=data.input_kind,
        parameters=estimates, theta=theta, layout=layout, rotation_guess=R0, functions=setup.functions,
        residuals_before=residuals_before, residuals_after=residuals_after,
        cv_errors=cv_errors, cv_folds=opts.cv_folds if cv_errors is not None else 0, cv_note=cv_note,
        identifiability=report, ok=bool(ok), status=status, message=message, iterations=iterations,
        fit_seconds=fit_seconds, loss=opts.loss, loss_scale=scale, measured=data.tip_positions.copy(),
        data_source=data.source, n_samples=len(data), notes=notes, n_distinct=len(setup.distinct),
        adequacy=verdict.adequacy, implausible=verdict.moved,
    )


@dataclass
class _Options:
    """The checked options of one calibration (as `calibrate` takes them; measurement_noise [m]
    is the given one or DEFAULT_NOISE; parameters and model_options completed for the data)."""

    model: str
    parameters: object
    model_options: dict
    loss: str
    loss_scale: float | None
    prior: dict | None
    measurement_noise: float
    noise_given: bool
    measurement_resolution: float | None
    orientation_weight: float
    base_pose: object
    cv_folds: int
    max_iterations: int
    time_limit: float
    identifiability_tolerance: float
    max_relative_standard_error: float
    seed: int
    assess: bool

    def for_cross_validation(self) -> dict:
        """The keyword arguments of `_calibrate` for one fold's fit: the same options, no nested
        cross-validation or model assessment, the noise only when it was given."""
        return dict(model=self.model, parameters=self.parameters, loss=self.loss, loss_scale=self.loss_scale,
                    prior=self.prior, measurement_noise=self.measurement_noise if self.noise_given else None,
                    measurement_resolution=self.measurement_resolution,
                    orientation_weight=self.orientation_weight, base_pose=self.base_pose, cv_folds=0,
                    max_iterations=self.max_iterations, time_limit=self.time_limit,
                    identifiability_tolerance=self.identifiability_tolerance,
                    max_relative_standard_error=self.max_relative_standard_error, _assess=False,
                    **self.model_options)


@dataclass
class _Setup:
    """One calibration's data side: the parameter layout and the selected (fitted) indices, the
    L0 set from length sums {index: L0 [m]}, the distinct commands (labels (N,), first rows),
    the too-few-commands message ("" when enough), the noise in use [m] (measured by repeats
    when noise_measured), and the measurement functions and residual problem."""

    layout: ParameterLayout
    selected: np.ndarray
    from_sums: dict
    labels: np.ndarray
    distinct: np.ndarray
    too_few: str
    noise: float
    noise_measured: bool
    functions: MeasurementFunctions
    problem: CalibrationProblem


@dataclass
class _Verdict:
    """The fit's judgement: ok, the status a failure or the solver gives (status_override: the
    model's verdict, which the fitted-robot checks keep), the message, the adequacy tests and the
    implausible parameter moves."""

    ok: bool
    status: str
    status_override: str | None
    message: str
    adequacy: object
    moved: list


def _robot_and_data(robot, data) -> tuple[Robot, Measurements]:
    """The robot and measurements, loaded from their files when given as paths."""
    if isinstance(robot, (str, Path)):
        robot = load_robot(robot)
    if not isinstance(robot, Robot):
        raise ValueError(f"robot must be a ccik.Robot or a robot name or file, got {type(robot).__name__}")
    if isinstance(data, (str, Path)):
        data = load_measurements(data)
    if not isinstance(data, Measurements):
        raise ValueError(f"data must be a ccik.Measurements or a measurements file, got {type(data).__name__}")
    data.check_for(robot)
    return robot, data


def _checked_options(robot, data, model, parameters, model_options, *, loss, loss_scale, prior,
                     measurement_noise, measurement_resolution, orientation_weight, base_pose, cv_folds,
                     max_iterations, time_limit, identifiability_tolerance, max_relative_standard_error, seed,
                     progress, assess) -> _Options:
    """Every option checked (ValueError naming it), the default parameters completed for measured
    poses and the rod's gravity direction taken from the measurements."""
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
    return _Options(model, parameters, model_options, loss, loss_scale, prior, measurement_noise, noise_given,
                    measurement_resolution, orientation_weight, base_pose, cv_folds, max_iterations, time_limit,
                    identifiability_tolerance, max_relative_standard_error, seed, assess)


def _set_up(robot, data, opts: _Options) -> _Setup:
    """The parameter layout and selection, the L0 the length sums fix, the distinct commands and
    the noise their repeats measure, and the residual problem."""
    gravity_declared = opts.model == "cosserat" and data.gravity_direction is not None
    layout = layout_for(robot, data.input_kind, opts.parameters, model=opts.model,
                        gravity_declared=gravity_declared)  # per-muscle maps where selected
    selected = layout.select(opts.parameters)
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
    noise = opts.measurement_noise
    repeat_noise, repeat_dof, _ = _adequacy.measured_noise(data.tip_positions, labels, opts.measurement_resolution)
    noise_measured = not opts.noise_given and repeat_dof > 0
    if noise_measured:  # the data's own noise, in place of the default guess
        noise = repeat_noise
    functions = MeasurementFunctions(robot, opts.model, opts.model_options, layout)
    rotations = None if data.tip_poses is None else data.tip_poses[:, :3, :3]
    problem = CalibrationProblem(functions, layout, data.inputs, data.tip_positions, opts.prior, noise,
                                 rotations, opts.orientation_weight)
    return _Setup(layout, selected, from_sums, labels, distinct, too_few, noise, noise_measured, functions, problem)


def _measurement_frame(setup: _Setup, base_pose):
    """(R0, θ0, the table's nominal θ, the note on the frame): the measurement frame's starting
    guess. A fitted base pose starts from a rigid alignment of the nominal tips to the measured
    ones ("auto") or from the given transform; a base pose left out of `parameters` is held at
    the given transform, or the identity (data in the robot's base frame) for "auto"/"identity":
    never at an alignment the fit cannot correct. The problem's nominal, rotation guess and
    bounds are set to match."""
    layout, selected, problem = setup.layout, setup.selected, setup.problem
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
    for i, L0 in setup.from_sums.items():
        theta0[i] = L0
    problem.nominal = theta0.copy()
    problem.rotation_guess = R0
    problem.lower = layout.lower + (theta0 - layout.nominal)  # the base position's box moves with its guess
    problem.upper = layout.upper + (theta0 - layout.nominal)
    return R0, theta0, reported_nominal, frame_note


def _checked_nominal(setup: _Setup, data, model: str, theta0, R0) -> np.ndarray:
    """The residuals [m] (N, 3) at the nominal parameters; ValueError where the model or its
    parameter Jacobian is not finite there."""
    functions = setup.functions
    y0 = functions.positions(data.inputs, theta0, R0)
    residuals_before = y0 - data.tip_positions
    if not np.isfinite(residuals_before).all():
        raise ValueError(f"model '{model}' is not finite on some samples at the nominal parameters")

    _, J0 = functions.positions_and_jacobian(data.inputs, theta0, R0)
    bad = np.flatnonzero(~np.isfinite(J0).all(axis=(1, 2)))
    if bad.size:
        raise ValueError(
            f"model '{model}': the parameter Jacobian is not finite on {bad.size} of {len(data)} samples (first: "
            f"sample {bad[0]}): its published formula is singular where a section is exactly straight; use "
            "'allen' or 'godage', or leave out those samples")
    return residuals_before


def _choose_parameters(setup: _Setup, opts: _Options, theta, loss, scale, sigma, say):
    """(kept, report): the rank test, then fixing what is determined only to worse than its
    scale (a standard error above a fraction of it, e.g. L0 against a threshold pressure),
    one at a time, the lowest in priority first, all at θ [SI]. sigma [m]: the noise for the
    covariance before a fit (None: the robust covariance at a solution)."""
    problem, layout, distinct = setup.problem, setup.layout, setup.distinct
    J_distinct = problem.jacobian(theta, rows=distinct)  # each distinct command once
    kept, report = analyse(J_distinct, setup.selected, layout, opts.identifiability_tolerance)
    for _ in range(len(kept)):
        worst = _poorly_determined(problem.covariance(theta, kept, loss, scale, sigma=sigma, rows=distinct),
                                   kept, layout, opts.max_relative_standard_error, report, say)
        if worst is None:
            break
        kept = np.array([i for i in kept if i != worst], dtype=int)
    report.rank = len(kept)
    report.condition_number = _condition_of(J_distinct, kept, layout)
    return kept, report


def _fit_with_restarts(setup: _Setup, opts: _Options, theta0, kept, say):
    """(fit, iterations, restarts): the linear fit from θ0, then, when it is not near the noise
    floor, restarts with each fitted section offset ψ0 turned by ±120° (a muscle-numbering
    error is a common local minimum that LM cannot leave), keeping the lowest cost. restarts:
    the sentence naming a kept restart that moved the offsets (empty otherwise)."""
    problem, layout = setup.problem, setup.layout
    fit = problem.fit(kept, theta0, "linear", 1.0, opts.max_iterations, opts.time_limit, say)
    iterations = fit.iterations
    restarts = []
    if not _noise_per_coordinate(problem.residuals(fit.theta)) > 3.0 * setup.noise:  # near the floor (or NaN)
        return fit, iterations, restarts
    best, best_start = fit, None
    for i in kept:
        if layout.parameters[i].group != "offset":
            continue
        for shift in (2.0 * math.pi / 3.0, -2.0 * math.pi / 3.0):
            start = theta0.copy()
            start[i] += shift
            trial = problem.fit(kept, start, "linear", 1.0, opts.max_iterations, opts.time_limit, lambda m: None)
            iterations += trial.iterations
            if trial.converged and trial.cost < best.cost:
                best, best_start = trial, (i, shift)
    if best is fit:
        return fit, iterations, restarts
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
    return best, iterations, restarts


def _robust_refit(setup: _Setup, opts: _Options, fit, kept, say):
    """(fit, loss scale [m] or None, iterations): the robust loss's fit from the linear one; a
    scale not given is 2 × the median tip error of the linear fit, then of a first robust one."""
    problem = setup.problem
    scale, iterations = opts.loss_scale, 0
    if opts.loss == "linear":
        return fit, scale, iterations
    if scale is None:  # from the linear fit, then once more from the robust one
        scale = 2.0 * float(np.median(np.linalg.norm(problem.residuals(fit.theta), axis=1)))
        fit = problem.fit(kept, fit.theta, opts.loss, max(scale, 1e-12), opts.max_iterations, opts.time_limit, say)
        iterations += fit.iterations
        scale = 2.0 * float(np.median(np.linalg.norm(problem.residuals(fit.theta), axis=1)))
    fit = problem.fit(kept, fit.theta, opts.loss, max(scale, 1e-12), opts.max_iterations, opts.time_limit, say)
    return fit, scale, iterations + fit.iterations


def _settle_fitted_set(setup: _Setup, opts: _Options, fit, kept, theta0, scale, say):
    """(fit, kept, report, rounds, settled, iterations): identifiability again at the solution,
    from scratch (what the nominal point could not separate may be identifiable where the fit
    went, and the reverse), refitting until the set of fitted parameters settles (4 rounds at
    most)."""
    problem, layout = setup.problem, setup.layout
    iterations, rounds, settled = 0, 1, False
    for rounds in range(1, 5):
        kept_new, report = _choose_parameters(setup, opts, fit.theta, opts.loss, scale or 1.0, None, say)
        if sorted(kept_new) == sorted(kept):
            settled = True
            break
        theta = fit.theta.copy()
        dropped = sorted(set(kept) - set(kept_new))
        # A dropped geometry or frame parameter returns to its nominal. A rod mechanical one
        # keeps the value the fit reached: it is dropped there because it has no effect at that
        # value (an EI so stiff that the section does not sag), and its nominal, a guess, would
        # put back the sag the data ruled out.
        reset = [i for i in dropped if layout.parameters[i].group not in _ROD_MECHANICS]
        theta[reset] = theta0[reset]
        admitted = [layout.names[i] for i in sorted(set(kept_new) - set(kept))]
        say(f"at the solution: {report.message}" + (f" (re-admitted: {', '.join(admitted)})" if admitted else ""))
        kept = np.array(sorted(kept_new), dtype=int)
        fit = problem.fit(kept, theta, opts.loss, scale or 1.0, opts.max_iterations, opts.time_limit, say)
        iterations += fit.iterations
    return fit, kept, report, rounds, settled, iterations


def _estimates(setup: _Setup, theta, kept, report, reported_nominal, loss, scale):
    """(the table's ParameterEstimate rows, the names of fitted parameters at a physical bound)."""
    problem, layout = setup.problem, setup.layout
    se = problem.standard_errors(theta, kept, loss, scale or 1.0)
    estimates = []
    for i, p in enumerate(layout.parameters):
        status = ("fitted" if i in kept else "set from the data: l1 + l2 + l3 = 3·L0" if i in setup.from_sums
                  else "fixed: unidentifiable" if p.name in report.unidentifiable else "not selected")
        nominal = reported_nominal[i]
        change = 100.0 * (theta[i] - nominal) / abs(nominal) if nominal != 0 else float("nan")
        estimates.append(ParameterEstimate(p.name, p.unit, float(nominal), float(theta[i]),
                                           float(se.get(i, float("nan"))), float(change), status))
    width = problem.upper - problem.lower
    at_bound = [layout.names[i] for i in kept
                if theta[i] <= problem.lower[i] + 1e-9 * width[i] or theta[i] >= problem.upper[i] - 1e-9 * width[i]]
    return estimates, at_bound


def _cross_validation(robot, data, setup: _Setup, opts: _Options, kept, say):
    """(held-out tip errors [m] (N,) or None, the note on them) of opts.cv_folds folds."""
    if opts.cv_folds and len(kept) == 0:
        return None, "nothing was fitted"
    if not opts.cv_folds:
        return None, ""
    say(f"{opts.cv_folds}-fold cross-validation")
    return _cross_validate(robot, data, setup.labels, len(kept), opts.cv_folds, opts.seed,
                           opts.for_cross_validation())


def _verdict(robot, data, setup: _Setup, opts: _Options, fit, residuals_after, scale, kept, report, estimates,
             cv_errors, notes) -> _Verdict:
    """Whether the fit calibrated the robot: converged and finite, its residuals at the noise
    floor, enough distinct commands and identifiable parameters, and a model class the
    adequacy tests do not reject. Notes (warnings) are appended to `notes`."""
    noise, noise_measured = setup.noise, setup.noise_measured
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
    if noise_hat > 10.0 * noise and not (opts.noise_given or noise_measured) and noise_hat <= 30.0 * noise:
        notes.append(f"warning: the residuals ({noise_hat * 1e3:.3g} mm per coordinate, robust estimate) are "
                     f"{noise_hat / noise:.0f} times the default measurement noise "
                     f"({noise * 1e3:.3g} mm): a model that does not fit these data, or a local minimum; "
                     "give measurement_noise to make this a failure")
    elif noise_hat > 10.0 * noise:
        message += (f"; the residuals ({noise_hat * 1e3:.3g} mm per coordinate, robust estimate) are "
                    f"{noise_hat / noise:.0f} times the "
                    + (f"noise measured by repeated commands ({noise * 1e3:.3g} mm)" if noise_measured
                       else f"expected measurement noise (measurement_noise = {noise * 1e3:.3g} mm)")
                    + ": the fit is not at the noise floor "
                    "(a local minimum, wrong units or frame, or a model that does not fit these data)")
        if ok:
            noise_status = "residual_above_noise"
        ok = False
    adequacy = _adequacy_of(data, setup, opts, residuals_after, scale, kept, cv_errors, rms_after) \
        if opts.assess else None
    moved = implausible_moves(estimates)
    status_override = None
    if setup.too_few:
        ok, status_override = False, "too_few_distinct_commands"
        message = setup.too_few + ("; " + message if message else "")
    elif structurally_ok and report.rank < MIN_RANK_FRACTION * report.n_selected:
        ok, status_override = False, "unidentifiable"
        message = (f"the data determine only {report.rank} of the {report.n_selected} selected parameters "
                   f"(fewer than {MIN_RANK_FRACTION:.0%}); not identifiable, held at nominal: "
                   f"{', '.join(report.unidentifiable)}; leave them out of `parameters` or give them a prior by "
                   "name, or collect more distinct commands" + ("; " + message if message else ""))
    elif adequacy is not None and adequacy.inadequate and structurally_ok:
        ok, status_override = False, "model_inadequate"
        message = (f"the {opts.model} model cannot explain these data: " + "; ".join(adequacy.evidence)
                   + (f"; the fit absorbed it into implausible parameters: {'; '.join(moved)}" if moved else "")
                   + _suggestion(opts.model) + f" (fit: {message})")
    if status_override == "model_inadequate":  # the verdict replaces the default-noise warning
        notes[:] = [n for n in notes if not n.startswith("warning: the residuals")]
    if moved and status_override != "model_inadequate":
        notes.append("warning: parameters moved implausibly far from the robot file (an effect the model does not "
                     "contain, or a wrong robot file): " + "; ".join(moved))
    return _Verdict(ok, status_override or noise_status or fit.status, status_override, message, adequacy, moved)


def _adequacy_of(data, setup: _Setup, opts: _Options, residuals_after, scale, kept, cv_errors, rms_after):
    """Can the model class explain the data? Evidence that needs no guessed noise level
    (ccik.calibrate.adequacy), on the samples a robust loss keeps (within 3 × its scale)."""
    N = len(data)
    rows = np.arange(N) if opts.loss == "linear" or not scale else \
        np.flatnonzero(np.linalg.norm(residuals_after, axis=1) <= 3.0 * scale)
    sub_labels = np.unique(setup.labels[rows], return_inverse=True)[1].ravel()
    predicted = residuals_after[rows] + data.tip_positions[rows]
    return _adequacy.assess(data.tip_positions[rows], residuals_after[rows], predicted, sub_labels, len(kept),
                            _rms_of_errors(cv_errors), rms_after, opts.cv_folds if cv_errors is not None else 0,
                            opts.measurement_resolution)


def _fitted_robot_checks(robot, data, layout, theta, verdict: _Verdict, message, notes):
    """(the fitted Robot or None, ok, status, message): the fitted values made a robot, its moved
    rest lengths noted, its actuator maps checked for the signature of a wrong pressure unit."""
    ok, status = verdict.ok, verdict.status
    try:
        new_robot = fitted_robot(robot, layout, theta)
    except ValueError as exc:  # e.g. a fitted polynomial map that is not monotone
        ok, new_robot, status = False, None, "invalid_robot"
        message = (f"the fitted values do not make a valid robot: {exc}; constrain the map with a prior "
                   "(prior={'coefficient': σ}) or a lower polynomial order, or fit over the full pressure range")
    if new_robot is None:
        return new_robot, ok, status, message
    for i, (s, t) in enumerate(zip(robot.sections, new_robot.sections)):
        L0 = theta[layout.index(f"rest_length[{i}]")]
        if t.rest_length != L0:
            notes.append(f"section {i}: its muscles' fitted thresholds lie outside their pressure limits in "
                         f"the fit's gauge; the fitted robot moves rest_length[{i}] ({L0:.6g} → "
                         f"{t.rest_length:.6g} m) and them together into the limits (the same lengths)")
    if data.input_kind == "pressures":
        # A gain far from nominal, or data in a corner of the limits, is a warning (the fit does
        # reproduce the data, and a nominal gain may be a rough guess: started from gains ×0.2 the
        # fit recovers the truth); a map that takes the pressure limits to lengths outside
        # 0.5–2 L0 is not a physical muscle and would be saved as such: not ok.
        map_notes, implausible = check_actuator_maps(robot, new_robot, data.pressures)
        notes += map_notes
        if implausible:
            ok = False
            status = status if verdict.status_override else "implausible_robot"
            message += "; " + implausible
    return new_robot, ok, status, message


_ROD_MECHANICS = ("bending_stiffness", "linear_weight", "torsional_stiffness")

# A fit that leaves most selected parameters to the identifiability analysis (held at nominal
# without the user naming them) has not calibrated the robot: not ok, status "unidentifiable".
MIN_RANK_FRACTION = 0.5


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



def _initial_frame(problem: CalibrationProblem, theta, base_pose):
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
