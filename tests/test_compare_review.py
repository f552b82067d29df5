"""The reviewer's findings on `ccik compare` (issue 15): each statement follows the run's numbers.

Expectations are computed independently: from the seed's table with one entry changed, from
hand-built timings, from a denser order scan, from the 50-digit arc, from lengths written out
by hand in another unit.
"""

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest

import ccik
from ccik import exact_arc
from ccik.cli import main
from ccik.compare import configuration_lengths, load_configurations, run_comparison, sampled_configurations
from ccik.compare import differences as diff
from ccik.compare.configs import ConfigFileError
from ccik.compare.cost import CostStudy, ModelCost
from ccik.compare.orders import OrderStudy, order_text
from ccik.compare.report import markdown_report, summary_lines


def _fast(robot="octarm", **kw):
    opts = dict(quick=True, stability=False, cost=False, variants=False, sensitivity=False, orders=())
    opts.update(kw)
    return run_comparison(robot, **opts)


@pytest.fixture(scope="module")
def sparse():
    return _fast(orders=(2, 4, 8))


@pytest.fixture(scope="module")
def dense():
    return _fast(orders=tuple(range(1, 9)))


def _by_key(result):
    return {s.key: s for s in diff.differences(result)}


# 1. pure elongation -----------------------------------------------------------------------------

def test_elongation_names_what_is_left_and_quotes_the_seeds_cfg24_spread(sparse, monkeypatch):
    st = _by_key(sparse)["elongation"]
    assert "must come from the measurement" not in st.text
    assert "implementations" in st.text and "same measured tip" in st.text
    col = {m: v[1] for m, v in diff.PAPER_TABLE3_CM.items()}
    assert st.numbers["paper_cfg24_cm"] == col
    assert st.numbers["paper_cfg24_spread_cm"] == pytest.approx(max(col.values()) - min(col.values()))
    for v in col.values():
        assert f"{v} cm" in st.text
    # Godage is exact under pure elongation at every order: checked here against the 50-digit arc
    for order in (1, 2, 5):
        q = sparse.lengths[1]  # CFG2, every section straight
        tip = ccik.make_model(sparse.robot_object, "godage", order=order).fk(q)[:3, 3]
        ref = exact_arc.to_numpy(exact_arc.tip_pose(q, sparse.robot_object.geometry))[:3, 3]
        assert np.linalg.norm(tip - ref) < 1e-12
    assert st.numbers["godage_max_from_exact_all_orders_m"] < 1e-12
    # change the seed's Godage CFG 2-4 entry: the quoted values and spread follow
    changed = {**diff.PAPER_TABLE3_CM, "godage": (3.6, 4.9, 13.1, 9.9)}
    monkeypatch.setattr(diff, "PAPER_TABLE3_CM", changed)
    st2 = diff.elongation_statement(sparse)
    assert "Godage 4.9 cm" in st2.text and "Godage 2.7 cm" not in st2.text
    assert st2.numbers["paper_cfg24_spread_cm"] == pytest.approx(5.3 - 4.9)


def test_godage_order_inference_is_qualified(sparse):
    text = _by_key(sparse)["godage_order"].text
    assert "need not come from truncation" in text


# 3. sparse order scans --------------------------------------------------------------------------

def test_sparse_scan_says_the_threshold_lies_between_scanned_orders(sparse, dense):
    top_dense = _by_key(dense)["godage_order"].numbers["highest_order_reproducing"]
    s = _by_key(sparse)["godage_order"]
    top, nxt = s.numbers["highest_order_reproducing"], s.numbers["next_scanned_order"]
    assert top <= top_dense < nxt  # the dense scan puts the true threshold inside the stated range
    assert f"between {top} and {nxt}" in s.text and "n/a" not in s.text
    assert f"N ≤ {top_dense} (N = {top_dense}:" in _by_key(dense)["godage_order"].text


