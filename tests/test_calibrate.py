"""Calibration: exact parameter Jacobians, the synthetic acceptance runs, identifiability, errors."""

from __future__ import annotations

import math

import mpmath as mp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import ccik
from ccik.calibrate import Measurements, calibrate, layout_for, synthetic_measurements
from ccik.calibrate.measurement_model import MeasurementFunctions
from ccik.truth.exact_arc import arc_parameters, arc_transform
import dataclasses as dc
from pathlib import Path
from ccik.cli import main as ccik_main
from ccik.units import PRESSURE_UNITS

OCTARM = ccik.load_robot("octarm")


# --- an independent mpmath measurement model (exact arc, Rodrigues, affine/polynomial maps) ----
def _mp_rotation(w):
    a = mp.sqrt(w[0] ** 2 + w[1] ** 2 + w[2] ** 2)
    K = mp.matrix([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    if a == 0:
        return mp.eye(3)
    return mp.eye(3) + (mp.sin(a) / a) * K + ((1 - mp.cos(a)) / a**2) * K * K


def mp_column(robot, layout, theta, u, R_guess, j, measure=None) -> np.ndarray:
    """Column j of the measurement Jacobian by a 40-digit central difference (step 1e-15 of the
    parameter's scale) of `measure` (default _mp_measurement), independent of CasADi; call
    inside mp.workdps(40)."""
    measure = measure or _mp_measurement
    h = mp.mpf(10) ** -15 * layout.scales[j]
    tp = [mp.mpf(float(x)) for x in theta]
    tm = list(tp)
    tp[j] += h
    tm[j] -= h
    col = (measure(robot, layout, tp, u, R_guess) - measure(robot, layout, tm, u, R_guess)) / (2 * h)
    return np.array([float(c) for c in col])


def _mp_measurement(robot, layout, theta, u, R_guess):
    v = dict(zip(layout.names, theta))
    R, p = mp.eye(3), mp.matrix([0, 0, 0])
    for i, s in enumerate(robot.sections):
        L0, d, psi = v[f"rest_length[{i}]"], v[f"radius[{i}]"], v[f"offset[{i}]"]
        lengths = []
        for k in range(3):
            x = mp.mpf(float(u[3 * i + k]))
            if layout.inputs == "lengths":
                lengths.append(x)
                continue
            x -= v[f"reference_pressure[{i}]"]
            if s.actuator.is_affine:
                lengths.append(L0 + v[f"gain[{i}]"] * x)
            else:
                lengths.append(L0 + sum(v[f"coefficient[{i}][{c}]"] * x**c
                                        for c in range(1, len(s.actuator.coefficients) + 1)))
        arc_s, th, beta = arc_parameters(*lengths, d)
        Ri, pi = arc_transform(arc_s, th, beta + psi)
        p = p + R * pi
        R = R * Ri
    m = mp.matrix([v[f"marker_offset[{a}]"] for a in "xyz"])
    t = mp.matrix([v[f"base_position[{a}]"] for a in "xyz"])
    Rb = mp.matrix(R_guess.tolist()) * _mp_rotation([v[f"base_rotation[{a}]"] for a in "xyz"])
    return t + Rb * (p + R * m)


def _check_jacobian(robot, inputs, model, rng, **opts):
    layout = layout_for(robot, inputs)
    theta = layout.nominal + layout.scales * rng.uniform(-0.05, 0.05, len(layout))
    R_guess = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
    f = MeasurementFunctions(robot, model, opts, layout)
    if inputs == "pressures":
        lim = robot.pressure_limits
        U = rng.uniform(lim[:, 0], lim[:, 1], size=(3, robot.n_actuators))
    else:
        U = robot.rest_lengths + rng.uniform(0.0, 0.1, size=(3, robot.n_actuators)) * robot.rest_lengths
    _, J = f.positions_and_jacobian(U, theta, R_guess)
    worst = 0.0
    with mp.workdps(40):
        for n in range(U.shape[0]):
            for j in range(len(layout)):
                ref = mp_column(robot, layout, theta, U[n], R_guess, j)
                scale = max(np.linalg.norm(ref), 1e-300)
                err = np.linalg.norm(J[n, :, j] - ref) / scale if np.linalg.norm(ref) > 0 else np.linalg.norm(J[n, :, j])
                worst = max(worst, err)
                assert err < 1e-9, (layout.names[j], err, J[n, :, j], ref)
    return worst


def test_parameter_jacobian_matches_mpmath_octarm_pressures():
    _check_jacobian(OCTARM, "pressures", "allen", np.random.default_rng(1))


@pytest.mark.slow
def test_parameter_jacobian_matches_mpmath_jones_and_lengths():
    _check_jacobian(OCTARM, "pressures", "jones", np.random.default_rng(2))
    _check_jacobian(ccik.load_robot("tdcr2"), "lengths", "allen", np.random.default_rng(3))


def test_parameter_jacobian_matches_mpmath_polynomial_map():
    s = OCTARM.sections
    poly = [ccik.Section(rest_length=x.rest_length, radius=x.radius, offset=0.1 * i,
                         actuator=ccik.PolynomialActuator(coefficients=(1.5e-7, 2e-13, -1e-19),
                                                          pressure_limits=(0.0, 6e5), reference_pressure=1e4))
            for i, x in enumerate(s)]
    _check_jacobian(ccik.Robot(sections=poly[:2]), "pressures", "allen", np.random.default_rng(4))


# --- the synthetic acceptance runs ---------------------------------------------------------
def _equivalent_truth(truth, robot, result):
    """The true parameters in the gauge the fit chose (Allen): ψ0 of section 0 fixed at nominal
    by moving the base yaw and the marker, and each threshold pressure fixed at nominal by moving
    L0 (l = L0 + g·(p − p0) depends on L0 − g·p0 only). Derived by hand, not from the fit."""
    eq = dict(truth)
    fixed = set(result.identifiability.unidentifiable)
    assert fixed == {"offset[0]", "reference_pressure[0]", "reference_pressure[1]", "reference_pressure[2]"}
    b = truth["offset[0]"] - robot.sections[0].offset
    Rz = Rotation.from_rotvec([0, 0, b]).as_matrix()
    for i in range(robot.n_sections):
        eq[f"offset[{i}]"] = truth[f"offset[{i}]"] - b
        p0_nom = robot.sections[i].actuator.reference_pressure
        eq[f"rest_length[{i}]"] = truth[f"rest_length[{i}]"] - truth[f"gain[{i}]"] * (truth[f"reference_pressure[{i}]"] - p0_nom)
        eq[f"reference_pressure[{i}]"] = p0_nom
    m = Rz.T @ np.array([truth[f"marker_offset[{a}]"] for a in "xyz"])
    Rb = Rotation.from_rotvec([truth[f"base_rotation[{a}]"] for a in "xyz"]).as_matrix() @ Rz
    r_rel = Rotation.from_matrix(result.rotation_guess.T @ Rb).as_rotvec()
    for k, a in enumerate("xyz"):
        eq[f"marker_offset[{a}]"] = m[k]
        eq[f"base_rotation[{a}]"] = r_rel[k]
    return eq


def _heldout_rms(result, truth, seed, n=300, noise=5e-4):
    test = synthetic_measurements(OCTARM, n, noise, seed=seed, truth=truth)
    e = result.predict(pressures=test.measurements.pressures) - test.measurements.tip_positions
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1)))), test.noise_rms


