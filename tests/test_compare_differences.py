"""`ccik compare`'s account of where it and the seed differ, and the parts it rests on: Godage's
default order from the workspace criterion, Godage's explicit shape-matrix form, the printed
variants of Walker–Frazelle and Jones, the cost study and the CLI flags.

References are independent of the code under test: the 50-digit arc of ccik.exact_arc, mpmath
Taylor coefficients, the leading-order expansion of the n-disk arc length, hand-built timings.
"""

import json
import math

import mpmath as mp
import numpy as np
import pytest

import ccik
from ccik import exact_arc
from ccik.cli import main
from ccik.compare import configuration_lengths, load_configurations, run_comparison
from ccik.compare.cost import CostStudy, ModelCost, random_configurations
from ccik.compare.differences import differences
from ccik.compare.orders import workspace_corners
from ccik.compare.report import markdown_report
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
                               "span", "jones_arc", "geometry"}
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
