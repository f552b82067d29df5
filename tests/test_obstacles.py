"""ObstacleAvoidance: the whole continuous backbone keeps min_distance from every obstacle at
every commanded q⁺, measured by an independent sampling (200 points per section through
model.backbone, not the limit's own chords); the sagitta bound against the exact arc; no effect
where no obstacle binds; random steps; input errors."""

from __future__ import annotations

import numpy as np
import pytest

import ccik
from ccik.control import ResolvedRateController, load_trajectory
from ccik.compiled import compiler
from ccik.control.obstacle_scene import load_obstacles
from ccik.control.obstacles import ObstacleAvoidance, sagitta_bounds
from ccik.control.tasks import Chain, Posture, TipPosition

needs_cc = pytest.mark.skipif(compiler() is None, reason="no C compiler: no compiled QP")
DT = 0.01
TOL = 1e-6  # m


@pytest.fixture(scope="module")
def arm():
    robot = ccik.load_robot("octarm")
    return robot, ccik.make_model(robot, "allen")


def clearance(model, q, spheres, points=200):
    """Independent: min over 200 backbone points per section of |x − c| − r."""
    P = model.backbone(q, points)
    return min(float((np.linalg.norm(P - np.asarray(c), axis=1) - r).min()) for c, r in spheres)


def sphere_list(limit):
    p = limit.parameters
    return [(p[4 * j:4 * j + 3], p[4 * j + 3]) for j in range(limit.n_spheres)]


def run(model, ctrl, trajectory):
    q = model.robot.rest_lengths.copy()
    for t in trajectory.times():
        s = ctrl.step(q, trajectory.reference(t))
        yield s
        q = s.q_next


# --- the sagitta bound -----------------------------------------------------------------------
def _chord_gaps(model, q, n_sections, N, per=400):
    """The largest distance from the exact backbone (model.backbone, `per` points per chord) to
    each chord between the N + 1 samples of each section, (n_sections, N)."""
    fine = model.backbone(q, per * N)
    out = np.zeros((n_sections, N))
    for i in range(n_sections):
        pts = fine[per * N * i:per * N * (i + 1) + 1]  # fraction 0..1 of section i
        for k in range(N):
            seg = pts[per * k:per * (k + 1) + 1]
            A, B = seg[0], seg[-1]
            d = B - A
            t = np.clip((seg - A) @ d / (d @ d), 0, 1)
            out[i, k] = float(np.linalg.norm(seg - (A + t[:, None] * d), axis=1).max())
    return out


def _inflation(model, n, N):
    import casadi as ca

    qs = ca.SX.sym("q", n)
    return ca.Function("d", [qs], [ca.vertcat(*[ca.vertcat(*c) for c in sagitta_bounds(Chain(model, qs), N)])])


def test_sagitta_bound_covers_the_arc_between_samples(arm):
    """δ_ik, each chord's sagitta from the section's curvature, bounds the distance from the exact
    backbone (model.backbone at 400 points per chord) to the chord on random configurations, and
    is that distance (an arc's largest distance to its chord is its sagitta)."""
    robot, model = arm
    N = 4
    f = _inflation(model, 9, N)
    rng = np.random.default_rng(0)
    lo, hi = robot.length_limits.T
    for _ in range(20):
        q = lo + (hi - lo) * rng.uniform(0, 1, 9)
        delta = np.array(f(q)).reshape(3, N)
        worst = _chord_gaps(model, q, 3, N)
        assert np.all(worst <= delta * (1 + 1e-9) + 1e-15)
        assert np.all(worst >= 0.999 * delta - 1e-12)


def test_sagitta_bound_holds_for_a_section_bent_beyond_pi():
    """A thin tendon section bent 3.6 rad and 5 rad (more than π: the tip tangent's angle alone
    would read 2π − θ): the inflation still covers the arc between the samples."""
    L0 = 0.05
    robot = ccik.Robot(sections=[ccik.Section(rest_length=L0, radius=0.002, extensible=False,
                                              length_limits=(0.8 * L0, 1.2 * L0), length_rate_limit=0.01)])
    model = ccik.make_model(robot, "allen")
    for N in (2, 4):
        f = _inflation(model, 3, N)
        for theta in (3.6, 5.0):
            q = robot.lengths_from_arcs([(L0, theta, 0.3)])
            delta = np.array(f(q)).reshape(1, N)
            worst = _chord_gaps(model, q, 1, N, per=2000)
            assert np.all(worst <= delta * (1 + 1e-9) + 1e-15), (N, theta, worst, delta)
            assert np.all(worst >= 0.999 * delta)


