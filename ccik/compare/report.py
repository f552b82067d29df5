"""Plain-text tables for stdout and the Markdown report of a ComparisonResult."""

from __future__ import annotations

import math
from pathlib import Path

from .configs import input_text
from .differences import PAPER_TABLE3_CM, differences  # noqa: F401  (PAPER_TABLE3_CM: the seed's Table III)
from .orders import THRESHOLDS, order_text
from .stability import EPS, digits_lost


def _e(x, unit: str = "") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.1e}{unit}"


def _table(header: list[str], rows: list[list[str]], first_width: int | None = None) -> list[str]:
    widths = [max(len(str(r[i])) for r in [header] + rows) for i in range(len(header))]
    if first_width:
        widths[0] = max(widths[0], first_width)
    fmt = lambda r: "  ".join(str(c).ljust(widths[0]) if i == 0 else str(c).rjust(widths[i])  # noqa: E731
                              for i, c in enumerate(r))
    return [fmt(header), "  ".join("-" * w for w in widths)] + [fmt(r) for r in rows]


def _status(s: str) -> str:
    return "ok" if s == "ok" else ("raised/" + s.split("(")[-1].rstrip(")") if "raised" in s else s)


def _display_path(source: str) -> str:
    """A configuration file's path relative to the working directory when it is inside it."""
    try:
        return str(Path(source).resolve().relative_to(Path.cwd().resolve()))
    except (ValueError, OSError):
        return source


def _given_head(cs) -> str:
    kinds = {c.pressures is not None for c in cs.configurations}
    return "pressures" if kinds == {True} else ("lengths as given" if kinds == {False} else "pressures or lengths")


def configuration_lines(result) -> list[str]:
    cs = result.configs
    rows = []
    for c, q, straight in zip(cs.configurations, result.lengths, result.accuracy.jones_straight_sections):
        rows.append([c.name, c.group, input_text(c, cs),
                     " ".join(f"{v:.4f}" for v in q), ",".join(straight) or "-"])
    return _table(["config", "group", _given_head(cs), "actuator lengths [m]", "Jones straight limit in"], rows)


def accuracy_lines(result) -> list[str]:
    acc, names = result.accuracy, result.accuracy.configurations
    out = ["Distance of each model's tip from the exact constant-curvature arc (50-digit reference) [m]"]
    out += _table(["config"] + [result.label(m) for m in acc.from_exact],
                  [[n] + [_e(acc.from_exact[m][i]) for m in acc.from_exact] for i, n in enumerate(names)])
    out += ["", "Pairwise distances between the models' tips [m]"]
    pairs = list(acc.pairwise)
    heads = [" vs ".join(result.label(m).split(" (")[0] for m in p.split(" vs ")) for p in pairs]
    rows = [[n] + [_e(acc.pairwise[p][i]) for p in pairs] for i, n in enumerate(names)]
    out += _table(["config"] + heads, rows + [["max"] + [_e(acc.pairwise[p].max()) for p in pairs]])
    out += ["", "Table III layout: mean distance from the exact arc [m]"]
    cols = result.columns
    out += _table(["model"] + cols, [[result.label(m)] + [_e(acc.table_exact[m][c]) for c in cols]
                                     for m in acc.table_exact])
    return out


def measured_lines(result) -> list[str]:
    ms = result.measured
    if ms is None:
        return []
    cols = result.columns
    out = list(ms.warnings) + [f"Table III: average Euclidean error against the measured tips [cm] "
           f"({len(ms.configurations)} configurations measured"
           + (f"; missing {', '.join(ms.missing)}" if ms.missing else "") + ")"]
    out += _table(["model"] + cols, [[result.label(m)] + [f"{ms.table[m][c] * 100:.2f}" for c in cols]
                                     for m in ms.table])
    out += ["", "Per configuration [cm]"]
    out += _table(["config"] + [result.label(m) for m in ms.errors],
                  [[n] + [f"{ms.errors[m][i] * 100:.2f}" for m in ms.errors] for i, n in enumerate(ms.configurations)])
    return out


