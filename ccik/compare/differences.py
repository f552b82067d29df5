"""Where this reproduction and the seed paper differ, computed from a ComparisonResult.

Each statement is built from the numbers of the run it describes (never typed in), so a change of
robot, configurations or options changes it; the seed's own numbers (Table III, typed in from
the paper in PAPER_TABLE3_CM below) appear only where a statement compares against them. A
statement whose inputs the run did not compute (a part skipped, a model left out) is omitted.

The bound used throughout: a model's error against a measurement is |p_model − p_measured|, so
two models' errors on one configuration differ by at most the distance between their tips
(triangle inequality), and the mean error of model A exceeds that of an exact model by at most
A's mean distance from the exact arc.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .accuracy import table3
from .forms import ALLEN_PRINTED, GODAGE_SHAPE_MATRIX, JONES_REWRITTEN
from .stability import EPS, digits_lost

PAPER_TABLE3_CM = {  # the seed's Table III [cm] (CFG 1, CFG 2-4, CFG 5-11, Total)
    "jones": (3.5, 5.3, 6.8, 6.3), "walker_frazelle": (3.3, 5.0, 8.0, 7.1),
    "godage": (3.6, 2.7, 13.1, 9.9), "allen": (3.5, 5.3, 6.8, 6.3),
}
PAPER_ROUNDING_CM = 0.1  # the seed prints Table III to 0.1 cm
PAPER_COLUMNS = ("CFG 1", "CFG 2-4", "CFG 5-11", "Total")
PAPER_NAMES = {"jones": "Jones", "godage": "Godage", "allen": "Allen", "walker_frazelle": "Walker-Frazelle"}


@dataclass
class Statement:
    key: str
    title: str
    text: str
    numbers: dict = field(default_factory=dict)  # the run's numbers the text quotes, SI units


def _len(x: float) -> str:
    """A length [m] in a readable unit."""
    if not math.isfinite(x):
        return "n/a"
    a = abs(x)
    if a == 0:
        return "0 m"
    if a >= 1e-2:
        return f"{x * 100:.2f} cm"
    if a >= 1e-3:
        return f"{x * 1e3:.2f} mm"
    if a >= 1e-6:
        return f"{x * 1e6:.2f} µm"
    return f"{x:.1e} m"


def _is_paper(result) -> bool:
    return result.configs.name == "octarm_paper" and [g.title for g in result.configs.groups] == list(PAPER_COLUMNS[:3])


def _straight_rows(result) -> list[int]:
    """Configurations in which every section is straight (all lengths equal per section)."""
    n = result.robot_object.n_sections if result.robot_object is not None else len(result.lengths[0]) // 3
    return [i for i, s in enumerate(result.accuracy.jones_straight_sections) if len(s) == n]


def elongation_statement(result) -> Statement | None:
    rows = _straight_rows(result)
    acc = result.accuracy
    if not rows or len(acc.tips) < 2:
        return None
    names = [acc.configurations[i] for i in rows]
    pair = max(float(acc.pairwise[p][rows].max()) for p in acc.pairwise)
    exact = max(float(acc.from_exact[m][rows].max()) for m in acc.from_exact)
    numbers = {"configurations": names, "max_pairwise_m": pair, "max_from_exact_m": exact}
    text = (f"In {', '.join(names)} every section is straight (no bending: at rest or pure elongation). There every model is the "
            f"exact arc: the largest distance between any two models' tips is {pair:.1e} m and from the exact "
            f"arc {exact:.1e} m. So errors against any measurement can differ between models by at most "
            f"{pair:.1e} m on these rows.")
    if _is_paper(result):
        cfg1 = {m: PAPER_TABLE3_CM[m][0] for m in acc.tips if m in PAPER_TABLE3_CM}
        cfg24 = {m: PAPER_TABLE3_CM[m][1] for m in acc.tips if m in PAPER_TABLE3_CM}
        spread = max(cfg1.values()) - min(cfg1.values())
        spread24 = max(cfg24.values()) - min(cfg24.values())
        # Each printed mean is rounded to 0.1 cm, so two of them can differ by rounding by at most 0.1 cm.
        rounding = PAPER_ROUNDING_CM  # two values, each within half a step of the truth
        numbers.update(paper_cfg1_cm=cfg1, paper_cfg1_spread_cm=spread, paper_cfg24_cm=cfg24,
                       paper_cfg24_spread_cm=spread24, paper_rounding_bound_cm=rounding)
        godage_exact = None
        if result.orders is not None and "godage" in acc.tips:
            godage_exact = max(max(e[i] for i in rows) for e in result.orders.errors)
            numbers["godage_max_from_exact_all_orders_m"] = godage_exact
        fmt = lambda d: " / ".join(f"{PAPER_NAMES[m]} {v} cm" for m, v in d.items())  # noqa: E731
        text += (f" The seed's CFG 1 errors are {fmt(cfg1)}, a spread of {spread:.1f} cm. Every model is scored "
                 "against the same measured tip per configuration, so a shared measurement cannot give them "
                 "different errors here"
                 + (f", and rounding the printed means to {PAPER_ROUNDING_CM} cm can account for at most "
                    f"{rounding:.1f} cm" if spread > rounding + 1e-9 else
                    f"; rounding the printed means to {PAPER_ROUNDING_CM} cm can account for up to {rounding:.1f} cm")
                 + ". What is left is a geometry fitted per model or the seed's own implementations of the models."
                 f" The same holds for the seed's CFG 2-4 column ({fmt(cfg24)}, a spread of {spread24:.1f} cm), the "
                 "basis of its claim that Godage is better in elongation: Godage's truncated series is exact under "
                 "pure elongation at any order"
                 + (f" (ccik, every scanned order {min(result.orders.orders)}–{max(result.orders.orders)}: at most "
                    f"{godage_exact:.1e} m from the exact arc on these rows)" if godage_exact is not None else "")
                 + ", so no truncation order explains it.")
    return Statement("elongation", "Pure elongation: the models cannot differ", text, numbers)


def _group_means(result, errors: list[float]) -> dict[str, float]:
    return table3(np.asarray(errors), result.configs)


def godage_order_statement(result) -> Statement | None:
    st, acc = result.orders, result.accuracy
    if st is None or "godage" not in acc.from_exact or not _is_paper(result):
        return None
    col = "CFG 5-11"
    exact_model = next((m for m in ("jones", "allen") if m in PAPER_TABLE3_CM), "jones")
    gap = (PAPER_TABLE3_CM["godage"][2] - PAPER_TABLE3_CM[exact_model][2]) / 100  # [m]
    means = {o: _group_means(result, e)[col] for o, e in zip(st.orders, st.errors)}
    reproduce = [o for o in st.orders if means[o] >= gap]
    n = result.godage_order
    at_default = float(acc.table_exact["godage"][col])
    numbers = {"seed_gap_m": gap, "default_order": n, "default_mean_m": at_default,
               "default_max_m": float(acc.from_exact["godage"].max()),
               "orders_reproducing": reproduce, "highest_order_reproducing": max(reproduce) if reproduce else None,
               "mean_by_order_m": means}
    text = (f"The seed finds Godage much worse in bending ({PAPER_TABLE3_CM['godage'][2]} against "
            f"{PAPER_TABLE3_CM[exact_model][2]} cm on CFG 5-11, a gap of {gap * 100:.1f} cm) and does not give its "
            f"truncation order. Since Jones is the exact arc, Godage's mean error can exceed Jones's by at most "
            f"its mean distance from the exact arc. At ccik's order N = {n} that is {_len(at_default)} on CFG 5-11 "
            f"(at most {_len(numbers['default_max_m'])} on any configuration). ")
    if reproduce:
        top = max(reproduce)
        nxt = next((o for o in st.orders if o > top), None)
        if nxt is None:
            where = f"for every scanned order up to N = {top} ({_len(means[top])})"
        elif nxt == top + 1:
            where = f"only for N ≤ {top} (N = {top}: {_len(means[top])}; N = {nxt}: {_len(means[nxt])})"
        else:
            where = (f"for N ≤ {top} of the scanned orders (N = {top}: {_len(means[top])}; next scanned N = {nxt}: "
                     f"{_len(means[nxt])}; the threshold lies between {top} and {nxt}, orders in between were not "
                     "scanned)")
        numbers["next_scanned_order"] = nxt
        text += (f"A mean distance of at least {gap * 100:.1f} cm, needed for the seed's ranking, occurs {where}. "
                 f"If the seed's bending gap came from truncation alone, its Godage would be of order about {top} on this "
                 "geometry; "
                 "but its CFG 2-4 column differs between models by more than rounding where every order is exact "
                 "(see 'Pure elongation'), so the seed's numbers contain model differences that no truncation "
                 "explains, and the gap need not come from truncation either.")
    more, extra = order_geometry_text(result, gap)
    text += more
    numbers.update(extra)
    return Statement("godage_order", "Godage in bending: which order reproduces the seed", text, numbers)


def wf_vs_godage_statement(result) -> Statement | None:
    st, acc = result.orders, result.accuracy
    if st is None or "walker_frazelle" not in acc.from_exact:
        return None
    col = "Total w/o control" if "Total w/o control" in result.columns else "Total"
    wf = float(acc.table_exact["walker_frazelle"][col])
    means = {o: _group_means(result, e)[col] for o, e in zip(st.orders, st.errors)}
    worse = [o for o in st.orders if means[o] > wf]
    better_from = next((o for o in st.orders if all(means[p] <= wf for p in st.orders if p >= o)), None)
    numbers = {"column": col, "walker_frazelle_mean_m": wf, "godage_orders_worse_than_wf": worse,
               "godage_better_from_order": better_from, "godage_mean_by_order_m": means}
    wf_name = result.label("walker_frazelle")
    text = (f"{wf_name} is closer to the exact arc than Godage on average ({col}: {wf_name} "
            f"{_len(wf)}) only for Godage orders " + (", ".join(map(str, worse)) if worse else "none")
            + (f"; from N = {better_from} on Godage is closer (N = {better_from}: {_len(means[better_from])})"
               if better_from else "")
            + (f" (the change lies between the scanned orders {prev} and {better_from})."
               if better_from and (prev := max((o for o in st.orders if o < better_from), default=None)) is not None
               and prev != better_from - 1 else "."))
    if _is_paper(result):
        text += (f" The seed ranks Walker-Frazelle ahead of Godage ({PAPER_TABLE3_CM['walker_frazelle'][3]} against "
                 f"{PAPER_TABLE3_CM['godage'][3]} cm Total), which in ccik "
                 + ("holds only at those orders." if worse else "holds at no scanned order."))
    return Statement("wf_vs_godage", "Walker-Frazelle against Godage, by Godage's order", text, numbers)


def _finite_max(values, distances, positive_only: bool = True) -> tuple[float, float]:
    """(largest finite value, its δ) over the distances (δ > 0 only unless positive_only=False)."""
    pairs = [(v, d) for v, d in zip(values, distances) if math.isfinite(v) and (d > 0 or not positive_only)]
    return max(pairs) if pairs else (math.nan, math.nan)


def _at(values, distances, delta):
    """The value at distance δ, or None when δ was not swept."""
    return next((v for v, d in zip(values, distances) if d == delta), None)


def forms_statement(result) -> Statement | None:
    """Jones and Allen each as printed and rewritten: what is intrinsic, what is evaluation order."""
    st = result.stability
    need = ("jones", JONES_REWRITTEN, ALLEN_PRINTED, "allen")
    if st is None or any(k not in st.points for k in need):
        return None
    D = st.distances
    tip = {k: st.tip_error_m(k) for k in need}
    jac = {k: [p.jacobian_error for p in st.points[k]] for k in need}
    zero = next((i for i, d in enumerate(D) if d == 0), None)
    numbers = {"distances_m": D, "tip_error_m": tip, "jacobian_relative_error": jac,
               "lateral_offset_effect_m": st.bend_offset}
    worst = {k: _finite_max(tip[k], D) for k in need}
    worst_jac = {k: _finite_max(jac[k], D) for k in need}
    numbers.update(worst_tip_m={k: w[0] for k, w in worst.items()}, worst_tip_at_m={k: w[1] for k, w in worst.items()},
                   worst_jacobian={k: w[0] for k, w in worst_jac.items()},
                   worst_jacobian_at_m={k: w[1] for k, w in worst_jac.items()})
    # Printed Allen against printed Jones where rounding dominates (the error above 100 ε of the reach)
    lossy = [i for i, d in enumerate(D) if d > 0 and math.isfinite(tip["jones"][i]) and math.isfinite(tip[ALLEN_PRINTED][i])
             and tip["jones"][i] > 100 * EPS * st.tip_scale[i]]
    ratios = [tip[ALLEN_PRINTED][i] / tip["jones"][i] for i in lossy]
    numbers["allen_printed_over_jones"] = ratios
    numbers["allen_printed_over_jones_at_m"] = [D[i] for i in lossy]
    status0 = ({k: (st.points[k][zero].fk_status, st.points[k][zero].jacobian_status) for k in need}
               if zero is not None else {})
    numbers["at_equal_lengths"] = status0
    L = result.sweep_label
    quoted = [d for d in (1e-5, 1e-9) if d in D] or ([worst[ALLEN_PRINTED][1]] if math.isfinite(worst[ALLEN_PRINTED][1]) else [])
    text = (f"The stability study sweeps Jones and Allen each in two evaluations of the same formula. "
            f"{L(ALLEN_PRINTED)}, the seed's eq. 10 evaluated literally (γ = (cos θ − 1)/θ², ζ = sin θ/θ, "
            "θ = √(u² + v²)), loses the sections' lateral offsets exactly as Jones's eq. 1 does: its tip is "
            + ", ".join(f"{_at(tip[ALLEN_PRINTED], D, d):.1e} m off at δ = {d:.0e} m (Jones "
                        f"{_at(tip['jones'], D, d):.1e} m)" for d in quoted)
            + (f", within a factor {min(ratios):.2f}–{max(ratios):.2f} of Jones's at the {len(ratios)} distances where "
               "rounding dominates" if ratios else "") + ". ")
    if zero is not None and status0[ALLEN_PRINTED][0] != "ok":
        text += "At exactly equal lengths it is 0/0 and gives NaN, though the seed says ζ and γ 'are still defined' there. "
    text += (f"Rewritten, neither loses anything: {L(JONES_REWRITTEN)} (1 − cos sκ as 2 sin²(sκ/2)) is at most "
             f"{worst[JONES_REWRITTEN][0]:.1e} m off at every δ > 0 and {L('allen')} (series in θ²) "
             f"{worst['allen'][0]:.1e} m, against {worst['jones'][0]:.1e} m for {L('jones')} "
             f"(δ = {worst['jones'][1]:.0e} m). So the lost offset is evaluation order, in both models. ")
    intrinsic = (f"What is intrinsic to Jones is its parametrisation: at exactly equal lengths κ = 0 and "
                 "φ = atan2(0, 0) in any evaluation (ccik substitutes the straight limit: tip "
                 + (f"{tip[JONES_REWRITTEN][zero]:.1e} m off, Jacobian {_status_word(status0[JONES_REWRITTEN][1])}"
                    if zero is not None else "not swept")
                 + "), and its Jacobian goes through √g and φ, whose derivatives grow as 1/δ: even rewritten its "
                 f"Jacobian's relative error reaches {worst_jac[JONES_REWRITTEN][0]:.1e} (δ = "
                 f"{worst_jac[JONES_REWRITTEN][1]:.0e} m), against {worst_jac['jones'][0]:.1e} as printed. ")
    text += intrinsic
    text += (f"Allen has nothing intrinsic: rewritten, its tip is within {worst['allen'][0]:.1e} m and its Jacobian "
             f"within {worst_jac['allen'][0]:.1e} (relative) at every δ"
             + (" including exactly equal lengths" if zero is not None and status0["allen"] == ("ok", "ok") else "")
             + f"; as printed, its Jacobian is as bad as Jones's ({worst_jac[ALLEN_PRINTED][0]:.1e}).")
    return Statement("stability_forms", "Jones and Allen, each as printed and rewritten", text, numbers)


def _status_word(status: str) -> str:
    return "finite" if status == "ok" else "not finite (SingularConfigurationError)"


def radicand_statement(result) -> Statement | None:
    rs = result.radicand
    if rs is None or not rs.distances:
        return None
    nan_at, finite_at = rs.nan_at, rs.finite_at
    ratio, at = rs.worst_ratio()
    worse = [d for d, e, o in zip(rs.distances, rs.tip_error, rs.lateral_offset) if math.isfinite(e) and e > o > 0]
    worst_err, worst_at = _finite_max(rs.tip_error, rs.distances)
    numbers = {"distances_m": rs.distances, "nan_at_m": nan_at, "finite_at_m": finite_at,
               "worst_ratio_to_lateral_offset": ratio, "worst_ratio_at_m": at,
               "finite_and_worse_than_dropping_the_offsets_at_m": worse,
               "worst_tip_error_m": worst_err, "worst_tip_error_at_m": worst_at}
    main = result.stability
    swept_nan = ([p.distance for p in main.points[rs.label] if p.fk_status != "ok" and p.distance > 0]
                 if main is not None and rs.label in main.points else [])
    numbers["main_sweep_nan_at_m"] = swept_nan
    text = (f"Jones with its radicand as printed (g = l1² + l2² + l3² − l1·l2 − l2·l3 − l1·l3, which cancels terms "
            f"of size l²) is evaluated literally at {len(rs.distances)} distances from {max(rs.distances):.0e} to "
            f"{min(rs.distances):.0e} m (4 per decade). Its tip is NaN at {len(nan_at)} of them, where rounding makes "
            f"some section's g negative, and finite at the other {len(finite_at)}")
    if finite_at:
        text += (f"; there it is off by up to {worst_err:.1e} m (δ = {worst_at:.2e} m) and by up to {ratio:.3g}× the "
                 f"sections' lateral offsets' effect on the tip (δ = {at:.2e} m)")
        if worse:
            text += (f"; at {len(worse)} distances it is finite and further off than a model that dropped the lateral "
                     "offsets entirely")
    text += ". "
    if swept_nan:
        below = [p.distance for p in main.points[rs.label] if 0 < p.distance <= max(swept_nan)]
        text += ((f"The main sweep happens to hit NaN at every δ ≤ {max(swept_nan):.0e} m it visits"
                  if len(below) == len(swept_nan) else
                  f"The main sweep hits NaN at {len(swept_nan)} of the {len(below)} δ ≤ {max(swept_nan):.0e} m it visits")
                 + ", but whether g rounds negative is chance; ")
    text += ("a finite wrong answer is worse than NaN, which is at least seen: ccik's compiled call raises "
             "SingularConfigurationError on NaN and cannot flag a wrong finite tip.")
    return Statement("printed_radicand", "Jones's printed radicand, evaluated literally", text, numbers)


def order_geometry_text(result, gap: float) -> tuple[str, dict]:
    """The order that reproduces a CFG 5-11 gap [m], on each geometry variant (text, numbers)."""
    og = result.order_geometry
    if og is None:
        return "", {}
    orders = {f"radius x{a:g}, length x{b:g}": og.highest_order_at_least((a, b), gap) for (a, b) in og.means}
    found = [o for o in orders.values() if o is not None]
    numbers = {"order_by_geometry": orders, "geometry_orders_scanned": og.orders}
    if not found:
        return (f" On none of the {len(orders)} geometry variants does a scanned order reach it.", numbers)
    lo, hi = min(found), max(found)
    examples = []
    for target in dict.fromkeys((lo, hi)):  # the first variant at the lowest and at the highest order
        key, name = next((key, k) for key, (k, o) in zip(og.means, orders.items()) if o == target)
        examples.append(f"{name.replace('x', '×')}: N = {target} ({og.means[key][target] * 100:.2f} cm)")
    parts = examples
    text = (f" That order depends on the assumed geometry: with the actuator radius ×{min(a for a, _ in og.means):g}–"
            f"{max(a for a, _ in og.means):g} and the length ×{min(b for _, b in og.means):g}–"
            f"{max(b for _, b in og.means):g} ({len(orders)} variants, table 'Godage's CFG 5-11 mean by order'), the "
            f"highest order that reproduces the gap is N = {lo}" + (f" to {hi}" if hi != lo else "")
            + (f", e.g. {'; '.join(parts[:2])}" if parts else "") + ".")
    numbers.update(order_by_geometry_min=lo, order_by_geometry_max=hi)
    return text, numbers


LOST_FRACTION = 0.5  # an error at least this fraction of the offsets' effect: the offset is lost
OPS_TIE = 0.05  # instruction counts within 5 % of each other are a tie: one count is no ranking


def ops_ranking(ops: dict[str, int]) -> list[list[str]]:
    """Forms from fewest to most instructions, as groups of ties: a form joins the previous group
    when its count is within OPS_TIE of the group's smallest."""
    groups: list[list[str]] = []
    for m in sorted(ops, key=ops.get):
        if groups and ops[m] <= ops[groups[-1][0]] * (1 + OPS_TIE):
            groups[-1].append(m)
        else:
            groups.append([m])
    return groups


