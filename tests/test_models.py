"""The four forward models against independent references (ccik.truth.exact_arc) and each other."""

import math
import re

import mpmath as mp
import numpy as np
import pytest

import ccik
from ccik.truth import exact_arc as ref
from conftest import arc_lengths, random_lengths

MODELS = ccik.MODEL_NAMES


@pytest.fixture(scope="module")
def models(octarm):
    return {name: ccik.make_model(octarm, name) for name in MODELS}


def test_jones_equals_allen_on_10000_configurations(octarm, models):
    rng = np.random.default_rng(1)
    Q = random_lengths(octarm, 10000, rng)
    diffs = np.abs(np.diff(Q.reshape(-1, 3, 3)[:, :, [0, 1, 2, 0]], axis=2))
    keep = (diffs >= 1e-6).all(axis=(1, 2))
    Q = Q[keep]
    assert len(Q) > 9900
    dT = np.abs(models["jones"].fk_batch(Q) - models["allen"].fk_batch(Q)).max()
    assert dT <= 1e-12, dT


def _allen_vs_reference(model, q):
    # the series switch and bends far from rest lie outside octarm's limits on purpose
    T = model.fk(q, allow_outside_limits=True)
    J = model.jacobian(q, allow_outside_limits=True)
    T_ref = ref.tip_pose(q, model.geometry)
    J_ref = ref.jacobian(q, model.geometry)
    return ref.relative_error(T, T_ref), ref.relative_error(J, J_ref)


@pytest.mark.parametrize("difference", [None, 0.0, 1e-3, 1e-6, 1e-9, 1e-12])
def test_allen_matches_50_digit_reference(octarm, models, difference):
    rng = np.random.default_rng(7)
    if difference is None:  # random configurations
        configs = random_lengths(octarm, 3, rng)
    else:  # near straight: each section's lengths differ by `difference`
        base = octarm.rest_lengths + 0.02
        signs = rng.choice([-1.0, 1.0], size=(3, octarm.n_actuators))
        configs = base + difference * signs * rng.random((3, octarm.n_actuators))
        if difference == 0:
            configs = np.tile(base, (1, 1))
    for q in configs:
        e_T, e_J = _allen_vs_reference(models["allen"], q)
        assert e_T <= 1e-12, (difference, e_T)
        assert e_J <= 1e-12, (difference, e_J)


@pytest.mark.parametrize("side", [-1e-9, 0.0, 1e-9, 1e-3])
def test_allen_at_series_switch_matches_reference(octarm, models, side):
    """Each section's θ² at the threshold where sin a/a and (1 − cos a)/a² switch from series to
    closed form (and their derivative, taken once per section and chained in): both sides agree
    with the 50-digit reference to 1e-12."""
    from ccik.models.arc import _SERIES_THRESHOLD

    q = octarm.rest_lengths.copy()
    theta = math.sqrt(_SERIES_THRESHOLD * (1 + side))
    for i, sec in enumerate(octarm.sections):  # l = (L, L + a, L − a): u = 2a/(√3 d), v = 0
        a = theta * math.sqrt(3) * sec.radius / 2
        q[3 * i + 1] += a
        q[3 * i + 2] -= a
    e_T, e_J = _allen_vs_reference(models["allen"], q)
    assert e_T <= 1e-12 and e_J <= 1e-12, (side, e_T, e_J)


def test_reference_is_independent_of_conventions_bug(octarm):
    """Sanity of the reference itself: a single 78-psi muscle bends away from that muscle."""
    q = octarm.lengths_from_pressures(np.r_[np.zeros(6), 78 * 6894.757293168361, 0, 0])
    T = ref.to_numpy(ref.tip_pose(q, octarm.geometry))
    # the base and mid sections are straight; the tip section bends towards −x by > 90°
    angle = math.degrees(math.acos(T[2, 2]))
    assert angle > 90
    assert T[0, 3] < 0 and abs(T[1, 3]) < 1e-12


@pytest.mark.slow
def test_godage_error_falls_with_order_and_elongation_is_exact(octarm):
    allen = ccik.make_model(octarm, "allen")
    q = arc_lengths(0.33, 1.2, 0.7, 0.04).tolist() + arc_lengths(0.30, 0.9, 2.5, 0.032).tolist() \
        + arc_lengths(0.29, 1.5, -1.0, 0.024).tolist()
    q = np.array(q)  # shorter than octarm's rest lengths in places: outside its limits on purpose
    p_exact = allen.fk(q, allow_outside_limits=True)[:3, 3]
    errors = []
    for order in range(2, 21):
        model = ccik.make_model(octarm, "godage", order=order)
        errors.append(np.linalg.norm(model.fk(q, allow_outside_limits=True)[:3, 3] - p_exact))
    errors = np.array(errors)
    # even orders add the next term of every series, so the error must fall strictly there
    even = errors[::2]
    assert np.all(np.diff(even) < 0), even
    assert errors[-1] < 1e-9 and errors[0] > 1e-3
    elongation = octarm.rest_lengths + np.repeat([0.05, 0.01, 0.09], 3)
    for order in (1, 2, 5, 8, 20):
        m = ccik.make_model(octarm, "godage", order=order)
        assert np.abs(m.fk(elongation) - allen.fk(elongation)).max() <= 1e-12


