"""`ccik compare`: the paper's configurations, accuracy, Table III, stability sweep, order study.

References are independent of the code under test: the seed's tables typed in below, the 50-digit
arc of ccik.truth.exact_arc, hand-computed group means, and known offsets in synthetic measurements.
"""

import dataclasses
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

import ccik
from ccik.truth import exact_arc
from ccik.truth import exact_arc as ref
from ccik.cli import main
from ccik.cli.compare import parse_orders
from ccik.compare import (ConfigFileError, configuration_lengths, load_configurations, load_measured,
                          run_comparison, sampled_configurations, table3)
from ccik.compare import differences as diff
from ccik.compare.cost import CostStudy, ModelCost
from ccik.compare.orders import OrderStudy, order_text
from ccik.compare.report import markdown_report, summary_lines
from ccik.compare.stability import DISTANCES, digits_lost

PSI = 6894.757293168361

# The seed's Tables I and II as printed: one row per muscle, one column per configuration.
TABLE_I = {  # CFG 1..4
    "Base 1": (0, 0, 65, 52), "Base 2": (0, 0, 65, 52), "Base 3": (0, 0, 65, 52),
    "Mid 1": (0, 52, 0, 52), "Mid 2": (0, 52, 0, 52), "Mid 3": (0, 52, 0, 52),
    "Tip 1": (0, 0, 39, 52), "Tip 2": (0, 0, 39, 52), "Tip 3": (0, 0, 39, 52),
}
TABLE_II = {  # CFG 5..11
    "Base 1": (0, 78, 0, 22, 0, 0, 0), "Base 2": (0, 0, 65, 0, 46, 0, 72), "Base 3": (0, 78, 65, 78, 46, 59, 0),
    "Mid 1": (0, 0, 0, 0, 46, 0, 52), "Mid 2": (0, 0, 52, 78, 0, 0, 0), "Mid 3": (0, 0, 52, 78, 46, 59, 52),
    "Tip 1": (0, 0, 0, 22, 46, 59, 0), "Tip 2": (78, 78, 39, 78, 46, 0, 78), "Tip 3": (0, 0, 39, 0, 0, 0, 0),
}
MUSCLES = ["Base 1", "Base 2", "Base 3", "Mid 1", "Mid 2", "Mid 3", "Tip 1", "Tip 2", "Tip 3"]


@pytest.fixture(scope="module")
def paper():
    return load_configurations()


@pytest.fixture(scope="module")
def result():
    """The full default comparison (stability sweep, cost, Godage orders 1–20)."""
    return run_comparison()


def test_paper_file_matches_tables_I_and_II(paper):
    assert paper.names == [f"CFG{k}" for k in range(1, 12)]
    assert paper.pressure_unit == "psi" and list(paper.muscles) == MUSCLES
    for k, c in enumerate(paper.configurations):
        table, col = (TABLE_I, k) if k < 4 else (TABLE_II, k - 4)
        expected = [table[m][col] for m in MUSCLES]
        assert c.pressures_in_unit.tolist() == expected, c.name
        np.testing.assert_allclose(c.pressures, np.array(expected) * PSI, rtol=1e-15)
    cfg8 = paper.configurations[7]
    assert cfg8.pressures_in_unit.tolist() == [22, 0, 78, 0, 78, 78, 22, 78, 0]
    assert [c.group for c in paper.configurations] == ["control"] + ["elongation"] * 3 + ["bending"] * 7
    assert [g.title for g in paper.groups] == ["CFG 1", "CFG 2-4", "CFG 5-11"]
    assert all(c.measured_tip is None for c in paper.configurations)


def test_lengths_follow_the_affine_muscles(paper, octarm):
    L = configuration_lengths(octarm, paper)
    # CFG 8, tip muscle 2 at 78 psi: 0.26 m + 78/90 of 35 % of 0.26 m (the robot file's gain)
    assert L[7, 7] == pytest.approx(0.26 * (1 + 0.35 * 78 / 90), rel=1e-12)
    assert np.all(L[0] == octarm.rest_lengths)


