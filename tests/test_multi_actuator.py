"""Sections with m ≥ 3 actuators, with and without tendons routed from the base: FK against an
independent exact constant-curvature arc, Jacobians against finite differences, the rows, and
the errors for bad input."""

import math
import textwrap

import numpy as np
import pytest

import ccik
from ccik.errors import RobotFileError
from ccik.model import make_model
from ccik.robot import Robot, Section
from ccik.robot_file import load_robot

CC_MODELS = ("jones", "godage", "allen")
# the test robots' limits are wide (extensible sections), so godage warns of bends beyond
# THETA_MAX that these tests never reach
pytestmark = pytest.mark.filterwarnings("ignore:godage order:RuntimeWarning")
THETA_MAX = 1.2  # [rad] per section in the random configurations


# --- the independent reference: (s, θ, β) per section → tip pose, and the actuator lengths ----
def arc_pose(s, theta, beta):
    """Exact arc (docs/conventions.md): rotation θ about (−sin β, cos β, 0), tip
    (s/θ)[(1 − cos θ)(cos β, sin β, 0) + sin θ ẑ]."""
    axis = np.array([-math.sin(beta), math.cos(beta), 0.0])
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R = np.eye(3) + math.sin(theta) * K + (1 - math.cos(theta)) * K @ K
    if theta == 0.0:
        p = np.array([0.0, 0.0, s])
    else:
        p = (s / theta) * np.array([(1 - math.cos(theta)) * math.cos(beta),
                                    (1 - math.cos(theta)) * math.sin(beta), math.sin(theta)])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def chain_pose(arcs):
    T = np.eye(4)
    for s, theta, beta in arcs:
        T = T @ arc_pose(s, theta, beta)
    return T


def tendon_lengths(spec, arcs):
    """Each tendon's length: its path s_j − d·θ_j·cos(ψ − β_j) summed over its own section, or
    over sections 1..i when it is routed from the base. spec: per section (offset, angles, radii,
    routed)."""
    out = []
    for i, (offset, angles, radii, routed) in enumerate(spec):
        for psi_rel, d in zip(angles, radii):
            psi = offset + psi_rel
            through = range(i + 1) if routed else [i]
            out.append(sum(arcs[j][0] - d * arcs[j][1] * math.cos(psi - arcs[j][2]) for j in through))
    return np.array(out)


def build(spec, L0=0.05, extensible=True):
    """A Robot from spec, with limits wide enough for every arc with θ ≤ THETA_MAX."""
    sections = []
    for i, (offset, angles, radii, routed) in enumerate(spec):
        reach = (i + 1) if routed else 1
        margin = reach * (0.3 * L0 + THETA_MAX * max(radii) * 1.01)
        rest = reach * L0
        sections.append(Section(rest_length=L0, radius=list(radii), offset=offset, extensible=extensible,
                                relative_angles=list(angles), length_limits=(rest - margin, rest + margin),
                                tendon_routing="base" if routed else "local", name=f"s{i}"))
    return Robot(sections, name="multi")


FOUR = [0.0, math.pi / 2, math.pi, 3 * math.pi / 2]
SIX = [0.1, 1.0, 2.2, 3.0, 4.1, 5.3]  # uneven, per-actuator radii below
SPECS = {
    "four_unrouted": [(0.0, FOUR, [0.005] * 4, False), (math.pi / 4, FOUR, [0.005] * 4, False)],
    "four_routed": [(0.0, FOUR, [0.005] * 4, False), (math.pi / 4, FOUR, [0.005] * 4, True)],
    "six_unrouted": [(0.3, SIX, [0.004, 0.005, 0.006, 0.0045, 0.0055, 0.005], False),
                     (-0.2, SIX, [0.006, 0.005, 0.004, 0.005, 0.0045, 0.0052], False)],
    "six_routed": [(0.3, SIX, [0.004, 0.005, 0.006, 0.0045, 0.0055, 0.005], False),
                   (-0.2, SIX, [0.006, 0.005, 0.004, 0.005, 0.0045, 0.0052], True),
                   (1.0, SIX, [0.005] * 6, True)],
}