def stability_lines(result) -> list[str]:
    st = result.stability
    if st is None:
        return []
    labels = list(st.points)
    out = [f"Stability towards straight: relative error against the 50-digit arc (ε = {EPS:.1e}); "
           "δ = actuator length difference in every section"
           + (f" (δ = {', '.join(f'{d:.0e}' for d in st.skipped)} m left out: they need a non-positive "
              "actuator length on this robot)" if st.skipped else "")]
    out += [line for line in forms_legend(result) if line]
    for what in ("fk", "jacobian"):
        out += ["", ("tip position" if what == "fk" else "Jacobian") + " relative error (digits lost, for the exact-arc models only: "
                "Godage's and Walker-Frazelle's error is mostly their approximation's, not rounding)"]
        rows = []
        for k, delta in enumerate(st.distances):
            row = [f"{delta:.0e}" if delta else "0 (equal)"]
            for lab in labels:
                p = st.points[lab][k]
                status = getattr(p, f"{what}_status")
                if status != "ok":
                    row.append(_status(status))
                else:
                    err = getattr(p, f"{what}_error")
                    row.append(f"{err:.1e}" if lab in APPROXIMATIONS
                               else f"{err:.1e} ({getattr(p, what + '_digits_lost'):.1f})")
            rows.append(row)
        out += _table(["δ [m]"] + [_label(result, lab) for lab in labels], rows)
    if st.bend_offset:
        out += ["", "tip error [m] (max norm), beside the effect of the sections' lateral offsets (1 − cos θ)/κ on "
                "the tip: a model whose error equals it has lost those offsets entirely"]
        rows = []
        for k, delta in enumerate(st.distances):
            row = [f"{delta:.0e}" if delta else "0 (equal)", _e(st.bend_offset[k])]
            for lab in labels:
                err = st.tip_error_m(lab)[k]
                row.append(_e(err) if math.isfinite(err) else _status(st.points[lab][k].fk_status))
            rows.append(row)
        out += _table(["δ [m]", "lateral offsets"] + [_label(result, lab) for lab in labels], rows)
    return out


def forms_legend(result) -> list[str]:
    """What each Jones and Allen line of the sweep evaluates."""
    from .forms import ALLEN_PRINTED, JONES_REWRITTEN

    st = result.stability
    lines = []
    if "jones" in st.points and JONES_REWRITTEN in st.points:
        lines.append(f"{result.sweep_label('jones')} = ccik's jones: eq. 1's lateral offset (1 − cos sκ)/κ as printed "
                     f"(radicand g as a sum of squares); {result.sweep_label(JONES_REWRITTEN)}: the same with "
                     "1 − cos sκ = 2 sin²(sκ/2); Jones (printed radicand): g also as printed, l1² + l2² + l3² − "
                     "l1·l2 − l2·l3 − l1·l3. All three take the straight limit at exactly equal lengths.")
    if "allen" in st.points and ALLEN_PRINTED in st.points:
        lines.append(f"{result.sweep_label(ALLEN_PRINTED)}: eq. 10 literally, θ = √(u² + v²), ζ = sin θ/θ, "
                     f"γ = (cos θ − 1)/θ² (0/0 at θ = 0); {result.sweep_label('allen')} = ccik's allen: ζ and γ "
                     "as series in θ² near 0, closed forms in sin(θ/2) above.")
    return lines


def radicand_lines(result) -> list[str]:
    rs = result.radicand
    if rs is None:
        return []
    out = [f"{result.sweep_label(rs.label)} evaluated literally (no finiteness check) at {len(rs.distances)} "
           "distances: tip error [m] against the 50-digit arc, beside the lateral offsets' effect"]
    rows = []
    for d, e, o in zip(rs.distances, rs.tip_error, rs.lateral_offset):
        rows.append([f"{d:.2e}", "NaN" if not math.isfinite(e) else f"{e:.1e}", f"{o:.1e}",
                     "-" if not math.isfinite(e) or o <= 0 else f"{e / o:.3g}"])
    out += _table(["δ [m]", "tip error [m]", "lateral offsets [m]", "error / offsets"], rows)
    return out


