"""The rod model's calibration parameters: layout, defaults, and exact parameter Jacobians."""

from __future__ import annotations

import numpy as np
import pytest

import ccik
from ccik.calibrate.measurement_model import MeasurementFunctions, rotation_matrix
from ccik.calibrate.parameters import ROD_GUESS_SAG_DIVISOR, ROD_GUESS_WEIGHT, layout_for


@pytest.fixture(scope="module")
def octarm():
    return ccik.load_robot("octarm")


def test_rod_layout_adds_the_mechanics_and_selects_them_by_default(octarm):
    cc = layout_for(octarm, "lengths")
    rod = layout_for(octarm, "lengths", model="cosserat")
    assert cc.names == rod.names[:len(cc)]  # the constant-curvature layout unchanged
    added = rod.names[len(cc):]
    assert added == [f"{g}[{i}]" for i in range(3) for g in ("bending_stiffness", "linear_weight",
                                                              "torsional_stiffness")] + \
        ["gravity_direction[a]", "gravity_direction[b]", "tip_force[x]", "tip_force[y]", "tip_force[z]"]
    chosen = {rod.names[i] for i in rod.select(None)}
    assert {"bending_stiffness[0]", "linear_weight[2]", "torsional_stiffness[1]", "gravity_direction[b]"} <= chosen
    assert not any(n.startswith("tip_force") for n in chosen)  # optional
    assert {rod.names[i] for i in rod.select("tip_force")} == {"tip_force[x]", "tip_force[y]", "tip_force[z]"}
    # the documented initial guess without file values: w = 10 N/m, EI = w·L³/0.16
    L = sum(s.rest_length for s in octarm.sections)
    assert rod.nominal[rod.index("linear_weight[1]")] == ROD_GUESS_WEIGHT
    assert rod.nominal[rod.index("bending_stiffness[1]")] == pytest.approx(ROD_GUESS_WEIGHT * L ** 3 / ROD_GUESS_SAG_DIVISOR)
    with pytest.raises(ValueError, match="bending_stiffness"):
        cc.select("bending_stiffness")


@pytest.mark.slow
def test_rod_measurement_jacobian_matches_finite_differences(octarm, monkeypatch):
    monkeypatch.setenv("CCIK_NO_COMPILE", "1")  # CasADi's VM: no kernel compile in this test
    lay = layout_for(octarm, "lengths", model="cosserat")
    mf = MeasurementFunctions(octarm, "cosserat", {}, lay)
    rng = np.random.default_rng(0)
    b = octarm.feasible_length_bounds
    Q = b[:, 0] + rng.random((3, 9)) * (b[:, 1] - b[:, 0])
    th = lay.nominal.copy()
    th[lay.index("gravity_direction[a]")] = 0.3
    th[lay.index("tip_force[x]")] = 0.5
    th[lay.index("base_position[y]")] = 0.05
    for i in range(3):
        th[lay.index(f"linear_weight[{i}]")] = 12.0
    R0 = rotation_matrix([0.1, 0.2, -0.1])
    y, J = mf.positions_and_jacobian(Q, th, R0)
    J_fd = np.zeros_like(J)
    for k in range(len(th)):
        h = 1e-6 * max(1.0, abs(th[k]))
        tp, tm = th.copy(), th.copy()
        tp[k] += h
        tm[k] -= h
        J_fd[:, :, k] = (mf.positions(Q, tp, R0) - mf.positions(Q, tm, R0)) / (2 * h)
    scaled = np.abs(J - J_fd) * lay.scales  # per parameter scale: a change of one scale unit [m]
    assert scaled.max() <= 1e-6 * (np.abs(J) * lay.scales).max()
    # the measurement is the rod model's tip in the measurement frame
    EI = [th[lay.index(f"bending_stiffness[{i}]")] for i in range(3)]
    g_meas = np.array([0.0, 0.0, -1.0]) + 0.3 * np.array([0.0, -1.0, 0.0])  # g0 + a·e1 (e1 = g0 × x̂)
    g_meas /= np.linalg.norm(g_meas)
    model = ccik.make_model(octarm, "cosserat", bending_stiffness=EI, linear_weight=[12.0] * 3,
                            torsional_stiffness=[e / 1.3 for e in EI], gravity_direction=tuple(R0.T @ g_meas),
                            tip_force=(0.5, 0, 0))
    for k, q in enumerate(Q):
        expected = np.array([0, 0.05, 0]) + R0 @ model.fk(q)[:3, 3]
        assert np.abs(y[k] - expected).max() < 1e-12