def random_arcs(rng, n_sections, L0=0.05):
    return [(L0 * rng.uniform(0.8, 1.2), rng.uniform(0.0, THETA_MAX), rng.uniform(-math.pi, math.pi))
            for _ in range(n_sections)]


@pytest.mark.slow
@pytest.mark.parametrize("name", SPECS)
@pytest.mark.parametrize("model_name", CC_MODELS)
def test_fk_equals_exact_arc_on_random_consistent_configurations(name, model_name):
    spec = SPECS[name]
    robot = build(spec)
    # Godage's default series (order 9) is off the arc by ~1e-7 m at 1.2 rad: its own truncation,
    # not the actuator map's; order 24 is exact to rounding on these bends.
    model = make_model(robot, model_name, **({"order": 24} if model_name == "godage" else {}))
    rng = np.random.default_rng(7)
    arcs = [random_arcs(rng, len(spec)) for _ in range(1000)]
    Q = np.array([tendon_lengths(spec, a) for a in arcs])
    T = model.fk_batch(Q)  # checked: the lengths meet the consistency rows
    ref = np.array([chain_pose(a) for a in arcs])
    assert np.abs(T[:, :3, 3] - ref[:, :3, 3]).max() <= 1e-12
    assert np.abs(T[:, :3, :3] - ref[:, :3, :3]).max() <= 1e-12


@pytest.mark.parametrize("name", ["four_routed", "six_routed"])
def test_fk_of_one_configuration_equals_exact_arc(name):
    spec = SPECS[name]
    model = make_model(build(spec), "allen")
    arcs = random_arcs(np.random.default_rng(3), len(spec))
    T = model.fk(tendon_lengths(spec, arcs))
    assert np.abs(T - chain_pose(arcs)).max() <= 1e-12


@pytest.mark.parametrize("name", ["four_routed", "six_routed"])
@pytest.mark.parametrize("model_name", CC_MODELS)
def test_jacobian_matches_central_differences(name, model_name):
    spec = SPECS[name]
    model = make_model(build(spec), model_name)
    rng = np.random.default_rng(11)
    for _ in range(3):
        q = tendon_lengths(spec, random_arcs(rng, len(spec)))
        T, J = model.fk_jacobian(q)
        h = 1e-7
        for c in range(q.size):
            e = np.zeros(q.size)
            e[c] = h
            Tp, Tm = model.fk(q + e, allow_outside_limits=True), model.fk(q - e, allow_outside_limits=True)
            dp = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
            dR = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h)
            W = dR @ T[:3, :3].T
            w = 0.5 * np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]])
            assert np.allclose(J[:3, c], dp, atol=1e-6, rtol=1e-6)
            assert np.allclose(J[3:, c], w, atol=1e-5, rtol=1e-6)


def test_consistency_rows_vanish_on_arcs_and_only_there():
    spec = SPECS["six_routed"]
    robot = build(spec)
    A, b = robot.sum_constraints()
    assert A.shape == (3 * 3, robot.n_actuators) and np.all(b == 0)
    rng = np.random.default_rng(5)
    for _ in range(20):
        q = tendon_lengths(spec, random_arcs(rng, len(spec)))
        assert np.abs(A @ q - b).max() <= 1e-15
    # the rows span every direction off the arcs: 3·ns arc parameters + rows = n
    X = robot.arc_parameters_map()
    assert np.linalg.matrix_rank(np.vstack([X, A])) == robot.n_actuators


def test_four_evenly_spaced_tendons_have_the_antagonistic_row():
    robot = build([(0.0, FOUR, [0.005] * 4, False)])
    C = robot.consistency_rows()
    assert C.shape == (1, 4)
    row = C[0] / C[0, 0]
    assert np.allclose(row, [1, -1, 1, -1], atol=1e-15)  # l1 + l3 = l2 + l4 = 2s


