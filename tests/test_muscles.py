"""Per-muscle actuator maps: Section(actuator=[m1, m2, m3]), the robot's pressure maps, the
controller, IK and generated C with them, robot files, and calibration of each muscle's map.

References are independent: each muscle's affine map written out here (L0 + g_j·(p_j − r_j)),
a 40-digit mpmath measurement model with central differences for the new Jacobian columns, and
synthetic truths whose muscles differ individually."""

from __future__ import annotations

import math

import mpmath as mp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import ccik
from ccik import AffineActuator, PolynomialActuator, Section
from ccik.calibrate import calibrate, layout_for, synthetic_measurements
from ccik.calibrate.measurement_model import MeasurementFunctions
from ccik.control import ResolvedRateController
from ccik.truth.exact_arc import arc_parameters, arc_transform
from test_calibrate import mp_column

PSI = 6894.757293168361
OCTARM = ccik.load_robot("octarm")


def _affine(gain_per_psi, ref_psi=0.0, limits_psi=(0.0, 90.0), rate_psi=math.inf):
    return AffineActuator(gain=gain_per_psi / PSI, pressure_limits=(limits_psi[0] * PSI, limits_psi[1] * PSI),
                          reference_pressure=ref_psi * PSI, pressure_rate_limit=rate_psi * PSI)


def _muscle_robot() -> ccik.Robot:
    """Two sections whose muscles differ in gain, threshold, pressure limits and rate limits."""
    s0 = Section(rest_length=0.30, radius=0.04, name="base", length_rate_limit=0.1, actuator=[
        _affine(1.1e-3, 0.0, (0, 90), 100), _affine(1.3e-3, 3.0, (0, 80), 60), _affine(0.95e-3, 1.0, (0, 90), 150)])
    s1 = Section(rest_length=0.26, radius=0.024, name="tip", offset=0.2, length_rate_limit=0.1, actuator=[
        _affine(1.0e-3, 2.0, (0, 70), 100), _affine(0.9e-3, 0.0, (0, 90), 100), _affine(1.15e-3, 0.0, (0, 90), 80)])
    return ccik.Robot(sections=[s0, s1], name="muscles", pressure_unit="psi")


def _independent(robot):
    """(L0, g, r, p_lo, p_hi, rate) per muscle, read from each map's own fields."""
    L0 = np.repeat([s.rest_length for s in robot.sections], 3)
    maps = [a for s in robot.sections for a in s.actuators]
    return (L0, np.array([a.gain for a in maps]), np.array([a.reference_pressure for a in maps]),
            np.array([a.pressure_limits[0] for a in maps]), np.array([a.pressure_limits[1] for a in maps]),
            np.array([a.pressure_rate_limit for a in maps]))


# --- Section and Robot ------------------------------------------------------------------------
def test_shared_map_is_unchanged_and_three_equal_maps_are_the_shared_one():
    s = OCTARM.sections[0]
    assert s.actuators_shared and isinstance(s.actuator, AffineActuator)
    assert s.actuators == (s.actuator,) * 3
    same = Section(rest_length=s.rest_length, radius=s.radius, length_limits=s.length_limits,
                   length_rate_limit=s.length_rate_limit, actuator=[s.actuator] * 3, name=s.name)
    assert same == s and same.actuator is s.actuator
    assert Section(rest_length=0.04, radius=0.005, length_limits=(0.035, 0.045)).actuators is None