def _rank_of(ranking: list[list[str]], name: str) -> int:
    return next(k for k, g in enumerate(ranking) if name in g)


def cost_statement(result) -> Statement | None:
    cs = result.cost
    if cs is None or "godage" not in cs.models:
        return None
    ranking = cs.ranking()
    med = {m: c.fk_ns for m, c in cs.models.items()}
    ops = {m: c.fk_operations for m, c in cs.models.items()}
    compared = [m for m in cs.models if m != GODAGE_SHAPE_MATRIX]
    ops_groups = ops_ranking({m: ops[m] for m in compared})
    fewest = ops_groups[0]
    g = _rank_of(ranking, "godage")
    others = [m for m in compared if m != "godage"]
    faster = [m for m in others if _rank_of(ranking, m) < g]  # measured faster than Godage (Horner)
    tied = [m for m in others if _rank_of(ranking, m) == g]
    slower = [m for m in others if _rank_of(ranking, m) > g]
    numbers = {"fk_ns": med, "fk_operations": ops, "ranking": ranking, "n_configs": cs.n_configs, "rounds": cs.rounds,
               "fewest_operations": fewest, "operations_ranking": ops_groups, "operations_tie_fraction": OPS_TIE,
               "faster_than_godage": faster, "tied_with_godage": tied, "slower_than_godage": slower}
    names = lambda ms: ", ".join(result.label(m) for m in ms)  # noqa: E731
    order_txt = " < ".join(" = ".join(result.label(m) for m in grp) for grp in ranking)
    text = (f"The seed calls Godage computationally intensive. Timed in C on {cs.n_configs} random configurations "
            f"({cs.rounds} interleaved rounds, median ns per FK): {order_txt}"
            + (" ('=': neither model was faster in 80 % of the paired rounds)" if any(len(grp) > 1 for grp in ranking)
               else " (each model faster than the next in at least 80 % of the paired rounds)") + ". ")
    if not others:
        verdict = "no other model was timed"
    elif not faster and not tied:
        verdict = "the seed's claim does not hold: Godage is the fastest of the compared models"
    elif not faster:
        verdict = f"the seed's claim does not hold: Godage ties with {names(tied)} for the fastest"
    elif not slower and not tied:
        verdict = "the seed's claim holds: Godage is the slowest of the compared models"
    else:
        verdict = (f"the seed's claim holds only in part: {names(faster)} faster, "
                   + (f"{names(tied)} tied, " if tied else "") + (f"{names(slower)} slower" if slower else "none slower"))
    text += f"In this run {verdict}. By instruction count (machine-independent; counts within {OPS_TIE:.0%} are a tie) "
    text += ((f"the fewest are {names(fewest)} (" + ", ".join(f"{ops[m]}" for m in fewest) + "), a tie")
             if len(fewest) > 1 else f"the fewest is {names(fewest)} ({ops[fewest[0]]})")
    text += (f"; Godage at N = {result.godage_order} has {ops['godage']}" + (f", Allen {ops['allen']}" if "allen" in ops else "")
             + ". ccik evaluates Godage's truncated series by Horner's rule in the three quantities it depends on "
             "(see ccik/models/godage.py).")
    if not faster:
        title = "Cost: Godage by Horner's rule is " + ("among the cheapest" if tied else "the cheapest")
    elif not slower and not tied:
        title = "Cost: Godage is the dearest, as the seed says"
    else:
        title = "Cost: Godage is neither the cheapest nor the dearest"
    if GODAGE_SHAPE_MATRIX in cs.models:
        sm = cs.models[GODAGE_SHAPE_MATRIX]
        base = "allen" if "allen" in med else fewest[0]
        s_rank = _rank_of(ranking, GODAGE_SHAPE_MATRIX)
        sm_beats = [m for m in others if _rank_of(ranking, m) > s_rank]  # measured slower than the shape matrix
        sm_ties = [m for m in others if _rank_of(ranking, m) == s_rank]
        numbers.update(shape_matrix_ns=sm.fk_ns, shape_matrix_operations=sm.fk_operations,
                       shape_matrix_vs_horner=sm.fk_ns / med["godage"], shape_matrix_vs_base=sm.fk_ns / med[base],
                       shape_matrix_faster_than=sm_beats, shape_matrix_tied_with=sm_ties)
        text += (f" Godage's explicit form (a constant shape matrix times all monomials of degree ≤ N in the joint "
                 f"variables, as the seed describes it) computes the same polynomial with {sm.fk_operations} "
                 f"instructions and {sm.fk_ns:.0f} ns: {sm.fk_ns / med['godage']:.1f}× the Horner form and "
                 f"{sm.fk_ns / med[base]:.1f}× {result.label(base)}. ")
        if others and not sm_beats and not sm_ties:
            text += "That form is the slowest of all: the seed's claim holds for it, not for the model as such."
        elif others:
            text += ("Even that form is measured faster than " + names(sm_beats) if sm_beats else "That form")
            text += ((", and ties with " if sm_beats else " ties with ") + names(sm_ties) if sm_ties else "")
            text += (", so the seed's claim does not hold even for the form it describes."
                     if sm_beats else ", so the seed's claim holds for it only against the models it is slower than.")
    return Statement("cost", title, text, numbers)