def test_rod_measurement_jacobian_is_finite_without_tip_force_or_load(octarm, monkeypatch):
    """At zero tip force (the nominal) and at zero weight the parameter Jacobian is finite: the
    solve's acceptance measures use 1-norms, whose derivative at 0 exists (a 2-norm's does not,
    and reverse-mode AD multiplies it by a zero seed into NaN)."""
    monkeypatch.setenv("CCIK_NO_COMPILE", "1")
    lay = layout_for(octarm, "lengths", model="cosserat")
    mf = MeasurementFunctions(octarm, "cosserat", {}, lay)
    q = octarm.feasible_length_bounds.mean(axis=1)[None, :]
    th = lay.nominal.copy()
    _, J = mf.positions_and_jacobian(q, th, np.eye(3))
    assert np.isfinite(J).all()
    for i in range(3):
        th[lay.index(f"linear_weight[{i}]")] = 0.0
    _, J = mf.positions_and_jacobian(q, th, np.eye(3))
    assert np.isfinite(J).all()


@pytest.mark.slow
def test_rod_calibration_fits_rod_data_that_the_arc_cannot(octarm):
    """Synthetic data from a sagging rod (EI 8/4/2 N·m², 14/9/5 N/m, gravity tilted 37° from the
    base axis, perturbed geometry, 0.3 mm noise): the rod model fits it from its documented
    initial guess to near the noise floor, the exact arc does not; under self-weight only the
    ratios of weight to EI are identifiable, and the report says so and names what it fixed."""
    from ccik.calibrate import synthetic_measurements
    from ccik.calibrate.fit import calibrate

    syn = synthetic_measurements(octarm, n_samples=60, noise=3e-4, seed=1, truth_model="cosserat",
                                 truth_options=dict(bending_stiffness=[8.0, 4.0, 2.0], linear_weight=[14.0, 9.0, 5.0],
                                                    gravity_direction=(0.6, 0.0, -0.8)))
    rod = calibrate(octarm, syn.measurements, model="cosserat", cv_folds=3, time_limit=300)
    arc = calibrate(octarm, syn.measurements, model="allen", cv_folds=3)
    print(f"held-out RMS: rod {rod.cv_rms * 1e3:.3f} mm, arc {arc.cv_rms * 1e3:.3f} mm, noise floor "
          f"{syn.noise_rms * 1e3:.3f} mm")
    assert rod.cv_rms <= 0.2 * arc.cv_rms
    assert rod.cv_rms <= 2.5 * syn.noise_rms
    _assert_self_weight_report(rod.identifiability)


# --- inside the rod class: perturbed geometry, EI and weight, 0.3 mm noise -----------------

# ~30 fitted parameters: a held-out error is the noise plus the error of a fit on 2/3 of the
# samples, √(1 + p/n_train) ≈ 1.08× the noise floor for p = 30 on 60 training samples (180
# coordinates) of linear least squares; 60 samples in all would already give 1.12×.
ROD_CLASS_SAMPLES = 90
ROD_TRUTH = dict(bending_stiffness=[8.0, 4.0, 2.0], linear_weight=[14.0, 9.0, 5.0], gravity_direction=(0.6, 0.0, -0.8))


