"""The static rod model ("cosserat"): exact arc without load, cantilever closed forms, an
independent scipy shooting solution, Jacobians against finite differences, bad input, failure."""

from __future__ import annotations

import math

import numpy as np
import pytest

import ccik
from ccik.models.cosserat import RodSolveError
from ccik.rod_model import make_cosserat_model

scipy = pytest.importorskip("scipy")
from scipy.integrate import solve_ivp  # noqa: E402
from scipy.optimize import root  # noqa: E402


@pytest.fixture(scope="module")
def octarm():
    return ccik.load_robot("octarm")


@pytest.fixture(scope="module")
def unloaded(octarm):
    return ccik.make_model(octarm, "cosserat", bending_stiffness=[4.0, 2.0, 1.0], linear_weight=0.0)


def straight_robot(n_sections=1, L0=0.3, d=0.02):
    sections = [ccik.Section(rest_length=L0, radius=d, length_limits=(0.5 * L0, 1.5 * L0)) for _ in range(n_sections)]
    return ccik.Robot(sections=sections, name="rod-test")


def random_configurations(robot, n, seed):
    rng = np.random.default_rng(seed)
    b = robot.feasible_length_bounds
    Q = b[:, 0] + rng.random((n, robot.n_actuators)) * (b[:, 1] - b[:, 0])
    # straight ones: every section's three lengths equal (pure elongation), and all at rest
    for k in range(0, n, 10):
        for i in range(robot.n_sections):
            Q[k, 3 * i:3 * i + 3] = Q[k, 3 * i]
    Q[1] = [s.rest_length for s in robot.sections for _ in range(3)]
    return np.clip(Q, b[:, 0], b[:, 1])


def _exact_arc_check(model, allen, Q):
    worst_tip = worst_backbone = 0.0
    for k, q in enumerate(Q):
        worst_tip = max(worst_tip, np.abs(model.fk(q) - allen.fk(q)).max())
        if k % 5 == 0:
            worst_backbone = max(worst_backbone, np.abs(model.backbone(q, 7) - allen.backbone(q, 7)).max())
    return worst_tip, worst_backbone


def test_unloaded_rod_is_the_exact_arc(octarm, unloaded, allen):
    tip, backbone = _exact_arc_check(unloaded, allen, random_configurations(octarm, 60, seed=1))
    assert tip <= 1e-12 and backbone <= 1e-12


@pytest.mark.slow
def test_unloaded_rod_is_the_exact_arc_on_1000_configurations(octarm, unloaded, allen):
    Q = random_configurations(octarm, 1000, seed=2)
    worst = max(np.abs(unloaded.fk(q) - allen.fk(q)).max() for q in Q)
    worst_backbone = max(np.abs(unloaded.backbone(q, 5) - allen.backbone(q, 5)).max() for q in Q)
    assert worst <= 1e-12 and worst_backbone <= 1e-12


def test_loaded_backbone_and_sections_compiled_equal_the_virtual_machines(octarm):
    """The backbone's base moment is solved by compiled C (built at first use) where the model
    is compiled: the same points and section transforms as CasADi's virtual machine."""
    options = dict(bending_stiffness=[4.0, 2.0, 1.0], linear_weight=[14.0, 9.0, 5.0], gravity_direction=(1, 0, 0))
    fast = ccik.make_model(octarm, "cosserat", **options)
    vm = ccik.make_model(octarm, "cosserat", compiled=False, **options)
    for q in random_configurations(octarm, 5, seed=11):
        assert np.abs(fast.backbone(q, 7) - vm.backbone(q, 7)).max() <= 1e-12
        assert np.abs(fast.section_transforms(q) - vm.section_transforms(q)).max() <= 1e-12
        assert np.abs(fast.backbone(q, 7)[-1] - fast.fk(q)[:3, 3]).max() <= 1e-12


def test_unloaded_jacobian_is_allens(octarm, unloaded, allen):
    for q in random_configurations(octarm, 10, seed=3):
        assert np.abs(unloaded.jacobian(q) - allen.jacobian(q)).max() <= 1e-9