def wf_stability_statement(result) -> Statement | None:
    st = result.stability
    if st is None or "walker_frazelle" not in st.points or "jones" not in st.points:
        return None
    wf, jo = st.points["walker_frazelle"], st.points["jones"]
    small = [k for k, d in enumerate(st.distances) if 0 < d <= 1e-9]
    ratios = [wf[k].fk_error / jo[k].fk_error for k in small
              if jo[k].fk_error > 0 and math.isfinite(wf[k].fk_error) and math.isfinite(jo[k].fk_error)]
    same = bool(ratios) and all(0.5 <= r <= 2 for r in ratios)
    zero = [k for k, d in enumerate(st.distances) if d == 0]
    jac0 = wf[zero[0]].jacobian_status if zero else "not swept"
    nonfinite_jac = [st.distances[k] for k, p in enumerate(wf) if p.jacobian_status != "ok"]
    numbers = {"distances_m": [st.distances[k] for k in small], "wf_over_jones_fk_error": ratios,
               "equal_within_factor_2": same, "wf_jacobian_at_equal_lengths": jac0,
               "wf_jacobian_nonfinite_at_m": nonfinite_jac,
               "wf_worst_fk_error": max((p.fk_error for p in wf if math.isfinite(p.fk_error)), default=math.nan)}
    offsets = st.bend_offset
    lost = None  # the largest δ from which on (towards 0) both models' error is at least half the offsets' effect
    if offsets:
        err = {m: st.tip_error_m(m) for m in ("walker_frazelle", "jones")}
        for k in sorted((k for k, d in enumerate(st.distances) if d > 0), key=lambda k: st.distances[k]):
            if offsets[k] > 0 and all(math.isfinite(err[m][k]) and err[m][k] >= LOST_FRACTION * offsets[k]
                                      for m in err):
                lost = st.distances[k]
            else:
                break
        numbers["offsets_lost_from_m"] = lost
        numbers["lost_fraction"] = LOST_FRACTION
    if ratios:
        verdict = "the same as Jones's" if same else "not the same as Jones's"
        text = ("The seed presents Walker-Frazelle as removing the singularity of Jones's model. In ccik's sweep "
                f"towards straight, for δ ≤ 1e-9 m Walker-Frazelle's tip error is {verdict} (ratio "
                f"{min(ratios):.2f}–{max(ratios):.2f} over {len(ratios)} distances)"
                + (": both evaluate (1 − cos sκ)/κ and lose the sections' lateral offsets the same way." if same
                   else "."))
        if offsets:
            k9 = max(small, key=lambda k: st.distances[k])
            text += (f" At δ = {st.distances[k9]:.0e} m the offsets move the tip by {offsets[k9]:.1e} m and the "
                     f"errors are {err['walker_frazelle'][k9]:.1e} (Walker-Frazelle) and {err['jones'][k9]:.1e} m "
                     "(Jones), so part of the offset survives there; ")
            text += (f"both lose it entirely (error ≥ {LOST_FRACTION:g} × the offsets' effect) for δ ≤ {lost:.0e} m."
                     if lost is not None else "at no swept δ is the whole offset lost by both.")
        if jac0 != "ok":
            text += (" At exactly equal lengths (δ = 0) its Jacobian is not finite: ccik raises "
                     "SingularConfigurationError there, as for Jones.")
        others = [d for d in nonfinite_jac if d != 0]
        if others:
            text += f" Its Jacobian is also non-finite at δ = {', '.join(f'{d:.0e}' for d in others)} m."
    else:
        text = "The sweep has no distance ≤ 1e-9 m to compare Walker-Frazelle with Jones at."
    title = "Walker-Frazelle's stability is Jones's" if same else "Walker-Frazelle's stability near straight, beside Jones's"
    return Statement("wf_stability", title, text, numbers)


