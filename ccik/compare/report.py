"""Plain-text tables for stdout and the Markdown report of a ComparisonResult."""

from __future__ import annotations

import math
from pathlib import Path

from .configs import pressure_text
from .orders import THRESHOLDS
from .stability import EPS, digits_lost

DISPLAY_PLAIN = {"jones": "Jones", "godage": "Godage", "allen": "Allen", "walker_frazelle": "Walker-Frazelle"}
PAPER_TABLE3_CM = {  # the seed's Table III (errors against the OctArm measurements), for reference
    "jones": (3.5, 5.3, 6.8, 6.3), "walker_frazelle": (3.3, 5.0, 8.0, 7.1),
    "godage": (3.6, 2.7, 13.1, 9.9), "allen": (3.5, 5.3, 6.8, 6.3),
}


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


def configuration_lines(result) -> list[str]:
    cs = result.configs
    rows = []
    for c, q, straight in zip(cs.configurations, result.lengths, result.accuracy.jones_straight_sections):
        rows.append([c.name, c.group, pressure_text(c.pressures_in_unit, cs.pressure_unit, cs.muscles),
                     " ".join(f"{v:.4f}" for v in q), ",".join(straight) or "-"])
    return _table(["config", "group", "pressures", "actuator lengths [m]", "Jones straight limit in"], rows)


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
    out = [f"Table III: average Euclidean error against the measured tips [cm] "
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
           "δ = actuator length difference in every section"]
    for what in ("fk", "jacobian"):
        out += ["", ("tip position" if what == "fk" else "Jacobian") + " relative error (digits lost)"]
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
                    row.append(f"{err:.1e} ({getattr(p, what + '_digits_lost'):.1f})")
            rows.append(row)
        out += _table(["δ [m]"] + [_label(result, lab) for lab in labels], rows)
    return out


def _label(result, lab: str) -> str:
    return result.label(lab) if lab in result.model_options else lab.replace("jones", "Jones")


def cost_lines(result) -> list[str]:
    if not result.cost:
        return []
    out = ["Cost through the compiled path [ns per evaluation, median (p5-p95)]"]
    rows = []
    for m, c in result.cost.items():
        rows.append([result.label(m)] + [f"{s['median']:.0f} ({s['p5']:.0f}-{s['p95']:.0f})"
                                         for s in (c.fk, c.fk_jacobian, c.fk_batch)])
    out += _table(["model", "fk (Python call)", "fk_jacobian (Python call)", "fk in C (fk_batch)"], rows)
    return out


def orders_lines(result) -> list[str]:
    st = result.orders
    if st is None:
        return []
    out = ["Godage against its truncation order N: tip distance from the exact arc on the configurations"]
    header = ["N", "max error [m]", "mean error [m]", "ops (fk+J)"]
    timed = bool(st.fk_ns)
    if timed:
        header += ["fk [ns]", "fk_jacobian [ns]", "fk in C [ns]"]
    rows = []
    for k, n in enumerate(st.orders):
        row = [str(n), _e(st.max_error[k]), _e(st.mean_error[k]), str(st.operations[k])]
        if timed:
            row += [f"{st.fk_ns[k]:.0f}", f"{st.fk_jacobian_ns[k]:.0f}", f"{st.fk_batch_ns[k]:.0f}"]
        rows.append(row)
    out += _table(header, rows)
    out += [", ".join(f"order for {k}: {_order(st.order_for(v))}" for k, v in THRESHOLDS.items())]
    return out


def _order(order) -> str:
    return "not reached in the scanned orders" if order is None else f"N = {order}"


def summary_lines(result) -> list[str]:
    f = result.findings()
    out = ["Findings"]
    out.append(f"- Jones vs Allen, all configurations: max tip distance {f['jones_vs_allen_max_m']:.1e} m")
    straight = [n for n, s in f["jones_straight_sections"].items() if s]
    if straight:
        out.append(f"- Jones took its exact straight limit (l1 = l2 = l3 exactly) in {', '.join(straight)}; "
                   "its Jacobian raises SingularConfigurationError there")
    if "stability_worst" in f:
        for lab, w in f["stability_worst"].items():
            fk, jac = w["fk"], w["jacobian"]
            sing = w["singular_at_m"]
            out.append(f"- {_label(result, lab)}: worst relative error tip {fk[0]:.1e} ({digits_lost(fk[0]):.1f} "
                       f"digits lost, δ = {fk[1]:.0e} m), Jacobian {jac[0]:.1e} ({digits_lost(jac[0]):.1f} digits "
                       f"lost, δ = {jac[1]:.0e} m)"
                       + ("; includes the model's approximation error" if lab in ("godage", "walker_frazelle") else "")
                       + (f"; singular at δ = {', '.join(f'{d:.0e}' if d else '0 (equal)' for d in sing)} m"
                          if sing else ""))
    if "godage_order_for" in f:
        out.append("- Godage order needed on these configurations: "
                   + ", ".join(f"{k}: {_order(v)}" for k, v in f["godage_order_for"].items()))
    out.append(f"- computed in {result.runtime_s:.1f} s (figures not included)")
    return out


