"""Bad input to the models gets a ValueError naming the argument, never a CasADi traceback or NaN."""

import numpy as np
import pytest

import ccik


@pytest.fixture(scope="module")
def allen(octarm):
    return ccik.make_model(octarm, "allen")


@pytest.mark.parametrize("method", ["fk", "jacobian", "fk_jacobian", "backbone", "section_transforms"])
@pytest.mark.parametrize(
    "bad, match",
    [
        (np.r_[np.nan, np.full(8, 0.3)], r"actuator_lengths\[0\] = nan"),
        (np.r_[np.full(4, 0.3), np.inf, np.full(4, 0.3)], r"actuator_lengths\[4\] = inf"),
        (np.r_[np.full(8, 0.3), -0.1], r"actuator_lengths\[8\] = -0.1.*positive"),
        (np.full(8, 0.3), r"shape \(9,\)"),
        (np.full((9, 1), 0.3), r"shape \(9,\)"),
        (0.3, r"shape \(9,\)"),
        (["a"] * 9, "actuator_lengths"),
    ],
)
def test_bad_lengths(allen, method, bad, match):
    with pytest.raises(ValueError, match=match):
        getattr(allen, method)(bad)


def test_bad_batch(allen):
    with pytest.raises(ValueError, match=r"shape \(N, 9\)"):
        allen.fk_batch(np.full((4, 8), 0.3))
    Q = np.full((5, 9), 0.3)
    Q[3, 2] = np.nan
    with pytest.raises(ValueError, match=r"actuator_lengths\[3, 2\]"):
        allen.fk_batch(Q)
    assert allen.fk_batch(np.zeros((0, 9))).shape == (0, 4, 4)


def test_unknown_model_and_options(octarm):
    with pytest.raises(ValueError, match="unknown model name 'cosserat'.*allen"):
        ccik.make_model(octarm, "cosserat")
    with pytest.raises(ValueError, match="unknown option.*order.*'allen'"):
        ccik.make_model(octarm, "allen", order=3)
    with pytest.raises(ValueError, match="option order"):
        ccik.make_model(octarm, "godage", order=0)
    with pytest.raises(ValueError, match="option span"):
        ccik.make_model(octarm, "walker_frazelle", span=-1)
    with pytest.raises(ValueError, match="option arc_length"):
        ccik.make_model(octarm, "jones", arc_length="chord")
    with pytest.raises(ValueError, match="robot must be a ccik.Robot"):
        ccik.make_model("octarm", "allen")


def test_jones_near_straight_is_reported_not_nan(octarm):
    """The printed radicand can round to a negative number near straight: the NaN it gives is
    reported as a singular configuration, never returned."""
    jones = ccik.make_model(octarm, "jones", radicand="expanded")
    rng = np.random.default_rng(5)
    raised = 0
    for _ in range(200):
        q = octarm.rest_lengths + 0.05 + 1e-13 * rng.standard_normal(9)
        try:
            T = jones.fk(q)
        except ccik.SingularConfigurationError as exc:
            raised += 1
            assert "jones" in str(exc)
        else:
            assert np.isfinite(T).all()
    assert raised > 0