# --- analytic cantilevers: one straight section, gravity or force across it -------------------
def test_cantilever_under_uniform_weight():
    robot = straight_robot()
    L, EI, w = 0.3, 2.0, 0.05
    model = make_cosserat_model(robot, bending_stiffness=EI, linear_weight=w, gravity_direction=(1, 0, 0),
                                compiled=False)
    tip = model.fk(np.full(3, L))[:3, 3]
    expected = w * L ** 4 / (8 * EI)
    assert abs(tip[0] - expected) <= 1e-3 * expected
    assert abs(tip[1]) < 1e-15


def test_cantilever_under_tip_force():
    robot = straight_robot()
    L, EI, F = 0.3, 2.0, 0.02
    model = make_cosserat_model(robot, bending_stiffness=EI, tip_force=(0, F, 0), compiled=False)
    tip = model.fk(np.full(3, L))[:3, 3]
    expected = F * L ** 3 / (3 * EI)
    assert abs(tip[1] - expected) <= 1e-3 * expected


def test_mass_is_conserved_when_a_section_extends():
    """Weight per rest length: an extended section keeps its total weight W = w·L0, so a straight
    cantilever of length L sags W·L³/(8EI) (the weight per current length is W/L)."""
    robot = straight_robot(L0=0.3)
    L, EI, w = 0.39, 2.0, 0.05
    model = make_cosserat_model(robot, bending_stiffness=EI, linear_weight=w, gravity_direction=(1, 0, 0),
                                compiled=False)
    tip = model.fk(np.full(3, L))[:3, 3]
    expected = (w * 0.3 / L) * L ** 4 / (8 * EI)
    assert abs(tip[0] - expected) <= 1e-3 * expected


# --- large deflection against an independent scipy shooting solver ------------------------------
def _skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def scipy_rod_tip(lengths, L0s, d, EI, GJ, w, g, F, levels=1):
    """Tip position of the Kirchhoff rod by shooting with solve_ivp in the global frame: state
    (p, R, m); n(s) = F + g·(weight beyond s); intrinsic curvature of the arc of each section.
    levels > 1: the load raised in equal steps, each solve started from the last."""
    sections = []
    for i, L0 in enumerate(L0s):
        l1, l2, l3 = lengths[3 * i:3 * i + 3]
        s = (l1 + l2 + l3) / 3
        d_i = d[i] if np.ndim(d) else d
        u, v = (l2 - l3) / (d_i * math.sqrt(3)), (l2 + l3 - 2 * l1) / (3 * d_i)
        sections.append((s, np.array([u, v, 0.0]) / s, w[i] * L0))
    K_inv = [np.diag([1 / EI[i], 1 / EI[i], 1 / GJ[i]]) for i in range(len(L0s))]

    def shoot(m0, lam=1.0):
        p, R, m = np.zeros(3), np.eye(3), np.array(m0, float)
        for i, (s, u_star, W) in enumerate(sections):
            after = sum(W_j for _, _, W_j in sections[i + 1:])

            def rhs(t, y, s=s, u_star=u_star, W=W, after=after, i=i):
                R = y[3:12].reshape(3, 3)
                m = y[12:]
                n = lam * (np.asarray(F) + np.asarray(g) * (after + W * (1 - t / s)))
                u = u_star + K_inv[i] @ R.T @ m
                dp = R[:, 2]
                return np.concatenate([dp, (R @ _skew(u)).ravel(), -np.cross(dp, n)])

            sol = solve_ivp(rhs, (0, s), np.concatenate([p, R.ravel(), m]), rtol=1e-11, atol=1e-13, method="DOP853")
            y = sol.y[:, -1]
            p, R, m = y[:3], y[3:12].reshape(3, 3), y[12:]
        return p, m

    m0 = np.zeros(3)
    for k in range(1, levels + 1):
        sol = root(lambda m: shoot(m, k / levels)[1], m0, method="hybr", tol=1e-12)
        assert np.linalg.norm(sol.fun) < 1e-10  # (hybr may report slow progress once converged)
        m0 = sol.x
    return shoot(m0)[0]