def test_godage_is_the_taylor_polynomial_of_the_exact_arc():
    """Along a ray q = t·u, Godage order N equals the degree-N Taylor polynomial in t of the exact
    arc, computed independently with mpmath (high-precision numerical derivatives)."""
    section = ccik.Section(rest_length=0.3, radius=0.04, length_limits=(0.2, 0.4))
    robot = ccik.Robot(sections=[section])
    u = np.array([0.03, -0.01, 0.02])
    t = 1.7
    geometry = robot.geometry

    def element(tt, a, b):
        q = [mp.mpf("0.3") + tt * mp.mpf(float(x)) for x in u]
        return ref.tip_pose(q, geometry)[a, b]

    for order in (2, 3, 6):
        model = ccik.make_model(robot, "godage", order=order)
        T = model.fk(0.3 + t * u)
        for a, b in ((0, 3), (2, 3), (0, 2), (1, 1)):
            coeffs = mp.taylor(lambda tt: element(tt, a, b), 0, order)
            expected = float(sum(c * mp.mpf(t) ** k for k, c in enumerate(coeffs)))
            assert abs(T[a, b] - expected) < 1e-12, (order, a, b, T[a, b], expected)


def test_walker_frazelle_exact_cases(octarm):
    wf = ccik.make_model(octarm, "walker_frazelle")
    allen = ccik.make_model(octarm, "allen")
    rest = octarm.rest_lengths
    cases = [
        rest + np.r_[0.05, 0, 0, 0, 0.04, 0, 0, 0, 0.03],  # r = 0: one longest actuator
        rest + np.r_[0.05, 0.05, 0, 0, 0.04, 0.04, 0.03, 0, 0.03],  # r = 1: two equal longest
        rest + np.repeat([0.02, 0.05, 0.08], 3),  # pure elongation
        rest + np.r_[0.05, 0.05, 0.05, 0.03, 0, 0, 0, 0.02, 0.02],
    ]
    for q in cases:
        assert np.abs(wf.fk(q) - allen.fk(q)).max() <= 1e-12


def test_walker_frazelle_direction_error_sweep():
    robot = ccik.Robot(sections=[ccik.Section(rest_length=0.3, radius=0.04, length_limits=(0.2, 0.45))])
    for span, bound in ((math.pi / 3, 1.2), ("paper", None)):
        wf = ccik.make_model(robot, "walker_frazelle", span=span)
        worst = 0.0
        for beta in np.linspace(-math.pi, math.pi, 3601):
            q = arc_lengths(0.32, 0.8, beta, 0.04)
            p = wf.fk(q)[:3, 3]
            err = abs(math.remainder(math.atan2(p[1], p[0]) - beta, 2 * math.pi))
            worst = max(worst, math.degrees(err))
        if bound is not None:
            assert 1.0 < worst <= bound, worst  # about 1.1° (conventions.md)
        else:
            assert worst > 1.2, worst  # the printed formula is worse


def test_walker_frazelle_ties_are_consistent(octarm):
    """Ties in the ordering: either branch gives the same pose (continuity across the switch)."""
    wf = ccik.make_model(octarm, "walker_frazelle")
    rest = octarm.rest_lengths
    for tie in ([0.04, 0.04, 0.01], [0.01, 0.04, 0.04], [0.04, 0.01, 0.04]):
        q = rest + np.tile(tie, 3)
        eps = 1e-9
        for k in range(3):
            q_eps = q.copy()
            q_eps[k] += eps
            assert np.abs(wf.fk(q_eps) - wf.fk(q)).max() < 1e-6