def order_geometry_lines(result) -> list[str]:
    og = result.order_geometry
    if og is None:
        return []
    out = [f"Godage's {og.column} mean distance from the exact arc [cm] by order, with the actuator radius and the "
           "arm's length scaled (rest length, limits and gain together)"]
    rows = [[f"radius ×{a:g}, length ×{b:g}"] + [f"{m[o] * 100:.2f}" for o in og.orders]
            for (a, b), m in og.means.items()]
    out += _table(["geometry"] + [f"N={o}" for o in og.orders], rows)
    return out


def calibrated_lines(result) -> list[str]:
    """Table III after calibration, with every failed fold (ccik.compare.calibrated)."""
    cal = getattr(result, "calibrated", None)
    if cal is None:
        return []
    return cal.text(result.columns).rstrip("\n").split("\n")


def _label(result, lab: str) -> str:
    return result.sweep_label(lab)


def cost_lines(result) -> list[str]:
    cs = result.cost
    if cs is None:
        return []
    out = [f"Cost of the compiled FK (C, fk_batch) on {cs.n_configs} random in-limit configurations, models "
           f"interleaved in {cs.rounds} rounds [ns per configuration]; instructions of the expression graphs"]
    rows = []
    rank = {m: k + 1 for k, group in enumerate(cs.ranking()) for m in group}
    for m, c in sorted(cs.models.items(), key=lambda mc: mc[1].fk_ns):
        rows.append([result.label(m), f"{c.fk_ns:.0f}", f"{c.fk_ns_p25:.0f}-{c.fk_ns_p75:.0f}",
                     f"{100 * c.spread:.0f} %", str(rank[m]), str(c.fk_operations), str(c.fk_jacobian_operations)])
    out += _table(["model", "fk median", "p25-p75", "IQR/median", "rank", "ops fk", "ops fk+J"], rows)
    if result.machine:
        out += [f"machine: {result.machine.get('cpu')}, {result.machine.get('cores')} cores, "
                f"Python {result.machine.get('python')} (timings on a shared machine vary by 10-20 % between runs)"]
    out += [f"rank: models share a rank unless one was faster in at least 80 % of the paired rounds. "
            f"ops: instructions the generated C executes (machine-independent). Time through a Python call "
            f"is not shown: it measures call overhead, not the model."]
    return out


def orders_lines(result) -> list[str]:
    st = result.orders
    if st is None:
        return []
    out = ["Godage against its truncation order N: largest tip distance from the exact arc on the configurations"
           + (f" and on the {st.n_corners} workspace corners (one or two actuators at full extension per section)"
              if st.workspace_max_error else "")]
    header = ["N", "max error [m]", "mean error [m]"]
    if st.workspace_max_error:
        header += ["workspace max [m]"]
    header += ["ops fk", "ops fk+J"]
    timed = bool(st.fk_batch_ns)
    if timed:
        header += ["fk in C [ns]", "p25-p75"]
    rows = []
    for k, n in enumerate(st.orders):
        row = [str(n), _e(st.max_error[k]), _e(st.mean_error[k])]
        if st.workspace_max_error:
            row += [_e(st.workspace_max_error[k])]
        row += [str(st.fk_operations[k]), str(st.operations[k])]
        if timed:
            row += [f"{st.fk_batch_ns[k]:.0f}", f"{st.fk_batch_p25[k]:.0f}-{st.fk_batch_p75[k]:.0f}"]
        rows.append(row)
    out += _table(header, rows)
    out += ["configurations: " + ", ".join(f"order for {k}: {order_text(st, v)}" for k, v in THRESHOLDS.items())]
    if st.workspace_max_error:
        out += ["workspace corners: " + ", ".join(f"order for {k}: {order_text(st, v, workspace=True)}"
                                                 for k, v in THRESHOLDS.items())]
    if timed:
        out += [orders_monotone_note(st)]
    return out