def test_per_muscle_section_limits_and_validation():
    robot = _muscle_robot()
    s = robot.sections[0]
    assert not s.actuators_shared and isinstance(s.actuator, tuple) and len(s.actuator) == 3
    L0, g, r, lo, hi, rate = _independent(robot)
    # length limits default to each muscle's own image of its pressure limits
    np.testing.assert_allclose(robot.length_limits[:, 0], L0 + g * (lo - r), rtol=1e-15)
    np.testing.assert_allclose(robot.length_limits[:, 1], L0 + g * (hi - r), rtol=1e-15)
    np.testing.assert_array_equal(robot.pressure_limits, np.column_stack([lo, hi]))
    np.testing.assert_array_equal(robot.pressure_rate_limits, rate)
    a = s.actuators[0]
    for bad, words in (([a, a], "exactly 3"), ([a, None, a], "None mixed"), ([a, 1.0, a], "muscle 2"),
                       ("affine", "sequence of three"), ([a] * 4, "exactly 3")):
        with pytest.raises(ValueError, match=words) as info:
            Section(rest_length=0.3, radius=0.04, actuator=bad)
        assert str(info.value).startswith("actuator")
    # one muscle whose pressure image misses the declared length limits: named
    short = _affine(1.1e-3, 0.0, (0, 90))
    with pytest.raises(ValueError, match="muscle 3's pressure_limits"):
        Section(rest_length=0.3, radius=0.04, length_limits=[(0.3, 0.4), (0.3, 0.4), (0.25, 0.3)],
                actuator=[short, short, _affine(1e-3, 0.0, (0, 10))])
    # inextensible (l1 + l2 + l3 = 3·L0): feasible within each muscle's own bounds
    ok = Section(rest_length=0.3, radius=0.04, extensible=False,
                 actuator=[_affine(1e-3, 45, (0, 90)), _affine(2e-3, 10, (0, 90)), _affine(1e-3, 80, (0, 90))])
    np.testing.assert_allclose(ccik.Robot(sections=[ok]).feasible_length_bounds,
                               0.3 + 1e-3 * np.array([[-45, 45], [-20, 160], [-80, 10]]), rtol=1e-14)
    assert ok.actuators[1].gain == pytest.approx(2e-3 / PSI)


def test_pressure_maps_per_muscle_against_closed_form():
    robot = _muscle_robot()
    L0, g, r, lo, hi, _ = _independent(robot)
    rng = np.random.default_rng(0)
    P = rng.uniform(lo, hi, size=(20, robot.n_actuators))
    for p in P:
        q = robot.lengths_from_pressures(p)
        np.testing.assert_allclose(q, L0 + g * (p - r), rtol=0, atol=1e-15)
        np.testing.assert_allclose(robot.pressures_from_lengths(q), r + (q - L0) / g, rtol=1e-12, atol=1e-6)
        np.testing.assert_allclose(robot.pressure_slopes(q), 1.0 / g, rtol=1e-14)
    with pytest.raises(ValueError, match=r"pressures\[1\]"):
        robot.lengths_from_pressures(np.r_[0.0, 85 * PSI, 0, 0, 0, 0])  # muscle 2 stops at 80 psi
    # a polynomial muscle beside affine ones
    poly = PolynomialActuator(coefficients=(1.2e-3 / PSI, 4e-6 / PSI**2), pressure_limits=(0, 90 * PSI))
    mixed = ccik.Robot(sections=[Section(rest_length=0.3, radius=0.04,
                                         actuator=[_affine(1.1e-3), poly, _affine(1e-3, 2.0)])])
    p = np.array([30.0, 50.0, 70.0]) * PSI
    x = p[1]
    expect = 0.3 + np.array([1.1e-3 / PSI * p[0], 1.2e-3 / PSI * x + 4e-6 / PSI**2 * x**2, 1e-3 / PSI * (p[2] - 2 * PSI)])
    np.testing.assert_allclose(mixed.lengths_from_pressures(p), expect, rtol=1e-14)
    np.testing.assert_allclose(mixed.pressures_from_lengths(expect), p, rtol=1e-10)


# --- controller, IK, generated C ------------------------------------------------------------
def _states(robot, n, rng):
    b = robot.feasible_length_bounds
    return rng.uniform(b[:, 0], b[:, 1], size=(n, robot.n_actuators))


def test_controller_step_and_ik_pressures_per_muscle():
    robot = _muscle_robot()
    model = ccik.make_model(robot, "allen")
    L0, g, r, lo, hi, rate = _independent(robot)
    dt = 0.01
    ctrl = ResolvedRateController(model, dt)
    rng = np.random.default_rng(1)
    active = 0
    for q in _states(robot, 60, rng):
        target = model.fk(q)[:3, 3] + rng.normal(0, 0.05, 3)  # far: limits become active
        s = ctrl.step(q, target)
        assert s.status == "solved"
        np.testing.assert_allclose(s.pressures, r + (s.q_next - L0) / g, rtol=1e-12, atol=1e-6)
        p_now = r + (q - L0) / g
        # each muscle's own pressure limits and pressure rate limit (gain_j·rate_j·dt in length)
        assert np.all(s.pressures >= lo - 1e-6) and np.all(s.pressures <= hi + 1e-6)
        assert np.all(np.abs(s.pressures - p_now) <= rate * dt * (1 + 1e-9) + 1e-6)
        active += np.sum(np.abs(np.abs(s.pressures - p_now) - rate * dt) < 1e-3 * rate * dt)
    assert active > 0  # the per-muscle rate limits did bind
    for q in _states(robot, 5, rng):
        res = ccik.solve_ik(model, model.fk(q)[:3, 3])
        assert res.success
        np.testing.assert_allclose(res.pressures, r + (res.q - L0) / g, rtol=1e-12, atol=1e-6)


