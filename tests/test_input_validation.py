"""Bad input to the models gets a ValueError naming the argument, never a CasADi traceback or NaN."""

import numpy as np
import pytest

import ccik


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
    with pytest.raises(ValueError, match="unknown model name 'kirchhoff'.*allen"):
        ccik.make_model(octarm, "kirchhoff")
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


# --- messages that name the field ------------------------------------------------------------

ENTRY_POINTS = ["fk", "jacobian", "fk_jacobian", "backbone", "section_transforms", "fk_batch"]


def call(model, method, q):
    """Call an entry point with one configuration (fk_batch gets it as a batch of one)."""
    if method == "fk_batch":
        return model.fk_batch([q] if isinstance(q, list) else np.asarray(q)[None])
    return getattr(model, method)(q)


@pytest.mark.parametrize("method", ENTRY_POINTS)
@pytest.mark.parametrize(
    "bad, what",
    [
        (["0.3"] * 9, "strings"),
        ([True] * 9, "boolean"),
        ([0.3] * 8 + [True], "boolean"),
        (np.ones(9, dtype=bool), "booleans"),
        (np.full(9, 0.3 + 1e-3j), "complex"),
        ([0.3 + 0j] * 9, "complex"),
        (np.array([0.3] * 9, dtype=object).astype(str), "strings"),
        ([{}] * 9, "dict"),
    ],
)
def test_non_real_lengths_are_refused(allen, method, bad, what):
    """numpy would convert "0.3" and True to numbers and drop imaginary parts without a word."""
    with pytest.raises(ValueError, match=f"actuator_lengths must be an array of real numbers.*{what}"):
        call(allen, method, bad)


@pytest.mark.parametrize("bad", [{}, "0.3", None, {"a": 1}])
def test_non_arrays_are_refused(allen, bad):
    for method in ("fk", "fk_batch", "backbone", "section_transforms", "jacobian"):
        with pytest.raises(ValueError, match="actuator_lengths must be an array of real numbers"):
            getattr(allen, method)(bad)


def test_integer_and_float32_lengths_are_accepted(octarm, allen):
    q = octarm.rest_lengths
    for x in (q.astype(np.float32), list(q), tuple(q), [np.float64(v) for v in q]):
        np.testing.assert_allclose(allen.fk(x), allen.fk(q), atol=1e-7)
    unit = ccik.Robot(sections=[ccik.Section(rest_length=1.0, radius=0.1, length_limits=(0.5, 2.0))])
    m = ccik.make_model(unit, "allen")
    np.testing.assert_allclose(m.fk([1, 1, 1]), _straight(1.0), atol=1e-15)  # equal lengths: straight


def _straight(length):
    T = np.eye(4)
    T[2, 3] = length
    return T


@pytest.mark.parametrize("method", ["fk", "fk_batch", "backbone", "section_transforms"])
def test_inextensible_sum_is_checked(tdcr2, method):
    """tdcr2 sections are 40 mm: six lengths of 45 mm put the tip 90 mm up (exact arc: straight
    section of length 45 mm each), which the robot cannot do."""
    model = ccik.make_model(tdcr2, "allen")
    q = np.full(6, 0.045)
    with pytest.raises(ValueError, match=r"actuator_lengths.*\[0:3\] sum to 0.135 m.*3·L0 = 0.12 m.*allow_outside_limits"):
        call(model, method, q)
    if method == "fk":
        np.testing.assert_allclose(model.fk(q, allow_outside_limits=True), _straight(0.09), atol=1e-15)
    elif method == "fk_batch":
        assert model.fk_batch(q[None], allow_outside_limits=True).shape == (1, 4, 4)
    else:
        getattr(model, method)(q, allow_outside_limits=True)
    # on the constraint (and within rounding of it) there is no complaint
    on = tdcr2.rest_lengths + np.array([1e-3, -2e-3, 1e-3, 0, 1e-3, -1e-3]) + 1e-12
    call(model, method, on)
    # the Jacobians apply the same rule; solvers that step off the constraint say so
    with pytest.raises(ValueError, match="inextensible"):
        model.fk_jacobian(q)
    model.fk_jacobian(q, allow_outside_limits=True)


def test_cli_fk_refuses_inextensible_sum_violation():
    from ccik.cli import main

    args = ["fk", "--robot", "tdcr2", "--lengths"] + ["45"] * 6  # mm, the file's unit: sums 135 ≠ 120 mm
    assert main(args) == 1
    assert main(args + ["--allow-outside-limits"]) == 0