def orders_monotone_note(st) -> str:
    """Whether the timings follow the instruction counts, and why they need not."""
    ops, ns = st.fk_operations, st.fk_batch_ns
    inversions = [(st.orders[k], st.orders[k + 1]) for k in range(len(ns) - 1) if ns[k + 1] < ns[k]]
    ops_inv = [(st.orders[k], st.orders[k + 1]) for k in range(len(ops) - 1) if ops[k + 1] < ops[k]]
    text = (f"Timed on {st.n_timing_configs} random configurations, orders interleaved in {st.timing_rounds} rounds. "
            f"Instruction count {'non-decreasing' if not ops_inv else 'decreasing at ' + str(ops_inv)} in N; it grows "
            "in steps because an odd order adds terms to only some of the series (d0 + 2k ≤ N). ")
    if inversions:
        overlap = [(a, b) for a, b in inversions
                   if st.fk_batch_ns[st.orders.index(b)] >= st.fk_batch_p25[st.orders.index(a)]
                   or st.fk_batch_ns[st.orders.index(a)] <= st.fk_batch_p75[st.orders.index(b)]]
        text += ("Median time decreases at N = " + ", ".join(f"{a}→{b}" for a, b in inversions) + "; "
                 + ("at each, one median lies inside the other's p25-p75 range" if len(overlap) == len(inversions)
                    else f"at {', '.join(f'{a}→{b}' for a, b in overlap)} one median lies inside the other's "
                         "p25-p75 range" if overlap else "no such median lies inside the other's p25-p75 range")
                 + (f", at {', '.join(f'{a}→{b}' for a, b in inversions if (a, b) not in overlap)} it does not"
                    if overlap and len(overlap) < len(inversions) else "") + ". ")
    else:
        text += "Median time is non-decreasing in N. "
    text += ("These timings come from their own harness (the Godage orders interleaved with each other in "
             f"{st.timing_rounds} rounds); the cost table times the compared models interleaved with each other, "
             "so the same order can differ between the two tables: compare times only within one table.")
    return text


def _order(order) -> str:
    return "not reached in the scanned orders" if order is None else f"N = {order}"


APPROXIMATIONS = ("godage", "walker_frazelle")  # models that are not the exact arc


def summary_lines(result) -> list[str]:
    f = result.findings()
    out = ["Findings"]
    if "jones_vs_allen_max_m" in f:
        out.append(f"- Jones vs Allen, all configurations: max tip distance {f['jones_vs_allen_max_m']:.1e} m")
    straight = [n for n, s in f["jones_straight_sections"].items() if s]
    if straight and "jones" in result.model_options:
        out.append(f"- Jones took its exact straight limit (l1 = l2 = l3 exactly) in {', '.join(straight)}; "
                   "its Jacobian raises SingularConfigurationError there")
    if "stability_worst" in f:
        for lab, w in f["stability_worst"].items():
            fk, jac = w["fk"], w["jacobian"]
            sing = w["singular_at_m"]
            if lab in APPROXIMATIONS:  # their error is mostly the approximation's, not rounding: no "digits lost"
                out.append(f"- {_label(result, lab)}: largest relative error of the approximation (not rounding) "
                           f"tip {fk[0]:.1e} (δ = {fk[1]:.0e} m), Jacobian {jac[0]:.1e} (δ = {jac[1]:.0e} m)"
                           + (f"; singular at δ = {', '.join(f'{d:.0e}' if d else '0 (equal)' for d in sing)} m"
                              if sing else ""))
                continue
            out.append(f"- {_label(result, lab)}: worst relative rounding error tip {fk[0]:.1e} ({digits_lost(fk[0]):.1f} "
                       f"digits lost, δ = {fk[1]:.0e} m), Jacobian {jac[0]:.1e} ({digits_lost(jac[0]):.1f} digits "
                       f"lost, δ = {jac[1]:.0e} m)"
                       + (f"; singular at δ = {', '.join(f'{d:.0e}' if d else '0 (equal)' for d in sing)} m"
                          if sing else ""))
    if "godage_order_for" in f:
        out.append("- Godage order needed on these configurations: "
                   + ", ".join(f"{k}: {order_text(result.orders, v)}" for k, v in THRESHOLDS.items()))
    if "godage_order_for_workspace" in f:
        out.append("- Godage order needed on the workspace corners: "
                   + ", ".join(f"{k}: {order_text(result.orders, v, workspace=True)}" for k, v in THRESHOLDS.items()))
    out.append(f"- computed in {result.runtime_s:.1f} s (figures not included)")
    return out