def total_statement(result) -> Statement | None:
    if not _is_paper(result):
        return None
    parts, numbers = [], {}
    for m, (c1, c24, c511, total) in PAPER_TABLE3_CM.items():
        all11, actuated = (c1 + 3 * c24 + 7 * c511) / 11, (3 * c24 + 7 * c511) / 10
        numbers[m] = {"printed": total, "mean_all_11": all11, "mean_cfg_2_11": actuated}
        parts.append(f"{PAPER_NAMES[m]} {total} (all 11: {all11:.2f}, "
                     f"CFG 2-11: {actuated:.2f})")
    # The group means are printed to 0.1 cm, so a recomputed mean is uncertain by 0.05 cm and the
    # printed Total by another 0.05 cm.
    ok = all(abs(v["printed"] - v["mean_cfg_2_11"]) <= 0.1 + 1e-9
             and abs(v["printed"] - v["mean_cfg_2_11"]) < abs(v["printed"] - v["mean_all_11"]) for v in numbers.values())
    numbers["printed_is_mean_cfg_2_11"] = ok
    text = ("The seed's Table III 'Total' [cm], recomputed from its group columns (1, 3 and 7 configurations): "
            + "; ".join(parts) + ". " + ("The printed Total is the mean over CFG 2-11 (within the 0.1 cm that rounding of the printed means allows), not over "
                                         "all 11 as the text says; ccik reports both ('Total w/o control' and 'Total')."
                                         if ok else "The printed Total is not the mean over CFG 2-11."))
    return Statement("total", "The 'Total' row of Table III", text, numbers)