def test_octarm_60_samples_heldout_within_10_percent_of_noise_floor():
    syn = synthetic_measurements(OCTARM, 60, 5e-4, seed=7)
    result = calibrate(OCTARM, syn.measurements)
    assert result.ok, result.message
    assert result.rms_before > 0.01  # centimetres before calibration
    rms, floor = _heldout_rms(result, syn.truth, seed=10_007)
    assert rms <= 1.10 * floor, (rms, floor)
    assert result.cv_rms <= 1.25 * syn.noise_rms  # k-fold agrees with the independent held-out set
    assert result.rms_after < syn.noise_rms  # in-sample beats the noise (it fits some of it)


@pytest.mark.slow
def test_true_parameters_within_three_standard_errors_in_95_percent_of_50_runs():
    inside = {}
    all_inside = 0
    for seed in range(50):
        syn = synthetic_measurements(OCTARM, 60, 5e-4, seed=100 + seed)
        result = calibrate(OCTARM, syn.measurements, cv_folds=0)
        assert result.ok, result.message
        eq = _equivalent_truth(syn.truth, OCTARM, result)
        ok_all = True
        for p in result.parameters:
            if p.status != "fitted":
                continue
            z = abs(p.fitted - eq[p.name]) / p.standard_error
            inside.setdefault(p.name, []).append(z <= 3.0)
            ok_all &= z <= 3.0
        all_inside += ok_all
    coverage = {k: float(np.mean(v)) for k, v in inside.items()}
    assert len(coverage) == 20
    assert min(coverage.values()) >= 0.95, coverage
    assert all_inside >= 0.85 * 50  # all 20 at once: ≈ 0.997^20 ≈ 0.95 expected


def test_outliers_robust_loss_within_20_percent_and_plain_loss_worse():
    syn = synthetic_measurements(OCTARM, 60, 5e-4, seed=11, outlier_fraction=0.05)
    assert syn.outliers.sum() == 3
    robust = calibrate(OCTARM, syn.measurements, loss="soft_l1", cv_folds=0)
    plain = calibrate(OCTARM, syn.measurements, cv_folds=0)
    assert robust.ok and plain.ok
    rms_robust, floor = _heldout_rms(robust, syn.truth, seed=10_011)
    rms_plain, _ = _heldout_rms(plain, syn.truth, seed=10_011)
    assert rms_robust <= 1.20 * floor, (rms_robust, floor)
    assert rms_plain >= 2.0 * rms_robust, (rms_plain, rms_robust)
    huber = calibrate(OCTARM, syn.measurements, loss="huber", cv_folds=0)
    assert _heldout_rms(huber, syn.truth, seed=10_011)[0] <= 1.20 * floor


def test_one_bending_plane_is_reported_and_fit_returns():
    truth = synthetic_measurements(OCTARM, 2, seed=3).truth
    for i in range(3):
        truth[f"offset[{i}]"] = 0.0  # every section bends in the same plane
    syn = synthetic_measurements(OCTARM, 60, 5e-4, seed=3, truth=truth, plane=True)
    result = calibrate(OCTARM, syn.measurements)
    un = set(result.identifiability.unidentifiable)
    # Planar tips: the marker's offset normal to the plane and the base's position along that
    # normal move every tip by the same vector, so only their sum is seen.
    assert {"marker_offset[y]"} <= un or {"base_position[y]"} <= un, un
    assert "marker_offset[y]" in result.identifiability.message
    assert result.rms_after < 3 * syn.noise_rms
    assert np.isfinite(result.cv_rms)


def test_never_actuated_section_is_reported_by_name():
    syn = synthetic_measurements(OCTARM, 60, 5e-4, seed=5, idle_sections=(1,))
    result = calibrate(OCTARM, syn.measurements, cv_folds=0)
    un = set(result.identifiability.unidentifiable)
    # Section 1 stays straight at p = p_min: its radius, its ψ0 and its gain have no effect.
    assert {"radius[1]", "gain[1]"} <= un, un
    assert "radius[1]" in result.identifiability.message
    assert result.ok
    assert result.rms_after < 2 * syn.noise_rms


@pytest.mark.parametrize("model,opts", [("jones", {}), ("godage", {"order": 8}), ("walker_frazelle", {})])
def test_same_fit_for_every_model_name(model, opts):
    syn = synthetic_measurements(OCTARM, 60, 5e-4, seed=21)
    result = calibrate(OCTARM, syn.measurements, model=model, cv_folds=0, **opts)
    assert result.rms_after < result.rms_before / 5
    if model != "walker_frazelle":  # the others are (nearly) the exact arc the data came from
        assert result.rms_after < 1.2 * syn.noise_rms
    else:  # a piecewise approximation, up to 1.3 cm off the arc: its own error remains
        assert result.rms_after > 3 * syn.noise_rms


def test_truth_outside_model_class_leaves_an_error():
    syn = synthetic_measurements(OCTARM, 60, 5e-4, seed=9, sag=0.1)
    result = calibrate(OCTARM, syn.measurements, cv_folds=0)
    assert result.rms_after > 1.5 * syn.noise_rms  # what calibration cannot fix shows


# --- results: save, load, predict ----------------------------------------------------------
def test_saved_robot_loads_and_reproduces_predictions(tmp_path):
    syn = synthetic_measurements(OCTARM, 60, 5e-4, seed=13)
    result = calibrate(OCTARM, syn.measurements, cv_folds=0)
    path = result.save(tmp_path / "fitted.toml")
    text = path.read_text()
    assert "psi" in text and "deg" in text and "# RMS tip error" in text
    loaded = ccik.load_robot(path)
    P = syn.measurements.pressures[:10]
    model = ccik.make_model(loaded, "allen")
    T = model.fk_batch(np.array([loaded.lengths_from_pressures(p) if np.all(p >= loaded.pressure_limits[:, 0])
                                 else _lengths(loaded, p) for p in P]))
    tips = T[:, :3, 3] + T[:, :3, :3] @ result.marker_offset
    world = tips @ result.base_pose[:3, :3].T + result.base_pose[:3, 3]
    assert np.abs(world - result.predict(pressures=P)).max() < 1e-9
    with pytest.raises(ValueError, match="refusing to overwrite"):
        result.save(path)
    assert OCTARM.sections[0].rest_length == 0.30  # the input robot is unchanged