def test_jones_equals_allen_and_both_are_the_exact_arc(result, octarm):
    acc = result.accuracy
    assert acc.pairwise["jones vs allen"].max() <= 1e-12
    for q, p in zip(acc.lengths, acc.tips["allen"]):
        exact = ref.to_numpy(ref.tip_pose(q, octarm.geometry))[:3, 3]
        assert np.linalg.norm(p - exact) <= 1e-12
    for name in ("jones", "allen"):
        assert acc.from_exact[name].max() <= 1e-12
    # Godage (N = 8) and Walker–Frazelle are exact for pure elongation, approximate when bent
    for name in ("godage", "walker_frazelle"):
        assert acc.from_exact[name][:4].max() <= 1e-12
    assert acc.from_exact["godage"][4:].min() > 1e-7
    assert acc.from_exact["walker_frazelle"].max() > 1e-3  # CFG 8 tests the interpolation


def test_jones_singular_path_is_reported(result):
    acc = result.accuracy
    all3 = ["base", "mid", "tip"]
    assert acc.jones_straight_sections[:6] == [all3, all3, all3, all3, ["base", "mid"], ["mid"]]
    assert all(s == [] for s in acc.jones_straight_sections[6:])
    assert all(j.startswith("SingularConfigurationError") for j in acc.jones_jacobian[:6])
    assert acc.jones_jacobian[6:] == ["ok"] * 5


def test_table3_means_by_hand(paper):
    errors = np.arange(1.0, 12.0)  # CFG k has error k
    t = table3(errors, paper)
    assert t == {"CFG 1": 1.0, "CFG 2-4": 3.0, "CFG 5-11": 8.0, "Total": 6.0, "Total w/o control": 6.5}
    # only some measured: CFG 2 and CFG 9
    t = table3(np.array([2.0, 9.0]), paper, rows=[1, 8])
    assert math.isnan(t["CFG 1"]) and t["CFG 2-4"] == 2.0 and t["CFG 5-11"] == 9.0 and t["Total"] == 5.5


def _synthetic_measurements(octarm, paper, offsets):
    L = configuration_lengths(octarm, paper)
    exact = np.array([ref.to_numpy(ref.tip_pose(q, octarm.geometry))[:3, 3] for q in L])
    return exact + offsets


@pytest.mark.slow
def test_measured_table_III_from_csv(tmp_path, octarm, paper):
    direction = np.array([2.0, -1.0, 2.0]) / 3.0  # unit vector
    offsets = np.outer(np.arange(1, 12) * 0.01, direction)  # CFG k measured k cm off the exact tip
    tips = _synthetic_measurements(octarm, paper, offsets)
    path = tmp_path / "measured.csv"
    rows = ["# synthetic: exact arc + k cm", "configuration,x,y,z,unit"]
    rows += [f"CFG{k + 1},{float(t[0]) * 100!r},{float(t[1]) * 100!r},{float(t[2]) * 100!r},cm"
             for k, t in enumerate(tips)]
    path.write_text("\n".join(rows) + "\n")
    res = run_comparison(octarm, paper, measured=path, stability=False, cost=False, orders=())
    ms = res.measured
    expected_cm = {"CFG 1": 1.0, "CFG 2-4": 3.0, "CFG 5-11": 8.0, "Total": 6.0, "Total w/o control": 6.5}
    for model in ("jones", "allen"):
        for col, v in expected_cm.items():
            assert ms.table[model][col] * 100 == pytest.approx(v, abs=1e-10), (model, col)
    # an approximate model's error differs from the offset by at most its distance from the arc
    for model in ("godage", "walker_frazelle"):
        gap = np.abs(ms.errors[model] - np.arange(1, 12) * 0.01)
        assert np.all(gap <= res.accuracy.from_exact[model] + 1e-12)
    assert ms.missing == []


@pytest.mark.slow
def test_measured_toml_with_a_constant_offset(tmp_path, octarm, paper):
    tips = _synthetic_measurements(octarm, paper, np.array([0.03, 0.04, 0.0]))  # 5 cm everywhere
    lines = ['length_unit = "mm"']
    for k in (0, 2, 5):  # CFG1, CFG3, CFG6 only
        t = [float(v) * 1000 for v in tips[k]]
        lines += ["[[measurement]]", f'configuration = "CFG{k + 1}"', f"tip = [{t[0]!r}, {t[1]!r}, {t[2]!r}]"]
    path = tmp_path / "measured.toml"
    path.write_text("\n".join(lines) + "\n")
    res = run_comparison(octarm, paper, measured=path, stability=False, cost=False, orders=())
    t = res.measured.table["allen"]
    assert t["CFG 1"] == pytest.approx(0.05, abs=1e-12) and t["CFG 2-4"] == pytest.approx(0.05, abs=1e-12)
    assert t["CFG 5-11"] == pytest.approx(0.05, abs=1e-12)
    assert res.measured.configurations == ["CFG1", "CFG3", "CFG6"]
    assert len(res.measured.missing) == 8