def variants_lines(result) -> list[str]:
    out = []
    sp = result.spans
    if sp is not None:
        out += [f"Walker-Frazelle's interpolation span: ccik's π/3 against the seed's printed eq. 15 (1 rad); "
                f"{sp.n_random} random in-limit configurations"]
        rows = [[lab, f"{math.degrees(v.direction_error_max):.2f}", _e(v.tip_error_max), _e(v.tip_error_mean),
                 _e(v.config_tip_error_max)] for lab, v in sp.spans.items()]
        out += _table(["span", "max direction error [deg]", "max tip error [m]", "mean tip error [m]",
                       "max on the configurations [m]"], rows)
    ja = result.jones_arcs
    if ja is not None:
        out += ["", "Jones with the n-disk arc length of eq. 2 (every section given n disks): tip distance from "
                "the exact arc of a continuous backbone (Allen) on the configurations [m]"]
        cols = [f"{form}, n={n}" for n in ja.disk_counts for form in ja.distance]
        rows = [[name] + [_e(ja.distance[form][n][i]) for n in ja.disk_counts for form in ja.distance]
                for i, name in enumerate(result.accuracy.configurations)]
        out += _table(["config"] + cols, rows)
    return out


def sensitivity_lines(result) -> list[str]:
    se = result.sensitivity
    if se is None:
        return []
    cols = result.columns
    out = ["Sensitivity to the illustrative geometry: Table III means of the tip distance from the exact arc [m] "
           "with one part of the geometry ×0.9 / ×1.1; last column: mean (max) displacement of the exact tip"]
    rows = [["nominal", result.label(m)] + [_e(se.nominal[m][c]) for c in cols] + ["-"] for m in se.models]
    for (part, f), table in se.distance.items():
        for m in se.models:
            rows.append([f"{part} ×{f:g}", result.label(m)] + [_e(table[m][c]) for c in cols]
                        + [f"{_e(se.exact_shift_mean[(part, f)])} ({_e(se.exact_shift_max[(part, f)])})"])
    out += _table(["geometry", "model"] + cols + ["exact tip moves [m]"], rows)
    if se.measured:
        out += ["", "Same variants, Table III against the measured tips [cm]"]
        rows = [["nominal", result.label(m)] + [f"{se.nominal_measured[m][c] * 100:.2f}" for c in cols]
                for m in se.nominal_measured]
        for (part, f), table in se.measured.items():
            rows += [[f"{part} ×{f:g}", result.label(m)] + [f"{table[m][c] * 100:.2f}" for c in cols] for m in table]
        out += _table(["geometry", "model"] + cols, rows)
    return out


def differences_lines(result) -> list[str]:
    items = differences(result)
    if not items:
        return []
    return ["Where this reproduction and the paper differ (computed in this run)"] + [
        f"- {s.title}: {s.text}" for s in items]


from .gravity import gravity_lines  # noqa: E402  (the rod model's section)


def text_report(result, prose: bool = True) -> str:
    """Everything as plain-text tables (what `ccik compare` prints); prose=False leaves out the
    Findings and the differences (report.md gives them as text above its tables)."""
    sections = [
        [f"ccik compare: robot {result.robot}, configurations {result.configs.name} "
         f"({_display_path(result.configs.source)})"
         + (f": {result.configs.description}" if result.configs.source == "<sampled>" else ""),
         f"models: " + ", ".join(result.label(m) for m in result.model_options)],
        configuration_lines(result), accuracy_lines(result), measured_lines(result), calibrated_lines(result),
        stability_lines(result),
        radicand_lines(result), cost_lines(result), orders_lines(result), order_geometry_lines(result),
        variants_lines(result), sensitivity_lines(result), gravity_lines(getattr(result, "gravity", None)),
    ] + ([summary_lines(result), differences_lines(result)] if prose else [])
    return "\n\n".join("\n".join(s) for s in sections if s) + "\n"


