"""Calibration of robots with m ≥ 3 actuators per section, per-actuator radii and tendons routed
from the base (tdcr4), and of a four-muscle pressure arm with per-muscle gains and thresholds:
the measurement model against the production forward model, the bundled tdcr4 set, held-out
error against the noise floor, and the fitted robot's file."""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

import ccik
from ccik.actuators import AffineActuator
from ccik.calibrate import calibrate, layout_for, load_measurements, synthetic_measurements
from ccik.calibrate.measurement_model import MeasurementFunctions
from ccik.calibrate.robot_toml import write_robot_toml
from ccik.model import make_model
from ccik.robot import Robot, Section

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "problems" / "calibration"
PSI = 6894.757293168361


def _generator():
    spec = importlib.util.spec_from_file_location("tdcr4_generate", DATA / "tdcr4_generate.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def four_muscle_arm() -> Robot:
    """Two pressure sections of four muscles each (not routed: a muscle acts on its own section)."""
    def section(offset, name):
        return Section(rest_length=0.2, radius=0.02, offset=offset, n_actuators=4, name=name,
                       actuator=AffineActuator(gain=0.1 / (40 * PSI), pressure_limits=(0.0, 40 * PSI)))
    return Robot([section(0.0, "a"), section(math.pi / 4, "b")], name="four_muscles")


def _positions_at(robot, inputs, layout, values):
    theta = layout.nominal.copy()
    for name, v in values.items():
        theta[layout.index(name)] = v
    return MeasurementFunctions(robot, "allen", {}, layout).positions(inputs, theta, np.eye(3))


def test_measurement_model_of_tdcr4_equals_the_forward_model_with_other_radii():
    # The calibration builds the actuator map from its parameters; at any radii and offsets it
    # must be the production map of the robot with those values (built by ccik.robot in NumPy).
    robot = ccik.load_robot("tdcr4")
    layout = layout_for(robot, "lengths")
    rng = np.random.default_rng(5)
    values = {p.name: p.nominal * (1 + 0.1 * rng.uniform(-1, 1)) for p in layout.parameters
              if p.group == "actuator_radius"}
    values.update({"offset[0]": 0.2, "offset[1]": 1.1})
    true = Robot([Section(rest_length=s.rest_length, radius=[values[f"actuator_radius[{robot.section_slice(i).start + k}]"]
                                                           for k in range(4)],
                          offset=values[f"offset[{i}]"], relative_angles=list(s.actuator_angles - s.offset),
                          extensible=False, length_limits=s.length_limits, tendon_routing=s.tendon_routing)
                  for i, s in enumerate(robot.sections)])

    Q = np.array([true.random_arc_lengths(rng) for _ in range(50)])
    Q[25:] += rng.normal(0, 2e-4, size=(25, robot.n_actuators))  # off the rows: the least-squares projection
    y = _positions_at(robot, Q, layout, values)
    ref = make_model(true, "allen").fk_batch(Q, allow_outside_limits=True)[:, :3, 3]
    assert np.abs(y - ref).max() <= 1e-12


def test_measurement_model_of_four_muscles_equals_the_forward_model():
    robot = four_muscle_arm()
    layout = layout_for(robot, "pressures", ("geometry", "muscles"))
    rng = np.random.default_rng(2)
    P = rng.uniform(0, 40 * PSI, size=(30, 8))
    y = _positions_at(robot, P, layout, {})
    Q = np.array([robot.lengths_from_pressures(p) for p in P])
    ref = make_model(robot, "allen").fk_batch(Q, allow_outside_limits=True)[:, :3, 3]
    assert np.abs(y - ref).max() <= 1e-12


def test_tdcr4_layout_has_per_tendon_radii_in_place_of_the_section_radius():
    layout = layout_for(ccik.load_robot("tdcr4"), "lengths")
    names = layout.names
    assert [n for n in names if "radius" in n] == [f"actuator_radius[{j}]" for j in range(8)]
    assert list(layout.select("radius")) == [names.index(f"actuator_radius[{j}]") for j in range(8)]


def test_committed_tdcr4_set_matches_its_generator(tmp_path):
    out = _generator().write(tmp_path / "tdcr4.csv")
    assert out.read_text() == (DATA / "tdcr4_synthetic.csv").read_text()


def _heldout_rms(result, truth, robot, kind, seed):
    test = synthetic_measurements(robot, 400, NOISE[kind], seed=seed, truth=truth,
                                  per_muscle=kind == "pressures")
    e = result.predict(test.measurements.inputs) - test.measurements.tip_positions
    return float(np.sqrt(np.mean(np.sum(e ** 2, axis=1)))), test.noise_rms


NOISE = {"lengths": 1e-4, "pressures": 5e-4}


@pytest.mark.slow
def test_bundled_tdcr4_set_calibrates_to_the_noise_floor(tmp_path):
    robot = ccik.load_robot("tdcr4")
    gen = _generator()
    truth = gen.data().truth
    result = calibrate(robot, load_measurements(DATA / "tdcr4_synthetic.csv"))
    assert result.ok, result.message
    assert result.rms_before > 5e-3  # millimetres before calibration
    rms, floor = _heldout_rms(result, truth, robot, "lengths", seed=10_007)
    assert rms <= 1.15 * floor, (rms, floor)
    # the fitted robot file keeps the layout and carries the per-tendon radii; its forward model
    # in the fitted measurement frame predicts what the calibration predicts
    path = write_robot_toml(result, tmp_path / "fitted.toml")
    fitted = ccik.load_robot(path)
    assert fitted.actuators_per_section == (4, 4)
    assert [s.tendon_routing for s in fitted.sections] == [s.tendon_routing for s in robot.sections]
    est = {p.name: p.fitted for p in result.parameters}
    assert [s.offset for s in fitted.sections] == pytest.approx([est["offset[0]"], est["offset[1]"]], abs=1e-12)
    radii = np.concatenate([s.radii for s in fitted.sections])
    np.testing.assert_allclose(radii, [est[f"actuator_radius[{j}]"] for j in range(8)], rtol=1e-12)
    Q = load_measurements(DATA / "tdcr4_synthetic.csv").lengths[:10]
    T = make_model(fitted, "allen").fk_batch(Q, allow_outside_limits=True)
    y = T[:, :3, 3] + T[:, :3, :3] @ result.marker_offset
    y = y @ result.base_pose[:3, :3].T + result.base_pose[:3, 3]
    assert np.abs(y - result.predict(Q)).max() <= 1e-9  # the file's decimal digits


@pytest.mark.slow
def test_four_muscle_arm_calibrates_per_muscle_gains_to_the_noise_floor():
    robot = four_muscle_arm()
    syn = synthetic_measurements(robot, 120, NOISE["pressures"], seed=3, per_muscle=True)
    result = calibrate(robot, syn.measurements, parameters=("geometry", "muscles", "base_pose", "marker_offset"))
    assert result.ok, result.message
    fitted = {p.name for p in result.parameters if p.status == "fitted"}
    assert {f"muscle_gain[{j}]" for j in range(8)} <= fitted
    assert {f"actuator_radius[{j}]" for j in range(8)} <= fitted
    rms, floor = _heldout_rms(result, syn.truth, robot, "pressures", seed=10_007)
    assert rms <= 1.15 * floor, (rms, floor)


def test_noise_floor_is_null_without_repeated_commands():
    from ccik.calibrate.adequacy import Adequacy
    assert Adequacy(n_distinct=10, noise_floor=4e-16).to_dict()["noise_floor_m"] is None
    assert Adequacy(n_distinct=10, noise_floor=4e-16, repeat_dof=3).to_dict()["noise_floor_m"] == 4e-16


def _six_tendon_arm(offset1: float, radii) -> Robot:
    return Robot([Section(rest_length=0.1, radius=0.006, n_actuators=6, actuator_radii=tuple(radii[:6]),
                          length_limits=(0.08, 0.12), extensible=False, name="a"),
                  Section(rest_length=0.08, radius=0.005, n_actuators=6, actuator_radii=tuple(radii[6:]),
                          offset=offset1, length_limits=(0.06, 0.10), name="b")], name="six_tendons")


@pytest.mark.slow
def test_offsets_of_six_actuator_sections_are_fitted_not_fixed():
    # per-actuator radii span an offset's first-order effect; the offset must be the one kept
    rng = np.random.default_rng(11)
    nominal = _six_tendon_arm(0.2, [0.006] * 6 + [0.005] * 6)
    true_radii = np.r_[np.full(6, 0.006), np.full(6, 0.005)] * (1 + rng.uniform(-0.08, 0.08, 12))
    truth = _six_tendon_arm(0.2 + math.radians(6.0), true_radii)
    model = make_model(truth, "allen")
    Q, P = [], []
    while len(Q) < 120:
        arcs = [(0.1, rng.uniform(0, 1.0), rng.uniform(-np.pi, np.pi)),
                (0.08 * rng.uniform(0.9, 1.1), rng.uniform(0, 1.0), rng.uniform(-np.pi, np.pi))]
        q = truth.lengths_from_arcs(arcs)
        lo, hi = truth.length_limits.T
        if np.all(q > lo) and np.all(q < hi):
            Q.append(q)
            P.append(model.fk(q)[:3, 3])
    noise = 1e-4
    data = ccik.Measurements(lengths=np.array(Q), tip_positions=np.array(P) + rng.normal(0, noise, (120, 3)))
    result = calibrate(nominal, data, cv_folds=0)
    assert result.ok, result.message
    fitted = {e.name: e for e in result.parameters}
    assert fitted["offset[1]"].status == "fitted"
    assert abs(fitted["offset[1]"].fitted - (0.2 + math.radians(6.0))) < math.radians(0.5)
    rms = float(np.sqrt(np.mean(np.sum(result.residuals_after ** 2, axis=1))))
    assert rms < 1.15 * math.sqrt(3) * noise, rms