@pytest.mark.parametrize("name", MODELS)
def test_batch_backbone_and_jacobian_consistency(octarm, models, name):
    model = models[name]
    rng = np.random.default_rng(3)
    Q = random_lengths(octarm, 50, rng, margin=1e-3)
    batch = model.fk_batch(Q)
    for q, T in zip(Q, batch):
        assert np.array_equal(model.fk(q), T)
    for q in Q[:5]:
        T = model.fk(q)
        assert np.abs(model.backbone(q, 7)[-1] - T[:3, 3]).max() <= 1e-15
        J = model.jacobian(q)
        h = 1e-6
        for j in range(octarm.n_actuators):
            dq = np.zeros_like(q)
            dq[j] = h
            Tp, Tm = model.fk(q + dq), model.fk(q - dq)
            dp = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
            W = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ T[:3, :3].T
            w = 0.5 * np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]])
            assert np.allclose(J[:3, j], dp, rtol=1e-6, atol=1e-7), (j, J[:3, j], dp)
            assert np.allclose(J[3:, j], w, rtol=1e-6, atol=1e-6), (j, J[3:, j], w)


def test_backbone_shape_and_base(octarm, models):
    bb = models["allen"].backbone(octarm.rest_lengths, points_per_section=10)
    assert bb.shape == (31, 3)
    assert np.array_equal(bb[0], np.zeros(3))
    L = [s.rest_length for s in octarm.sections]
    expected_z = np.concatenate([[0.0]] + [sum(L[:i]) + L[i] * np.arange(1, 11) / 10 for i in range(3)])
    assert np.abs(bb[:, 2] - expected_z).max() <= 1e-15
    assert np.abs(bb[:, :2]).max() == 0.0
    with pytest.raises(ValueError, match="points_per_section"):
        models["allen"].backbone(octarm.rest_lengths, points_per_section=0)


@pytest.mark.parametrize("name", ["jones", "walker_frazelle"])
def test_singular_models_raise_at_straight(octarm, models, name):
    model = models[name]
    q = octarm.rest_lengths.copy()
    q[3:] += np.r_[0.01, 0.0, 0.02, 0.03, 0.0, 0.0]  # section 0 straight, the others bent
    T = model.fk(q)  # the straight limit is returned
    assert np.abs(T - models["allen"].fk(q)).max() <= 1e-12
    with pytest.raises(ccik.SingularConfigurationError) as info:
        model.jacobian(q)
    msg = str(info.value)
    assert name in msg and "section 0" in msg and "allen" in msg
    assert info.value.section == 0


@pytest.mark.parametrize("name", ["allen", "godage"])
def test_smooth_models_are_finite_at_straight(octarm, models, name):
    J = models[name].jacobian(octarm.rest_lengths)
    assert np.isfinite(J).all()


def test_geometry_is_a_parameter_not_a_constant(octarm):
    m1 = ccik.make_model(octarm, "allen")
    sections = [ccik.Section(rest_length=s.rest_length, radius=1.05 * s.radius, actuator=s.actuator,
                             length_limits=s.length_limits[0]) for s in octarm.sections]
    other = ccik.Robot(sections=sections)
    m2 = ccik.make_model(other, "allen")
    # same symbolic kind and the same compiled library: only the geometry vector differs
    # (its cost, ~0.01 ms, is measured by `ccik bench fk`, not here)
    assert m2.symbolic is m1.symbolic and m2._kernels is m1._kernels
    q = octarm.rest_lengths + np.r_[0.03, 0, 0, 0, 0, 0, 0, 0, 0]
    assert not np.allclose(m1.fk(q), m2.fk(q))
    # derivatives with respect to the geometry are available symbolically
    import casadi as ca

    g = ca.SX.sym("g", len(m1.geometry))
    qs = ca.SX.sym("q", 9)
    dT = ca.Function("d", [qs, g], [ca.jacobian(m1.parametric_function(qs, g)[0, 3], g)])
    assert np.isfinite(np.array(dT(q, m1.geometry))).all()


def test_function_is_composable(octarm, models):
    import casadi as ca

    f = models["allen"].function
    q = octarm.rest_lengths + 0.01 * np.arange(9) / 9
    assert np.allclose(np.array(f(q)), models["allen"].fk(q), atol=1e-15)
    x = ca.MX.sym("x", 9)
    assert ca.Function("g", [x], [ca.jacobian(f(x)[2, 3], x)])(q).shape == (1, 9)


def test_tdcr_models(tdcr2):
    """Jones with spacer disks differs from the mean-arc models by the n-disk correction."""
    jones = ccik.make_model(tdcr2, "jones")
    jones_mean = ccik.make_model(tdcr2, "jones", arc_length="mean")
    allen = ccik.make_model(tdcr2, "allen")
    q = np.r_[arc_lengths(0.04, 1.0, 0.3, 0.005), arc_lengths(0.04, 0.6, 2.0, 0.005, offset=math.pi / 3)]
    assert np.abs(jones_mean.fk(q) - allen.fk(q)).max() <= 1e-12
    n, d = 10, 0.005
    l = q[:3]
    g = (l**2).sum() - l[0] * l[1] - l[1] * l[2] - l[0] * l[2]
    s_disks = n * d * l.sum() / math.sqrt(g) * math.asin(math.sqrt(g) / (3 * n * d))
    assert s_disks > l.mean()  # chord-to-arc correction lengthens the arc
    single = ccik.Robot(sections=[tdcr2.sections[0]])
    p = ccik.make_model(single, "jones").fk(q[:3])[:3, 3]
    kappa = 2 * math.sqrt(g) / (d * l.sum())
    theta = s_disks * kappa
    assert abs(np.linalg.norm(p[:2]) - (1 - math.cos(theta)) / kappa) < 1e-14