def test_order_text_reports_the_range_when_the_orders_below_were_not_scanned():
    def study(orders, errors):
        return OrderStudy(orders=list(orders), max_error=list(errors), mean_error=list(errors),
                          errors=[[e] for e in errors])
    # true threshold for 1 mm: order 7 (errors fall with the order)
    err = {n: 10.0 ** (-(n - 0.5) / 2) for n in range(1, 21)}
    assert [n for n in err if err[n] <= 1e-3][0] == 7
    dense = study(range(1, 21), err.values())
    assert order_text(dense, 1e-3) == "N = 7"
    sparse = study((2, 4, 8), [err[2], err[4], err[8]])
    text = order_text(sparse, 1e-3)
    assert text.startswith("N between 5 and 8") and "--orders 5-8" in text
    assert order_text(sparse, 1e-12) == "not reached in the scanned orders"


# 2 and 9. cost verdict from the ranking; instruction-count ties ------------------------------------

def _cost_result(times: dict, ops: dict):
    models = {m: ModelCost(float(np.median(t)), 0, 0, list(t), ops[m], 2 * ops[m]) for m, t in times.items()}
    cs = CostStudy(n_configs=1000, rounds=len(next(iter(times.values()))), models=models)
    arr = {m: np.array(t) for m, t in times.items()}
    cs.beats = {x: {y: float(np.mean(arr[x] < arr[y])) for y in arr if y != x} for x in arr}
    return SimpleNamespace(cost=cs, godage_order=4, label=lambda m: m)


SM = "godage (shape matrix)"


def test_cost_verdict_follows_a_ranking_where_godage_is_slowest():
    r = _cost_result({"allen": [1] * 5, "jones": [2] * 5, "walker_frazelle": [3] * 5, "godage": [4] * 5, SM: [9] * 5},
                     {"allen": 485, "jones": 596, "walker_frazelle": 661, "godage": 900, SM: 5000})
    st = diff.cost_statement(r)
    assert "the seed's claim holds" in st.text and "does not hold" not in st.text
    assert "dearest" in st.title
    assert st.numbers["slower_than_godage"] == []


def test_cost_verdict_when_the_shape_matrix_form_beats_jones_and_wf():
    # the reviewer's `--order 4` ranking: Godage < Allen < shape matrix < Jones < WF
    r = _cost_result({"godage": [1] * 5, "allen": [2] * 5, SM: [3] * 5, "jones": [4] * 5, "walker_frazelle": [5] * 5},
                     {"godage": 435, "allen": 485, SM: 1688, "jones": 596, "walker_frazelle": 661})
    st = diff.cost_statement(r)
    assert "holds for that form" not in st.text and "holds for it, not for the model" not in st.text
    assert "does not hold even for the form" in st.text
    assert st.numbers["shape_matrix_faster_than"] == ["jones", "walker_frazelle"]
    assert st.title == "Cost: Godage by Horner's rule is the cheapest"


def test_instruction_counts_within_the_tie_fraction_are_a_tie():
    assert diff.ops_ranking({"godage": 482, "allen": 485, "jones": 596}) == [["godage", "allen"], ["jones"]]
    assert diff.ops_ranking({"godage": 435, "allen": 485}) == [["godage"], ["allen"]]
    r = _cost_result({"godage": [1] * 5, "allen": [2] * 5}, {"godage": 482, "allen": 485})
    st = diff.cost_statement(r)
    assert st.numbers["fewest_operations"] == ["godage", "allen"] and "a tie" in st.text


# 4 and 5. flags that must show or refuse ---------------------------------------------------------

def test_numeric_span_is_in_the_label(sparse):
    for span, shown in ((1.0, "span 1 rad"), (0.9, "span 0.9 rad"), ("paper", "span 1 rad")):
        r = dataclasses.replace(sparse, model_options={**sparse.model_options, "walker_frazelle": {"span": span}})
        assert shown in r.label("walker_frazelle")
    r = dataclasses.replace(sparse, model_options={**sparse.model_options, "walker_frazelle": {"span": math.pi / 3}})
    assert r.label("walker_frazelle") == "Walker-Frazelle"