@pytest.mark.parametrize("name", ["jones", "allen", "godage", "walker_frazelle"])
def test_section_transforms_raises_where_fk_raises(octarm, name):
    """Huge lengths overflow every model: section_transforms used to return NaN there."""
    model = ccik.make_model(octarm, name)
    q = np.full(9, 1e154)
    q[0] = 2e154
    out = {"allow_outside_limits": True}  # far outside the limits on purpose: the models' own errors
    try:
        model.fk(q, **out)
    except (ValueError, ArithmeticError) as exc:
        for method in ("section_transforms", "backbone"):
            with pytest.raises(type(exc)):
                getattr(model, method)(q, **out)
    else:  # Walker–Frazelle stays finite here: then so must the others
        assert np.isfinite(model.section_transforms(q, **out)).all() and np.isfinite(model.backbone(q, **out)).all()


def test_section_transforms_of_jones_expanded_near_straight(octarm):
    jones = ccik.make_model(octarm, "jones", radicand="expanded")
    rng = np.random.default_rng(5)
    raised = 0
    for _ in range(200):
        q = octarm.rest_lengths + 0.05 + 1e-9 * rng.standard_normal(9) * (rng.random(9) < 0.5)
        try:
            jones.fk(q)
        except ccik.SingularConfigurationError:
            raised += 1
            with pytest.raises(ccik.SingularConfigurationError):
                jones.section_transforms(q)
        else:
            assert np.isfinite(jones.section_transforms(q)).all()
    assert raised > 0


def test_jacobians_refuse_lengths_off_an_inextensible_sum_like_fk():
    """fk_jacobian, jacobian, fk_jacobian_batch and ccik.batch.jacobian apply fk's rule: lengths
    off an inextensible section's sum are refused (a pose of no real configuration) unless
    allow_outside_limits=True, which evaluates the model there (solvers step off the sum)."""
    import ccik

    robot = ccik.load_robot("tdcr2")
    model = ccik.make_model(robot, "allen")
    off = np.full(6, 0.045)  # sums 0.135 m, 3·L0 = 0.12 m
    calls = (model.fk, model.fk_jacobian, model.jacobian, lambda q: model.fk_batch(q[None]),
             lambda q: model.fk_jacobian_batch(q[None]), lambda q: ccik.batch.jacobian(model, q[None]),
             lambda q: ccik.batch.fk(model, q[None]))
    for f in calls:
        with pytest.raises(ValueError, match="inextensible"):
            f(off)
    T, J = model.fk_jacobian(off, allow_outside_limits=True)
    np.testing.assert_array_equal(T, model.fk(off, allow_outside_limits=True))
    np.testing.assert_array_equal(J, model.jacobian(off, allow_outside_limits=True))
    np.testing.assert_array_equal(model.fk_jacobian_batch(off[None], allow_outside_limits=True)[1][0], J)
    q = robot.rest_lengths
    np.testing.assert_array_equal(model.fk_jacobian(q)[0], model.fk(q))


LIMITED_CALLS = {
    "fk": lambda m, q, **kw: m.fk(q, **kw),
    "fk_jacobian": lambda m, q, **kw: m.fk_jacobian(q, **kw),
    "jacobian": lambda m, q, **kw: m.jacobian(q, **kw),
    "fk_batch": lambda m, q, **kw: m.fk_batch(q[None], **kw),
    "fk_jacobian_batch": lambda m, q, **kw: m.fk_jacobian_batch(q[None], **kw),
    "backbone": lambda m, q, **kw: m.backbone(q, **kw),
    "section_transforms": lambda m, q, **kw: m.section_transforms(q, **kw),
    "batch.fk": lambda m, q, **kw: ccik.batch.fk(m, q[None]),
}


@pytest.mark.parametrize("call", list(LIMITED_CALLS))
def test_lengths_in_mm_given_to_the_si_api_are_refused_with_a_hint(allen, call):
    """The Python API is SI: octarm's rest lengths in mm are refused as 1000× off (they used to
    give a tip 840 "m" away), and allow_outside_limits=True evaluates them anyway."""
    q_mm = allen.robot.rest_lengths * 1000
    with pytest.raises(ValueError, match=r"outside its limits .*looks like mm given as m\?.*allow_outside_limits=True"):
        LIMITED_CALLS[call](allen, q_mm)
    if call != "batch.fk":
        assert np.isfinite(LIMITED_CALLS[call](allen, q_mm, allow_outside_limits=True)[0]).all()