@pytest.mark.slow
def test_generated_c_controller_uses_each_muscles_map(tmp_path):
    pytest.importorskip("ccik.compiled")
    from ccik.compiled import compiler

    if compiler() is None:
        pytest.skip("no C compiler")
    robot = _muscle_robot()
    model = ccik.make_model(robot, "allen")
    L0, g, r, lo, hi, rate = _independent(robot)
    folder = tmp_path / "c"
    ccik.codegen.generate(model, folder, what=("fk", "jacobian", "controller"))
    lib = ccik.codegen.load(folder)
    dt = 0.01
    c, py = lib.controller(dt), ResolvedRateController(model, dt)
    rng = np.random.default_rng(2)
    for q in _states(robot, 40, rng):
        target = model.fk(q)[:3, 3] + rng.normal(0, 0.05, 3)
        b, a = c.step(q, target), py.step(q, target)
        assert b.status == "solved"
        np.testing.assert_allclose(b.q_next, a.q_next, atol=1e-9)
        np.testing.assert_allclose(b.pressures, r + (b.q_next - L0) / g, rtol=1e-12, atol=1e-6)
        p_now = r + (q - L0) / g
        assert np.all(b.pressures >= lo - 1e-6) and np.all(b.pressures <= hi + 1e-6)
        assert np.all(np.abs(b.pressures - p_now) <= rate * dt * (1 + 1e-9) + 1e-6)


# --- robot files ------------------------------------------------------------------------------
_FILE = """
name = "pm"
length_unit = "mm"
pressure_unit = "psi"
[[section]]
rest_length = 300
radius = 40
{body}
"""
_TABLES = """
[[section.actuators]]
gain = 1.1
pressure_limits = [0, 90]
[[section.actuators]]
gain = 1.3
reference_pressure = 3
pressure_limits = [0, 80]
pressure_rate_limit = 60
[[section.actuators]]
model = "polynomial"
coefficients = [1.0, 0.004]
pressure_limits = [0, 90]
"""


def test_robot_file_per_muscle_tables(tmp_path):
    path = tmp_path / "pm.toml"
    path.write_text(_FILE.format(body=_TABLES))
    s = ccik.load_robot(path).sections[0]
    a, b, c = s.actuators
    assert a.gain == pytest.approx(1.1e-3 / PSI, rel=1e-15) and b.gain == pytest.approx(1.3e-3 / PSI, rel=1e-15)
    assert b.reference_pressure == pytest.approx(3 * PSI) and b.pressure_limits[1] == pytest.approx(80 * PSI)
    assert b.pressure_rate_limit == pytest.approx(60 * PSI) and math.isinf(a.pressure_rate_limit)
    assert c.coefficients == pytest.approx((1e-3 / PSI, 4e-6 / PSI**2), rel=1e-15)
    assert s.length_limits[1] == pytest.approx((0.3 - 1.3e-3 * 3, 0.3 + 1.3e-3 * 77), rel=1e-12)
    both = _TABLES + "[section.actuator]\ngain = 1\npressure_limits = [0, 90]\n"
    for body, field in ((both, "section[0].actuators"),
                        (_TABLES.rsplit("[[section.actuators]]", 1)[0], "section[0].actuators"),
                        (_TABLES.replace("gain = 1.3", "gain = 0"), "section[0].actuators[1].gain"),
                        (_TABLES.replace("gain = 1.3", "gian = 1.3"), "section[0].actuators[1].gian")):
        path.write_text(_FILE.format(body=body))
        with pytest.raises(ccik.RobotFileError) as info:
            ccik.load_robot(path)
        assert field in str(info.value), str(info.value)
    # per-muscle length limits: three pairs, in the file's length unit
    path.write_text(_FILE.format(body="length_limits = [[295, 400], [297, 390], [300, 380]]\n" + _TABLES))
    assert ccik.load_robot(path).sections[0].length_limits[1] == pytest.approx((0.297, 0.39))
    for pairs, field in (("[[295, 400], [297, 390]]", "section[0].length_limits"),
                         ("[[295, 400], [297], [300, 380]]", "section[0].length_limits[1]")):
        path.write_text(_FILE.format(body=f"length_limits = {pairs}\n" + _TABLES))
        with pytest.raises(ccik.RobotFileError) as info:
            ccik.load_robot(path)
        assert field in str(info.value), str(info.value)
    path.write_text(_FILE.format(body=_TABLES).replace('pressure_unit = "psi"\n', ""))
    with pytest.raises(ccik.RobotFileError, match="pressure_unit"):
        ccik.load_robot(path)