def _lengths(robot, p):
    return np.concatenate([s.rest_length + s.actuator.extension(p[3 * i:3 * i + 3]) for i, s in enumerate(robot.sections)])


def test_csv_round_trip_in_declared_units(tmp_path):
    from ccik.calibrate import write_measurements_csv

    syn = synthetic_measurements(OCTARM, 20, 5e-4, seed=2)
    path = write_measurements_csv(tmp_path / "d.csv", syn.measurements, pressure_unit="psi", length_unit="mm",
                                  comment="test data")
    back = ccik.load_measurements(path)
    assert np.allclose(back.pressures, syn.measurements.pressures, rtol=1e-14)
    assert np.allclose(back.tip_positions, syn.measurements.tip_positions, rtol=1e-14)
    # Units declared once, as in robot files, above a header of bare names.
    (tmp_path / "declared.csv").write_text('# length_unit = "mm"\n# pressure_unit = "psi"\n'
                                           + ",".join([f"p{k}" for k in range(1, 10)] + ["x", "y", "z"]) + "\n"
                                           + ",".join(["10"] * 9 + ["1", "2", "3"]) + "\n")
    d = ccik.load_measurements(tmp_path / "declared.csv")
    assert np.allclose(d.pressures, 10 * 6894.757293168361) and np.allclose(d.tip_positions, [[1e-3, 2e-3, 3e-3]])
    np.savez(tmp_path / "d.npz", pressures=syn.measurements.pressures, tip_positions=syn.measurements.tip_positions)
    assert np.array_equal(ccik.load_measurements(tmp_path / "d.npz").pressures, syn.measurements.pressures)


def test_committed_octarm_dataset_calibrates():
    from ccik.bundled import PROBLEMS_DIR

    data = ccik.load_measurements(PROBLEMS_DIR / "calibration" / "octarm_synthetic.csv")
    result = calibrate(OCTARM, data)
    assert result.ok and result.rms_after < 1e-3 and result.rms_before > 1e-2


# --- bad input -----------------------------------------------------------------------------
def test_bad_input_errors(tmp_path):
    P = np.zeros((10, 9))
    Y = np.zeros((10, 3))
    with pytest.raises(ValueError, match="10 samples but the measured tips have 9"):
        Measurements(pressures=P, tip_positions=Y[:9])
    bad = P.copy()
    bad[4, 2] = np.nan
    with pytest.raises(ValueError, match="row 4 is not finite"):
        Measurements(pressures=bad, tip_positions=Y)
    (tmp_path / "nounits.csv").write_text("p1,p2,p3,p4,p5,p6,p7,p8,p9,x,y,z\n" + ",".join(["0"] * 12) + "\n")
    with pytest.raises(ValueError, match="has no unit"):
        ccik.load_measurements(tmp_path / "nounits.csv")
    (tmp_path / "nan.csv").write_text("p1 [psi],x [m],y [m],z [m]\n1,2,3,4\n1,nan,3,4\n")
    with pytest.raises(ValueError, match="line 3 has a NaN"):
        ccik.load_measurements(tmp_path / "nan.csv")
    syn = synthetic_measurements(OCTARM, 20, seed=1)
    with pytest.raises(ValueError, match="unknown parameter 'stiffness'"):
        calibrate(OCTARM, syn.measurements, parameters=["radius", "stiffness"])
    with pytest.raises(ValueError, match="5 samples give 15 tip coordinates for 24 parameters"):
        calibrate(OCTARM, syn.measurements.subset(range(5)))
    with pytest.raises(ValueError, match="has 3 columns but robot 'octarm' has 9"):
        calibrate(OCTARM, Measurements(pressures=np.zeros((20, 3)), tip_positions=np.zeros((20, 3))))
    with pytest.raises(ValueError, match="loss must be one of"):
        calibrate(OCTARM, syn.measurements, loss="cauchy")
    with pytest.raises(ValueError, match=r"outside robot 'octarm''s limits \[0, 90\] psi .*pressure unit"):
        calibrate(OCTARM, Measurements(pressures=syn.measurements.pressures * 100, tip_positions=syn.measurements.tip_positions))
    wrong_unit = calibrate(OCTARM, Measurements(pressures=syn.measurements.pressures,
                                                tip_positions=syn.measurements.tip_positions * 1000), cv_folds=0)
    assert not wrong_unit.ok and "check the units" in wrong_unit.message
    with pytest.raises(ValueError, match="gain' needs pressure data"):
        calibrate(ccik.load_robot("tdcr2"), Measurements(lengths=np.full((20, 6), 0.04), tip_positions=Y[:1].repeat(20, 0)),
                  parameters=["gain"])


# --- other robots, priors, gauges ------------------------------------------------------------
def _tendon_measurements(robot, n, noise, seed):
    """Length commands of inextensible sections (sum 3·L0), tips by the production FK, a base
    far away and turned by ~115°, a marker offset."""
    from ccik.calibrate.measurement_model import rotation_matrix

    rng = np.random.default_rng(seed)
    Q = []
    for _ in range(n):
        q = []
        for s in robot.sections:
            lo, hi = s.length_limits[0]
            d = rng.uniform(-1, 1, 3)
            q += list(s.rest_length + (d - d.mean()) * (hi - lo) * 0.4)
        Q.append(q)
    Q = np.array(Q)
    T = ccik.make_model(robot, "allen").fk_batch(Q)
    R, t = rotation_matrix([0.1, -0.2, 2.0]), np.array([1.0, 2.0, -0.5])
    Y = (T[:, :3, 3] + T[:, :3, :3] @ [0.003, 0.0, 0.01]) @ R.T + t + rng.normal(0, noise, (n, 3))
    return Measurements(lengths=Q, tip_positions=Y)