# --- the bundled scenario --------------------------------------------------------------------
@pytest.mark.slow
@needs_cc
def test_bundled_scenario_keeps_the_clearance_on_every_step(arm):
    robot, model = arm
    limit, info = load_obstacles("circle_three_spheres")
    assert info["robot"] == "octarm" and limit.n_spheres == 3
    tr = load_trajectory(info["trajectory"])
    spheres = sphere_list(limit)
    free = ResolvedRateController(model, DT)
    free_clear = [clearance(model, s.q_next, spheres, 50) for s in run(model, free, tr)]
    assert min(free_clear) < limit.min_distance - 0.005  # the spheres do press on the free sweep
    ctrl = ResolvedRateController(model, DT, tasks=[TipPosition(), Posture()], constraints=[limit])
    errors, worst, limited = [], np.inf, 0
    for s in run(model, ctrl, tr):
        assert s.status == "solved"
        worst = min(worst, clearance(model, s.q_next, spheres))
        errors.append(s.position_error)
        limited += any(label.startswith("obstacle") for _, labels in s.limited for label in labels)
    assert worst >= limit.min_distance - TOL
    assert limited > 50
    rms = float(np.sqrt(np.mean(np.array(errors[int(1.0 / DT):]) ** 2)))
    assert rms <= 10e-6


@pytest.mark.slow
@needs_cc
def test_tip_error_equals_the_free_run_where_no_obstacle_binds(arm):
    """Obstacles far away: the whole run's tip errors equal the run without obstacles (and the
    default controller's) to 1e-9 m. Pressing obstacles: every step where no obstacle row is
    active moves the tip as the controller without obstacles does from the same q (1e-9 m)."""
    robot, model = arm
    tr = load_trajectory("circle")
    limit, _ = load_obstacles("circle_three_spheres")
    far = ObstacleAvoidance(spheres=[((1.0, 1.0, 0.2), 0.05), ((-1.0, 0.5, 0.5), 0.1)], min_distance=0.02)
    free = ResolvedRateController(model, DT, tasks=[TipPosition(), Posture()])
    with_far = ResolvedRateController(model, DT, tasks=[TipPosition(), Posture()], constraints=[far])
    default = ResolvedRateController(model, DT)
    for k, (a, b, d) in enumerate(zip(run(model, free, tr), run(model, with_far, tr), run(model, default, tr))):
        assert abs(a.position_error - b.position_error) <= 1e-9
        assert abs(a.position_error - d.position_error) <= 1e-9
        if k > 250:
            break
    pressing = ResolvedRateController(model, DT, tasks=[TipPosition(), Posture()], constraints=[limit])
    q, compared, bound = robot.rest_lengths.copy(), 0, 0
    for t in tr.times():
        ref = tr.reference(t)
        s = pressing.step(q, ref)
        if any(label.startswith("obstacle") for _, labels in s.limited for label in labels):
            bound += 1
        else:
            f = free.step(q, ref)
            assert np.linalg.norm(model.fk(s.q_next)[:3, 3] - model.fk(f.q_next)[:3, 3]) <= 1e-9
            compared += 1
        q = s.q_next
    assert compared > 100 and bound > 50


# --- random steps ----------------------------------------------------------------------------
def random_steps(model, n_steps, seed, gain=0.5):
    robot = model.robot
    rng = np.random.default_rng(seed)
    lo, hi = robot.length_limits.T
    limit = ObstacleAvoidance(spheres=[((0.0, 0.0, 2.0), 0.01)] * 3, min_distance=0.01, gain=gain)
    ctrl = ResolvedRateController(model, DT, tasks=[TipPosition(), Posture()], constraints=[limit])
    rate = robot.length_rate_limits * DT
    done = violations = limit_violations = bound_steps = resolves = 0
    while done < n_steps:
        q = lo + (hi - lo) * rng.uniform(0, 1, 9)
        P = model.backbone(q, 20)
        for _attempt in range(20):
            spheres = []
            for _ in range(3):  # near a random backbone point, just outside min_distance of it
                x = P[rng.integers(5, len(P))]
                r = rng.uniform(0.005, 0.05)
                u = rng.normal(size=3)
                spheres.append((x + u / np.linalg.norm(u) * (r + 0.01 + rng.uniform(0.002, 0.012)), r))
            limit.set_obstacles(spheres=spheres)
            if ctrl._stages._margin(q, _limit_params(ctrl, q)).min() >= 0:
                break  # the guarantee's premise: the start keeps the (certified) clearance
        else:
            continue
        ref = model.fk(q)[:3, 3] + rng.normal(size=3) * 0.02
        s = ctrl.step(q, ref)
        done += 1
        resolves += s.resolves
        bound_steps += any(label.startswith("obstacle") for _, labels in s.limited for label in labels)
        if clearance(model, s.q_next, spheres) < limit.min_distance - TOL:
            violations += 1
        if np.any(s.q_next < lo - 1e-12) or np.any(s.q_next > hi + 1e-12) or np.any(np.abs(s.dq) > rate + 1e-12):
            limit_violations += 1
    return violations, limit_violations, bound_steps, resolves