def _rod_class_run(robot, seed: int):
    """(held-out RMS / noise floor, {combination: (fitted − true) / standard error}, result) of one
    calibration of the rod model on data from a perturbed rod. The combinations are the ones
    identifiable under self-weight whatever gauge the fit chose: each section's weight over its
    EI, w·L0/EI (w·L0 the section's weight; a fitted L0 absorbs the reference pressure), and the
    gravity direction's two components in the measurement frame. Standard errors come from the
    linearised least-squares covariance s²(JᵀJ)⁻¹ over the fitted parameters, computed here from
    the measurement Jacobian, not from the fit's report."""
    from ccik.calibrate import synthetic_measurements
    from ccik.calibrate.fit import calibrate
    from ccik.calibrate.measurement_model import _tangent_basis

    syn = synthetic_measurements(robot, n_samples=ROD_CLASS_SAMPLES, noise=3e-4, seed=seed, truth_model="cosserat",
                                 truth_options=ROD_TRUTH)
    res = calibrate(robot, syn.measurements, model="cosserat", cv_folds=3, time_limit=300)
    lay, th = res.layout, res.theta
    kept = [i for i, p in enumerate(res.parameters) if p.status == "fitted"]
    _, J = res.functions.positions_and_jacobian(syn.measurements.inputs, th, res.rotation_guess)
    A = J.reshape(-1, len(th))[:, kept] * lay.scales[kept]
    r = res.residuals_after.ravel()
    s2 = r @ r / (r.size - len(kept))
    cov = s2 * np.linalg.inv(A.T @ A)  # in scaled units
    z = {}

    def add(name, value, truth, grad):  # grad: d value / d θ (SI), over all parameters
        g = grad[kept] * lay.scales[kept]
        z[name] = (value - truth) / np.sqrt(g @ cov @ g)

    for i in range(robot.n_sections):
        iw, iL, iE = (lay.index(f"{g}[{i}]") for g in ("linear_weight", "rest_length", "bending_stiffness"))
        value = th[iw] * th[iL] / th[iE]
        L0_true = syn.truth.get(f"rest_length[{i}]", robot.sections[i].rest_length)
        truth = ROD_TRUTH["linear_weight"][i] * L0_true / ROD_TRUTH["bending_stiffness"][i]
        grad = np.zeros(len(th))
        grad[iw], grad[iL], grad[iE] = value / th[iw], value / th[iL], -value / th[iE]
        add(f"weight/EI[{i}]", value, truth, grad)
    # gravity in the measurement frame: g ∝ g0 + a·e1 + b·e2 with g0 = (0, 0, -1)
    from ccik.calibrate.measurement_model import rotation_matrix
    R = rotation_matrix([syn.truth[f"base_rotation[{a}]"] for a in "xyz"])
    g_true = R @ np.asarray(ROD_TRUTH["gravity_direction"])
    g0 = np.array([0.0, 0.0, -1.0])
    for k, e in enumerate(_tangent_basis(g0)):
        i = lay.index(f"gravity_direction[{'ab'[k]}]")
        grad = np.zeros(len(th))
        grad[i] = 1.0
        add(f"gravity_direction[{'ab'[k]}]", th[i], (g_true @ e) / (g_true @ g0), grad)
    return res.cv_rms / syn.noise_rms, z, res


def _check_rod_class_runs(robot, seeds):
    ratios, within, reports = [], 0, []
    for seed in seeds:
        ratio, z, res = _rod_class_run(robot, seed)
        ratios.append(ratio)
        within += all(abs(v) <= 3.0 for v in z.values())
        reports.append(res.identifiability)
        print(f"seed {seed}: held-out {ratio:.3f}× the noise floor; z " + ", ".join(f"{k} {v:+.2f}" for k, v in z.items()))
    return np.array(ratios), within, reports


def _assert_self_weight_report(report):
    """The report says only w/EI is identifiable and names what it fixed for it."""
    msg = report.message
    assert "only the ratios of weight to bending stiffness" in msg
    fixed = set(report.unidentifiable)
    # one scale among the weights (the gauge), and every reference pressure (L0 carries them)
    assert len([n for n in fixed if n.startswith("linear_weight[")]) == 1
    assert {"reference_pressure[0]", "reference_pressure[1]", "reference_pressure[2]"} <= fixed
    assert all(n in msg for n in fixed)


@pytest.mark.long  # about a minute: make test-long
def test_rod_calibration_inside_the_rod_class_reaches_the_noise_floor(octarm):
    """Three seeds: held-out RMS within 1.2× the noise floor, the identifiable combinations within
    3 standard errors of the truth, and the self-weight gauge reported by name."""
    ratios, within, reports = _check_rod_class_runs(octarm, range(3))
    assert ratios.max() <= 1.2
    assert within == 3
    for r in reports:
        _assert_self_weight_report(r)