def test_tendon_arms_with_length_data():
    for robot in (ccik.load_robot("tdcr2"),
                  ccik.Robot(sections=[ccik.Section(rest_length=0.05, radius=0.006, extensible=False, offset=0.3 * i,
                                                    length_limits=(0.045, 0.055)) for i in range(4)])):
        data = _tendon_measurements(robot, 80, 2e-5, seed=robot.n_sections)
        result = calibrate(robot, data)
        assert result.ok, result.message
        assert result.rms_after < 1.2 * 2e-5 * math.sqrt(3) and result.rms_before > 1e-3
        # With length commands an inextensible section's L0 is the data's l1 + l2 + l3 over 3 (it
        # enters the Allen model nowhere else), set from them rather than fitted.
        status = {p.name: p for p in result.parameters}
        for i, s in enumerate(robot.sections):
            assert status[f"rest_length[{i}]"].status.startswith("set from the data")
            assert abs(status[f"rest_length[{i}]"].fitted - data.lengths[:, 3 * i:3 * i + 3].sum(axis=1).mean() / 3) < 1e-15
        assert np.allclose(result.base_pose[:3, 3], [1.0, 2.0, -0.5], atol=2e-3)


def test_polynomial_threshold_pressure_is_confounded_with_L0_and_c1():
    s = OCTARM.sections
    robot = ccik.Robot(sections=[ccik.Section(rest_length=x.rest_length, radius=x.radius,
                                              actuator=ccik.PolynomialActuator(coefficients=(1.2e-7, 4e-13),
                                                                               pressure_limits=(0, 6.2e5)))
                                 for x in s])
    syn = synthetic_measurements(robot, 80, 5e-4, seed=7)
    result = calibrate(robot, syn.measurements, cv_folds=0)
    assert result.ok and result.rms_after < syn.noise_rms * 1.05
    # p0 shifts are absorbed exactly by L0 and c1 (a re-expansion of the quadratic).
    assert set(result.identifiability.confounded_with["reference_pressure[1]"]) == {"rest_length[1]", "coefficient[1][1]"}


def test_prior_makes_a_threshold_pressure_determined():
    syn = synthetic_measurements(OCTARM, 60, 5e-4, seed=8)
    result = calibrate(OCTARM, syn.measurements, prior={"reference_pressure": 3 * 6894.757}, cv_folds=0)
    assert "reference_pressure[0]" not in result.identifiability.unidentifiable
    row = next(p for p in result.parameters if p.name == "reference_pressure[0]")
    assert row.status == "fitted" and np.isfinite(row.standard_error)


def test_godage_separates_L0_from_threshold_only_through_truncation_and_says_so():
    syn = synthetic_measurements(OCTARM, 60, 5e-4, seed=21)
    result = calibrate(OCTARM, syn.measurements, model="godage", order=8, cv_folds=0)
    assert "reference_pressure[0]" in result.identifiability.poorly_determined
    assert "times its scale" in result.identifiability.message
    assert all(p.standard_error < 0.25 * abs(p.nominal) for p in result.parameters
               if p.status == "fitted" and p.name.startswith("rest_length"))


def test_calibrate_is_callable_as_package_and_function():
    import ccik.calibrate as package

    syn = synthetic_measurements(OCTARM, 20, 5e-4, seed=1)
    assert callable(ccik.calibrate) and callable(package)
    assert ccik.calibrate(OCTARM, syn.measurements, cv_folds=0).ok


def test_compiled_and_virtual_machine_paths_agree(monkeypatch):
    from ccik.calibrate import measurement_model as mm

    layout = layout_for(OCTARM, "pressures")
    rng = np.random.default_rng(0)
    theta = layout.nominal + layout.scales * rng.uniform(-0.05, 0.05, len(layout))
    U = rng.uniform(0, 6e5, size=(7, 9))
    R = Rotation.from_rotvec([0.3, -0.2, 1.0]).as_matrix()
    fast = MeasurementFunctions(OCTARM, "allen", {}, layout)
    slow = MeasurementFunctions(OCTARM, "allen", {}, layout)
    slow._batch = None  # CasADi's virtual machine, as without a C compiler
    y1, J1 = fast.positions_and_jacobian(U, theta, R)
    y2, J2 = slow.positions_and_jacobian(U, theta, R)
    assert fast._batch is not None or mm._compiled  # a compiler is present on the test machine
    assert np.abs(y1 - y2).max() < 1e-14 and np.abs(J1 - J2).max() <= 1e-12 * np.abs(J2).max()
    assert np.abs(fast.positions(U, theta, R) - y2).max() < 1e-14


def test_nothing_identifiable_returns_not_ok_with_the_reason():
    syn = synthetic_measurements(OCTARM, 60, 5e-4, seed=5, idle_sections=(1,))
    result = calibrate(OCTARM, syn.measurements, parameters="radius[1],gain[1]")
    assert not result.ok and result.status == "unidentifiable"
    assert result.identifiability.unidentifiable == ["radius[1]", "gain[1]"]
    assert result.rms_after == result.rms_before  # nothing was changed


def test_measured_poses_add_orientation_residuals():
    from ccik.calibrate.problem import CalibrationProblem

    syn = synthetic_measurements(OCTARM, 40, 5e-4, seed=12)
    truth_fit = calibrate(OCTARM, syn.measurements, cv_folds=0)
    # Poses of the true marker frame (orientation from the true robot), positions as measured.
    layout = layout_for(OCTARM, "pressures")
    theta = np.array([syn.truth[n] for n in layout.names])
    R, _ = truth_fit.functions.orientations_and_jacobian(syn.measurements.pressures, theta, np.eye(3))
    poses = np.tile(np.eye(4), (40, 1, 1))
    poses[:, :3, :3], poses[:, :3, 3] = R, syn.measurements.tip_positions
    result = calibrate(OCTARM, Measurements(pressures=syn.measurements.pressures, tip_poses=poses), cv_folds=0)
    assert result.ok and result.rms_after < 1.2 * syn.noise_rms
    # The orientation rows' Jacobian against central differences of their residual.
    problem = CalibrationProblem(result.functions, layout, syn.measurements.pressures, syn.measurements.tip_positions,
                                 None, 5e-4, rotations=R, orientation_weight=0.1)
    problem.rotation_guess = result.rotation_guess
    r0, J = problem.data_rows(problem.inputs, problem.tips, R, result.theta)
    assert J.shape == (40, 6, len(layout))
    for j in (layout.index("radius[1]"), layout.index("base_rotation[z]"), layout.index("gain[2]")):
        h = 1e-6 * layout.scales[j]
        tp, tm = result.theta.copy(), result.theta.copy()
        tp[j] += h
        tm[j] -= h
        fd = (problem.data_rows(problem.inputs, problem.tips, R, tp)[0]
              - problem.data_rows(problem.inputs, problem.tips, R, tm)[0]) / (2 * h)
        assert np.abs(fd - J[:, :, j]).max() <= 1e-6 * np.abs(J[:, :, j]).max()
    bad = poses.copy()
    bad[3, :3, :3] *= 2
    with pytest.raises(ValueError, match=r"tip_poses\[3\] has a rotation block that is not a rotation"):
        Measurements(pressures=syn.measurements.pressures, tip_poses=bad)