def span_statement(result) -> Statement | None:
    sp = result.spans
    if sp is None:
        return None
    a, b = sp.spans.get("pi/3"), sp.spans.get("paper")
    if a is None or b is None:
        return None
    numbers = {"n_random": sp.n_random,
               **{f"{k}_{f}": getattr(v, f) for k, v in (("pi3", a), ("paper", b))
                  for f in ("direction_error_max", "tip_error_max", "tip_error_mean", "config_tip_error_max")}}
    text = (f"Eq. 15 as printed interpolates the bending direction over 1 rad; ccik's default span is π/3, exact "
            f"at r = 0 and r = 1. On {sp.n_random} random in-limit configurations the largest bending-direction "
            f"error of a section is {math.degrees(b.direction_error_max):.2f}° with the printed span against "
            f"{math.degrees(a.direction_error_max):.2f}° with π/3, and the largest tip distance from the exact arc "
            f"{_len(b.tip_error_max)} against {_len(a.tip_error_max)} (means {_len(b.tip_error_mean)} and "
            f"{_len(a.tip_error_mean)}). On the comparison's configurations: at most "
            f"{_len(b.config_tip_error_max)} against {_len(a.config_tip_error_max)}. "
            f"Run `ccik compare --span paper` to put the printed span in every table.")
    return Statement("span", "Walker-Frazelle's printed span", text, numbers)