@pytest.mark.long  # about a minute: make test-long
def test_rod_calibration_on_constant_curvature_truth_is_ok_with_no_sag(octarm):
    """Data from Allen's arcs (no sag): the rod model must be able to reach zero sag (EI so stiff,
    or w so small, that the section does not bend under its weight) and say ok; the mechanics it
    cannot identify there keep the fitted value, not the sagging guess."""
    rng = np.random.default_rng(11)
    from ccik.calibrate.synthetic import sample_pressures

    P = sample_pressures(octarm, 40, rng)
    P = np.vstack([P, np.repeat(P[:10], 2, axis=0)])
    syn = ccik.calibrate.synthetic_measurements(octarm, len(P), 3e-4, seed=11, pressures=P)
    result = ccik.calibrate(octarm, syn.measurements, model="cosserat", cv_folds=0)
    assert result.ok, (result.status, result.message)
    theta = dict(zip(result.layout.names, result.theta))
    L = sum(s.rest_length for s in octarm.sections)
    # the fitted sag measure w·L³/EI of every section is far below the 10 % guess (0.8)
    for i in range(octarm.n_sections):
        assert theta[f"linear_weight[{i}]"] * L ** 3 / theta[f"bending_stiffness[{i}]"] < 0.08
    assert np.sqrt(np.mean(np.sum(result.residuals_after ** 2, axis=1) / 3)) < 2 * 3e-4


@pytest.mark.long
def test_rod_calibration_inside_the_rod_class_over_50_seeds(octarm):
    ratios, within, reports = _check_rod_class_runs(octarm, range(50))
    print(f"held-out / noise floor: median {np.median(ratios):.3f}, max {ratios.max():.3f}; "
          f"{within} of 50 within 3 standard errors")
    assert np.mean(ratios <= 1.2) >= 0.95
    assert within >= 48  # ≥ 95 % of 50
    for r in reports:
        _assert_self_weight_report(r)


# --- gravity declared by the data ---------------------------------------------------------

def test_measurements_gravity_direction_is_normalised_and_checked():
    m = ccik.Measurements(lengths=np.ones((2, 9)), tip_positions=np.zeros((2, 3)), gravity_direction=(0, 0, -2))
    assert m.gravity_direction == (0.0, 0.0, -1.0)
    assert m.subset([1]).gravity_direction == (0.0, 0.0, -1.0)
    for bad in ((0, 0, 0), (1.0, 2.0), (0, float("nan"), -1)):
        with pytest.raises(ValueError, match="gravity_direction"):
            ccik.Measurements(lengths=np.ones((2, 9)), tip_positions=np.zeros((2, 3)), gravity_direction=bad)


def test_csv_header_declares_gravity_and_round_trips(tmp_path):
    from ccik.calibrate.measurements import write_measurements_csv

    g = np.array([0.3, -0.1, -1.0])
    m = ccik.Measurements(lengths=np.full((2, 9), 0.3), tip_positions=np.zeros((2, 3)), gravity_direction=g)
    path = write_measurements_csv(tmp_path / "m.csv", m, length_unit="mm")
    assert "# gravity_direction = " in path.read_text()
    back = ccik.load_measurements(path)
    assert np.allclose(back.gravity_direction, g / np.linalg.norm(g), atol=1e-15)
    text = path.read_text().replace("# gravity_direction = ", "# gravity_direction = [0, 0, -1]  # was: ")
    (tmp_path / "other.csv").write_text("# gravity_direction = [0, 0.0, -1]\n" + "\n".join(
        ln for ln in path.read_text().splitlines() if not ln.startswith("# gravity")))
    assert ccik.load_measurements(tmp_path / "other.csv").gravity_direction == (0.0, 0.0, -1.0)
    # a line that starts with gravity_direction is a declaration: text after the numbers is refused
    (tmp_path / "comment.csv").write_text(text)
    with pytest.raises(ValueError, match="line 1: gravity_direction"):
        ccik.load_measurements(tmp_path / "comment.csv")
    (tmp_path / "zero.csv").write_text("# gravity_direction = 0 0 0\n" + path.read_text())
    with pytest.raises(ValueError, match="line 1: gravity_direction"):
        ccik.load_measurements(tmp_path / "zero.csv")
    # other comments that mention gravity are comments
    (tmp_path / "mention.csv").write_text("# gravity along -z in the base frame\n" + "\n".join(
        ln for ln in path.read_text().splitlines() if not ln.startswith("# gravity")))
    assert ccik.load_measurements(tmp_path / "mention.csv").gravity_direction is None


@pytest.mark.parametrize("line", ["# gravity_direction = nan 0 -1", "# gravity_direction = 0 0",
                                  "# gravity_direction = 1 0 0 # lateral", "# gravity_direction: 0 0 -1",
                                  "# gravity_direction = [0.0, 0.0, -1.0] in the base frame",
                                  "# gravity_direction = 0 0 -2", "#gravity_direction 0 0 -1"])
