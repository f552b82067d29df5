"""Issue-11 review: the tracking verdict counts unsolved steps, judges orientation, scales its
defaults with the robot, skips infinite rate limits; bad options are refused."""

import math

import numpy as np
import pytest

import ccik
from ccik.control import ResolvedRateController, Trajectory, load_trajectory, track
from ccik.control.reference import Reference, so3_exp
from ccik.control.tracking import UnreachableTrajectoryError, check_reach, default_error_threshold


@pytest.fixture(scope="module")
def line_run(allen):
    tr = load_trajectory("line")
    return track(allen, tr, ResolvedRateController(allen, tr.dt))


def test_verdict_fails_on_unsolved_steps(line_run):
    res = line_run
    n = len(res.statuses)
    assert res.ok
    good = list(res.statuses)
    try:
        # a handful (≤ 1 %) of iterates is tolerated but reported ...
        res.statuses = ["max_iter"] * (n // 100) + good[n // 100:]
        assert res.ok and "unsolved" in res.verdict
        # ... a majority is not, even though no step fell back and the error is small
        res.statuses = ["inaccurate"] * (n // 2) + ["max_iter"] * (n - n // 2)
        s = res.summary()
        assert s["unsolved_steps"] == n and not s["ok"]
        assert "not solved" in s["verdict"] and "max_iter" in s["verdict"]
    finally:
        res.statuses = good


@pytest.mark.slow
def test_orientation_error_is_judged(allen):
    base = load_trajectory("pose_circle")
    res = track(allen, base, ResolvedRateController(allen, base.dt))
    s = res.summary()
    assert res.ok, res.verdict
    assert s["max_orientation_error_rad"] < 0.05
    res.orientation_threshold = 0.5 * s["max_orientation_error_rad"]
    assert not res.ok and "orientation error" in res.verdict


def test_pose_reach_is_checked_for_a_4dof_robot(tdcr2):
    m = ccik.make_model(tdcr2, "allen")
    q = tdcr2.rest_lengths.copy()
    p = m.fk(q)[:3, 3]
    # a circle of the tip position with a fixed, tilted orientation: 4 DoF cannot hold it
    tr = Trajectory(name="posecircle", kind="circle", duration=4.0, ramp=1.0,
                    params=dict(center=list(p - [0.003, 0, 0]), radius=0.003, speed=0.003),
                    orientation=dict(rotation_vector=[0.0, 0.3, 0.0]))
    bad = check_reach(m, tr)
    assert bad
    with pytest.raises(UnreachableTrajectoryError, match="orientation"):
        track(m, tr, ResolvedRateController(m, 0.01))


def test_default_thresholds_scale_with_robot_length(octarm, tdcr2):
    L_oct = sum(s.rest_length for s in octarm.sections)
    L_td = sum(s.rest_length for s in tdcr2.sections)
    assert default_error_threshold(octarm) == pytest.approx(1e-2 * L_oct)
    assert default_error_threshold(tdcr2) == pytest.approx(1e-2 * L_td)
    m = ccik.make_model(tdcr2, "allen")
    # 0.3 mm beyond the straight (fully extended) tip: out of reach of the inextensible arm,
    # yet within the old absolute 1 mm tolerance
    tip = m.fk(tdcr2.rest_lengths)[:3, 3]
    far = tip + [0, 0, 3e-4]
    tr = Trajectory(name="beyond", kind="line", duration=2.0, ramp=0.5,
                    params=dict(start=list(far), end=list(far + [1e-4, 0, 0])))
    assert check_reach(m, tr, tol=1e-3) == []
    with pytest.raises(UnreachableTrajectoryError, match="tolerance"):
        track(m, tr, ResolvedRateController(m, 0.01))


def test_infinite_rate_limit_is_skipped_in_the_rate_report():
    secs = [ccik.Section(rest_length=0.1, radius=0.01, length_limits=(0.09, 0.12), length_rate_limit=0.002),
            ccik.Section(rest_length=0.1, radius=0.01, length_limits=(0.0995, 0.1005), length_rate_limit=math.inf)]
    robot = ccik.Robot(sections=secs, name="inf_rate")
    m = ccik.make_model(robot, "allen")
    p = m.fk(robot.rest_lengths)[:3, 3]
    tr = Trajectory(name="push", kind="line", duration=2.0, ramp=0.5,
                    params=dict(start=list(p), end=list(p + [0.03, 0, -0.005])))
    with np.errstate(all="raise"):
        res = track(m, tr, ResolvedRateController(m, 0.01), check_reachable=False, settle=False)
    assert np.all(np.isfinite(res.rate_margin))
    # the proximal (finite-rate) actuators saturate: the report must say so
    dq = np.abs(np.diff(res.q, axis=0))[:, :3]
    hit = np.any(dq >= 0.002 * 0.01 * (1 - 1e-9), axis=1)
    assert hit.any()
    assert res.summary()["rate_limit_active_fraction"] == pytest.approx(np.mean(hit))


def test_near_rotation_reference_is_accepted_and_orthonormalised():
    R = so3_exp([0.3, -0.2, 0.1])
    noisy = R + 1e-3 * np.array([[1, 0, 0], [0, -1, 0], [0, 0, 0.5]])
    ref = Reference([0, 0, 0.1], noisy)
    assert np.abs(ref.orientation.T @ ref.orientation - np.eye(3)).max() < 1e-12
    assert np.abs(ref.orientation - R).max() < 2e-3
    with pytest.raises(ValueError, match="rotation"):
        Reference([0, 0, 0.1], R + 0.2 * np.eye(3))
    with pytest.raises(ValueError, match="rotation"):
        Reference([0, 0, 0.1], -R)


def test_godage_pose_is_a_valid_reference(octarm):
    g = ccik.make_model(octarm, "godage")
    q = octarm.rest_lengths * np.repeat([1.2, 0.8, 1.1], 3) * np.tile([1.0, 0.97, 1.03], 3)
    q = np.clip(q, octarm.length_limits[:, 0], octarm.length_limits[:, 1])
    T = g.fk(q)
    c = ResolvedRateController(g, 0.01)
    st = c.step(q, T)
    assert st.ok


def test_bad_tracking_options_are_refused(allen):
    tr = load_trajectory("line")
    c = ResolvedRateController(allen, tr.dt)
    for bad in (-1.0, math.nan, 0.0, math.inf):
        with pytest.raises(ValueError, match="error_threshold"):
            track(allen, tr, c, error_threshold=bad, check_reachable=False)
        with pytest.raises(ValueError, match="orientation_threshold"):
            track(allen, tr, c, orientation_threshold=bad, check_reachable=False)
    for bad in (-1.0, math.nan, tr.duration):
        with pytest.raises(ValueError, match="transient"):
            track(allen, tr, c, transient=bad, check_reachable=False)
    p = dict(start=[0, 0, 0.7], end=[0.01, 0, 0.7])
    with pytest.raises(ValueError, match="raduis"):
        Trajectory(name="typo", kind="line", duration=2.0, params={**p, "raduis": 3})
    huge = Trajectory(name="long", kind="line", duration=1e9, params=p)
    with pytest.raises(ValueError, match="steps"):
        track(allen, huge, c, check_reachable=False)
    with pytest.raises(ValueError, match="samples"):
        huge.times(0.01)
    fine = Trajectory(name="fine", kind="line", duration=2.0, params=p)
    with pytest.raises(ValueError, match="steps"):
        track(allen, fine, ResolvedRateController(allen, 1e-7), check_reachable=False)


def test_large_dt_message_names_the_real_constraint(allen):
    with pytest.raises(ValueError) as exc:
        ResolvedRateController(allen, 1000.0)
    msg = str(exc.value)
    assert "dt" in msg and "posture_gain=" in msg and "1000" in msg
    ResolvedRateController(allen, 1000.0, posture_gain=1e-3)  # the fix it names works