def _fd_tip(model, q, j, h):
    """Forward and backward differences of the full tip twist (position rows, and ω from R)."""
    def twist(qa, qb):
        Ta, Tb = model.fk(qa, allow_outside_limits=True), model.fk(qb, allow_outside_limits=True)
        D = Tb[:3, :3] @ Ta[:3, :3].T
        W = (D - D.T) / 2  # ≈ [ω]x·h to O(h²)
        return np.concatenate([Tb[:3, 3] - Ta[:3, 3], [W[2, 1], W[0, 2], W[1, 0]]]) / h
    e = np.zeros(q.size)
    e[j] = h
    return twist(q, q + e), twist(q - e, q)


@pytest.mark.parametrize("section", [(0.35, 0.30, 0.30), (0.35, 0.35, 0.30), (0.35, 0.32, 0.32),
                                     (0.30, 0.30, 0.36), (0.31, 0.36, 0.31)])
@pytest.mark.parametrize("span", [math.pi / 3, "paper"])
def test_walker_frazelle_jacobian_is_one_sided_at_ties(octarm, section, span):
    """At a tie of the two shortest or two longest lengths the Jacobian column of every actuator
    equals its forward or its backward finite difference (one branch), not a mixture."""
    m = ccik.make_model(octarm, "walker_frazelle", span=span)
    q = np.array([*section, 0.33, 0.31, 0.29, 0.30, 0.31, 0.27])  # ties below rest: outside the limits on purpose
    J = m.jacobian(q, allow_outside_limits=True)
    h = 1e-7
    for j in range(9):
        fwd, bwd = _fd_tip(m, q, j, h)
        err = min(np.max(np.abs(J[:, j] - fwd)), np.max(np.abs(J[:, j] - bwd)))
        assert err < 1e-4, (j, J[:, j], fwd, bwd)
    # the tied section's columns differ between the two sides, so the test distinguishes them
    assert max(np.max(np.abs(np.subtract(*_fd_tip(m, q, j, h)))) for j in range(3)) > 0.1


def test_godage_warns_at_construction_when_the_limits_allow_bends_its_series_cannot_represent():
    """The tester's robot: L0 = 0.1, d = 0.02, limits (0.05, 0.2); bent to its limits, order 9 gives
    a matrix far from a rotation. make_model warns (naming an order that is enough), and that order
    really is accurate there: compared with the exact arc (Allen)."""
    import warnings

    sec = ccik.Section(rest_length=0.1, radius=0.02, length_limits=(0.05, 0.2))
    robot = ccik.Robot(sections=[sec, sec], name="wide")
    with pytest.warns(RuntimeWarning, match=r"order=(\d+)") as rec:
        m = ccik.make_model(robot, "godage")
    needed = int(re.search(r"order=(\d+)", str(rec[0].message)).group(1))
    assert len(rec) == 1 and rec[0].filename == __file__  # points at the caller, once
    q = np.array([0.2, 0.05, 0.05, 0.2, 0.05, 0.05])
    R = m.fk(q)[:3, :3]
    assert np.max(np.abs(R.T @ R - np.eye(3))) > 1.0  # the nonsense the warning is about
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        better = ccik.make_model(robot, "godage", order=needed)  # no warning at the named order
    one = ccik.Robot(sections=[sec], name="one")
    Rn = ccik.make_model(one, "godage", order=needed).fk(q[:3])[:3, :3]
    Ra = ccik.make_model(one, "allen").fk(q[:3])[:3, :3]
    assert np.max(np.abs(Rn - Ra)) <= 1e-2  # a section at its largest bend: within the documented bound
    assert np.max(np.abs(better.fk(q)[:3, :3].T @ better.fk(q)[:3, :3] - np.eye(3))) < 0.1
    # the bundled robots stay quiet at the default order
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for name in ("octarm", "tdcr2"):
            ccik.make_model(ccik.load_robot(name), "godage")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ccik.make_model(robot, "godage", order=9)  # an order chosen explicitly is deliberate: quiet
