"""`ccik compare`'s account of where it and the seed differ, and the parts it rests on: Godage's
default order from the workspace criterion, Godage's explicit shape-matrix form, the printed
variants of Walker–Frazelle and Jones, the cost study and the CLI flags.

References are independent of the code under test: the 50-digit arc of ccik.truth.exact_arc, mpmath
Taylor coefficients, the leading-order expansion of the n-disk arc length, hand-built timings.
"""

import json
import math

import mpmath as mp
import numpy as np
import pytest

import ccik
from ccik.truth import exact_arc
from ccik.cli import main
from ccik.compare import configuration_lengths, load_configurations, run_comparison
from ccik.compare.cost import CostStudy, ModelCost, random_configurations
from ccik.compare.differences import differences
from ccik.compare.orders import workspace_corners
from ccik.compare.report import markdown_report, text_report
from ccik.compare.stability import digits_lost
from ccik.compare.sensitivity import scaled_robot
from ccik.compare.variants import with_disks
from ccik.models.godage import DEFAULT_ORDER, WORKSPACE_TOLERANCE

ORDERS = (2, 3, 4, 5, 6, 8, DEFAULT_ORDER)


def _exact_tips(robot, Q):
    return np.array([exact_arc.to_numpy(exact_arc.tip_pose(q, robot.geometry))[:3, 3] for q in Q])


@pytest.fixture(scope="module")
def run(octarm):
    return run_comparison(octarm, quick=True, orders=ORDERS, cost_rounds=5)


@pytest.fixture(scope="module")
def run_wider(octarm):
    """The same comparison on the octarm with 10 % larger actuator radii: every bend is smaller."""
    return run_comparison(scaled_robot(octarm, "radius", 1.1), quick=True, orders=ORDERS, cost_rounds=5)


def test_godage_default_order_meets_the_workspace_criterion_and_one_below_does_not(octarm):
    corners = workspace_corners(octarm)
    bounds = octarm.feasible_length_bounds
    assert corners.shape == (216, 9)
    for q in corners:  # one or two actuators per section at the top, the rest at the bottom
        for i in range(3):
            top = np.isclose(q[3 * i : 3 * i + 3], bounds[3 * i : 3 * i + 3, 1])
            bottom = np.isclose(q[3 * i : 3 * i + 3], bounds[3 * i : 3 * i + 3, 0])
            assert np.all(top | bottom) and top.sum() in (1, 2)
    exact = _exact_tips(octarm, corners)
    error = {}
    for order in (DEFAULT_ORDER - 1, DEFAULT_ORDER):
        tips = ccik.make_model(octarm, "godage", order=order).fk_batch(corners)[:, :3, 3]
        error[order] = np.linalg.norm(tips - exact, axis=1).max()
    assert error[DEFAULT_ORDER] <= WORKSPACE_TOLERANCE < error[DEFAULT_ORDER - 1], error
    assert ccik.make_model(octarm, "godage").options["order"] == DEFAULT_ORDER


def test_workspace_corners_of_an_inextensible_arm_keep_the_length_sum():
    s = ccik.Section(rest_length=0.04, radius=0.005, extensible=False, length_limits=(0.035, 0.045))
    robot = ccik.Robot(sections=[s, s])
    corners = workspace_corners(robot)
    assert corners.shape == (36, 6)
    np.testing.assert_allclose(corners.reshape(-1, 3).sum(axis=1), 0.12, atol=1e-15)
    assert corners.min() >= 0.035 - 1e-15 and corners.max() <= 0.045 + 1e-15
    assert np.isclose(corners, 0.035).any() or np.isclose(corners, 0.045).any()  # as far as the limits allow