def jones_arc_statement(result) -> Statement | None:
    ja = result.jones_arcs
    if ja is None:
        return None
    numbers, parts = {}, []
    for n in ja.disk_counts:
        for form in ja.distance:
            lo, hi = ja.span(form, n)
            numbers[f"{form}_{n}_disks_m"] = (lo, hi)
        parts.append(f"with {n} disks per section {_len(ja.span('sin', n)[0])}–{_len(ja.span('sin', n)[1])} "
                     f"(sin, as printed) and {_len(ja.span('arcsin', n)[0])}–{_len(ja.span('arcsin', n)[1])} (arcsin)")
    text = ("Jones's eq. 2 is the arc length of a section with n spacer disks (the seed prints it with sin; "
            "Jones & Walker 2006 with arcsin). Given disks, Jones is no longer the exact arc of a continuous "
            "backbone (Allen): on the bent configurations its tip is " + "; ".join(parts)
            + " from Allen's. 'Jones and Allen are identical' holds for a continuous backbone (n = 0, the "
            "mean length), not for a disked arm.")
    return Statement("jones_arc", "Jones's printed n-disk arc length", text, numbers)


def geometry_statement(result) -> Statement | None:
    se = result.sensitivity
    if se is None or not se.distance:
        return None
    numbers, parts = {}, []
    for m in se.models:
        for col in result.columns:
            numbers[f"{m}|{col}"] = se.largest_change(m, col)
        col = "CFG 5-11" if "CFG 5-11" in result.columns else result.columns[-1]
        parts.append(f"{result.label(m)}'s {col} mean {_len(se.nominal[m][col])} changes by up to "
                     f"{_len(se.largest_change(m, col))}")
    shift_lo, shift = min(se.exact_shift_mean.values()), max(se.exact_shift_mean.values())
    numbers["exact_tip_shift_mean_min_m"] = shift_lo
    numbers["exact_tip_shift_mean_max_m"] = shift
    numbers["exact_tip_shift_max_m"] = max(se.exact_shift_max.values())
    robot = result.robot_object
    offsets = sorted({round(math.degrees(s.offset), 6) for s in robot.sections}) if robot is not None else [0.0]
    layout = (f"actuator k at (k−1)·120°{', offsets 0' if offsets == [0.0] else ' plus each section offset'}")
    illustrative = robot is None or "illustrative" in (robot.description or "").lower()
    opening = (f"The robot's geometry is illustrative and the muscle layout assumed ({layout}); the seed gives neither."
               if illustrative else f"Every number here depends on the robot's geometry and layout ({layout}).")
    text = (opening + f" Changing one of {', '.join(se.parts)} by ±10 %: " + "; ".join(parts)
            + f". The exact tip itself moves, averaged over the configurations, by {_len(shift_lo)} to "
            f"{_len(shift)} depending on the variant ({len(se.exact_shift_mean)} variants; at most "
            f"{_len(numbers['exact_tip_shift_max_m'])} on one configuration)" + (", so errors measured on an arm of another geometry "
                                                           "say little about these models." if illustrative else "."))
    return Statement("geometry", "The geometry is assumed", text, numbers)