def test_stability_sweep(result):
    st = result.stability
    assert st.distances == list(DISTANCES) and st.distances[0] == 0.1 and st.distances[-1] == 0.0
    assert len(st.distances) == 16
    for p in st.points["allen"]:  # Allen: within 1e-12 of the 50-digit arc at every distance
        assert p.fk_status == p.jacobian_status == "ok"
        assert p.fk_error <= 1e-12 and p.jacobian_error <= 1e-12, p
    jones = {p.distance: p for p in st.points["jones"]}
    assert jones[0.1].fk_error <= 1e-14  # far from straight it is exact to rounding
    assert jones[1e-9].fk_digits_lost > 4 and jones[1e-9].jacobian_digits_lost > 10
    assert jones[0.0].fk_status == "ok"  # exact straight limit substituted
    assert jones[0.0].jacobian_status == "raised SingularConfigurationError (nan)"
    printed = {p.distance: p for p in st.points["jones (printed radicand)"]}
    # the printed radicand cancels: it loses digits earlier and fails (g < 0 → NaN) before straight
    assert printed[1e-3].fk_error > 10 * jones[1e-3].fk_error
    assert printed[1e-12].fk_status.startswith("raised SingularConfigurationError")
    assert result.findings()["stability_worst"]["jones"]["fk"][0] > 1e-10


def test_digits_lost():
    assert digits_lost(0.0) == 0.0 and digits_lost(1e-17) == 0.0
    assert digits_lost(2.220446049250313e-16 * 1e6) == pytest.approx(6.0)
    assert math.isnan(digits_lost(math.nan))


def test_godage_error_falls_with_order(result):
    st = result.orders
    assert st.orders == list(range(1, 21))
    even = np.array(st.max_error[1::2])
    assert np.all(np.diff(even) < 0), even
    assert st.max_error[0] > 1e-2 and st.max_error[-1] < 1e-9
    n_mm, n_um = st.order_for(1e-3), st.order_for(1e-6)
    assert n_mm is not None and n_um is not None and n_mm < n_um
    assert st.max_error[st.orders.index(n_mm)] <= 1e-3 < st.max_error[st.orders.index(n_mm) - 1]
    assert len(st.fk_batch_ns) == 20 and all(t > 0 for t in st.fk_batch_ns)
    # the corners of the workspace bend more than the paper's configurations
    assert st.n_corners == 216 and all(w >= e for w, e in zip(st.workspace_max_error, st.max_error))
    assert np.all(np.diff(st.fk_operations) >= 0) and np.all(np.diff(st.operations) >= 0)


def test_order_for_needs_every_larger_order_below():
    st = OrderStudy(orders=[1, 2, 3, 4], max_error=[1.0, 1e-4, 1e-2, 1e-5], mean_error=[0] * 4, errors=[])
    assert st.order_for(1e-3) == 4 and st.order_for(1e-6) is None and st.order_for(10) == 1


def test_cost_is_measured_for_every_model(result):
    cs = result.cost
    assert cs.n_configs >= 1000 and cs.rounds >= 3
    for name in ccik.MODEL_NAMES:
        c = cs.models[name]
        assert c.fk_ns_p25 <= c.fk_ns <= c.fk_ns_p75 and len(c.fk_ns_rounds) == cs.rounds
        assert 0 < c.fk_operations < c.fk_jacobian_operations
    ranked = [m for group in cs.ranking() for m in group]
    assert sorted(ranked) == sorted(cs.models)


def test_quick_api_skips_the_slow_parts(octarm):
    res = run_comparison(octarm, quick=True, cost=False, variants=False, sensitivity=False)
    assert res.orders is None and res.cost is None and len(res.stability.distances) == 7
    assert "jones_vs_allen_max_m" in res.findings()