def test_routed_lengths_are_the_routing_matrix_times_per_section_lengths():
    spec = SPECS["four_routed"]
    robot = build(spec)
    arcs = random_arcs(np.random.default_rng(1), 2)
    unrouted = [(o, a, r, False) for o, a, r, _ in spec]
    assert np.allclose(robot.routing_matrix @ tendon_lengths(unrouted, arcs), tendon_lengths(spec, arcs),
                       atol=1e-16, rtol=0)
    assert np.allclose(robot.rest_lengths, [0.05] * 4 + [0.10] * 4, atol=1e-17)


def test_three_actuators_at_explicit_default_angles_match_the_standard_section():
    plain = Robot([Section(rest_length=0.1, radius=0.01, offset=0.2, length_limits=(0.08, 0.12))])
    explicit = Robot([Section(rest_length=0.1, radius=0.01, offset=0.2, length_limits=(0.08, 0.12),
                              relative_angles=[0.0, 2 * math.pi / 3, 4 * math.pi / 3])])
    assert plain.model_map is None and explicit.model_map is not None
    q = np.array([0.095, 0.102, 0.11])
    for name in CC_MODELS:
        a, b = make_model(plain, name).fk(q), make_model(explicit, name).fk(q)
        assert np.abs(a - b).max() <= 1e-15


def test_standard_robots_keep_their_sum_rows():
    tdcr2 = load_robot("tdcr2")
    A, b = tdcr2.sum_constraints()
    assert tdcr2.standard_layout and tdcr2.model_map is None
    assert np.array_equal(A, [[1, 1, 1, 0, 0, 0], [0, 0, 0, 1, 1, 1]]) and np.array_equal(b, [0.12, 0.12])


def test_fk_refuses_lengths_off_the_consistency_rows():
    spec = SPECS["four_unrouted"]
    model = make_model(build(spec), "allen")
    q = tendon_lengths(spec, random_arcs(np.random.default_rng(2), 2))
    q_off = q.copy()
    q_off[1] += 1e-3  # beyond the tolerance (1e-4 × the rest length)
    with pytest.raises(ValueError, match="consistency rows of section 0"):
        model.fk(q_off)
    with pytest.raises(ValueError, match="consistency rows"):
        model.fk_batch(np.vstack([q, q_off]))
    # allowed: the least-squares projection, i.e. the arc whose lengths are nearest
    X = model.robot.arc_parameters_map()
    x = X @ q_off
    arcs = [(x[3 * i], math.hypot(x[3 * i + 1], x[3 * i + 2]), math.atan2(x[3 * i + 2], x[3 * i + 1]))
            for i in range(2)]
    assert np.abs(model.fk(q_off, allow_outside_limits=True) - chain_pose(arcs)).max() <= 1e-12


def test_fk_takes_lengths_within_the_consistency_tolerance_at_their_projection():
    from ccik.robot import CONSISTENCY_ABS_TOL
    spec = SPECS["four_unrouted"]
    model = make_model(build(spec), "allen")
    robot = model.robot
    q = tendon_lengths(spec, random_arcs(np.random.default_rng(3), 2))
    q_round = np.round(q, 5)  # lengths rounded to 0.01 mm, as an encoder gives them
    C = robot.consistency_rows()
    assert 0 < np.abs(C @ q_round).max() <= 2 * 5e-6 < CONSISTENCY_ABS_TOL  # √m·(0.01 mm / 2) at worst
    X = robot.arc_parameters_map()
    x = X @ q_round
    arcs = [(x[3 * i], math.hypot(x[3 * i + 1], x[3 * i + 2]), math.atan2(x[3 * i + 2], x[3 * i + 1]))
            for i in range(2)]
    np.testing.assert_allclose(model.fk(q_round), chain_pose(arcs), rtol=0, atol=1e-12)
    np.testing.assert_allclose(model.fk_batch(q_round[None])[0], chain_pose(arcs), rtol=0, atol=1e-12)
    robot.check_lengths(q_round)
    # just beyond the tolerance along the first row: refused
    tol = CONSISTENCY_ABS_TOL  # the floor: this robot's tendons are 50 mm long
    q_far = q + 1.01 * tol * C[0]
    with pytest.raises(ValueError, match="consistency rows of section 0"):
        model.fk(q_far)


