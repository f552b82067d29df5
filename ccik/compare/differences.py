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
from .stability import EPS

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
                 f"If the seed's bending gap came from truncation alone, its Godage would be of order about {top}; "
                 "but its CFG 2-4 column differs between models by more than rounding where every order is exact "
                 "(see 'Pure elongation'), so the seed's numbers contain model differences that no truncation "
                 "explains, and the gap need not come from truncation either.")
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
    from . import GODAGE_SHAPE_MATRIX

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


BUILDERS = (elongation_statement, godage_order_statement, wf_vs_godage_statement, cost_statement,
            wf_stability_statement, total_statement, span_statement, jones_arc_statement, geometry_statement)


def differences(result) -> list[Statement]:
    """Every statement the run has the numbers for, in a fixed order."""
    return [s for s in (b(result) for b in BUILDERS) if s is not None]


__all__ = ["Statement", "differences", "PAPER_TABLE3_CM", "EPS"]