@pytest.mark.slow
def test_cli_json_is_clean_and_complete(capsys):
    assert main(["compare", "--json", "--quick", "--orders", "2,8"]) == 0
    out, err = capsys.readouterr()
    data = json.loads(out)
    assert "[compare]" in err and "[compare]" not in out
    assert set(data) >= {"accuracy", "stability", "cost", "godage_orders", "findings", "configurations",
                         "differences", "walker_frazelle_spans", "jones_arc_lengths", "sensitivity"}
    assert data["godage_orders"]["orders"] == [2, 8]
    assert data["accuracy"]["distance_from_exact_m"]["allen"]["CFG8"] <= 1e-12
    assert data["configurations"]["items"][7]["pressures"] == [22, 0, 78, 0, 78, 78, 22, 78, 0]
    jac = data["stability"]["models"]["jones"][-1]
    assert jac["distance"] == 0 and jac["jacobian_error"] is None and jac["jacobian_status"].startswith("raised")


@pytest.mark.slow
def test_cli_out_writes_figures_and_report(tmp_path, capsys):
    out = tmp_path / "cmp"
    assert main(["compare", "--quick", "--orders", "1-4", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Table III layout" in text and "Stability towards straight" in text
    report = (out / "report.md").read_text()
    for name in ("backbones", "accuracy", "stability", "godage_orders", "walker_frazelle_direction", "sensitivity"):
        png = out / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
        assert f"]({name}.png)" in report
    assert "## Where this reproduction and the paper differ" in report and "CFG 2-11: 6.35" in report


def test_bad_configuration_files(tmp_path, octarm):
    bad = tmp_path / "bad.toml"
    bad.write_text('pressure_unit = "psi"\n[[configuration]]\nname = "A"\npressures = [0, 0, 0]\n')
    with pytest.raises(ValueError, match="'A' has 3 pressures"):
        run_comparison(octarm, bad, stability=False, cost=False, orders=())
    bad.write_text('pressure_unit = "psi"\n[[configuration]]\nname = "A"\npressures = [95, 0, 0, 0, 0, 0, 0, 0, 0]\n')
    with pytest.raises(ValueError, match="configuration 'A': pressures\\[0\\] = 95 psi is outside"):
        run_comparison(octarm, bad, stability=False, cost=False, orders=())
    bad.write_text('pressure_unit = "atm"\n[[configuration]]\nname = "A"\npressures = [0]\n')
    with pytest.raises(ConfigFileError, match="pressure_unit: unknown unit 'atm'"):
        load_configurations(bad)
    bad.write_text('[[configuration]]\nname = "A"\npressures = [0, "x"]\n')
    with pytest.raises(ConfigFileError, match="A.pressures"):
        load_configurations(bad)
    bad.write_text('[[group]]\nname = "g"\n[[configuration]]\nname = "A"\ngroup = "h"\npressures = [0]\n')
    with pytest.raises(ConfigFileError, match="unknown group 'h'"):
        load_configurations(bad)
    with pytest.raises(ValueError, match="cannot read configuration file"):
        load_configurations(tmp_path / "missing.toml")


def test_bad_measured_files(tmp_path, paper):
    m = tmp_path / "m.csv"
    m.write_text("configuration,x,y\nCFG1,0,0\n")
    with pytest.raises(ConfigFileError, match="needs columns configuration,x,y,z"):
        load_measured(m, paper.names)
    m.write_text("configuration,x,y,z\nCFG99,0,0,1\n")
    with pytest.raises(ConfigFileError, match="CFG99: unknown configuration"):
        load_measured(m, paper.names)
    m.write_text("configuration,x,y,z\nCFG1,0,nan,1\n")
    with pytest.raises(ConfigFileError, match="finite"):
        load_measured(m, paper.names)
    m.write_text("configuration,x,y,z\nCFG1,0,0,1\nCFG1,0,0,1\n")
    with pytest.raises(ConfigFileError, match="measured twice"):
        load_measured(m, paper.names)
    m.write_text("configuration,x,y,z,unit\nCFG1,0,0,1,ft\n")
    with pytest.raises(ConfigFileError, match="unknown unit 'ft'"):
        load_measured(m, paper.names)


def test_parse_orders():
    assert parse_orders(None) is None and parse_orders("0") == ()
    assert parse_orders("1-3,8,2") == (1, 2, 3, 8)
    with pytest.raises(ValueError, match="--orders"):
        parse_orders("5-2")
    with pytest.raises(ValueError, match="--orders"):
        parse_orders("a")


def test_example_measured_file_parses(paper):
    from pathlib import Path

    tips = load_measured(Path(__file__).parent / "data" / "measured_example.csv", paper.names)
    assert list(tips) == paper.names
    # CFG 1 is unactuated: the tip is straight above the base at 0.30 + 0.28 + 0.26 m, plus (3, -4, 0) cm
    np.testing.assert_allclose(tips["CFG1"], [0.03, -0.04, 0.84], atol=1e-15)


def test_every_failed_fold_is_shown_and_the_means_say_over_which_folds(octarm, paper):
    """An outlier of 30 cm in CFG10 makes the leave-one-out fits that see it fail: each failed
    fold is listed with its status, in-sample RMS and held-out error, and the 'after' means are
    given over every fold and over the ok folds, as recomputed here from independent fits."""
    from ccik.calibrate import Measurements
    from ccik.compare.calibrated import LEAVE_ONE_OUT_PARAMETERS, calibrated_comparison
    from ccik.compare.report import text_report

    Q = configuration_lengths(octarm, paper)
    tips = np.array([ref.to_numpy(ref.tip_pose(q, octarm.geometry))[:3, 3] for q in Q]) + [0.03, -0.04, 0.0]
    tips[paper.names.index("CFG10")] += [0.0, 0.0, 0.3]
    res = run_comparison(octarm, paper, measured=dict(zip(paper.names, tips)), models="allen", stability=False,
                         cost=False, orders=(), variants=False, sensitivity=False)
    res.calibrated = cal = calibrated_comparison(res)
    P = np.array([c.pressures for c in paper.configurations])
    fits = []
    for k in range(len(P)):  # the folds, fitted here independently of the table's code
        train = [j for j in range(len(P)) if j != k]
        r = ccik.calibrate(octarm, Measurements(pressures=P[train], tip_positions=tips[train]), model="allen",
                           parameters=LEAVE_ONE_OUT_PARAMETERS, base_pose=np.eye(4), cv_folds=0)
        fits.append((r, float(np.linalg.norm(r.predict(pressures=P[k:k + 1])[0] - tips[k]))))
    failed = [k for k, (r, _) in enumerate(fits) if not r.ok]
    assert failed and len(failed) < len(fits)  # some folds fail, some do not
    text = text_report(res)
    assert f"Allen: {len(fits) - len(failed)} of {len(fits)} folds ok" in text
    for k, (r, err) in enumerate(fits):
        line = f"FAILED fold, {paper.names[k]} held out: status {r.status}, in-sample RMS {r.rms_after * 1e3:.3g} mm, " \
               f"held-out error {err * 100:.2f} cm"
        assert (line in text) == (k in failed), line
    errors = np.array([e for _, e in fits])
    ok = np.array([r.ok for r, _ in fits])
    assert cal.table["allen"]["Total"] == pytest.approx(errors.mean(), rel=1e-9)
    assert cal.table_ok["allen"]["Total"] == pytest.approx(errors[ok].mean(), rel=1e-9)
    assert f"{errors.mean() * 100:6.2f}! [{errors[ok].mean() * 100:6.2f}]" in text  # '!': includes failed folds
    folds = res.to_dict()["calibrated"]["folds"]["allen"]
    assert [f["ok"] for f in folds] == ok.tolist() and len(folds) == len(fits)


def _folds(model, oks, errors):
    from ccik.compare.calibrated import Fold

    return [Fold(model, [f"CFG{k + 1}"], ok, "converged" if ok else "residual_above_noise", "m", 0.01, [e])
            for k, (ok, e) in enumerate(zip(oks, errors))]


def test_after_means_of_failed_folds_are_marked_and_a_model_with_every_fold_failed_is_named():
    from ccik.compare.calibrated import CalibratedComparison

    folds = {"godage": _folds("godage", [False] * 3, [0.10, 0.11, 0.12]),
             "allen": _folds("allen", [True, False, True], [0.001, 0.2, 0.003]),
             "jones": _folds("jones", [True] * 3, [0.001, 0.002, 0.003])}
    mean = {m: {"Total": float(np.mean([f.errors[0] for f in fs]))} for m, fs in folds.items()}
    ok_mean = {m: {"Total": float(np.mean([f.errors[0] for f in fs if f.ok])) if any(f.ok for f in fs) else math.nan}
               for m, fs in folds.items()}
    cal = CalibratedComparison(configurations=["CFG1", "CFG2", "CFG3"], method="leave-one-out", folds=folds,
                               errors={m: np.array([f.errors[0] for f in fs]) for m, fs in folds.items()},
                               table=mean, table_ok=ok_mean, before={m: {"Total": 0.05} for m in folds})
    rows = {line.split()[0]: line for line in cal.text(["Total"]).splitlines()[2:5]}
    assert "11.00! [   n/a]" in rows["godage"]  # every fold failed: its mean is marked, not shown as valid
    assert f"{100 * np.mean([0.001, 0.2, 0.003]):6.2f}! [  0.20]" in rows["allen"]
    assert "  0.20 [  0.20]" in rows["jones"] and "!" not in rows["jones"]
    text = cal.text(["Total"])
    assert "godage: 0 of 3 folds ok; every fold FAILED: no calibrated result" in text
    assert "'!': this 'after' mean includes folds whose calibration FAILED" in text
    assert cal.all_failed == ["godage"]
    d = cal.to_dict()
    assert d["all_folds_failed"] == ["godage"]
    assert d["after_includes_failed_folds"] == {"godage": True, "allen": True, "jones": False}


def test_compare_exits_non_zero_when_every_fold_of_a_model_fails(monkeypatch, capsys):
    """The command's verdict on a comparison whose every godage fold failed: exit 1, one line naming
    the model; the tables are still printed."""
    import ccik.compare as compare_pkg
    import ccik.compare.calibrated as calibrated_mod
    from ccik.compare.calibrated import CalibratedComparison

    folds = {"godage": _folds("godage", [False] * 2, [0.1, 0.1])}

    def fake(result, data=None, parameters=None, progress=None):
        return CalibratedComparison(["CFG1", "CFG2"], "leave-one-out", folds, {"godage": np.array([0.1, 0.1])},
                                    {"godage": {"Total": 0.1}}, {"godage": {"Total": math.nan}},
                                    {"godage": {"Total": 0.05}})

    monkeypatch.setattr(calibrated_mod, "calibrated_comparison", fake)
    real = compare_pkg.run_comparison
    monkeypatch.setattr(compare_pkg, "run_comparison",
                        lambda *a, **k: real(*a, **{**k, "stability": False, "cost": False, "orders": (),
                                                    "variants": False, "sensitivity": False, "gravity": False}))
    from pathlib import Path

    measured = Path(__file__).parent / "data" / "measured_example.csv"
    code = main(["compare", "--measured", str(measured), "--calibrate", "--model", "godage", "--order", "2",
                 "--quick", "--orders", "0"])
    err = capsys.readouterr().err
    assert code == 1
    errors = [ln for ln in err.splitlines() if ln.startswith("ccik: error:")]
    assert len(errors) == 1 and "every calibration fold failed for godage (2 of 2: residual_above_noise)" in errors[0]
    folds["godage"][0] = _folds("godage", [True], [0.1])[0]  # one fold ok: a warning, exit 0
    assert main(["compare", "--measured", str(measured), "--calibrate", "--model", "godage", "--order", "2",
                 "--quick", "--orders", "0"]) == 0
    assert "1 of 2 calibration folds of godage failed" in capsys.readouterr().err


def test_a_model_whose_every_calibration_was_refused_shows_nothing_and_is_not_a_failed_run():
    from ccik.compare.calibrated import CalibratedComparison, Fold

    refused = [Fold("jones", [f"CFG{k}"], False, "raised", "Jacobian not finite", math.nan, [math.nan])
               for k in (1, 2)]
    cal = CalibratedComparison(["CFG1", "CFG2"], "leave-one-out", {"jones": refused},
                               {"jones": np.array([math.nan, math.nan])}, {"jones": {"Total": math.nan}},
                               {"jones": {"Total": math.nan}}, {"jones": {"Total": 0.05}})
    assert cal.all_failed == [] and "jones" in cal.failures
    row = cal.text(["Total"]).splitlines()[2]
    assert "n/a" in row and "!" not in row


# ==================================================================================================
# The statements of the report (ccik.compare.differences) follow the run's numbers. Expectations
# are computed independently: from the seed's table with one entry changed, from hand-built
# timings, from a denser order scan, from the 50-digit arc, from lengths written out by hand in
# another unit.
# ==================================================================================================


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