@pytest.mark.slow
def test_large_deflection_matches_independent_shooting():
    robot = straight_robot(n_sections=2, L0=0.3, d=0.02)
    q = np.array([0.28, 0.33, 0.31, 0.35, 0.30, 0.29])
    EI, w = [0.6, 0.3], [5.0, 4.0]
    g = np.array([1.0, 0.3, -0.4])
    g /= np.linalg.norm(g)
    F = (0.3, -0.4, 0.1)
    model = make_cosserat_model(robot, bending_stiffness=EI, linear_weight=w, gravity_direction=g, tip_force=F,
                                compiled=False)
    tip = model.fk(q)[:3, 3]
    reference = scipy_rod_tip(q, [0.3, 0.3], 0.02, EI, [e / 1.3 for e in EI], w, g, F)
    arc = make_cosserat_model(robot, bending_stiffness=EI, compiled=False).fk(q)[:3, 3]
    arm = 0.6
    assert np.linalg.norm(tip - arc) > 0.15 * arm  # a large deflection indeed (about 18 %)
    assert np.linalg.norm(tip - reference) <= 1e-3 * arm


@pytest.mark.slow
def test_convergence_in_nodes():
    """The tip converges with the RK4 step count (4th order); printed for the report."""
    robot = straight_robot(n_sections=2)
    q = np.array([0.28, 0.33, 0.31, 0.35, 0.30, 0.29])
    kw = dict(bending_stiffness=[0.6, 0.3], linear_weight=[2.0, 1.5], gravity_direction=(1, 0, 0), compiled=False)
    tips = {n: make_cosserat_model(robot, nodes=n, **kw).fk(q)[:3, 3] for n in (2, 4, 8, 16, 32)}
    errors = {n: float(np.linalg.norm(tips[n] - tips[32])) for n in (2, 4, 8, 16)}
    print("tip error against nodes=32 [m]:", errors)
    assert errors[2] > errors[4] > errors[8] > errors[16]
    assert errors[8] < 1e-5 and errors[16] < errors[8] / 8  # better than 3rd order


# --- Jacobians ---------------------------------------------------------------------------------
def test_jacobian_matches_finite_differences(octarm):
    model = ccik.make_model(octarm, "cosserat", bending_stiffness=[4.0, 2.0, 1.0], linear_weight=[14.0, 9.0, 5.0],
                            gravity_direction=(0.6, 0, -0.8), tip_force=(0.2, 0.1, 0))
    rng = np.random.default_rng(4)
    b = octarm.feasible_length_bounds
    for _ in range(3):
        q = b[:, 0] + (0.1 + 0.8 * rng.random(9)) * (b[:, 1] - b[:, 0])
        T, J = model.fk_jacobian(q)
        h = 1e-6
        J_fd = np.zeros((6, 9))
        for j in range(9):
            dq = np.zeros(9)
            dq[j] = h
            Tp, Tm = model.fk(q + dq), model.fk(q - dq)
            J_fd[:3, j] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
            W = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ T[:3, :3].T
            J_fd[3:, j] = 0.5 * np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]])
        assert np.abs(J - J_fd).max() <= 1e-6 * np.abs(J).max()
        assert np.linalg.norm(T[:3, 3] - model.fk(q)[:3, 3]) == 0.0


def test_batch_equals_single_calls(octarm):
    model = ccik.make_model(octarm, "cosserat", bending_stiffness=[4.0, 2.0, 1.0], linear_weight=[14.0, 9.0, 5.0])
    Q = random_configurations(octarm, 6, seed=5)
    T, J = model.fk_jacobian_batch(Q)
    assert np.array_equal(model.fk_batch(Q), T)
    for k, q in enumerate(Q):
        Tk, Jk = model.fk_jacobian(q)
        assert np.array_equal(T[k], Tk) and np.array_equal(J[k], Jk)