# ==================================================================================================
# Frames and fit quality: the base frame held when not fitted, identifiability re-tested at the
# solution, the ψ0 multi-start and the noise floor, the marker rotation, output hygiene. Truth:
# synthetic data made here with make_model(truth).fk, independent of the measurement model.
# ==================================================================================================


ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "problems" / "calibration" / "octarm_synthetic.csv"


def _truth(robot, rng):
    sections = []
    for s in robot.sections:
        a = s.actuator
        sections.append(dc.replace(s, length_limits=None, rest_length=s.rest_length * (1 + 0.04 * rng.uniform(-1, 1)),
                                   radius=s.radius * (1 + 0.08 * rng.uniform(-1, 1)),
                                   offset=s.offset + 0.1 * rng.uniform(-1, 1),
                                   actuator=dc.replace(a, gain=a.gain * (1 + 0.1 * rng.uniform(-1, 1)))))
    return dc.replace(robot, sections=tuple(sections))


def _poses(truth, pressures, T, marker, marker_rotation=np.eye(3)):
    model = ccik.make_model(truth, "allen")
    out = []
    for p in pressures:
        G = T @ model.fk(truth.lengths_from_pressures(p), allow_outside_limits=True)
        H = np.eye(4)
        H[:3, :3] = G[:3, :3] @ marker_rotation
        H[:3, 3] = G[:3, 3] + G[:3, :3] @ marker
        out.append(H)
    return np.array(out)


def _pressures(rng, n):
    return rng.uniform(0, 0.8 * 620528, (n, 9))


def test_base_pose_left_out_is_the_identity_not_an_alignment():
    rng = np.random.default_rng(12)
    truth = _truth(OCTARM, rng)
    P = _pressures(rng, 50)
    Y = _poses(truth, P, np.eye(4), np.zeros(3))[:, :3, 3] + rng.normal(0, 5e-4, (50, 3))
    res = ccik.calibrate(OCTARM, ccik.Measurements(pressures=P, tip_positions=Y),
                         parameters=["geometry", "actuators"], cv_folds=0)
    assert res.ok, res.message
    np.testing.assert_array_equal(res.base_pose, np.eye(4))
    assert any("held at the identity" in n for n in res.notes)
    for fitted, true in zip(res.robot.sections, truth.sections):
        assert abs(fitted.rest_length - true.rest_length) < 2e-3  # the Kabsch-held fit was ~1.5 cm off
    # A given transform is held as given when the base pose is not fitted.
    T = np.eye(4)
    T[:3, 3] = [0.01, -0.02, 0.005]
    res2 = ccik.calibrate(OCTARM, ccik.Measurements(pressures=P, tip_positions=Y + T[:3, 3]),
                          parameters=["geometry", "actuators"], base_pose=T, cv_folds=0)
    np.testing.assert_allclose(res2.base_pose, T, atol=1e-15)
    assert abs(res2.rms_after - res.rms_after) < 1e-6
    with pytest.raises(ValueError, match="base_pose"):
        ccik.calibrate(OCTARM, ccik.Measurements(pressures=P, tip_positions=Y), base_pose="kabsch")


@pytest.mark.parametrize("factor", [0.2])
def test_identifiability_is_retested_at_the_solution(factor):
    start = dc.replace(OCTARM, sections=tuple(dc.replace(s, actuator=dc.replace(s.actuator, gain=s.actuator.gain * factor))
                                              for s in OCTARM.sections))
    reference = ccik.calibrate(OCTARM, DATA, cv_folds=0)
    res = ccik.calibrate(start, DATA, cv_folds=0)
    assert res.ok, res.message
    # Far from nominal the nominal-point test fixed radius[2] and marker_offset[z] (2 mm RMS);
    # re-tested at the solution they are fitted and the fit reaches the same floor.
    assert res.rms_after < 1.05 * reference.rms_after
    assert sorted(res.identifiability.unidentifiable) == sorted(reference.identifiability.unidentifiable)
    assert res.iterations > reference.iterations  # every stage counted


def test_offset_numbering_error_restarts_and_a_stuck_fit_is_not_ok():
    rng = np.random.default_rng(13)
    truth = _truth(OCTARM, rng)
    s = list(truth.sections)
    s[1] = dc.replace(s[1], offset=s[1].offset + 2 * np.pi / 3)
    truth = dc.replace(truth, sections=tuple(s))
    P = _pressures(rng, 50)
    Y = _poses(truth, P, np.eye(4), np.array([0.003, -0.004, 0.015]))[:, :3, 3] + rng.normal(0, 5e-4, (50, 3))
    data = ccik.Measurements(pressures=P, tip_positions=Y)
    res = ccik.calibrate(OCTARM, data, cv_folds=0)
    assert res.ok, res.message
    assert res.rms_after < 2 * np.sqrt(3) * 5e-4
    # Only the marker fitted: the residuals stay far above the stated noise → not ok, with why.
    stuck = ccik.calibrate(OCTARM, data, parameters=["marker_offset"], base_pose="identity",
                           measurement_noise=5e-4, cv_folds=0)
    assert not stuck.ok and "noise floor" in stuck.message


def test_marker_rotation_is_fitted_with_poses():
    rng = np.random.default_rng(15)
    truth = _truth(OCTARM, rng)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([0.02, -0.03, 0.04]).as_matrix()
    T[:3, 3] = [0.01, -0.02, 0.015]
    Rm = Rotation.from_rotvec([0.17, 0.0, 0.0]).as_matrix()  # the marker body turned 10° about x
    P = _pressures(rng, 70)
    H = _poses(truth, P, T, np.array([0.003, -0.004, 0.015]), Rm)
    H[:, :3, 3] += rng.normal(0, 5e-4, (70, 3))
    res = ccik.calibrate(OCTARM, ccik.Measurements(pressures=P[:50], tip_poses=H[:50]), cv_folds=0)
    assert res.ok, res.message
    held_out = np.linalg.norm(res.predict(pressures=P[50:]) - H[50:, :3, 3], axis=1)
    assert np.sqrt(np.mean(held_out**2)) < 1.5e-3  # was 6 mm with the marker held parallel
    # The fitted marker orientation in the tip frame, up to the gauge about the tip's z axis:
    # offset[0] is held at nominal (confounded with base_rotation[z]), so the twist it leaves
    # (truth's offset[0]) moves into marker_rotation[z]; x and y are determined.
    error = Rotation.from_matrix(res.marker_rotation.T @ Rm).as_rotvec()
    assert np.abs(error[:2]).max() < np.radians(0.5), np.degrees(error)
    assert abs(abs(error[2]) - abs(truth.sections[0].offset)) < np.radians(0.5), np.degrees(error)