def wf_complexity_statement(result) -> Statement | None:
    """The seed calls Walker-Frazelle's complexity low (Sec. II.D) and increased (Sec. IV.A)."""
    cs = result.cost
    if cs is None or "walker_frazelle" not in cs.models or "jones" not in cs.models:
        return None
    ops = {m: c.fk_operations for m, c in cs.models.items()}
    jops = {m: c.fk_jacobian_operations for m, c in cs.models.items()}
    ns = {m: c.fk_ns for m, c in cs.models.items()}
    ranking = cs.ranking()
    wf, jo = "walker_frazelle", "jones"
    rank = {m: _rank_of(ranking, m) for m in cs.models}
    cheaper_ops = ops[wf] < ops[jo] * (1 - OPS_TIE)
    dearer_ops = ops[wf] > ops[jo] * (1 + OPS_TIE)
    faster = rank[wf] < rank[jo]
    slower = rank[wf] > rank[jo]
    numbers = {"fk_operations": ops, "fk_jacobian_operations": jops, "fk_ns": ns, "ranking": ranking,
               "wf_over_jones_operations": ops[wf] / ops[jo], "wf_over_jones_ns": ns[wf] / ns[jo],
               "wf_cheaper_than_jones": bool(cheaper_ops or faster), "wf_dearer_than_jones": bool(dearer_ops or slower)}
    others = [m for m in ("jones", "allen") if m in cs.models]
    text = ("The seed says Walker-Frazelle was built 'with the intent of low computational complexity' (Sec. II.D) and "
            "that its stability 'comes at the cost of increased computational complexity' (Sec. IV.A); it measures "
            f"neither. In this run its FK has {ops[wf]} instructions ("
            + ", ".join(f"{result.label(m)} {ops[m]}" for m in others) + f"; FK + Jacobian {jops[wf]}, "
            + ", ".join(f"{result.label(m)} {jops[m]}" for m in others)
            + f") and takes {ns[wf]:.0f} ns in C (" + ", ".join(f"{result.label(m)} {ns[m]:.0f} ns" for m in others)
            + f"; {ns[wf] / ns[jo]:.2f}× Jones, "
            + ("faster than" if faster else "slower than" if slower else "tied with") + " Jones by the paired rounds). ")
    if cheaper_ops or faster:
        verdict = "It is cheaper than Jones, the model it approximates: Sec. II.D holds, Sec. IV.A does not."
    elif dearer_ops or slower:
        verdict = ("It is not cheaper than Jones, the model it approximates: Sec. IV.A's 'increased' holds, "
                   "Sec. II.D's 'low' does not.")
    else:
        verdict = "It costs the same as Jones within the tie margins: neither 'low' nor 'increased' holds."
    text += verdict
    return Statement("wf_complexity", "Walker-Frazelle's complexity: 'low' and 'increased'", text, numbers)