@pytest.mark.parametrize("order", [1, 3, 6])
@pytest.mark.slow
def test_godage_shape_matrix_form_is_the_same_taylor_polynomial(order):
    """Godage's explicit form against the degree-N Taylor polynomial of the exact arc along a ray
    (mpmath), and against the Horner form in value and Jacobian on random configurations."""
    section = ccik.Section(rest_length=0.3, radius=0.04, length_limits=(0.2, 0.4))
    robot = ccik.Robot(sections=[section])
    explicit = ccik.make_model(robot, "godage", order=order, form="shape_matrix")
    u, t = np.array([0.03, -0.01, 0.02]), 1.7
    T = explicit.fk(0.3 + t * u)
    for a, b in ((0, 3), (2, 3), (0, 2), (1, 1)):
        def element(tt):
            return exact_arc.tip_pose([mp.mpf("0.3") + tt * mp.mpf(float(x)) for x in u], robot.geometry)[a, b]
        coeffs = mp.taylor(element, 0, order)
        assert abs(T[a, b] - float(sum(c * mp.mpf(t) ** k for k, c in enumerate(coeffs)))) < 1e-12
    arm = ccik.Robot(sections=[section, section])
    horner = ccik.make_model(arm, "godage", order=order)
    explicit = ccik.make_model(arm, "godage", order=order, form="shape_matrix")
    for q in random_configurations(arm, 20, seed=3):
        (T1, J1), (T2, J2) = horner.fk_jacobian(q), explicit.fk_jacobian(q)
        assert np.abs(T1 - T2).max() < 1e-12 and np.abs(J1 - J2).max() < 1e-11 * max(1, np.abs(J1).max())
    assert explicit.symbolic.fk.n_instructions() > horner.symbolic.fk.n_instructions()
    with pytest.raises(ValueError, match="option form"):
        ccik.make_model(arm, "godage", form="matrix")


def test_jones_printed_arc_lengths_bracket_the_mean_and_shrink_as_one_over_n_squared(octarm):
    """s_sin < s_mean < s_arcsin, and each differs from s_mean by ≈ s·g/(54·n²·d²) (the first
    term of sin/arcsin), so the tip offset from Allen falls by (10/3)² from 3 to 10 disks."""
    paper = load_configurations()
    q = configuration_lengths(octarm, paper)[10]  # CFG 11: three bent sections
    allen_tip = ccik.make_model(octarm, "allen").fk(q)[:3, 3]
    offsets = {}
    for n in (3, 10):
        disked = with_disks(octarm, n)
        for form in ("sin", "arcsin"):
            offsets[form, n] = np.linalg.norm(ccik.make_model(disked, "jones", arc_length=form).fk(q)[:3, 3] - allen_tip)
    for form in ("sin", "arcsin"):
        assert offsets[form, 3] / offsets[form, 10] == pytest.approx((10 / 3) ** 2, rel=0.15)
    # the leading term for one section: s·g/(54 n² d²)
    single = ccik.Robot(sections=[ccik.Section(rest_length=0.3, radius=0.04, length_limits=(0.2, 0.4), n_disks=5)])
    l = np.array([0.30, 0.33, 0.36])
    g = ((l[0] - l[1]) ** 2 + (l[1] - l[2]) ** 2 + (l[2] - l[0]) ** 2) / 2
    expected = l.mean() * g / (54 * 25 * 0.04 ** 2)
    mean = ccik.make_model(single, "jones", arc_length="mean").fk(l)
    for form, sign in (("sin", -1), ("arcsin", 1)):
        T = ccik.make_model(single, "jones", arc_length=form).fk(l)
        # same curvature and plane, different arc length: the tip moves along the arc by Δs
        ds = np.linalg.norm(T[:3, 3] - mean[:3, 3]) * sign
        assert ds == pytest.approx(sign * expected, rel=0.05)


