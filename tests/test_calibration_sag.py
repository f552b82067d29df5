"""The bundled sag set (problems/calibration/octarm_sag.csv): a sagging rod that the rod model
explains and no constant-curvature model does; and the droop set (octarm_droop.csv), a
vertical-only displacement added to arc tips, which no model explains."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

import ccik
from ccik.calibrate import calibrate
from conftest import ROOT

OCTARM = ccik.load_robot("octarm")
DATA = ROOT / "problems" / "calibration"
CC_MODELS = [("allen", {}), ("jones", {}), ("godage", {}), ("walker_frazelle", {})]


def _generator():
    spec = importlib.util.spec_from_file_location("calibration_generate", DATA / "generate.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_sag_generator_rod_agrees_with_the_rod_model():
    """generate.py's own rod (fixed-point Kirchhoff rod, 40 segments per section) and ccik's
    cosserat model, given the same EI, weight and gravity, agree to far below the 0.5 mm noise;
    without weight the generator reduces to the arc. Else the sag set would not be inside the
    rod class."""
    gen = _generator()
    from ccik.calibrate.synthetic import sample_pressures

    P = sample_pressures(OCTARM, 8, np.random.default_rng(3))
    Q = np.array([OCTARM.lengths_from_pressures(p) for p in P])
    tips, frames = gen.rod_tips(OCTARM, P, weights=gen.SAG_WEIGHT, stiffness=gen.SAG_EI, stiffening=0.0,
                                variation=0.0, frames=True)
    T = ccik.make_model(OCTARM, "cosserat", bending_stiffness=gen.SAG_EI, linear_weight=gen.SAG_WEIGHT).fk_batch(Q)
    assert np.max(np.linalg.norm(T[:, :3, 3] - tips, axis=1)) < 5e-5
    assert np.max(np.abs(T[:, :3, :3] - frames)) < 5e-4
    sag = np.linalg.norm(tips - ccik.make_model(OCTARM, "allen").fk_batch(Q)[:, :3, 3], axis=1)
    assert sag.min() > 5e-3  # the weight moves every tip by millimetres or more
    unloaded = gen.rod_tips(OCTARM, P, weights=(0.0, 0.0, 0.0), stiffness=gen.SAG_EI, stiffening=0.0, variation=0.0)
    assert np.max(np.linalg.norm(unloaded - ccik.make_model(OCTARM, "allen").fk_batch(Q)[:, :3, 3], axis=1)) < 1e-9


def test_sag_set_is_what_the_generator_writes(tmp_path):
    """The committed file is write_sag's output (fixed seed), so its comment block is its truth."""
    gen = _generator()
    out = gen.write_sag(tmp_path / "sag.csv")
    assert out.read_text() == (DATA / "octarm_sag.csv").read_text()


@pytest.mark.parametrize("model,opts", CC_MODELS)
def test_sag_set_is_inadequate_for_every_constant_curvature_model(model, opts):
    data = ccik.load_measurements(DATA / "octarm_sag.csv")
    res = calibrate(OCTARM, data, model=model, cv_folds=0, **opts)  # default noise settings
    assert not res.ok and res.status == "model_inadequate", res.message
    assert res.adequacy.repeat_dof > 0 and res.adequacy.lack_of_fit_p < 1e-4
    assert "cosserat" in res.message  # the rod model is suggested


@pytest.mark.long  # about a minute: make test-long
def test_sag_set_is_adequate_for_the_rod_model_and_better_than_the_arc():
    """The rod model at default settings (its documented initial guess, gravity fitted, 5 folds):
    ok, no lack of fit against the repeated commands, held out within 1.2× the noise floor (0.5 mm
    per axis: 0.87 mm RMS) and a fraction of Allen's."""
    data = ccik.load_measurements(DATA / "octarm_sag.csv")
    rod = calibrate(OCTARM, data, model="cosserat", time_limit=600)
    assert rod.ok and rod.status == "converged", rod.message
    assert rod.adequacy.lack_of_fit_p > 1e-3 and rod.adequacy.neighbour_z < 4
    allen = calibrate(OCTARM, data, model="allen")
    print(f"held out: rod {rod.cv_rms * 1e3:.3f} mm, allen {allen.cv_rms * 1e3:.3f} mm")
    assert rod.cv_rms <= 1.2 * 0.5e-3 * np.sqrt(3)  # 1.2× the noise floor
    assert rod.cv_rms <= 0.2 * allen.cv_rms


@pytest.mark.long
def test_droop_set_is_outside_the_rod_class_too():
    """The droop (0.1·reach² along −z, nothing sideways) is not what gravity does to an upright
    arm, whose tip it also moves outwards: the rod model cannot absorb it, and says so."""
    data = ccik.load_measurements(DATA / "octarm_droop.csv")
    rod = calibrate(OCTARM, data, model="cosserat", cv_folds=0, time_limit=600)
    allen = calibrate(OCTARM, data, model="allen", cv_folds=0)
    assert not rod.ok and rod.status == "model_inadequate", rod.message
    assert rod.rms_after > 0.8 * allen.rms_after