def test_tdcr4_bundled_robot():
    robot = load_robot("tdcr4")
    assert robot.actuators_per_section == (4, 4) and robot.n_actuators == 8
    assert np.allclose(robot.rest_lengths, [0.06] * 4 + [0.12] * 4, rtol=0, atol=1e-17)
    assert all(s.tendon_routing == "base" for s in robot.sections)
    A, b = robot.sum_constraints()
    assert A.shape == (4, 8)  # two arc lengths, two consistency rows
    assert np.abs(A @ robot.rest_lengths - b).max() <= 1e-15
    spec = [(0.0, FOUR, [0.005] * 4, True), (math.pi / 4, FOUR, [0.005] * 4, True)]
    arcs = [(0.06, 0.8, 0.3), (0.06, 0.5, -2.0)]
    q = tendon_lengths(spec, arcs)
    assert np.abs(make_model(robot, "allen").fk(q) - chain_pose(arcs)).max() <= 1e-12


def test_walker_frazelle_refuses_four_actuators():
    with pytest.raises(ValueError, match="walker_frazelle.*4 actuators"):
        make_model(load_robot("tdcr4"), "walker_frazelle")


def test_cosserat_refuses_four_actuators():
    with pytest.raises(ValueError, match="m ≠ 3"):
        make_model(load_robot("tdcr4"), "cosserat", bending_stiffness=0.01)


# --- robot files -------------------------------------------------------------------------
BASE = """
length_unit = "mm"
angle_unit = "deg"
[[section]]
rest_length = 50
"""


def load_text(tmp_path, text):
    path = tmp_path / "robot.toml"
    path.write_text(textwrap.dedent(text))
    return load_robot(path)


def test_file_with_angles_radii_and_routing(tmp_path):
    robot = load_text(tmp_path, """
        length_unit = "mm"
        angle_unit = "deg"
        tendon_routing = "base"
        [[section]]
        rest_length = 50
        radius = [4, 5, 6, 5]
        actuator_angles = [0, 80, 180, 270]
        length_limits = [40, 60]
        [[section]]
        rest_length = 50
        radius = 5
        n_actuators = 5
        length_limits = [85, 115]
        """)
    s0, s1 = robot.sections
    assert np.allclose(s0.radii, [0.004, 0.005, 0.006, 0.005]) and np.allclose(np.degrees(s0.actuator_angles), [0, 80, 180, 270])
    assert s1.m == 5 and np.allclose(np.diff(s1.actuator_angles), 2 * math.pi / 5)
    assert robot.n_actuators == 9 and np.allclose(robot.rest_lengths[4:], 0.1)


@pytest.mark.parametrize("extra, field", [
    ("radius = 5\nactuator_angles = [0, 90, 180, 270]\nn_actuators = 5\nlength_limits = [40, 60]",
     "section[0].n_actuators"),
    ("radius = [5, 5, 5]\nactuator_angles = [0, 90, 180, 270]\nlength_limits = [40, 60]",
     "section[0].actuator_angles"),
    ("radius = 5\nn_actuators = 4\nlength_limits = [[40, 60], [40, 60], [40, 60]]", "section[0].length_limits"),
    ("radius = 5\nn_actuators = 2\nlength_limits = [40, 60]", "section[0].n_actuators"),
    ("radius = 5\nactuator_angles = [0, 180, 360, 540]\nlength_limits = [40, 60]", "section[0].actuator_angles"),
    ("radius = 5\nn_actuators = 4\ntendon_routing = \"top\"\nlength_limits = [40, 60]", "section[0].tendon_routing"),
])
def test_file_errors_name_the_field(tmp_path, extra, field):
    with pytest.raises(RobotFileError) as err:
        load_text(tmp_path, BASE + extra + "\n")
    assert err.value.field == field, str(err.value)