def test_each_statement_quotes_the_numbers_of_its_run(run, octarm):
    statements = {s.key: s for s in differences(run)}
    assert set(statements) == {"elongation", "godage_order", "wf_vs_godage", "cost", "wf_stability", "total",
                               "span", "jones_arc", "geometry", "stability_forms", "printed_radicand",
                               "wf_complexity", "several_cm", "stability_claim", "jones_vs_allen"}
    acc = run.accuracy
    el = statements["elongation"].numbers
    assert el["configurations"] == ["CFG1", "CFG2", "CFG3", "CFG4"]
    assert el["max_pairwise_m"] == max(acc.pairwise[p][:4].max() for p in acc.pairwise) <= 1e-15
    assert f"{el['max_pairwise_m']:.1e}" in statements["elongation"].text
    assert el["paper_cfg1_spread_cm"] == pytest.approx(0.3)
    # Godage's order: recompute the CFG 5-11 mean distance from the exact arc independently
    paper = load_configurations()
    L = configuration_lengths(octarm, paper)[4:]
    exact = _exact_tips(octarm, L)
    mean = {o: np.linalg.norm(ccik.make_model(octarm, "godage", order=o).fk_batch(L)[:, :3, 3] - exact, axis=1).mean()
            for o in (3, 4)}
    go = statements["godage_order"].numbers
    assert mean[3] >= go["seed_gap_m"] > mean[4]
    assert go["highest_order_reproducing"] == 3 and go["seed_gap_m"] == pytest.approx(0.063)
    assert "N ≤ 3" in statements["godage_order"].text
    # Walker-Frazelle ahead of Godage only at low orders
    wf = statements["wf_vs_godage"].numbers
    assert wf["godage_orders_worse_than_wf"] == [o for o in ORDERS if wf["godage_mean_by_order_m"][o]
                                                 > wf["walker_frazelle_mean_m"]]
    assert max(wf["godage_orders_worse_than_wf"]) < DEFAULT_ORDER
    cost = statements["cost"].numbers
    assert cost["shape_matrix_operations"] > 5 * cost["fk_operations"]["godage"]
    assert f"{cost['shape_matrix_ns']:.0f} ns" in statements["cost"].text
    st = statements["wf_stability"].numbers
    assert st["equal_within_factor_2"] and st["wf_jacobian_at_equal_lengths"].startswith("raised")
    sweep = run.stability
    expected = [w.fk_error / j.fk_error for w, j, d in zip(sweep.points["walker_frazelle"], sweep.points["jones"],
                                                            sweep.distances) if 0 < d <= 1e-9]
    assert st["wf_over_jones_fk_error"] == expected and f"{min(expected):.2f}" in statements["wf_stability"].text
    assert statements["total"].numbers["printed_is_mean_cfg_2_11"]
    sp = statements["span"].numbers
    assert sp["paper_direction_error_max"] > 2 * sp["pi3_direction_error_max"]
    assert sp["paper_tip_error_max"] > 2 * sp["pi3_tip_error_max"]
    assert f"{math.degrees(sp['paper_direction_error_max']):.2f}°" in statements["span"].text
    lo3, hi3 = statements["jones_arc"].numbers["sin_3_disks_m"]
    lo10, hi10 = statements["jones_arc"].numbers["sin_10_disks_m"]
    assert hi3 > hi10 > 0 and lo3 > lo10 > 0
    report = markdown_report(run, {})
    for s in statements.values():
        assert s.text in report


def test_statements_change_when_the_input_changes(run, run_wider):
    """A 10 % larger radius means smaller bends: Godage and Walker-Frazelle move closer to the arc,
    and each statement's numbers follow."""
    a = {s.key: s for s in differences(run)}
    b = {s.key: s for s in differences(run_wider)}
    assert b["godage_order"].numbers["default_mean_m"] < a["godage_order"].numbers["default_mean_m"]
    assert b["godage_order"].text != a["godage_order"].text
    assert b["span"].numbers["paper_tip_error_max"] != a["span"].numbers["paper_tip_error_max"]
    assert b["jones_arc"].numbers["sin_10_disks_m"] != a["jones_arc"].numbers["sin_10_disks_m"]
    assert b["wf_vs_godage"].numbers["walker_frazelle_mean_m"] != a["wf_vs_godage"].numbers["walker_frazelle_mean_m"]
    assert b["geometry"].text != a["geometry"].text
    # the seed's own numbers (the Total row) do not depend on the run
    assert b["total"].numbers == a["total"].numbers


@pytest.mark.slow
def test_statements_follow_the_configurations(octarm, tmp_path):
    """Without straight configurations there is no elongation statement; other configuration
    files get no comparison with the seed's numbers."""
    text = "\n".join(['pressure_unit = "psi"', "[[configuration]]", 'name = "A"',
                      "pressures = [0, 40, 0, 0, 0, 30, 20, 0, 0]"])
    path = tmp_path / "c.toml"
    path.write_text(text + "\n")
    res = run_comparison(octarm, path, quick=True, cost=False, orders=(2, 8), sensitivity=False)
    keys = {s.key for s in differences(res)}
    assert "elongation" not in keys and "total" not in keys and "godage_order" not in keys
    assert {"wf_vs_godage", "span", "jones_arc"} <= keys