def several_cm_statement(result) -> Statement | None:
    """'Several centimeters closer than either approximation' against the seed's own Table III."""
    if not _is_paper(result):
        return None
    total = {m: PAPER_TABLE3_CM[m][3] for m in PAPER_TABLE3_CM}
    bending = {m: PAPER_TABLE3_CM[m][2] for m in PAPER_TABLE3_CM}
    exact_total = min(total["jones"], total["allen"])
    gap = {m: round(total[m] - exact_total, 6) for m in ("walker_frazelle", "godage")}
    gap_bending = {m: round(bending[m] - min(bending["jones"], bending["allen"]), 6) for m in ("walker_frazelle", "godage")}
    numbers = {"paper_total_cm": total, "gap_total_cm": gap, "gap_cfg_5_11_cm": gap_bending}
    text = ("The seed says Jones and Allen were 'several centimeters closer on average to the true value than either "
            f"of the approximation models'. By its own Table III (Total) they are {gap['godage']:.1f} cm closer than "
            f"Godage ({total['godage']} against {exact_total} cm) but only {gap['walker_frazelle']:.1f} cm closer than "
            f"Walker-Frazelle ({total['walker_frazelle']} against {exact_total} cm; CFG 5-11: "
            f"{gap_bending['walker_frazelle']:.1f} cm): not several centimetres.")
    acc = result.accuracy
    if "walker_frazelle" in acc.table_exact and acc.table_exact["walker_frazelle"].get(
            "Total w/o control" if "Total w/o control" in result.columns else "Total", 0) > 0:
        col = "Total w/o control" if "Total w/o control" in result.columns else "Total"
        wf = float(acc.table_exact["walker_frazelle"][col])
        wf_max = float(acc.from_exact["walker_frazelle"].max())
        numbers.update(wf_mean_from_exact_m=wf, wf_max_from_exact_m=wf_max, column=col)
        text += (f" In this run Walker-Frazelle's tip is {_len(wf)} from the exact arc on average ({col}; at most "
                 f"{_len(wf_max)}), which bounds by how much its mean error can exceed an exact model's against any "
                 f"measurement: the seed's {gap['walker_frazelle']:.1f} cm is {gap['walker_frazelle'] / 100 / wf:.0f}× "
                 "that bound on this geometry.")
    return Statement("several_cm", "'Several centimeters closer than either approximation'", text, numbers)


def stability_claim_statement(result) -> Statement | None:
    """The abstract promises numerical stability, which the seed never measures."""
    st = result.stability
    if st is None:
        return None

    exact_models = [m for m in st.points if m not in ("godage", "walker_frazelle")]
    worst = {m: (st.worst(m, "fk"), st.worst(m, "jacobian")) for m in exact_models}
    numbers = {"worst_fk": {m: w[0] for m, w in worst.items()}, "worst_jacobian": {m: w[1] for m, w in worst.items()},
               "digits_lost_fk": {m: _digits(w[0][0]) for m, w in worst.items()},
               "digits_lost_jacobian": {m: _digits(w[1][0]) for m, w in worst.items()},
               "distances_m": st.distances}
    text = ("The abstract says 'the comparative accuracy of the models is reported, along with relative numerical "
            "stability'. The seed reports accuracy only (Table III against hand measurements, printed to 0.1 cm); it "
            "has no stability measurement, no near-straight configuration and no Jacobian. This run measures it "
            f"against a 50-digit arc at {len(st.distances)} distances δ from straight: worst digits lost of float64's "
            "16, tip / Jacobian: "
            + "; ".join(f"{result.sweep_label(m)} {numbers['digits_lost_fk'][m]:.1f} / "
                        f"{numbers['digits_lost_jacobian'][m]:.1f}" for m in exact_models)
            + ". The seed's stability statements (Jones 'unstable when approaching zero curvature', Allen and "
            "Walker-Frazelle stable) are claims it did not test"
            + ("; Allen is stable only as rewritten" if ALLEN_PRINTED in st.points and "allen" in st.points else "")
            + ("; Walker-Frazelle's is not borne out (see 'Walker-Frazelle's stability')"
               if "walker_frazelle" in st.points and "jones" in st.points else "") + ".")
    return Statement("stability_claim", "The abstract's 'relative numerical stability' is not measured", text, numbers)


def _digits(relative_error: float) -> float:

    return digits_lost(relative_error)


def jones_allen_statement(result) -> Statement | None:
    """Why the seed could not separate Jones and Allen: they differ by under 1 nm everywhere."""
    st, acc = result.stability, result.accuracy
    if st is None or "jones" not in st.points or "allen" not in st.points:
        return None
    dist = st.tip_distance_m("jones", "allen")
    worst, at = _finite_max(dist, st.distances, positive_only=False)
    configs = float(acc.pairwise["jones vs allen"].max()) if "jones vs allen" in acc.pairwise else math.nan
    numbers = {"sweep_distance_m": dist, "sweep_max_m": worst, "sweep_max_at_m": at, "configurations_max_m": configs,
               "under_1_nm": bool(worst < 1e-9 and (not math.isfinite(configs) or configs < 1e-9))}
    resolution = PAPER_ROUNDING_CM / 100
    text = ("The seed 'tested several scenarios in order to separate these two models' and found them identical. "
            f"In this run Jones's and Allen's tips differ by at most {worst:.1e} m over the {len(dist)} swept distances "
            f"from straight (largest at δ = {at:.0e} m, where Jones's rounding is worst)"
            + (f" and by at most {configs:.1e} m on the configurations" if math.isfinite(configs) else "")
            + (": under 1 nm everywhere" if numbers["under_1_nm"] else "")
            + f", {resolution / max(worst, configs if math.isfinite(configs) else 0, 1e-300):.0e}× below the "
            f"{PAPER_ROUNDING_CM} cm to which Table III is printed. No measurement of a real arm can separate them; "
            "only the Jacobian near straight does (see 'Jones and Allen, each as printed and rewritten').")
    return Statement("jones_vs_allen", "Why Jones and Allen could not be separated", text, numbers)


BUILDERS = (elongation_statement, godage_order_statement, wf_vs_godage_statement, cost_statement,
            wf_stability_statement, forms_statement, radicand_statement, total_statement, span_statement,
            jones_arc_statement, geometry_statement,
            # what the seed says that its own evidence does not support
            wf_complexity_statement, several_cm_statement, stability_claim_statement, jones_allen_statement)


def differences(result) -> list[Statement]:
    """Every statement the run has the numbers for, in a fixed order."""
    return [s for s in (b(result) for b in BUILDERS) if s is not None]


__all__ = ["Statement", "differences", "PAPER_TABLE3_CM", "EPS"]