@pytest.mark.slow
def test_jones_arc_refused_without_disks_and_applied_with_them(octarm, tdcr2):
    with pytest.raises(ValueError, match="--jones-arc sin.*no spacer disks"):
        _fast(octarm, jones_arc_length="sin")
    r = _fast(tdcr2, jones_arc_length="sin", models="jones,allen")  # tdcr2 has 10 disks per section
    assert r.label("jones") == "Jones (sin arc)"
    assert r.accuracy.from_exact["jones"].max() > 1e-7  # the n-disk arc is not the continuous arc


# 6. lengths in configuration files; robots the paper's configurations do not fit ------------------

def test_lengths_in_a_configuration_file_give_the_same_comparison(octarm, tmp_path, sparse):
    paper = load_configurations()
    Q = configuration_lengths(octarm, paper)
    lines = ['name = "octarm_lengths"', 'length_unit = "mm"']
    for c, q in zip(paper.configurations, Q):
        lines += ["[[configuration]]", f'name = "{c.name}"', f"lengths = [{', '.join(repr(float(v) * 1000) for v in q)}]"]
    path = tmp_path / "lengths.toml"
    path.write_text("\n".join(lines) + "\n")
    cs = load_configurations(path)
    assert cs.configurations[0].lengths is not None and cs.configurations[0].pressures is None
    r = _fast(octarm, configs=path)
    np.testing.assert_allclose(r.lengths, Q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(r.accuracy.exact_tips, sparse.accuracy.exact_tips, rtol=0, atol=1e-12)
    assert "mm" in markdown_report(r, {})


@pytest.mark.parametrize("entry, message", [
    ("pressures = [0, 0, 0, 0, 0, 0, 0, 0, 0]\nlengths = [1, 1, 1, 1, 1, 1, 1, 1, 1]", "not both"),
    ("lengths = [0.3, -0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3]", "positive"),
    ("lengths = [0.3, nan, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3]", "finite"),
])
def test_malformed_lengths_are_refused(tmp_path, entry, message):
    path = tmp_path / "bad.toml"
    path.write_text(f'[[configuration]]\nname = "A"\n{entry}\n')
    with pytest.raises(ConfigFileError, match=message):
        load_configurations(path)


def test_out_of_limit_lengths_name_the_configuration(octarm, tmp_path):
    path = tmp_path / "far.toml"
    path.write_text('[[configuration]]\nname = "FAR"\nlengths = [0.9, 0.3, 0.3, 0.28, 0.28, 0.28, 0.26, 0.26, 0.26]\n')
    with pytest.raises(ValueError, match="FAR.*outside its limits"):
        _fast(octarm, configs=path)


@pytest.mark.slow
def test_tdcr2_runs_on_sampled_in_limit_configurations(tdcr2):
    r = run_comparison(tdcr2, quick=True, cost=False, variants=False, orders=(2, 4), stability=True)
    cs = r.configs
    assert cs.source == "<sampled>" and len(cs.configurations) == 11
    for q in r.lengths:
        tdcr2.check_lengths(q)  # in limits, inextensible sums kept
    assert "sampled" in cs.description and "6 actuators" in cs.description
    assert "random in-limit configurations" in markdown_report(r, {})
    # the stability sweep keeps only distances with positive lengths on this 1 cm-range arm
    assert r.stability.skipped and all(d > 0.04 for d in r.stability.skipped)
    # an explicit configuration file that does not fit is an error saying how to proceed
    with pytest.raises(ValueError, match=r"9 pressures; robot 'tdcr2' has 6 actuators.*lengths"):
        _fast(tdcr2, configs=ccik.compare.PAPER_CONFIGS)


def test_sampled_configurations_are_reproducible(tdcr2):
    a, b = sampled_configurations(tdcr2), sampled_configurations(tdcr2)
    assert [c.lengths.tolist() for c in a.configurations] == [c.lengths.tolist() for c in b.configurations]


# 7, 8, 10, 12, 13 ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def full():
    return run_comparison("octarm", quick=True, cost=False, variants=False, orders=(2, 4, 8, 9))


def test_geometry_statement_reports_the_range_of_the_exact_tip_shift(full):
    se = full.sensitivity
    st = _by_key(full)["geometry"]
    lo, hi = min(se.exact_shift_mean.values()), max(se.exact_shift_mean.values())
    assert lo < hi and st.numbers["exact_tip_shift_mean_min_m"] == lo
    assert f"{lo * 100:.2f} cm to {hi * 100:.2f} cm" in st.text
    # one variant recomputed independently: radius ×0.9 moves the exact tips by this mean
    from ccik.compare.sensitivity import scaled_robot
    r09 = scaled_robot(full.robot_object, "radius", 0.9)
    shift = [np.linalg.norm(exact_arc.to_numpy(exact_arc.tip_pose(q, r09.geometry))[:3, 3] - p)
             for q, p in zip(full.lengths, full.accuracy.exact_tips)]
    assert lo - 1e-12 <= np.mean(shift) <= hi + 1e-12


def test_wf_stability_delta_of_lost_offsets_comes_from_the_sweep(full):
    st = full.stability
    s = _by_key(full)["wf_stability"]
    lost = s.numbers["offsets_lost_from_m"]
    err = {m: st.tip_error_m(m) for m in ("walker_frazelle", "jones")}
    both = {d: all(err[m][k] >= 0.5 * st.bend_offset[k] for m in err)
            for k, d in enumerate(st.distances) if d > 0}
    assert lost is not None and all(both[d] for d in both if d <= lost)
    assert not all(both[d] for d in both if d > lost)
    assert f"δ ≤ {lost:.0e} m" in s.text
    if not both[1e-9]:
        assert "part of the offset survives" in s.text


def test_findings_call_approximation_error_by_its_name(full):
    lines = summary_lines(full)
    for lab in ("Godage", "Walker-Frazelle"):
        line = next(x for x in lines if x.startswith(f"- {lab}"))
        assert "approximation" in line and "digits lost" not in line
    assert "digits lost" in next(x for x in lines if x.startswith("- Jones (printed):"))


def test_report_md_does_not_repeat_the_prose_in_the_tables(full):
    md = markdown_report(full, {})
    assert md.count("Where this reproduction and the paper differ") == 1
    tables = md.split("## Tables", 1)[1]
    assert "Findings" not in tables and "memory traffic" not in md


@pytest.mark.slow
def test_cli_tdcr2_compare_runs(capsys):
    assert main(["compare", "--robot", "tdcr2", "--quick", "--orders", "0", "--jones-disks", "0"]) == 0
    out = capsys.readouterr().out
    assert "tdcr2_sampled" in out and "random in-limit configurations" in out


def test_a_robot_without_pressure_model_and_nine_actuators_is_sampled_too(tdcr2):
    # three tendon sections: 9 actuators like the paper's 9 pressures, but no pressure model
    tdcr3 = dataclasses.replace(tdcr2, sections=tuple(tdcr2.sections) + (tdcr2.sections[0],), name="tdcr3")
    r = _fast(tdcr3)
    assert r.configs.source == "<sampled>" and "no pressure actuator model" in r.configs.description
    for q in r.lengths:
        tdcr3.check_lengths(q)


def test_calibrate_refuses_configurations_without_pressures(capsys):
    assert main(["compare", "--robot", "tdcr2", "--quick", "--orders", "0", "--jones-disks", "0",
                 "--calibrate"]) == 1
    assert "--calibrate" in capsys.readouterr().err


def test_wf_stability_title_follows_the_ratio(full):
    s = _by_key(full)["wf_stability"]
    ratios = s.numbers["wf_over_jones_fk_error"]
    same = all(0.5 <= r <= 2 for r in ratios)
    assert s.numbers["equal_within_factor_2"] == same
    assert (s.title == "Walker-Frazelle's stability is Jones's") == same