# --- bad input and failure -----------------------------------------------------------------------
@pytest.mark.parametrize("options, field", [
    (dict(bending_stiffness=-1.0), "bending_stiffness"),
    (dict(bending_stiffness=0.0), "bending_stiffness"),
    (dict(bending_stiffness=float("nan")), "bending_stiffness"),
    (dict(bending_stiffness=[1.0, 2.0]), "bending_stiffness"),
    (dict(bending_stiffness=1.0, linear_weight=-0.5), "linear_weight"),
    (dict(bending_stiffness=1.0, linear_weight=float("nan")), "linear_weight"),
    (dict(bending_stiffness=1.0, gravity_direction=(0, 0, -2)), "gravity_direction"),
    (dict(bending_stiffness=1.0, gravity_direction=(0, float("nan"), -1)), "gravity_direction"),
    (dict(bending_stiffness=1.0, tip_force=(0, 1)), "tip_force"),
    (dict(bending_stiffness=1.0, tip_force=(0, float("inf"), 0)), "tip_force"),
    (dict(bending_stiffness=1.0, torsional_stiffness=-1), "torsional_stiffness"),
    (dict(bending_stiffness=1.0, nodes=0), "nodes"),
    (dict(), "bending_stiffness"),
])
def test_bad_options_name_the_field(octarm, options, field):
    with pytest.raises(ValueError, match=field):
        ccik.make_model(octarm, "cosserat", **options)


@pytest.mark.parametrize("robot_name, ei, q, message", [
    ("octarm", 1.0, [0.29] + [0.3] * 8, "outside its limits"),
    ("tdcr2", 0.01, [0.042, 0.0395, 0.0395, 0.04, 0.04, 0.04], "inextensible"),
])
def test_lengths_outside_the_limits_are_refused_as_by_allen(robot_name, ei, q, message):
    """Every entry point refuses what Allen's model refuses (length limit, inextensible sum),
    and evaluates it with allow_outside_limits=True."""
    robot = ccik.load_robot(robot_name)
    model = ccik.make_model(robot, "cosserat", bending_stiffness=ei)
    allen = ccik.make_model(robot, "allen")
    q = np.array(q)
    with pytest.raises(ValueError, match=message):
        allen.fk(q)
    for call in (model.fk, model.fk_jacobian, model.backbone, model.section_transforms,
                 lambda x: model.fk_batch(x[None, :]), lambda x: model.fk_jacobian_batch(x[None, :])):
        with pytest.raises(ValueError, match=message):
            call(q)
    assert np.abs(model.fk(q, allow_outside_limits=True) - allen.fk(q, allow_outside_limits=True)).max() <= 1e-12
    model.fk_jacobian(q, allow_outside_limits=True)
    model.fk_batch(q[None, :], allow_outside_limits=True)


def test_load_too_large_is_a_documented_failure(octarm):
    """A load the solver cannot follow raises RodSolveError; it never returns a pose."""
    model = ccik.make_model(octarm, "cosserat", bending_stiffness=1e-3, linear_weight=500.0,
                            gravity_direction=(1, 0, 0))
    q = octarm.feasible_length_bounds.mean(axis=1)
    with pytest.raises(RodSolveError):
        model.fk(q)
    with pytest.raises(RodSolveError):
        model.fk_jacobian(q)
    with pytest.raises(RodSolveError):
        model.fk_batch(q[None, :])