def test_a_malformed_gravity_declaration_is_refused_by_line(tmp_path, line):
    body = "l1 [m], l2 [m], l3 [m], x [m], y [m], z [m]\n0.3, 0.3, 0.3, 0, 0, 0.3\n"
    (tmp_path / "g.csv").write_text("# a comment\n" + line + "\n" + body)
    with pytest.raises(ValueError, match="line 2: gravity_direction"):
        ccik.load_measurements(tmp_path / "g.csv")


@pytest.mark.parametrize("line, expected", [
    ("# gravity_direction = 0 0.6 -0.8", (0.0, 0.6, -0.8)),
    ("# gravity_direction = [0, 0.6, -0.8]", (0.0, 0.6, -0.8)),
    ("#   gravity_direction = 0,0.6,-0.8   ", (0.0, 0.6, -0.8)),
])
def test_a_gravity_declaration_in_the_documented_format_is_read(tmp_path, line, expected):
    body = "l1 [m], l2 [m], l3 [m], x [m], y [m], z [m]\n0.3, 0.3, 0.3, 0, 0, 0.3\n"
    (tmp_path / "g.csv").write_text(line + "\n" + body)
    assert np.allclose(ccik.load_measurements(tmp_path / "g.csv").gravity_direction, expected, atol=1e-15)


def test_bundled_rod_data_declare_no_gravity():
    """Their simulator's gravity is in the base frame, the tips in the tracker's: nothing declared."""
    from conftest import ROOT

    for name in ("octarm_sag.csv", "octarm_rod.csv"):
        assert ccik.load_measurements(ROOT / "problems" / "calibration" / name).gravity_direction is None


def test_declared_gravity_is_not_fitted(octarm):
    fitted = layout_for(octarm, "pressures", model="cosserat")
    declared = layout_for(octarm, "pressures", model="cosserat", gravity_declared=True)
    a, b = set(fitted.select(None)), set(declared.select(None))
    assert a - b == {fitted.index("gravity_direction[a]"), fitted.index("gravity_direction[b]")} and b < a
    with pytest.raises(ValueError, match="declare gravity"):
        declared.select("gravity_direction")


# --- the fitted rod written back into a robot file ----------------------------------------

def test_robot_file_holds_the_fitted_mechanics_in_its_units(octarm, tmp_path):
    """bending_stiffness is written in N·length_unit², linear_weight in N/length_unit: a file in
    mm loads back to the same SI values."""
    import dataclasses
    from types import SimpleNamespace

    from ccik.calibrate.identifiability import Identifiability
    from ccik.calibrate.robot_toml import robot_toml_text

    src = tmp_path / "src.toml"
    src.write_text('length_unit = "mm"\npressure_unit = "kPa"\nangle_unit = "deg"\n')
    sections = [dataclasses.replace(s, bending_stiffness=ei, linear_weight=w)
                for s, ei, w in zip(octarm.sections, (8.25, 4.5, 2.125), (14.5, 9.25, 5.0))]
    robot = dataclasses.replace(octarm, sections=tuple(sections))
    result = SimpleNamespace(robot=robot, input_robot=dataclasses.replace(octarm, source=str(src)),
                             identifiability=Identifiability(0, 0, 1.0, 1.0), base_pose=np.eye(4),
                             marker_offset=np.zeros(3), data_source="x", n_samples=1, input_kind="pressures",
                             model="allen", model_options={}, loss="linear", rms_before=0.0, rms_after=0.0,
                             max_after=0.0, cv_folds=0, cv_rms=float("nan"), ok=True, message="", layout=None)
    text = robot_toml_text(result)
    assert "bending_stiffness = 8250000.0" in text  # 8.25 N·m² = 8.25e6 N·mm²
    assert "linear_weight = 0.0145" in text  # 14.5 N/m = 0.0145 N/mm
    (tmp_path / "r.toml").write_text(text)
    back = ccik.load_robot(tmp_path / "r.toml")
    for s, t in zip(robot.sections, back.sections):
        assert t.bending_stiffness == pytest.approx(s.bending_stiffness, rel=1e-15)
        assert t.linear_weight == pytest.approx(s.linear_weight, rel=1e-15)


