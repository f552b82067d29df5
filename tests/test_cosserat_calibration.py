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
    initial guess to near the noise floor, the exact arc does not; under self-weight the weights
    are not identifiable beside EI and are reported fixed by name."""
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
    fixed = set(rod.identifiability.unidentifiable)
    assert {"linear_weight[0]", "linear_weight[1]", "linear_weight[2]"} <= fixed