@pytest.mark.slow
@pytest.mark.parametrize("w, nodes", [(20.0, 8), (80.0, 32)])
def test_large_load_follows_the_branch_from_the_unloaded_arc(w, nodes):
    """Loads beyond the direct solve's limit (Λ = W·L²/EI = 10.8 and 43) are applied by load
    continuation: the rod hangs, as the independent solver finds it by raising the load in
    steps (a direct Newton solve from zero moment at Λ = 43 converges to a rod curled through
    its base, tip near x = 0). At Λ = 43 the bend concentrates at the base: the default 8 nodes
    are 0.7 mm off there, 32 nodes are needed for 1e-3 of the length."""
    robot = straight_robot()
    L, EI = 0.3, 0.05
    model = make_cosserat_model(robot, bending_stiffness=EI, linear_weight=w, gravity_direction=(1, 0, 0),
                                nodes=nodes, compiled=False)
    q = np.full(3, L)
    tip = model.fk(q)[:3, 3]
    reference = scipy_rod_tip(q, [L], 0.02, [EI], [EI / 1.3], [w], (1, 0, 0), (0, 0, 0), levels=40)
    assert tip[0] > 0.2  # hanging along gravity
    assert np.linalg.norm(tip - reference) <= 1e-3 * L
    T, J = model.fk_jacobian(q)
    assert np.array_equal(T, model.fk(q)) and np.isfinite(J).all()


def test_a_heavy_tendon_arm_is_solved_by_the_compiled_solve():
    """tdcr2 (inextensible) under a sideways weight at Λ ≈ 55: its levels (model.levels) track
    the branch, so the compiled solve itself (the one the controller runs) gives the pose that the
    adaptive continuation finds, instead of NaN."""
    from ccik.rod_model import continuation_solve

    robot = ccik.load_robot("tdcr2")
    model = ccik.make_model(robot, "cosserat", bending_stiffness=0.05, linear_weight=70.0 * 0.05 / 0.08 ** 3,
                            gravity_direction=(1, 0, 0), compiled=False)
    for dq in (np.zeros(6), np.array([1, -0.5, -0.5, 0, 0, 0]) * 2e-3, np.array([0, 0, 0, -0.5, 1, -0.5]) * 4e-3):
        q = robot.rest_lengths + dq
        direct = np.array(model.symbolic.fk(q, model.geometry))
        T_cont = continuation_solve(robot.n_sections, model.options["nodes"], q, model.geometry)[0].reshape(4, 4)
        assert np.isfinite(direct).all()
        assert np.abs(direct - T_cont).max() <= 1e-8


@pytest.mark.long  # the independent reference raises the load in 100 shooting solves (~30 s)
def test_a_tip_force_against_the_bend_is_followed_past_a_branch_the_moment_cannot_tell_apart():
    """A bent section pushed back by a tip force along −x at Λ = 43. The force's moment at the base
    depends on the tip's height alone, and another, unstable equilibrium (tip near (−0.10, 0.10))
    has nearly the same height: a long continuation step that lands there must be shortened, not
    reported as buckling. The tip is on the independent shooting solver's branch (the load raised
    in 100 steps; 8 RK4 nodes put the tip within 2 mm of the converged rod at this bend, the other
    equilibrium is 0.3 m away), and the continuation's pose equals the compiled solve's."""
    from ccik.rod_model import continuation_solve

    robot = straight_robot(L0=0.4, d=0.03)
    q = np.array([0.4, 0.46, 0.46])
    force = -43.0 / q.mean() ** 2  # Λ = |F|·L²/EI, EI = 1
    model = make_cosserat_model(robot, bending_stiffness=1.0, tip_force=(force, 0, 0), compiled=False)
    T_cont = continuation_solve(1, model.options["nodes"], q, model.geometry)[0].reshape(4, 4)
    reference = scipy_rod_tip(q, [0.4], 0.03, [1.0], [1.0 / 1.3], [0.0], (1, 0, 0), (force, 0, 0), levels=100)
    assert np.linalg.norm(T_cont[:3, 3] - reference) <= 5e-3
    assert np.abs(T_cont - np.array(model.symbolic.fk(q, model.geometry))).max() <= 1e-8


_BENT_OCTARM = np.array([0.322, 0.3, 0.3, 0.302, 0.28, 0.28, 0.282, 0.26, 0.26])
_big_load_reference: dict = {}