def test_readme_per_muscle_example_loads(tmp_path):
    from conftest import ROOT

    text = (ROOT / "README.md").read_text()
    block = text[text.index("**Per-muscle maps.**"):].split("```toml\n", 1)[1].split("```", 1)[0]
    path = tmp_path / "pm.toml"
    path.write_text('name = "pm"\nlength_unit = "mm"\npressure_unit = "psi"\n' + block)
    a, b, c = ccik.load_robot(path).sections[0].actuators
    assert (a.gain, b.reference_pressure, c.coefficients[1]) == pytest.approx((1.1e-3 / PSI, 3 * PSI, 4e-6 / PSI**2))


# --- calibration ------------------------------------------------------------------------------
def _mp_measurement(robot, layout, theta, u, R_guess):
    """Tip marker in the measurement frame at 40 digits: exact arcs, each muscle's map from its
    own parameter if the layout has one, else its section's."""
    v = dict(zip(layout.names, theta))
    R, p = mp.eye(3), mp.matrix([0, 0, 0])
    for i, s in enumerate(robot.sections):
        L0, d, psi = v[f"rest_length[{i}]"], v[f"radius[{i}]"], v[f"offset[{i}]"]
        lengths = []
        for k, a in enumerate(s.actuators):
            j = 3 * i + k
            get = lambda g, tail="": v.get(f"muscle_{g}[{j}]{tail}", v.get(f"{g}[{i}]{tail}"))  # noqa: E731
            x = mp.mpf(float(u[j])) - get("reference_pressure")
            if a.is_affine:
                lengths.append(L0 + get("gain") * x)
            else:
                lengths.append(L0 + sum(get("coefficient", f"[{c}]") * x**c for c in range(1, len(a.coefficients) + 1)))
        arc_s, th, beta = arc_parameters(*lengths, d)
        Ri, pi = arc_transform(arc_s, th, beta + psi)
        p = p + R * pi
        R = R * Ri
    w = [v[f"base_rotation[{a}]"] for a in "xyz"]
    angle = mp.sqrt(sum(c**2 for c in w))
    K = mp.matrix([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    Rw = mp.eye(3) + (mp.sin(angle) / angle) * K + ((1 - mp.cos(angle)) / angle**2) * K * K
    m = mp.matrix([v[f"marker_offset[{a}]"] for a in "xyz"])
    t = mp.matrix([v[f"base_position[{a}]"] for a in "xyz"])
    return t + mp.matrix(R_guess.tolist()) * Rw * (p + R * m)


@pytest.mark.slow
def test_muscle_parameter_jacobian_matches_mpmath():
    poly = PolynomialActuator(coefficients=(1.2e-3 / PSI, 4e-6 / PSI**2), pressure_limits=(0, 90 * PSI),
                              reference_pressure=1 * PSI)
    robot = ccik.Robot(sections=[
        Section(rest_length=0.3, radius=0.04, actuator=[_affine(1.1e-3), poly, _affine(1e-3, 2.0)]),
        OCTARM.sections[1]])
    # section 0 per muscle (its maps differ); section 1 per muscle for the gains only
    layout = layout_for(robot, "pressures", ["geometry", "actuators", "muscle_gain[4]", "base_pose", "marker_offset"])
    names = layout.names
    assert "muscle_coefficient[1][2]" in names and "muscle_reference_pressure[2]" in names and "gain[0]" not in names
    assert "muscle_gain[3]" in names and "gain[1]" not in names and "reference_pressure[1]" in names
    rng = np.random.default_rng(3)
    theta = layout.nominal + layout.scales * rng.uniform(-0.05, 0.05, len(layout))
    theta[[layout.index(f"base_rotation[{a}]") for a in "xyz"]] += 0.2  # away from the rotation's origin
    R_guess = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
    f = MeasurementFunctions(robot, "allen", {}, layout)
    U = rng.uniform(robot.pressure_limits[:, 0], robot.pressure_limits[:, 1], size=(2, robot.n_actuators))
    y, J = f.positions_and_jacobian(U, theta, R_guess)
    muscle_columns = [j for j, n in enumerate(names) if n.startswith("muscle_") or n.startswith("reference")]
    with mp.workdps(40):
        for n in range(U.shape[0]):
            y_ref = _mp_measurement(robot, layout, [mp.mpf(float(x)) for x in theta], U[n], R_guess)
            np.testing.assert_allclose(y[n], [float(c) for c in y_ref], atol=1e-13)
            for j in muscle_columns:
                ref = mp_column(robot, layout, theta, U[n], R_guess, j, _mp_measurement)
                assert np.linalg.norm(ref) > 0, names[j]
                assert np.linalg.norm(J[n, :, j] - ref) <= 1e-9 * np.linalg.norm(ref), (names[j], J[n, :, j], ref)


def test_selection_of_muscle_groups():
    both = layout_for(OCTARM, "pressures", "geometry,actuators,muscle_gain")
    assert [p.name for p in both.parameters if "gain" in p.name] == [f"muscle_gain[{j}]" for j in range(9)]
    assert "reference_pressure[2]" in both.names  # the reference stays section-level
    assert list(both.select("gain")) == [both.index(f"muscle_gain[{j}]") for j in range(9)]
    one = layout_for(OCTARM, "pressures", "muscle_reference_pressure[7]")
    assert "reference_pressure[0]" in one.names and "reference_pressure[2]" not in one.names
    assert [n for n in one.names if n.startswith("muscle_")] == [f"muscle_reference_pressure[{j}]" for j in (6, 7, 8)]
    with pytest.raises(ValueError, match=r"'gain\[1\]'.*muscle_gain\[3\.\.5\]"):
        layout_for(OCTARM, "pressures", "gain[1],muscle_gain[4]")
    with pytest.raises(ValueError, match=r"'gain\[0\]'.*own maps"):
        layout_for(_muscle_robot(), "pressures", "gain[0]")
    with pytest.raises(ValueError, match="needs pressure data"):
        layout_for(OCTARM, "lengths", "muscle_gain").select("muscle_gain")
    with pytest.raises(ValueError, match="unknown parameter 'muscle_gain\\[9\\]'"):
        layout_for(OCTARM, "pressures", "muscle_gain[9]").select("muscle_gain[9]")


def _muscle_truth(seed):
    """Every muscle's gain ±15 % on its own, thresholds of 2–4 psi on four muscles, the rest of
    the perturbations of the section-level acceptance test."""
    rng = np.random.default_rng(seed)
    base = synthetic_measurements(OCTARM, 5, 5e-4, seed=seed).truth
    truth = {k: v for k, v in base.items() if not k.startswith(("gain", "reference_pressure"))}
    for j in range(9):
        truth[f"muscle_gain[{j}]"] = OCTARM.sections[j // 3].actuator.gain * (1 + 0.15 * rng.uniform(-1, 1))
        truth[f"muscle_reference_pressure[{j}]"] = rng.uniform(2, 4) * PSI if j in (0, 4, 5, 7) else 0.0
    return truth


@pytest.mark.slow
def test_per_muscle_fit_recovers_each_gain_and_section_fit_cannot(tmp_path):
    truth = _muscle_truth(11)
    # 32 parameters: 120 samples keep the held-out error's over-fitting share, √(1 + P/3N), near 4 %
    syn = synthetic_measurements(OCTARM, 120, 5e-4, seed=11, truth=truth)
    held = synthetic_measurements(OCTARM, 200, 5e-4, seed=12, truth=truth)

    def heldout(result):
        e = result.predict(pressures=held.measurements.pressures) - held.measurements.tip_positions
        return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))

    fit = calibrate(OCTARM, syn.measurements, parameters="geometry,muscles,base_pose,marker_offset", cv_folds=0)
    assert fit.ok, fit.message
    est = {p.name: p for p in fit.parameters}
    for j in range(9):
        p = est[f"muscle_gain[{j}]"]
        assert p.status == "fitted"
        assert abs(p.fitted - truth[p.name]) <= 3 * p.standard_error, (p.name, p.fitted, truth[p.name], p.standard_error)
        assert p.standard_error < 0.02 * p.fitted
    # L0 and a section's three thresholds meet only in L0 − g_j·r_j: one of them per section is the gauge
    assert set(fit.identifiability.unidentifiable) == {"offset[0]"} | {f"muscle_reference_pressure[{j}]" for j in (2, 5, 8)}
    floor = held.noise_rms
    print(f"held-out RMS per muscle {heldout(fit) * 1e3:.3f} mm, noise floor {floor * 1e3:.3f} mm")
    assert heldout(fit) <= 1.1 * floor, (heldout(fit), floor)
    # the fitted robot reproduces the fit's predictions through its own per-muscle maps, and its
    # every threshold lies within its pressure limits (L0 moved with them where needed)
    robot = fit.robot
    assert all(not s.actuators_shared for s in robot.sections)
    local = ccik.make_model(robot, "allen").fk_batch(np.array([robot.lengths_from_pressures(p)
                                                               for p in held.measurements.pressures[:20]]))
    T = fit.base_pose
    tips = (local[:, :3, 3] + local[:, :3, :3] @ fit.marker_offset) @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(tips, fit.predict(pressures=held.measurements.pressures[:20]), atol=1e-9)
    # written and loaded again: the same robot
    path = fit.save(tmp_path / "fitted")
    loaded = ccik.load_robot(path)
    _assert_same_robot(loaded, robot)

    section = calibrate(OCTARM, syn.measurements, cv_folds=0)  # the section-level default
    print(f"held-out RMS per section {heldout(section) * 1e3:.3f} mm")
    assert heldout(section) > 5 * floor, heldout(section)


def _assert_same_robot(a, b):
    assert a.n_sections == b.n_sections
    for s, t in zip(a.sections, b.sections):
        assert s.actuators_shared == t.actuators_shared
        np.testing.assert_allclose([s.rest_length, s.radius, s.offset], [t.rest_length, t.radius, t.offset], rtol=1e-14)
        np.testing.assert_allclose(s.length_limits, t.length_limits, rtol=1e-14)
        for x, y in zip(s.actuators, t.actuators):
            assert type(x) is type(y)
            np.testing.assert_allclose([x.gain, x.reference_pressure, *x.pressure_limits, x.pressure_rate_limit],
                                       [y.gain, y.reference_pressure, *y.pressure_limits, y.pressure_rate_limit],
                                       rtol=1e-14, atol=1e-9)


def test_round_trip_of_a_per_muscle_robot_file(tmp_path):
    from types import SimpleNamespace

    from ccik.calibrate.identifiability import Identifiability
    from ccik.calibrate.robot_toml import robot_toml_text

    robot = _muscle_robot()
    fake = SimpleNamespace(robot=robot, input_robot=robot, data_source="none", n_samples=0, input_kind="pressures",
                           model="allen", model_options={}, loss="linear", rms_before=0.0, rms_after=0.0,
                           max_after=0.0, cv_folds=0, cv_rms=0.0, ok=True, message="test",
                           identifiability=Identifiability(0, 0, 1.0, 1.0), base_pose=np.eye(4),
                           marker_offset=np.zeros(3))
    text = robot_toml_text(fake)
    assert text.count("[[section.actuators]]") == 6 and "[section.actuator]" not in text
    (tmp_path / "r.toml").write_text(text)
    _assert_same_robot(ccik.load_robot(tmp_path / "r.toml"), robot)


@pytest.mark.slow
def test_a_muscle_never_pressurised_is_named():
    truth = {k: (0.0 if k.startswith("muscle_reference") else v) for k, v in _muscle_truth(5).items()}
    rng = np.random.default_rng(5)
    P = rng.uniform(0, 90 * PSI, size=(50, 9))
    P[:, 4] = 0.0  # muscle 5 (section 1's second) never moves
    syn = synthetic_measurements(OCTARM, 50, 5e-4, seed=5, truth=truth, pressures=P)
    fit = calibrate(OCTARM, syn.measurements, parameters="geometry,muscle_gain,base_pose,marker_offset", cv_folds=0)
    ident = fit.identifiability
    assert "muscle_gain[4]" in ident.unidentifiable and "no effect" in ident.message
    assert {p.name: p.status for p in fit.parameters}["muscle_gain[4]"] == "fixed: unidentifiable"
    assert [n for n in ident.unidentifiable if n.startswith("muscle_gain")] == ["muscle_gain[4]"]


def _predicted_by_robot(result, pressures):
    """Tips in the measurement frame through the fitted Robot's own maps and FK (not θ)."""
    robot = result.robot
    T = ccik.make_model(robot, "allen").fk_batch(np.array([robot.lengths_from_pressures(p) for p in pressures]))
    B = result.base_pose
    return (T[:, :3, 3] + T[:, :3, :3] @ result.marker_offset) @ B[:3, :3].T + B[:3, 3]


@pytest.mark.slow
def test_polynomial_and_affine_muscles_fit_and_the_fitted_robot_reproduces_the_fit():
    """A robot whose sections mix polynomial and affine muscles (so only per-muscle parameters
    exist): thresholds of 1–4 psi on every muscle, fitted to the noise floor; the fitted robot
    keeps every threshold within its limits (L0, thresholds and coefficients moved together)
    and gives the fit's own predictions."""
    secs = []
    for s in OCTARM.sections:
        g = s.actuator.gain
        secs.append(Section(rest_length=s.rest_length, radius=s.radius, actuator=[
            PolynomialActuator(coefficients=(0.8 * g, 0.4 * g / (90 * PSI)), pressure_limits=(0, 90 * PSI)),
            AffineActuator(gain=g, pressure_limits=(0, 90 * PSI)),
            PolynomialActuator(coefficients=(1.1 * g, -0.1 * g / (90 * PSI)), pressure_limits=(0, 80 * PSI))]))
    robot = ccik.Robot(sections=secs, name="mixed")
    syn = synthetic_measurements(robot, 100, 5e-4, seed=3)
    assert "muscle_coefficient[8][2]" in syn.truth and "gain[0]" not in syn.truth
    fit = calibrate(robot, syn.measurements, cv_folds=0)
    assert fit.ok, fit.message
    noise = float(np.sqrt(np.mean(syn.noise**2)))  # per coordinate
    assert fit.rms_after <= 1.1 * math.sqrt(3) * noise
    for s in fit.robot.sections:
        for a in s.actuators:
            assert a.pressure_limits[0] <= a.reference_pressure <= a.pressure_limits[1]
    P = syn.measurements.pressures[:25]
    np.testing.assert_allclose(_predicted_by_robot(fit, P), fit.predict(pressures=P), atol=1e-9)


@pytest.mark.slow
def test_cli_selects_per_muscle_groups(tmp_path):
    import json
    import os
    import subprocess
    import sys

    from conftest import ROOT

    truth = _muscle_truth(11)
    syn = synthetic_measurements(OCTARM, 120, 5e-4, seed=11, truth=truth)
    rows = np.column_stack([syn.measurements.pressures / PSI, syn.measurements.tip_positions * 1e3])
    csv = tmp_path / "m.csv"
    header = ",".join([f"p{k} [psi]" for k in range(1, 10)] + ["x [mm]", "y [mm]", "z [mm]"])
    np.savetxt(csv, rows, delimiter=",", header=header, comments="", fmt="%.12g")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    run = subprocess.run([sys.executable, "-m", "ccik", "calibrate", "--measured", str(csv), "--parameters",
                          "geometry,muscles,base_pose,marker_offset", "--folds", "0", "--out", str(tmp_path / "out"),
                          "--json"], capture_output=True, text=True, env=env, cwd=ROOT)
    assert run.returncode == 0, run.stderr
    d = json.loads(run.stdout)
    assert d["ok"] and d["rms_after_m"] < 1e-3
    robot = ccik.load_robot(d["files"]["robot"])
    gains = [a.gain for a in robot.actuators]
    np.testing.assert_allclose(gains, [truth[f"muscle_gain[{j}]"] for j in range(9)], rtol=0.03)
    assert len(set(gains)) == 9
    bad = subprocess.run([sys.executable, "-m", "ccik", "calibrate", "--measured", str(csv), "--parameters",
                          "gain[0],muscle_gain[1]"], capture_output=True, text=True, env=env, cwd=ROOT)
    assert bad.returncode == 1 and "muscle_gain[0..2]" in bad.stderr and bad.stderr.count("\n") == 1