@pytest.mark.slow
def test_generate_validates_refuses_to_overwrite_and_supports_length_driven_robots(tmp_path):
    import subprocess
    import sys

    script = Path(__file__).resolve().parents[1] / "problems" / "calibration" / "generate.py"

    def run(*args):
        return subprocess.run([sys.executable, str(script), *map(str, args)], capture_output=True, text=True)

    out = tmp_path / "tdcr2.csv"
    first = run("--robot", "tdcr2", "--samples", "30", "--noise-mm", "0.05", "--out", out)
    assert first.returncode == 0, first.stderr
    data = ccik.load_measurements(out)
    assert data.input_kind == "lengths" and len(data) == 30
    res = ccik.calibrate("tdcr2", data, cv_folds=0, measurement_noise=5e-5)
    assert res.ok and res.rms_after < 3 * np.sqrt(3) * 5e-5, res.summary()
    again = run("--robot", "tdcr2", "--out", out)
    assert again.returncode != 0 and "--force" in again.stderr
    for bad in (["--samples", "0"], ["--noise-mm", "-1"], ["--outliers", "2"], ["--outliers", "-0.1"],
                ["--truth-order", "0"]):
        r = run(*bad, "--out", tmp_path / "x.csv")
        assert r.returncode == 2 and "error" in r.stderr and "Traceback" not in r.stderr, (bad, r.stderr)
    assert not (tmp_path / "x.csv").exists()


@pytest.mark.parametrize("mode", ["poses", "huber"])
def test_standard_errors_match_the_scatter_over_seeds(mode):
    # z = (fitted − truth) / standard error over independent data sets: its RMS is ~1 when the
    # standard errors are right (pooling orientation and position rows, or plugging robust
    # weights into the variance, gave ~0.4).
    z = []
    for seed in range(8):
        rng = np.random.default_rng(300 + seed)
        truth = _truth(OCTARM, rng)
        marker = np.array([0.004, -0.003, 0.015])
        P = _pressures(rng, 50)
        H = _poses(truth, P, np.eye(4), marker)
        if mode == "poses":
            for i in range(len(H)):
                H[i, :3, :3] = Rotation.from_rotvec(rng.normal(0, 0.02, 3)).as_matrix() @ H[i, :3, :3]
            H[:, :3, 3] += rng.normal(0, 5e-4, (50, 3))
            data, kw = ccik.Measurements(pressures=P, tip_poses=H), {}
        else:
            Y = H[:, :3, 3] + rng.normal(0, 5e-4, (50, 3))
            Y[rng.choice(50, 3, replace=False)] += rng.normal(0, 0.03, (3, 3))
            data, kw = ccik.Measurements(pressures=P, tip_positions=Y), {"loss": "huber"}
        res = ccik.calibrate(OCTARM, data, cv_folds=0, **kw)
        fitted, se = res.fitted_parameters, res.standard_errors
        for i, s in enumerate(truth.sections):
            for name, true in ((f"rest_length[{i}]", s.rest_length), (f"radius[{i}]", s.radius),
                               (f"gain[{i}]", s.actuator.gain)):
                if name in se:
                    z.append((fitted[name] - true) / se[name])
        z.append((fitted["marker_offset[x]"] - marker[0]) / se["marker_offset[x]"])
    rms = float(np.sqrt(np.mean(np.square(z))))
    assert 0.7 < rms < 1.6, rms


def test_cross_validation_folds_are_independent_calibrations():
    data = ccik.load_measurements(DATA).subset(np.arange(40))
    res = ccik.calibrate(OCTARM, data, cv_folds=4, seed=1)
    order = np.random.default_rng(1).permutation(40)
    for fold in np.array_split(order, 4):
        train = np.sort(np.setdiff1d(order, fold))
        alone = ccik.calibrate(OCTARM, data.subset(train), cv_folds=0)  # sees nothing of the fold
        expected = np.linalg.norm(alone.predict(data.inputs[fold]) - data.tip_positions[fold], axis=1)
        np.testing.assert_allclose(res.cv_errors[fold], expected, rtol=1e-9, atol=1e-12)
    assert res.cv_rms > res.rms_after  # held out is worse than in sample


def test_small_input_checks(tmp_path):
    text = DATA.read_text()
    bom = tmp_path / "bom.csv"
    bom.write_text("\ufeff" + text, encoding="utf-8")
    a, b = ccik.load_measurements(bom), ccik.load_measurements(DATA)
    np.testing.assert_array_equal(a.inputs, b.inputs)
    with pytest.raises(ValueError, match="is a folder"):
        ccik.load_measurements(tmp_path)
    H = np.tile(np.eye(4), (5, 1, 1))
    H[2, 3, 0] = 0.5
    with pytest.raises(ValueError, match=r"tip_poses\[2\] has bottom row"):
        ccik.Measurements(pressures=np.zeros((5, 9)), tip_poses=H)
    res = ccik.calibrate(OCTARM, b, cv_folds=0)
    too_high = b.inputs[:2].copy()
    too_high[1, 4] = 10 * OCTARM.pressure_limits[4, 1]
    with pytest.raises(ValueError, match=r"pressures\[1, 4\].*outside"):
        res.predict(pressures=too_high)
    assert np.isfinite(res.predict(pressures=too_high, allow_outside_limits=True)).all()
    res.data_source = "line one\nline two"
    saved = res.save(tmp_path / "fit.toml")
    assert ccik.load_robot(saved).n_sections == 3


# ==================================================================================================
# Units, tendon sums, options and saving: pressures in the wrong unit, tendon lengths off the
# inextensible sum, the muscle-numbering note, option validation, CalibrationResult.save and
# implausible measured tips in `ccik compare`. Truth: data made with make_model(...).fk or the
# bundled synthetic file, independent of the calibration's measurement model.
# ==================================================================================================


PSI_PER_KPA = PRESSURE_UNITS["psi"] / PRESSURE_UNITS["kPa"]  # 6.89...