def _given(cs) -> str:
    kinds = {c.pressures is not None for c in cs.configurations}
    return " and ".join(["pressures in " + cs.pressure_unit] * (True in kinds)
                        + ["actuator lengths in " + cs.length_unit] * (False in kinds))


def markdown_report(result, figures: dict[str, str]) -> str:
    """report.md: the findings in prose, the figures, and the tables (as preformatted text)."""
    f = result.findings()
    layout = ", ".join(f"{s.name or i}: actuator k at {math.degrees(s.offset):g}° + (k−1)·120°"
                       for i, s in enumerate(result.robot_object.sections)) if result.robot_object else ""
    md = [f"# Model comparison: {result.robot}", "",
          f"Robot: {result.robot_description or result.robot}. Configurations: `{_display_path(result.configs.source)}` "
          f"({len(result.configs.configurations)}, " + _given(result.configs) + "). "
          + (f"{result.configs.description}. " if result.configs.source == "<sampled>" else "") +
          f"Models: {', '.join(result.label(m) for m in result.model_options)}. "
          "Every distance is against the exact constant-curvature arc, computed independently in "
          "mpmath at 50 digits (`ccik.truth.exact_arc`), unless it says measured.", "",
          f"Assumed muscle layout ({layout}): the seed gives neither the geometry nor the layout; where the "
          "geometry is illustrative, the section 'The geometry is assumed' below and the sensitivity table say "
          "how much the numbers depend on it.", "",
          "## Where this reproduction and the paper differ", "",
          "Each statement is computed in this run from the numbers it quotes.", ""]
    for st in differences(result):
        md += [f"- **{st.title}.** {st.text}", ""]
    md += ["## Findings", ""]
    md += [line for line in summary_lines(result)[1:]]
    md += ["", "Jones's singular path: where a section's three actuator lengths are exactly equal (every "
           "section of the pure-elongation configurations, and the unactuated sections of the others), "
           "the published formula is 0/0; ccik's `jones` model then evaluates the exact straight limit "
           "(a translation along z by the mean length), so its tip is exact there, while its Jacobian, "
           "which does not exist there in the published form, raises `SingularConfigurationError`.", ""]
    if result.measured is not None and result.measured.warnings:
        md += [f"**{w[0].upper() + w[1:]}.**" for w in result.measured.warnings] + [""]
    if result.measured is None:
        md += ["No measured tips were given (the seed reports only averages), so Table III is shown "
               "against the exact arc; pass `--measured FILE` for the errors against measurements.", ""]
    if result.stability is not None:
        md += ["Reading the stability sweep: errors are relative to the largest entry of the reference "
               "(for the tip, about the arm's reach). Near straight, the bent part of the tip position "
               "is proportional to δ, so an error that falls in proportion to δ means that part is lost "
               "entirely: (1 − cos sκ)/κ rounds to 0 and the section loses its lateral offset (its rotation is kept; "
               "the third panel and table show it in metres). For Godage and "
               "Walker-Frazelle the error also contains their approximation error, which is not a "
               "rounding effect. Jones and Allen are each swept in two evaluations of the same formula, as printed "
               "and rewritten (the legend under the sweep's heading says which is which): what the two share is "
               "intrinsic to the model, what differs is evaluation order.", ""]
    titles = {"backbones": "Backbones of every configuration, four models overlaid, tip deviations magnified",
              "accuracy": "Distance from the exact arc by model and Table III group, beside the seed's Table III",
              "stability": "Stability towards straight against the 50-digit reference",
              "godage_orders": "Godage: accuracy and cost against the truncation order",
              "walker_frazelle_direction": "Walker-Frazelle: error against the bending direction",
              "sensitivity": "Table III means with the geometry changed by ±10 %"}
    for key, path in figures.items():
        md += [f"## {titles.get(key, key)}", "", f"![{titles.get(key, key)}]({path})", ""]
    md += ["## Tables", "", "```text", text_report(result, prose=False).rstrip(), "```", ""]
    return "\n".join(md)


def write_report(result, out_dir: str | Path, figures: dict[str, str]) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "report.md"
    path.write_text(markdown_report(result, figures))
    return path