def test_model_limits_agree_with_robot_check_lengths(octarm, allen):
    """Accepted by fk exactly when Robot.check_lengths accepts (beyond the rounding tolerance),
    on random lengths around the limits; the message names the first offending index."""
    from ccik.model import LIMIT_TOL

    rng = np.random.default_rng(3)
    lo, hi = octarm.feasible_length_bounds.T
    refused = 0
    for _ in range(300):
        q = lo + (hi - lo) * rng.uniform(-0.15, 1.15, 9)
        q = np.where(np.abs(q - lo) < 2 * LIMIT_TOL, lo, q)  # no draws inside the tolerance band
        try:
            octarm.check_lengths(q)
            ok = True
        except ValueError:
            ok = False
        outside = np.flatnonzero((q < lo) | (q > hi))
        if ok:
            np.testing.assert_array_equal(allen.fk(q), allen.fk(q, allow_outside_limits=True))
        else:
            refused += 1
            with pytest.raises(ValueError, match=rf"actuator_lengths\[{outside[0]}\] = "):
                allen.fk(q)
            with pytest.raises(ValueError, match=rf"actuator_lengths\[{outside[0]}\] = "):
                allen.fk(list(q))  # the checked (Python) path says the same
    assert 50 < refused < 300


def test_limits_allow_rounding_at_a_bound(octarm, allen):
    """A solver's clamped q or float32 input may sit a rounding error beyond a bound."""
    from ccik.model import LIMIT_TOL

    q = octarm.rest_lengths.copy()  # octarm's rest lengths are its lower limits
    allen.fk(q - 0.5 * LIMIT_TOL)
    with pytest.raises(ValueError, match=r"actuator_lengths\[0\]"):
        allen.fk(q - np.r_[3 * LIMIT_TOL, np.zeros(8)])


def _cli_json(capsys, args):
    import json

    from ccik.cli import main

    assert main(args + ["--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_cli_fk_lengths_and_positions_in_the_robot_files_unit(capsys, tdcr2):
    """tdcr2's file is in mm: --lengths are read in mm and positions printed in mm (text and
    JSON), against model.fk on the same lengths in metres."""
    from ccik.cli import main

    q_mm = [42.0, 40.0, 38.0, 40.0, 39.0, 41.0]
    out = _cli_json(capsys, ["fk", "--robot", "tdcr2", "--lengths", *map(str, q_mm)])
    tip_m = ccik.make_model(tdcr2, "allen").fk(np.array(q_mm) / 1000)[:3, 3]
    assert out["length_unit"] == "mm"
    np.testing.assert_allclose(out["tip_position"], tip_m * 1000, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out["tip_position_m"], tip_m, rtol=0, atol=1e-15)
    np.testing.assert_allclose(out["actuator_lengths"], q_mm, rtol=1e-15)
    assert main(["fk", "--robot", "tdcr2", "--lengths", *map(str, q_mm)]) == 0
    text = capsys.readouterr().out
    assert "actuator lengths [mm]: 42.000 40.000 38.000" in text
    assert "tip position [mm]:     " + " ".join(f"{v:+.3f}" for v in tip_m * 1000) in text


@pytest.mark.parametrize("robot, values, hint", [
    ("tdcr2", ["0.042", "0.04", "0.038", "0.04", "0.04", "0.04"], "looks like m given as mm?"),
    ("octarm", ["310"] + ["300"] * 8, "looks like mm given as m?"),
])
def test_cli_fk_thousandfold_lengths_get_a_unit_hint(capsys, robot, values, hint):
    from ccik.cli import main

    assert main(["fk", "--robot", robot, "--lengths", *values]) == 1
    err = capsys.readouterr().err
    assert "outside its limits" in err and hint in err


def test_cli_fk_lengths_slightly_outside_get_no_unit_hint(capsys):
    from ccik.cli import main

    assert main(["fk", "--lengths", "0.5"] + ["0.3"] * 8) == 1
    err = capsys.readouterr().err
    assert "outside its limits [0.3, 0.405] m" in err and "looks like" not in err