@pytest.mark.long
def test_cli_rod_calibration_writes_a_robot_that_reproduces_the_fit(octarm, tmp_path):
    """`ccik calibrate --model cosserat --out D` on rod data whose CSV declares gravity: the
    gravity is not fitted, and D's robot file with make_model(..., "cosserat") and the options
    its comment names reproduces the fitted tips (the same RMS against the data)."""
    import json
    import re
    import subprocess
    import sys

    from ccik.calibrate import synthetic_measurements
    from ccik.calibrate.measurement_model import rotation_matrix
    from ccik.calibrate.measurements import write_measurements_csv

    syn = synthetic_measurements(octarm, n_samples=40, noise=3e-4, seed=4, truth_model="cosserat",
                                 truth_options=ROD_TRUTH)
    R = rotation_matrix([syn.truth[f"base_rotation[{a}]"] for a in "xyz"])
    m = syn.measurements
    data = ccik.Measurements(pressures=m.pressures, tip_positions=m.tip_positions,
                             gravity_direction=R @ np.asarray(ROD_TRUTH["gravity_direction"]))
    csv_path = write_measurements_csv(tmp_path / "rod.csv", data, pressure_unit="psi", length_unit="mm")
    out = tmp_path / "out"
    run = subprocess.run([sys.executable, "-m", "ccik", "calibrate", "--measured", str(csv_path), "--model",
                          "cosserat", "--folds", "0", "--out", str(out), "--json"],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    report = json.loads(run.stdout[run.stdout.index("{"):])
    names = {p["name"] for p in report["parameters"]}
    assert not any(n.startswith("gravity_direction") for n in names)  # declared: not fitted
    toml = next(out.glob("*.toml"))
    text = toml.read_text()
    robot = ccik.load_robot(toml)
    assert all(s.bending_stiffness is not None and s.linear_weight is not None for s in robot.sections)
    opts = re.search(r"make_model\(robot, 'cosserat', gravity_direction=\(([^)]*)\), "
                     r"torsional_stiffness=\[([^\]]*)\]", text)
    g = [float(v) for v in opts.group(1).split(",")]
    gj = [float(v) for v in opts.group(2).split(",")]
    model = ccik.make_model(robot, "cosserat", gravity_direction=g, torsional_stiffness=gj)
    T = np.array(report["base_pose"])
    marker = np.array(report["marker_offset_m"])
    Q = np.array([robot.lengths_from_pressures(p) for p in m.pressures])
    F = model.fk_batch(Q, allow_outside_limits=True)
    tips = (F[:, :3, 3] + np.einsum("nij,j->ni", F[:, :3, :3], marker)) @ T[:3, :3].T + T[:3, 3]
    rms = float(np.sqrt(np.mean(np.sum((tips - m.tip_positions) ** 2, axis=1))))
    assert rms == pytest.approx(report["rms_after_m"], rel=1e-6)
    assert rms < 2.0 * syn.noise_rms


# --- outside every class: the bundled rod-truth and sag sets ------------------------------

DATA = __import__("pathlib").Path(__file__).resolve().parents[1] / "problems" / "calibration"


@pytest.mark.long
def test_rod_model_on_rod_truth_beats_every_constant_curvature_model(octarm):
    """octarm_rod.csv (an independent simulator: curvature ±15 % along each section, EI growing
    with pressure): the rod model's held-out RMS is at most 0.4× the best constant-curvature
    model's. (Its verdict there is not asserted: neither the pressure-dependent EI nor the
    curvature's variation along a section is in the rod model, and the lack-of-fit test against
    the repeated commands' noise detects what remains.)"""
    from ccik.calibrate.fit import calibrate

    data = ccik.load_measurements(DATA / "octarm_rod.csv")
    rod = calibrate(octarm, data, model="cosserat")
    assert rod.status in ("converged", "model_inadequate"), rod.message
    cc = {m: calibrate(octarm, data, model=m, **o).cv_rms
          for m, o in (("allen", {}), ("jones", {}), ("walker_frazelle", {}), ("godage", {}))}
    best = min(cc.values())
    print(f"held out: rod {rod.cv_rms * 1e3:.3f} mm; " + ", ".join(f"{m} {v * 1e3:.3f} mm" for m, v in cc.items()))
    assert rod.cv_rms <= 0.4 * best