@pytest.mark.slow
@pytest.mark.parametrize("force, nodes", [(45.0, 4), (45.0, 8), (45.0, 16), (100.0, 8)])
def test_large_tip_force_on_a_bent_arm_follows_the_branch_from_the_unloaded_arc(octarm, force, nodes):
    """A lateral tip force of 45 N on the bent OctArm (Λ = 8.4, within the compiled solve's
    range): a direct Newton solve can land on an equilibrium curled through the base; the model
    must return the one the independent solver reaches by raising the load in small steps."""
    if force not in _big_load_reference:
        _big_load_reference[force] = scipy_rod_tip(
            _BENT_OCTARM, [0.3, 0.28, 0.26], [0.04, 0.032, 0.024], [4.0] * 3, [4.0 / 1.3] * 3, [0.0] * 3,
            (1, 0, 0), (force, 0, 0), levels=int(force // 3))
    reference = _big_load_reference[force]
    model = ccik.make_model(octarm, "cosserat", bending_stiffness=4.0, tip_force=(force, 0, 0), nodes=nodes)
    tip = model.fk(_BENT_OCTARM)[:3, 3]
    print(f"F = {force} N, nodes = {nodes}: tip {tip}, reference {reference}")
    assert reference[0] > 0.6  # pushed along the force, not curled back through the base
    assert np.linalg.norm(tip - reference) <= 1e-3 * 0.84
    T, J = model.fk_jacobian(_BENT_OCTARM)
    assert np.array_equal(T[:3, 3], tip) and np.isfinite(J).all()
    assert np.array_equal(model.fk_batch(_BENT_OCTARM[None, :])[0, :3, 3], tip)


@pytest.mark.parametrize("ratio", [0.9, 1.1])
def test_compression_beyond_the_euler_load_is_refused(ratio):
    """A straight clamped-free column buckles at P = π²EI/(4L²): below it the rod stays straight;
    above it the model raises RodSolveError naming the buckling, never the straight pose."""
    robot = straight_robot()
    L, EI = 0.3, 0.5
    P_cr = math.pi ** 2 * EI / (4 * L ** 2)
    model = make_cosserat_model(robot, bending_stiffness=EI, tip_force=(0, 0, -ratio * P_cr), compiled=False)
    q = np.full(3, L)
    if ratio < 1:
        assert np.abs(model.fk(q)[:3, 3] - [0, 0, L]).max() <= 1e-12
        return
    for call in (model.fk, model.fk_jacobian, model.backbone, lambda x: model.fk_batch(x[None, :])):
        with pytest.raises(RodSolveError, match="buckles"):
            call(q)


@pytest.mark.parametrize("ratio", [0.95, 1.05, 7.5, 9.0])
def test_upright_column_beyond_its_self_weight_buckling_load_is_refused(ratio):
    """Greenhill: a clamped upright column buckles under its weight at w·L³/EI = 7.837. Beyond
    its second critical load (55.98, ratio 7.14) the straight column is stable again, but the
    load path from the unloaded rod crossed the first: still refused."""
    robot = straight_robot()
    L, EI = 0.3, 0.1
    model = make_cosserat_model(robot, bending_stiffness=EI, linear_weight=ratio * 7.837 * EI / L ** 3,
                                compiled=False)
    q = np.full(3, L)
    if ratio < 1:
        assert np.abs(model.fk(q)[:3, 3] - [0, 0, L]).max() <= 1e-12
    else:
        with pytest.raises(RodSolveError, match="buckles"):
            model.fk(q)


@pytest.mark.slow
def test_compression_beyond_the_euler_load_of_the_octarm_is_refused(octarm):
    q = np.array([s.rest_length for s in octarm.sections for _ in range(3)])
    model = ccik.make_model(octarm, "cosserat", bending_stiffness=(4, 2, 1), tip_force=(0, 0, -50))
    with pytest.raises(RodSolveError, match="buckles"):
        model.fk(q)


# --- robot files ---------------------------------------------------------------------------------
def _robot_dict(**section_extra):
    section = {"rest_length": 30.0, "radius": 2.0, "length_limits": [20.0, 40.0], **section_extra}
    return {"name": "rod-file", "length_unit": "cm", "section": [section]}


def test_robot_file_mechanics_are_in_newtons_and_the_files_length_unit():
    from ccik.robot_file import robot_from_dict

    robot = robot_from_dict(_robot_dict(bending_stiffness=1.0e4, linear_weight=0.1))
    s = robot.sections[0]
    assert s.bending_stiffness == pytest.approx(1.0)  # 1e4 N·cm² = 1 N·m²
    assert s.linear_weight == pytest.approx(10.0)  # 0.1 N/cm = 10 N/m
    from_file = make_cosserat_model(robot, gravity_direction=(1, 0, 0), compiled=False)
    explicit = make_cosserat_model(robot, bending_stiffness=1.0, linear_weight=10.0, gravity_direction=(1, 0, 0),
                                   compiled=False)
    q = np.full(3, 0.3)
    assert np.array_equal(from_file.fk(q), explicit.fk(q))


@pytest.mark.parametrize("field, value", [("bending_stiffness", -1.0), ("bending_stiffness", 0.0),
                                          ("linear_weight", -0.1), ("bending_stiffness", "stiff"),
                                          ("linear_weight", float("nan"))])
def test_robot_file_mechanics_errors_name_the_field(field, value):
    from ccik.errors import RobotFileError
    from ccik.robot_file import robot_from_dict

    with pytest.raises(RobotFileError, match=rf"section\[0\]\.{field}"):
        robot_from_dict(_robot_dict(**{field: value}))


def test_section_refuses_bad_mechanics_by_name():
    for field, value in (("bending_stiffness", -2.0), ("linear_weight", float("inf"))):
        with pytest.raises(ValueError, match=field):
            ccik.Section(rest_length=0.3, radius=0.02, length_limits=(0.2, 0.4), **{field: value})


# --- command line ---------------------------------------------------------------------------------
def _cli(*args):
    import os
    import subprocess
    import sys

    from conftest import ROOT

    return subprocess.run([sys.executable, "-m", "ccik", *map(str, args)], capture_output=True, text=True,
                          timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT)}, cwd=ROOT)