# --- 2: pressures in the wrong unit ----------------------------------------------------------------
def test_psi_data_read_as_kpa_fail_as_implausible_and_say_the_unit(tmp_path, capsys):
    good = ccik.load_measurements(DATA)
    # The psi numbers read as kPa: every pressure PSI_PER_KPA times too small.
    wrong = ccik.Measurements(pressures=good.pressures / PSI_PER_KPA, tip_positions=good.tip_positions)
    res = ccik.calibrate(OCTARM, wrong, cv_folds=0)
    assert not res.ok and res.status == "implausible_robot", res.message
    assert "pressure unit" in res.message and "0.5–2 L0" in res.message
    gains = [n for n in res.notes if n.startswith("warning: section") and "moved by a factor" in n]
    assert len(gains) == 3 and all("% of the limits" in n and "pressure unit" in n for n in gains)
    ratio = res.fitted_parameters["gain[0]"] / OCTARM.sections[0].actuator.gain
    assert ratio > 2 and f"factor {ratio:.3g}" in gains[0]
    # A failed fit is not saved unless asked; asked, its file says FAILED.
    with pytest.raises(ValueError, match="allow_failed"):
        res.save(tmp_path / "kpa.toml")
    saved = res.save(tmp_path / "kpa.toml", allow_failed=True)
    assert "# Status: FAILED" in saved.read_text()
    # The right unit: ok, and no actuator warning.
    ok = ccik.calibrate(OCTARM, good, cv_folds=0)
    assert ok.ok and not [n for n in ok.notes if n.startswith("warning: section")], ok.notes
    # The CLI prints the warnings on stderr and exits 1.
    bad = tmp_path / "kpa.csv"
    bad.write_text("\n".join(ln.replace("[psi]", "[kPa]") for ln in DATA.read_text().splitlines()) + "\n")
    assert ccik_main(["calibrate", "--measured", str(bad), "--folds", "0"]) == 1
    err = capsys.readouterr().err
    assert "ccik: warning: section 1: gain[1] moved by a factor" in err and "pressure unit" in err


def test_a_gain_far_from_nominal_is_a_warning_when_the_map_is_physical():
    # The nominal robot's gains are 0.4 × the truth's: the fit recovers them (×2.5), the lengths at
    # the pressure limits stay physical: ok, with a warning note naming the gain.
    sections = [dc.replace(s, length_limits=None, actuator=dc.replace(s.actuator, gain=0.4 * s.actuator.gain))
                for s in OCTARM.sections]
    guess = dc.replace(OCTARM, sections=tuple(sections))
    res = ccik.calibrate(guess, ccik.load_measurements(DATA), cv_folds=0)
    assert res.ok, res.message
    assert any("gain[0] moved by a factor" in n for n in res.notes)
    reference = ccik.calibrate(OCTARM, ccik.load_measurements(DATA), cv_folds=0).fitted_parameters
    for i in range(3):
        assert abs(res.fitted_parameters[f"gain[{i}]"] / reference[f"gain[{i}]"] - 1) < 1e-6
    assert not any("% of the limits" in n for n in res.notes)  # the data span the limits
    # Only part of the pressure range used: a note on the span, still ok.
    rng = np.random.default_rng(3)
    truth = _truth(OCTARM, rng)
    P = rng.uniform(0, 0.15 * 620528, (40, 9))
    Y = _poses(truth, P, np.eye(4), np.array([0.003, -0.004, 0.015]))[:, :3, 3] + rng.normal(0, 2e-4, (40, 3))
    small = ccik.calibrate(OCTARM, ccik.Measurements(pressures=P, tip_positions=Y), cv_folds=0,
                           parameters=["geometry", "gain", "base_pose", "marker_offset"])
    spans = [n for n in small.notes if "% of the limits" in n]
    assert small.ok and len(spans) == 3, small.notes


# --- 3: tendon lengths off the inextensible sum ------------------------------------------------------
def _tendon_data(offset=5e-4, n=40):
    rob = ccik.load_robot("tdcr2")
    rng = np.random.default_rng(0)
    x = rng.uniform(-3e-3, 3e-3, (n, 6))
    x[:, :3] -= x[:, :3].mean(1, keepdims=True)
    x[:, 3:] -= x[:, 3:].mean(1, keepdims=True)
    Q = rob.sections[0].rest_length + offset + x  # every tendon +offset: each sum is 3·(L0 + offset)
    Y = ccik.make_model(rob, "allen").fk_batch(Q, allow_outside_limits=True)[:, :3, 3] + rng.normal(0, 2e-5, (n, 3))
    return rob, Q, Y


def test_tendon_lengths_set_L0_from_the_sums_and_the_fitted_robot_evaluates_them():
    rob, Q, Y = _tendon_data()
    res = ccik.calibrate(rob, ccik.Measurements(lengths=Q, tip_positions=Y), cv_folds=0)
    assert res.ok, res.message
    table = {p.name: p for p in res.parameters}
    for i in range(2):
        assert table[f"rest_length[{i}]"].status.startswith("set from the data")
        assert abs(res.robot.sections[i].rest_length - Q[:, 3 * i:3 * i + 3].sum(1).mean() / 3) < 1e-15
        assert abs(res.robot.sections[i].rest_length - 0.0405) < 1e-12
    # The fitted robot evaluates its own training data (no sum error), and its FK through the
    # fitted frame gives the tips predict() gives.
    model = ccik.make_model(res.robot, "allen")
    T = np.array([model.fk(q) for q in Q])
    R, t = res.base_pose[:3, :3], res.base_pose[:3, 3]
    tips = (T[:, :3, 3] + T[:, :3, :3] @ res.marker_offset) @ R.T + t
    np.testing.assert_allclose(tips, res.predict(lengths=Q), atol=1e-12)
    assert np.sqrt(np.mean(np.sum((tips - Y) ** 2, 1))) < 1e-4


def test_tendon_rows_off_the_sum_are_refused_naming_section_and_rows():
    rob, Q, Y = _tendon_data()
    Q[[5, 9], 4] += 1e-6  # two rows of section 1 off the others' sum
    with pytest.raises(ValueError, match=r"section 1 .*inextensible.*rows 5, 9"):
        ccik.calibrate(rob, ccik.Measurements(lengths=Q, tip_positions=Y), cv_folds=0)
    # L0 held at nominal: the sums must be 3·L0 = 0.12 m.
    rob, Q, Y = _tendon_data()
    with pytest.raises(ValueError, match=r"section 0 .*3·L0 = 0.12 m.*rows 0, 1, .*rest_length\[0\]"):
        ccik.calibrate(rob, ccik.Measurements(lengths=Q, tip_positions=Y), parameters=["radius", "base_pose"],
                       cv_folds=0)
    # Exactly on the nominal sum, with L0 not selected: accepted.
    rob, Q, Y = _tendon_data(offset=0.0)
    res = ccik.calibrate(rob, ccik.Measurements(lengths=Q, tip_positions=Y), parameters=["radius", "base_pose",
                                                                                           "marker_offset"], cv_folds=0)
    assert res.ok, res.message