def _limit_params(ctrl, q):
    st = ctrl._stages
    st._load_rate_box(q)
    return st._p_lim


@pytest.mark.slow
@needs_cc
def test_random_steps_with_random_spheres_keep_clearance_and_limits(arm):
    _, model = arm
    violations, limit_violations, bound, _ = random_steps(model, 1000, seed=11)
    assert violations == 0 and limit_violations == 0
    assert bound > 100  # the obstacles do bind on many of the steps


@pytest.mark.slow
@needs_cc
@pytest.mark.long
def test_ten_thousand_random_steps_keep_clearance_and_limits(arm):
    _, model = arm
    violations, limit_violations, bound, _ = random_steps(model, 10000, seed=12)
    assert violations == 0 and limit_violations == 0


# --- moving obstacles and inputs --------------------------------------------------------------
@pytest.mark.slow
@needs_cc
def test_moved_obstacle_changes_the_step(arm):
    robot, model = arm
    q = robot.rest_lengths + 0.03
    x = model.backbone(q, 4)[6]
    limit = ObstacleAvoidance(spheres=[((5.0, 5.0, 5.0), 0.01)], min_distance=0.01)
    ctrl = ResolvedRateController(model, DT, tasks=[TipPosition(), Posture()], constraints=[limit])
    ref = model.fk(q)[:3, 3] + [0.01, 0.0, 0.0]
    a = ctrl.step(q, ref)
    limit.set_obstacles(spheres=[(x + [0.03, 0.0, 0.0], 0.0195)])  # 0.5 mm beyond min_distance
    b = ctrl.step(q, ref)
    assert a.limited == [] or not any(label.startswith("obstacle") for _, ls in a.limited for label in ls)
    assert any(label.startswith("obstacle 0") for _, ls in b.limited for label in ls)
    assert clearance(model, b.q_next, [(x + [0.03, 0.0, 0.0], 0.0195)]) >= 0.01 - TOL


@pytest.mark.parametrize("kw, field", [
    (dict(spheres=[((0, 0), 0.1)]), r"spheres\[0\]\[0\]"),
    (dict(spheres=[((0, 0, 1), -0.1)]), r"spheres\[0\] radius"),
    (dict(spheres=[((0, 0, np.nan), 0.1)]), r"spheres\[0\]\[0\]"),
    (dict(capsules=[((0, 0, 1), (0, 0, 1), 0.1)]), r"capsules\[0\]: a and b must differ"),
    (dict(planes=[((0, 0, 1), (0, 0, 0))]), r"planes\[0\] normal"),
    (dict(min_distance=-1.0), "min_distance"),
    (dict(gain=1.5), r"ObstacleAvoidance\.gain"),
    (dict(segments_per_section=1), "segments_per_section"),
])
def test_bad_obstacle_input_names_the_field(kw, field):
    with pytest.raises(ValueError, match=field):
        ObstacleAvoidance(**kw)


def test_obstacle_count_is_fixed_once_built():
    limit = ObstacleAvoidance(spheres=[((0, 0, 1), 0.1)])
    with pytest.raises(ValueError, match="built with 1"):
        limit.set_obstacles(spheres=[((0, 0, 1), 0.1)] * 2)


def test_obstacle_file_in_millimetres(tmp_path):
    f = tmp_path / "obs.toml"
    f.write_text('length_unit = "mm"\nmin_distance = 20\n[[sphere]]\ncenter = [100, 0, 500]\nradius = 30\n'
                 '[[plane]]\npoint = [0, 0, 50]\nnormal = [0, 0, 2]\n')
    limit, _ = load_obstacles(f)
    assert limit.min_distance == pytest.approx(0.02)
    assert np.allclose(limit.parameters, [0.1, 0, 0.5, 0.03, 0, 0, 0.05, 0, 0, 1])
    f.write_text('[[sphere]]\ncentre = [0, 0, 1]\nradius = 1\n')
    with pytest.raises(ValueError, match=r"sphere\[0\]: unknown key\(s\) centre"):
        load_obstacles(f)


def capsule_clearance(model, q, a, b, r, points=200):
    """Independent: min over 200 backbone points per section of the distance to segment ab − r."""
    P = model.backbone(q, points)
    d = b - a
    t = np.clip((P - a) @ d / (d @ d), 0, 1)
    return float((np.linalg.norm(P - (a + t[:, None] * d), axis=1) - r).min())