@pytest.mark.slow
def test_cli_ik_and_track_take_the_rod_model_with_the_robot_files_mechanics(tmp_path):
    import json

    path = tmp_path / "rod.toml"
    path.write_text('name = "rodcli"\nlength_unit = "m"\n[[section]]\nrest_length = 0.3\nradius = 0.02\n'
                    'length_limits = [0.2, 0.4]\nbending_stiffness = 0.5\nlinear_weight = 5.0\n')
    target = np.array([0.05, 0.0, 0.28])
    run = _cli("ik", "--robot", path, "--model", "cosserat", "--target", *target, "--json")
    assert run.returncode == 0, run.stderr
    q = np.array(json.loads(run.stdout)["actuator_lengths_m"])
    robot = ccik.load_robot(str(path))
    # the rod under its weight reaches the target; Allen's arc at the same lengths does not
    rod = ccik.make_model(robot, "cosserat", bending_stiffness=0.5, linear_weight=5.0, compiled=False)
    assert np.linalg.norm(rod.fk(q)[:3, 3] - target) < 1e-6
    assert np.linalg.norm(ccik.make_model(robot, "allen").fk(q)[:3, 3] - target) > 1e-3
    missing = _cli("ik", "--model", "cosserat", "--target", 0.05, 0, 0.8)
    assert missing.returncode != 0 and "bending_stiffness" in missing.stderr
    assert "cosserat" in _cli("track", "--help").stdout



def test_gravity_direction_within_1e_9_of_unit_is_normalised_and_otherwise_shows_its_norm(octarm):
    m = ccik.make_model(octarm, "cosserat", bending_stiffness=1.0, gravity_direction=(0, 0, -1 - 5e-10))
    assert m.mechanics.gravity_direction == (0.0, 0.0, -1.0)
    with pytest.raises(ValueError, match=r"norm 1\.0000001"):
        ccik.make_model(octarm, "cosserat", bending_stiffness=1.0, gravity_direction=(0, 0, -1.0000001))