def test_file_refuses_per_muscle_tables_of_the_wrong_count(tmp_path):
    table = '[[section.actuators]]\nmodel = "affine"\ngain = 0.1\npressure_limits = [0, 50]\n'
    with pytest.raises(RobotFileError, match="exactly 4") as err:
        load_text(tmp_path, 'pressure_unit = "kPa"\n' + BASE + "radius = 5\nn_actuators = 4\n" + table * 3)
    assert err.value.field == "section[0].actuators"


def test_routed_limits_must_hold_the_routed_rest_length(tmp_path):
    with pytest.raises(RobotFileError, match="rest lengths") as err:
        load_text(tmp_path, BASE + """radius = 5
            n_actuators = 4
            length_limits = [40, 60]
            [[section]]
            rest_length = 50
            radius = 5
            n_actuators = 4
            tendon_routing = "base"
            length_limits = [40, 60]
            """.replace("            ", ""))
    assert err.value.field == "section[1].length_limits"


def test_sections_with_other_radii_are_not_equal():
    a = Section(rest_length=0.05, radius=[0.004, 0.006, 0.005, 0.005], n_actuators=4, length_limits=(0.04, 0.06))
    b = Section(rest_length=0.05, radius=[0.005, 0.005, 0.004, 0.006], n_actuators=4, length_limits=(0.04, 0.06))
    assert a.radius == b.radius and a != b
    assert a == Section(rest_length=0.05, radius=[0.004, 0.006, 0.005, 0.005], n_actuators=4,
                        length_limits=(0.04, 0.06))


@pytest.mark.parametrize("angles, what", [
    ("[0, 90, 90, 270]", "entry 2 duplicates entry 1"),
    ("[0, 90, 360, 270]", "entry 2 duplicates entry 0"),
    ("[0, 1e-9, 180, 180.000000001]", "duplicates"),
    ("[0, 0.1, 180, 180.1]", "ill-conditioned"),
    ("[0, 180, 0.05, 180.05]", "ill-conditioned"),
])
def test_duplicate_and_near_collinear_angles_are_refused(tmp_path, angles, what):
    path = tmp_path / "r.toml"
    path.write_text(f'name = "b"\nlength_unit = "mm"\nangle_unit = "deg"\n[[section]]\nrest_length = 100\n'
                    f'length_limits = [80, 120]\nradius = 5\nactuator_angles = {angles}\n')
    with pytest.raises(RobotFileError, match=rf"section\[0\].*actuator_angles.*{what}"):
        load_robot(path)


def test_layout_condition_bound_against_closed_form():
    # M = [1, cos ψ, sin ψ] for ψ = 0, δ, π, π + δ: its condition number from the closed-form
    # Gram matrix MᵀM (sums of cos², sin·cos, sin² over the four angles).
    from ccik.robot import MAX_LAYOUT_CONDITION
    for deg, ok in ((10.0, True), (0.1, False)):
        d = math.radians(deg)
        psi = np.array([0, d, math.pi, math.pi + d])
        G = np.array([[4, 0, 0], [0, 2 + 2 * math.cos(d) ** 2, 2 * math.sin(d) * math.cos(d)],
                      [0, 2 * math.sin(d) * math.cos(d), 2 * math.sin(d) ** 2]])
        ev = np.linalg.eigvalsh(G)
        cond = math.sqrt(ev[-1] / ev[0])
        assert (cond <= MAX_LAYOUT_CONDITION) == ok
        if ok:
            Section(rest_length=0.1, radius=0.005, relative_angles=tuple(psi), length_limits=(0.08, 0.12))
        else:
            with pytest.raises(ValueError, match="ill-conditioned"):
                Section(rest_length=0.1, radius=0.005, relative_angles=tuple(psi), length_limits=(0.08, 0.12))