@pytest.mark.slow
@needs_cc
def test_capsule_and_plane_keep_the_clearance_on_random_steps(arm):
    robot, model = arm
    rng = np.random.default_rng(21)
    lo, hi = robot.length_limits.T
    limit = ObstacleAvoidance(capsules=[((0, 0, 2.0), (0, 0.1, 2.0), 0.01)], planes=[((0, 0, -1.0), (0, 0, 1.0))],
                              min_distance=0.01)
    ctrl = ResolvedRateController(model, DT, tasks=[TipPosition(), Posture()], constraints=[limit])
    done, bound = 0, {"capsule": 0, "plane": 0}
    while done < 150:
        q = lo + (hi - lo) * rng.uniform(0, 1, 9)
        P = model.backbone(q, 20)
        x = P[rng.integers(8, len(P))]
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        r = rng.uniform(0.005, 0.03)
        a = x + u * (r + 0.012 + rng.uniform(0, 0.01))
        w = np.cross(u, rng.normal(size=3))
        b = a + w / np.linalg.norm(w) * 0.1  # a 10 cm axis across the offset direction
        normal = rng.normal(size=3)
        normal /= np.linalg.norm(normal)  # a wall 12-22 mm from the backbone, facing it
        point = normal * (float((P @ normal).min()) - 0.012 - rng.uniform(0, 0.01))
        limit.set_obstacles(capsules=[(a, b, r)], planes=[(point, normal)])
        st = ctrl._stages
        st._load_rate_box(q)
        if st._margin(q, st._p_lim).min() < 0:
            continue
        s = ctrl.step(q, model.fk(q)[:3, 3] + rng.normal(size=3) * 0.02)
        done += 1
        for kind in bound:
            bound[kind] += any(f"({kind})" in label for _, labels in s.limited for label in labels)
        assert capsule_clearance(model, s.q_next, a, b, r) >= 0.01 - TOL
        Pn = model.backbone(s.q_next, 200)
        assert float(((Pn - point) @ normal).min()) >= 0.01 - TOL
    assert bound["capsule"] > 10 and bound["plane"] > 10, bound


@pytest.mark.slow
@needs_cc
def test_full_gain_steps_are_tightened_and_keep_the_clearance(arm):
    """γ = 1 asks each step to use the whole linearised margin, so the curvature of d makes the
    first solve overshoot on some steps: those are re-solved with tightened rows, and no commanded
    q⁺ comes closer than min_distance."""
    _, model = arm
    violations, limit_violations, bound, resolves = random_steps(model, 300, seed=13, gain=1.0)
    assert violations == 0 and limit_violations == 0
    assert resolves > 5  # some steps needed a re-solve


class _RadiusInInflation(ObstacleAvoidance):
    """The spheres of ObstacleAvoidance with each radius moved from d into the inflation: the
    same rows h = |c − chord| − δ − r − min_distance, through the assembler's path for an
    inflation that reads the item's parameters (the built-in one reads only the chain)."""

    def item_kinds(self):
        (count, size, sphere, prefix), *rest = super().item_kinds()

        def rows_of_one(chain, p):
            d, infl, suffixes = sphere(chain, p)
            return d + p[3], infl + p[3], suffixes
        return [(count, size, rows_of_one, prefix), *rest]


@needs_cc
def test_an_inflation_read_from_the_items_parameters_gives_the_same_steps(arm):
    robot, model = arm
    traj = load_trajectory("circle")
    bundled, _ = load_obstacles("circle_three_spheres")
    spheres = sphere_list(bundled)
    ctrls = [ResolvedRateController(model, DT, tasks=[TipPosition(), Posture()],
                                    constraints=[kind(spheres=spheres, min_distance=bundled.min_distance)])
             for kind in (ObstacleAvoidance, _RadiusInInflation)]
    q, bound = robot.rest_lengths.copy(), 0
    for t in traj.times()[:150]:
        a, b = (c.step(q, traj.reference(t)) for c in ctrls)
        assert a.status == b.status == "solved"
        assert np.abs(a.q_next - b.q_next).max() <= 1e-12
        bound += any(label.startswith("obstacle") for _, ls in a.limited for label in ls)
        q = a.q_next
    assert bound > 0  # the spheres bound on some steps: the rows were exercised


def test_the_sagitta_bound_warns_on_a_model_whose_sections_are_not_arcs(arm):
    """The bound assumes constant-curvature sections; the loaded rod's are not arcs: building its
    rows says so (once), the constant-curvature models' do not."""
    import warnings

    import casadi as ca

    robot, allen = arm
    rod = ccik.make_model(robot, "cosserat", bending_stiffness=[4.0, 2.0, 1.0], linear_weight=[14.0, 9.0, 5.0],
                          compiled=False)
    qs = ca.SX.sym("q", robot.n_actuators)
    with pytest.warns(RuntimeWarning, match="bends its sections unevenly under load"):
        sagitta_bounds(Chain(rod, qs), 8)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sagitta_bounds(Chain(allen, qs), 8)