def paper_table3_note(label=lambda m: m) -> str:
    """How the seed's Table III 'Total' relates to its group columns (1, 3 and 7 configurations)."""
    parts = []
    for m, (c1, c24, c511, total) in PAPER_TABLE3_CM.items():
        all11 = (c1 + 3 * c24 + 7 * c511) / 11
        actuated = (3 * c24 + 7 * c511) / 10
        parts.append(f"{label(m)}: printed {total}, mean of all 11 {all11:.2f}, mean of CFG 2-11 {actuated:.2f}")
    return ("The seed's Table III [cm] (CFG 1 / CFG 2-4 / CFG 5-11 / Total): "
            + "; ".join(f"{label(m)} {'/'.join(map(str, v))}" for m, v in PAPER_TABLE3_CM.items())
            + ". Recomputing its Total from its group means: " + "; ".join(parts)
            + ". The printed Total matches the mean over the ten actuated configurations (our 'Total w/o control' "
            "column), not the mean over all eleven (our 'Total' column), although the text says 'all "
            "configurations'. Both are reported.")


def text_report(result) -> str:
    """Everything as plain-text tables (what `ccik compare` prints)."""
    sections = [
        [f"ccik compare: robot {result.robot}, configurations {result.configs.name} ({result.configs.source})",
         f"models: " + ", ".join(result.label(m) for m in result.model_options)],
        configuration_lines(result), accuracy_lines(result), measured_lines(result), stability_lines(result),
        cost_lines(result), orders_lines(result), summary_lines(result),
    ]
    return "\n\n".join("\n".join(s) for s in sections if s) + "\n"


def markdown_report(result, figures: dict[str, str]) -> str:
    """report.md: the findings in prose, the figures, and the tables (as preformatted text)."""
    f = result.findings()
    md = [f"# Model comparison: {result.robot}", "",
          f"Robot: {result.robot_description or result.robot}. Configurations: `{result.configs.source}` "
          f"({len(result.configs.configurations)}, pressures in {result.configs.pressure_unit}). "
          f"Models: {', '.join(result.label(m) for m in result.model_options)}. "
          "Every distance is against the exact constant-curvature arc, computed independently in "
          "mpmath at 50 digits (`ccik.exact_arc`), unless it says measured.", "",
          "## Findings", ""]
    md += [line for line in summary_lines(result)[1:]]
    md += ["", "Jones's singular path: where a section's three actuator lengths are exactly equal (every "
           "section of the pure-elongation configurations, and the unactuated sections of the others), "
           "the published formula is 0/0; ccik's `jones` model then evaluates the exact straight limit "
           "(a translation along z by the mean length), so its tip is exact there, while its Jacobian, "
           "which does not exist there in the published form, raises `SingularConfigurationError`.", ""]
    if result.measured is None:
        md += ["No measured tips were given (the seed reports only averages), so Table III is shown "
               "against the exact arc; pass `--measured FILE` for the errors against measurements.", ""]
    if result.configs.name == "octarm_paper":
        md += paper_table3_note(lambda m: DISPLAY_PLAIN.get(m, m)), ""
    if result.stability is not None:
        md += ["Reading the stability sweep: errors are relative to the largest entry of the reference "
               "(for the tip, about the arm's reach). Near straight, the bent part of the tip position "
               "is proportional to δ, so an error that falls in proportion to δ means that part is lost "
               "entirely: (1 − cos sκ)/κ rounds to 0 and the section comes out straight. For Godage and "
               "Walker-Frazelle the error also contains their approximation error, which is not a "
               "rounding effect.", ""]
    titles = {"backbones": "Backbones of every configuration, four models overlaid",
              "accuracy": "Distance from the exact arc by model and Table III group",
              "stability": "Stability towards straight against the 50-digit reference",
              "godage_orders": "Godage: accuracy and cost against the truncation order"}
    for key, path in figures.items():
        md += [f"## {titles.get(key, key)}", "", f"![{titles.get(key, key)}]({path})", ""]
    md += ["## Tables", "", "```text", text_report(result).rstrip(), "```", ""]
    return "\n".join(md)


def write_report(result, out_dir: str | Path, figures: dict[str, str]) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "report.md"
    path.write_text(markdown_report(result, figures))
    return path