def test_stability_shows_the_lost_bend(run):
    st = run.stability
    k = st.distances.index(1e-12)
    bend = st.bend_offset[k]
    assert 0 < bend < 1e-11
    for model in ("jones", "walker_frazelle"):  # the whole bend is gone
        assert st.tip_error_m(model)[k] == pytest.approx(bend, rel=0.5)
    assert st.tip_error_m("allen")[k] < 1e-3 * bend
    big = st.distances.index(1e-1)
    assert st.bend_offset[big] > 1e4 * bend  # proportional to δ in between


def test_cost_ranking_ties_unless_one_wins_most_rounds():
    def cost(ns):
        return ModelCost(float(np.median(ns)), 0, 0, list(ns), 1, 2)

    study = CostStudy(n_configs=1000, rounds=5, models={"a": cost([1, 1, 1, 1, 1]), "b": cost([2, 0.5, 2, 0.5, 2]),
                                                        "c": cost([3, 3, 3, 3, 3])})
    times = {m: np.array(c.fk_ns_rounds) for m, c in study.models.items()}
    study.beats = {x: {y: float(np.mean(times[x] < times[y])) for y in times if y != x} for x in times}
    assert study.ranking() == [["a", "b"], ["c"]]


@pytest.mark.slow
def test_cli_compare_model_order_span_and_variants(capsys, tmp_path):
    assert main(["compare", "--model", "godage,allen", "--order", "4", "--quick", "--orders", "0", "--json",
                 "--jones-disks", "0"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data["models"]) == {"godage", "allen"} and data["models"]["godage"]["order"] == 4
    assert "godage_orders" not in data  # --order is the compared model's order, never --orders
    assert "jones_arc_lengths" not in data
    cost = next(s for s in data["differences"] if s["key"] == "cost")
    assert cost["numbers"]["shape_matrix_operations"] == data["cost"]["models"]["godage (shape matrix)"]["fk_operations"]
    assert "N = 4" in cost["text"] and set(cost["numbers"]["fk_ns"]) == {"godage", "allen", "godage (shape matrix)"}
    out = tmp_path / "cmp"
    assert main(["compare", "--span", "paper", "--quick", "--orders", "0", "--out", str(out)]) == 0
    capsys.readouterr()
    report = (out / "report.md").read_text()
    assert "Walker-Frazelle (span 1 rad)" in report
    # the octarm has no spacer disks: the n-disk arc length would change nothing but the label
    assert main(["compare", "--jones-arc", "sin", "--quick", "--orders", "0"]) == 1
    err = capsys.readouterr().err
    assert "--jones-arc" in err and "no spacer disks" in err
    assert "Walker-Frazelle's printed span" in report and "Jones's printed n-disk arc length" in report
    for bad, message in ((["--model", "bogus"], "models"), (["--span", "5"], "--span"),
                         (["--jones-disks", "x"], "--jones-disks")):
        assert main(["compare", "--quick", "--orders", "0", *bad]) == 1
        assert message in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["compare", "--ord", "4"])  # no abbreviations



# --- independent float64 evaluations of the printed formulas, and an independent 50-digit arc ----