# --- 6: the muscle-numbering note -------------------------------------------------------------------
def test_a_restart_back_to_the_same_offsets_is_not_called_a_numbering_error():
    rng = np.random.default_rng(0)
    truth = _truth(OCTARM, rng)
    P = _pressures(rng, 40)
    Y = _poses(truth, P, np.eye(4), np.array([0.003, -0.004, 0.015]))[:, :3, 3] + rng.normal(0, 5e-3, (40, 3))
    said = []
    res = ccik.calibrate(OCTARM, ccik.Measurements(pressures=P, tip_positions=Y), cv_folds=0, progress=said.append)
    assert any("returned to the first fit's offsets" in m for m in said)  # a restart was kept ...
    assert not any("numbering" in n for n in res.notes), res.notes  # ... but it is the same minimum
    fitted = [res.robot.sections[i].offset for i in range(3)]
    assert np.all(np.abs(np.array(fitted) - [s.offset for s in truth.sections])[1:] < 0.2)


def test_a_real_numbering_error_is_still_named():
    rng = np.random.default_rng(13)
    truth = _truth(OCTARM, rng)
    s = [dc.replace(x, offset=x.offset + k * 2 * np.pi / 3) for x, k in zip(truth.sections, (0, 1, -1))]
    truth = dc.replace(truth, sections=tuple(s))
    P = _pressures(rng, 40)
    Y = _poses(truth, P, np.eye(4), np.array([0.003, -0.004, 0.015]))[:, :3, 3] + rng.normal(0, 5e-4, (40, 3))
    res = ccik.calibrate(OCTARM, ccik.Measurements(pressures=P, tip_positions=Y), cv_folds=0)
    assert res.ok and res.rms_after < 2 * np.sqrt(3) * 5e-4, res.message
    note = [n for n in res.notes if "numbering" in n]
    assert len(note) == 1 and "was kept, which moved offset[2] by" in note[0], res.notes
    # The kept offsets are the truth's (mod 360°, up to the base yaw's gauge in offset[0]).
    gauge = res.robot.sections[0].offset - truth.sections[0].offset
    for fitted, true in zip(res.robot.sections[1:], truth.sections[1:]):
        assert abs((fitted.offset - true.offset - gauge + np.pi) % (2 * np.pi) - np.pi) < 0.1


# --- 8: option and input validation -------------------------------------------------------------------
@pytest.mark.parametrize("option, value", [
    ("prior", {"radius": "x"}), ("prior", [1]), ("prior", {"radius": -1.0}), ("seed", "a"), ("seed", -1),
    ("max_relative_standard_error", float("nan")), ("max_relative_standard_error", 0.0),
    ("identifiability_tolerance", -1.0), ("identifiability_tolerance", 0.0), ("identifiability_tolerance", 2.0),
    ("measurement_noise", "1e-3"), ("orientation_weight", float("inf")), ("loss_scale", True),
    ("time_limit", float("nan")), ("max_iterations", 2.5), ("cv_folds", True), ("loss", ["huber"]),
    ("progress", "yes"),
])
def test_calibrate_options_are_refused_by_name(option, value):
    data = ccik.load_measurements(DATA)
    with pytest.raises(ValueError, match=option):
        ccik.calibrate(OCTARM, data, cv_folds=0, **{option: value}) if option != "cv_folds" else \
            ccik.calibrate(OCTARM, data, cv_folds=value)


@pytest.mark.parametrize("value, what", [
    (np.zeros((4, 9), dtype=complex), "complex"), (np.zeros((4, 9), dtype=bool), "boolean"),
    ([["1"] * 9] * 4, "strings|str"),
])
def test_measurement_arrays_must_be_real(value, what):
    with pytest.raises(ValueError, match=rf"Measurements: pressures must be an array of real numbers.*({what})"):
        ccik.Measurements(pressures=value, tip_positions=np.zeros((4, 3)))
    with pytest.raises(ValueError, match="Measurements: tip_positions"):
        ccik.Measurements(pressures=np.zeros((4, 9)), tip_positions=np.zeros((4, 3), dtype=complex))


# --- 9: CalibrationResult.save --------------------------------------------------------------------------
def test_save_refuses_folders_other_suffixes_and_failed_fits(tmp_path):
    data = ccik.load_measurements(DATA)
    res = ccik.calibrate(OCTARM, data, parameters=["geometry", "gain", "base_pose"], cv_folds=0)
    assert res.ok, res.message
    folder = tmp_path / "dir"
    folder.mkdir()
    with pytest.raises(ValueError, match="is a folder"):
        res.save(folder)
    assert not (tmp_path / "dir.toml").exists() and not any(folder.iterdir())
    with pytest.raises(ValueError, match=r"must end in \.toml"):
        res.save(tmp_path / "fit.json")
    assert res.save(tmp_path / "fit") == tmp_path / "fit.toml"
    assert ccik.load_robot(tmp_path / "fit.toml").n_sections == 3
    (tmp_path / "taken.toml").mkdir()
    with pytest.raises(ValueError, match="is a folder"):
        res.save(tmp_path / "taken")
    failed = ccik.calibrate(OCTARM, data, parameters=["marker_offset"], base_pose="identity",
                            measurement_noise=5e-4, cv_folds=0)
    assert not failed.ok
    with pytest.raises(ValueError, match="calibration failed.*allow_failed=True"):
        failed.save(tmp_path / "failed.toml")
    assert not (tmp_path / "failed.toml").exists()


# --- 10b: ccik compare's measured tips ---------------------------------------------------------------------
def test_compare_warns_when_measured_tips_are_far_from_every_model(tmp_path):
    from ccik.compare import run_comparison
    from ccik.compare.report import markdown_report, text_report

    example = ROOT / "tests" / "data" / "measured_example.csv"
    cm_as_mm = tmp_path / "mm.csv"  # the numbers are centimetres, the unit column says mm
    cm_as_mm.write_text(example.read_text().replace(",cm", ",mm"))
    quick = dict(quick=True, stability=False, cost=False, variants=False, sensitivity=False, orders=(),
                 models=["allen", "godage"])
    said = []
    bad = run_comparison("octarm", None, measured=cm_as_mm, progress=said.append, **quick)
    (warning,) = bad.measured.warnings
    assert "more than half the robot's length" in warning and "length unit" in warning
    assert "about 10× as far" in warning or "about 9.9" in warning
    assert warning in text_report(bad) and warning[1:] in markdown_report(bad, {})
    assert warning in said and bad.to_dict()["measured"]["warnings"] == [warning]
    good = run_comparison("octarm", None, measured=example, **quick)
    assert good.measured.warnings == [] and "warning" not in text_report(good)