def test_compare_refuses_sections_of_other_than_three_actuators_up_front():
    import subprocess
    import sys
    from ccik.compare import resolve_inputs
    with pytest.raises(ValueError, match=r"robot: .*three-actuator.*'tdcr4' has 4 actuators in section 0"):
        resolve_inputs("tdcr4", None)
    run = subprocess.run([sys.executable, "-m", "ccik", "compare", "--robot", "tdcr4", "--quick"],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode != 0 and run.stderr.count("error") == 1 and "three-actuator" in run.stderr


MCK4 = """
name = "mck4"
length_unit = "mm"
pressure_unit = "bar"
angle_unit = "deg"
[[section]]
rest_length = 200
radius = 20
n_actuators = 4
[[section.actuators]]
gain = -12
pressure_limits = [0, 4]
[[section.actuators]]
gain = -13
pressure_limits = [0, 4]
[[section.actuators]]
gain = -11
pressure_limits = [0, 4]
[[section.actuators]]
gain = -12.5
pressure_limits = [0, 4]
"""


def test_fk_cli_row_errors_in_the_files_unit_with_one_hint(tmp_path):
    import subprocess
    import sys

    def fk(*args):
        return subprocess.run([sys.executable, "-m", "ccik", "fk", *args], capture_output=True, text=True, timeout=120)
    r = fk("--robot", "tdcr4", "--lengths", "60", "60", "60", "61", "120", "120", "120", "120")
    assert r.returncode != 0
    # closed form: s = mean of the four lengths = 60.25 mm for evenly spaced, equal radii
    assert "arc length 60.25 mm" in r.stderr and "off by +0.25 mm" in r.stderr
    assert "allow_outside_limits=True" not in r.stderr and r.stderr.count("--allow-outside-limits") == 1
    path = tmp_path / "mck4.toml"
    path.write_text(MCK4)
    r = fk("--robot", str(path), "--pressures", "1", "1", "1", "1")
    assert r.returncode != 0 and "--pressures" in r.stderr and "consistency rows of section 0" in r.stderr
    # C = ±½(−1, 1, −1, 1) for four evenly spaced tendons: C·l = ±½(−g1 + g2 − g3 + g4)·(1 bar)
    # = ±½(12 − 13 + 11 − 12.5) mm = ±1.25 mm
    assert "row 0 off by -1.25 mm" in r.stderr or "row 0 off by +1.25 mm" in r.stderr, r.stderr
    assert "1000×" not in r.stderr and "looks like" not in r.stderr
    assert "allow_outside_limits=True" not in r.stderr


def test_inextensible_arc_length_within_the_section_tolerance_is_accepted():
    from ccik.robot import CONSISTENCY_ABS_TOL
    robot = load_robot("tdcr4")  # inextensible sections of four evenly spaced tendons: s = mean of l
    model = make_model(robot, "allen")
    q = robot.lengths_from_arcs([(0.06, 0.3, 0.4), (0.06, 0.5, -1.0)])
    near = q + 0.5 * CONSISTENCY_ABS_TOL * np.r_[np.ones(4), np.zeros(4)]  # s off L0 by 10 µm
    model.fk(near)
    model.fk_batch(near[None])
    far = q + 1.5 * CONSISTENCY_ABS_TOL * np.r_[np.ones(4), np.zeros(4)]
    with pytest.raises(ValueError, match="section 0 the arc length"):
        model.fk(far)
    with pytest.raises(ValueError, match="arc length"):
        model.fk_batch(far[None])