SQRT3 = math.sqrt(3.0)


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _chain_tip(q, geometry, section):
    T = np.eye(4)
    for i in range(len(q) // 3):
        H = section(*q[3 * i:3 * i + 3], geometry[4 * i + 1])
        if H is None:
            return np.full(3, np.nan)
        off = geometry[4 * i + 2]
        T = T @ _rz(off) @ H @ _rz(-off)
    return T[:3, 3]


def allen_eq10_literal(l1, l2, l3, d):
    """Seed eq. 10 in float64, in the printed order: θ = √(u² + v²), ζ = sin θ/θ, γ = (cos θ − 1)/θ²."""
    s = (l1 + l2 + l3) / 3
    u, v = (l2 - l3) / (d * SQRT3), (s - l1) / d
    th = math.sqrt(u * u + v * v)
    if th == 0:
        return None  # 0/0
    z, g = math.sin(th) / th, (math.cos(th) - 1) / th**2
    return np.array([[g * v * v + 1, -g * u * v, z * v, -g * s * v], [-g * u * v, g * u * u + 1, -z * u, g * s * u],
                     [-z * v, z * u, math.cos(th), z * s], [0, 0, 0, 1]])


def jones_literal(l1, l2, l3, d, radicand="squares", half_angle=False):
    """Seed eqs. 1–4 in float64: rotation by sκ about (cos φ, sin φ, 0), lateral offset (1 − cos sκ)/κ
    (or 2 sin²(sκ/2)/κ), radicand as printed ("expanded") or as a sum of squares."""
    if l1 == l2 == l3:
        H = np.eye(4)
        H[2, 3] = l1
        return H
    g = (l1**2 + l2**2 + l3**2 - l1 * l2 - l2 * l3 - l1 * l3 if radicand == "expanded"
         else ((l1 - l2) ** 2 + (l2 - l3) ** 2 + (l3 - l1) ** 2) / 2)
    if g <= 0:
        return None  # √ of a negative number, or κ = 0 in a division: NaN
    k = 2 * math.sqrt(g) / (d * (l1 + l2 + l3))
    phi = math.atan2(SQRT3 * (l2 + l3 - 2 * l1), 3 * (l2 - l3))
    s = (l1 + l2 + l3) / 3
    c, sp, ck, sk = math.cos(phi), math.sin(phi), math.cos(s * k), math.sin(s * k)
    vers = 2 * math.sin(s * k / 2) ** 2 / k if half_angle else (1 - ck) / k
    K = np.array([[0, 0, sp], [0, 0, -c], [-sp, c, 0]])
    H = np.eye(4)
    H[:3, :3] = np.eye(3) + sk * K + (1 - ck) * K @ K
    H[:3, 3] = [sp * vers, -c * vers, sk / k]
    return H


def exact_tip_mp(q, geometry, lateral_offsets=True):
    """The exact constant-curvature arc, chained, at 50 digits (conventions.md), as mp numbers;
    lateral_offsets=False: each section's tip displacement keeps only its axial component."""
    with mp.workdps(50):
        R, p = mp.eye(3), mp.matrix([0, 0, 0])
        for i in range(len(q) // 3):
            l = [mp.mpf(float(x)) for x in q[3 * i:3 * i + 3]]
            d, off = mp.mpf(float(geometry[4 * i + 1])), mp.mpf(float(geometry[4 * i + 2]))
            s = sum(l) / 3
            u, v = (l[1] - l[2]) / (d * mp.sqrt(3)), (s - l[0]) / d
            th = mp.sqrt(u * u + v * v)
            if th == 0:
                Rl, pl = mp.eye(3), mp.matrix([0, 0, s])
            else:
                a = [u / th, v / th]
                K = mp.matrix([[0, 0, a[1]], [0, 0, -a[0]], [-a[1], a[0], 0]])
                Rl = mp.eye(3) + mp.sin(th) * K + (1 - mp.cos(th)) * K * K
                pl = (s / th) * ((1 - mp.cos(th)) * mp.matrix([a[1], -a[0], 0]) + mp.sin(th) * mp.matrix([0, 0, 1]))
            Rz = mp.matrix([[mp.cos(off), -mp.sin(off), 0], [mp.sin(off), mp.cos(off), 0], [0, 0, 1]])
            if not lateral_offsets:
                pl = mp.matrix([0, 0, pl[2]])
            p = p + R * (Rz * pl)
            R = R * (Rz * Rl * Rz.T)
        return p


def tip_error(tip, exact) -> float:
    if not np.isfinite(tip).all():
        return math.nan
    with mp.workdps(50):
        return float(max(abs(mp.mpf(float(tip[k])) - exact[k]) for k in range(3)))


def sweep_q(robot, delta):
    from ccik.compare.stability import sweep_lengths

    return sweep_lengths(robot, delta)


def test_printed_allen_loses_the_offsets_as_printed_jones_and_rewritten_jones_does_not(run, octarm):
    from ccik.compare.forms import ALLEN_PRINTED, JONES_REWRITTEN

    st = run.stability
    for delta in (1e-9, 1e-12):
        k = st.distances.index(delta)
        q = sweep_q(octarm, delta)
        exact = exact_tip_mp(q, octarm.geometry)
        allen = tip_error(_chain_tip(q, octarm.geometry, allen_eq10_literal), exact)
        jones = tip_error(_chain_tip(q, octarm.geometry, jones_literal), exact)
        rewritten = tip_error(_chain_tip(q, octarm.geometry, lambda *a: jones_literal(*a, half_angle=True)), exact)
        assert st.tip_error_m(ALLEN_PRINTED)[k] == pytest.approx(allen, rel=0.05)
        assert st.tip_error_m("jones")[k] == pytest.approx(jones, rel=0.05)
        assert allen == pytest.approx(jones, rel=0.05)  # the same loss
        assert rewritten < 1e-15 and st.tip_error_m(JONES_REWRITTEN)[k] < 1e-15
        assert st.tip_error_m("allen")[k] < 1e-15
    assert allen > 1e3 * rewritten  # δ = 1e-12: printed Allen has lost the offset, ~2e-12 m
    zero = st.distances.index(0.0)
    assert st.points[ALLEN_PRINTED][zero].fk_status.startswith("raised")  # 0/0 as printed
    assert st.points[JONES_REWRITTEN][zero].jacobian_status.startswith("raised")  # φ undefined: intrinsic


def test_printed_allen_quoted_numbers_at_1e5_and_1e9(octarm):
    """The issue's figures: printed eq. 10 is 6.7e-14 m off at δ = 1e-5 and 7.6e-10 m at 1e-9."""
    from ccik.compare.forms import ALLEN_PRINTED, FormModel
    from ccik.compare.stability import sweep

    st = sweep(octarm, {ALLEN_PRINTED: FormModel(octarm, ALLEN_PRINTED)}, (1e-5, 1e-9))
    for k, (delta, quoted) in enumerate(((1e-5, 6.7e-14), (1e-9, 7.6e-10))):
        q = sweep_q(octarm, delta)
        independent = tip_error(_chain_tip(q, octarm.geometry, allen_eq10_literal), exact_tip_mp(q, octarm.geometry))
        assert independent == pytest.approx(quoted, rel=0.03)
        assert st.tip_error_m(ALLEN_PRINTED)[k] == pytest.approx(independent, rel=0.03)


def test_form_models_jacobians_match_the_exact_arc_when_bent(octarm):
    from ccik.compare.forms import ALLEN_PRINTED, JONES_REWRITTEN, FormModel

    q = sweep_q(octarm, 0.05)
    J_ref = exact_arc.to_numpy(exact_arc.jacobian(q, octarm.geometry))
    T_ref = exact_arc.to_numpy(exact_arc.tip_pose(q, octarm.geometry))
    for form in (ALLEN_PRINTED, JONES_REWRITTEN):
        m = FormModel(octarm, form)
        assert np.abs(m.fk(q) - T_ref).max() < 1e-14
        assert np.abs(m.jacobian(q) - J_ref).max() < 1e-10 * np.abs(J_ref).max()


def test_forms_statement_quotes_the_run(run):
    from ccik.compare.forms import ALLEN_PRINTED, JONES_REWRITTEN

    s = next(s for s in differences(run) if s.key == "stability_forms")
    st = run.stability
    k = st.distances.index(1e-9)
    assert f"{st.tip_error_m(ALLEN_PRINTED)[k]:.1e} m off at δ = 1e-09 m" in s.text
    worst = max(e for e, d in zip(st.tip_error_m(JONES_REWRITTEN), st.distances) if d > 0)
    assert s.numbers["worst_tip_m"][JONES_REWRITTEN] == worst < 1e-15
    assert f"at most {worst:.1e} m off at every δ > 0" in s.text
    jac = max(p.jacobian_error for p in st.points[JONES_REWRITTEN] if math.isfinite(p.jacobian_error))
    assert jac > 1e-6 and f"reaches {jac:.1e}" in s.text  # the Jacobian through √g and φ: intrinsic
    assert "evaluation order" in s.text and "intrinsic" in s.text


def test_printed_radicand_literally_is_nan_only_at_some_distances(run, octarm):
    rs = run.radicand
    s = next(s for s in differences(run) if s.key == "printed_radicand")
    nan, finite, worst = [], [], 0.0
    for d, err in zip(rs.distances, rs.tip_error):
        q = sweep_q(octarm, d)
        mine = tip_error(_chain_tip(q, octarm.geometry, lambda *a: jones_literal(*a, radicand="expanded")),
                         exact_tip_mp(q, octarm.geometry))
        (finite if math.isfinite(mine) else nan).append(d)
        assert math.isfinite(err) == math.isfinite(mine), d
        if math.isfinite(mine):
            assert err == pytest.approx(mine, rel=0.05)
            # the lateral offsets' effect: the exact tip against the chain whose sections keep
            # only their rotation and axial displacement
            exact = exact_tip_mp(q, octarm.geometry)
            dropped = exact_tip_mp(q, octarm.geometry, lateral_offsets=False)
            with mp.workdps(50):
                offsets = float(max(abs(exact[k] - dropped[k]) for k in range(3)))
            worst = max(worst, mine / offsets)
    assert nan and finite and min(finite) < max(nan)  # finite again below some NaN distances
    assert s.numbers["nan_at_m"] == nan and s.numbers["finite_at_m"] == finite
    assert worst > 1e3  # finite and wrong by far more than the whole lateral offset
    assert s.numbers["worst_ratio_to_lateral_offset"] == pytest.approx(worst, rel=0.05)
    assert f"NaN at {len(nan)} of them" in s.text and f"finite at the other {len(finite)}" in s.text
    assert "worse than NaN" in s.text


def test_godage_reproducing_order_depends_on_the_geometry(run, octarm):
    go = next(s for s in differences(run) if s.key == "godage_order")
    paper = load_configurations()
    r = scaled_robot(octarm, "radius", 0.8)
    L = configuration_lengths(r, paper)[4:]  # CFG 5-11
    exact = _exact_tips(r, L)
    mean = {o: np.linalg.norm(ccik.make_model(r, "godage", order=o).fk_batch(L)[:, :3, 3] - exact, axis=1).mean()
            for o in (4, 5)}
    assert mean[4] >= go.numbers["seed_gap_m"] > mean[5]  # radius ×0.8: N = 4 reproduces the gap
    assert go.numbers["order_by_geometry"]["radius x0.8, length x1"] == 4
    assert go.numbers["order_by_geometry"]["radius x1, length x1"] == 3
    assert f"N = 4 ({mean[4] * 100:.2f} cm)" in go.text
    assert "depends on the assumed geometry" in go.text
    assert "Godage's CFG 5-11 mean distance" in text_report(run)


def test_the_seeds_unsupported_statements_quote_the_run(run, octarm):
    s = {st.key: st for st in differences(run)}
    cost = run.cost.models
    wf = s["wf_complexity"]
    assert "Sec. II.D" in wf.text and "Sec. IV.A" in wf.text
    for m in ("walker_frazelle", "jones", "allen"):
        assert wf.numbers["fk_operations"][m] == cost[m].fk_operations
        assert f"{cost[m].fk_ns:.0f} ns" in wf.text
    assert f"FK has {cost['walker_frazelle'].fk_operations} instructions" in wf.text
    cm = s["several_cm"]
    assert cm.numbers["gap_total_cm"]["walker_frazelle"] == pytest.approx(7.1 - 6.3)
    assert "only 0.8 cm closer than Walker-Frazelle (7.1 against 6.3 cm" in cm.text
    wf_mean = run.accuracy.from_exact["walker_frazelle"][1:].mean()  # CFG 2-11, from the tips
    assert cm.numbers["wf_mean_from_exact_m"] == pytest.approx(wf_mean, rel=1e-12)
    sc = s["stability_claim"]
    assert "relative numerical stability" in sc.text
    worst = max(p.fk_error for p in run.stability.points["jones"] if math.isfinite(p.fk_error))
    assert f"Jones (printed) {digits_lost(worst):.1f} /" in sc.text
    ja = s["jones_vs_allen"]
    jones, allen = ccik.make_model(octarm, "jones"), ccik.make_model(octarm, "allen")
    dist = [np.linalg.norm(jones.fk(q, allow_outside_limits=True)[:3, 3]
                           - allen.fk(q, allow_outside_limits=True)[:3, 3]) for q in
            (sweep_q(octarm, d) for d in run.stability.distances)]
    assert max(dist) < 1e-9 and ja.numbers["under_1_nm"]
    assert ja.numbers["sweep_max_m"] == pytest.approx(max(dist), rel=1e-9)
    assert f"at most {max(dist):.1e} m" in ja.text
    report = markdown_report(run, {})
    for key in ("wf_complexity", "several_cm", "stability_claim", "jones_vs_allen", "stability_forms",
                "printed_radicand"):
        assert s[key].text in report
