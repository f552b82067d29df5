"""`generate(model, out_dir, what=..., precision=...)`: a self-contained C99 folder for one robot.

FK and Jacobian come from the model's own CasADi expressions (`model.symbolic.fk_rowmajor` and
`fk_jacobian`) evaluated on a symbolic q with this robot's geometry substituted as numbers, so
CasADi folds the constants (a zero actuator offset removes its rotations) before the
instructions are printed as C (`ccik.codegen.emit`). The IK loop, the QP solver and the
controller step are hand-written C in ccik/csrc, copied next to the generated file with the
robot's limits baked in as `const` data.
"""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import casadi as ca
import numpy as np

from ..compiled import CSRC
from ..model import Model
from . import folder
from .conventions import (MANIFEST, STRICT_CFLAGS, TEMPLATES, WARN_CFLAGS, Generated, apply_prefix, check_prefix,
                          parse_what, render)
from .emit import function_body, literal, math_helpers
from .tasks import generate_task_controller
# Single precision (CCIK_REAL=float) against the double-precision Python model, over random
# in-limit configurations of the bundled robots: max |ΔT| (m for positions, 1 for rotations) and
# max |ΔJ| / max |J|. Measured (octarm): Allen 2.9e-6 / 2.1e-6, Godage 1.2e-6 / 1.1e-6, Jones
# 1.4e-6 / 2.0e-5, Walker–Frazelle 2.1e-6 / 1.6e-5 (Jones's √g and Walker–Frazelle's ratio lose
# more digits); the bounds below leave a factor ≥ 3. Part of it is rounding q itself to float.
FLOAT_TOLERANCE = {"T": 1e-5, "J": 1e-4}



def baked_functions(model: Model) -> tuple[ca.Function, ca.Function]:
    """(fk, fk_jacobian) as SX Functions of q alone, geometry folded in as constants.

    fk: q (n) → T row-major (16); fk_jacobian: q → (T row-major (16), J row-major (6n)).
    """
    n = model.n_actuators
    q = ca.SX.sym("q", n)
    geometry = ca.DM(model.geometry)
    T = model.symbolic.fk_rowmajor(q, geometry)
    T2, J = model.symbolic.fk_jacobian(q, geometry)
    opts = {"cse": True}  # common-subexpression elimination across T and J
    fk = ca.Function("ccik_fk_eval", [q], [ca.densify(T)], opts)
    fkj = ca.Function("ccik_fkj_eval", [q], [ca.densify(T2), ca.densify(J)], opts)
    return fk, fkj


def position_function(model: Model) -> ca.Function:
    """q → (tip position (3), rows 0–2 of the Jacobian row-major (3n)): the part of fk_jacobian
    a position-target IK reads, from the same CasADi expressions (CasADi drops the rest), geometry
    folded in as constants."""
    n = model.n_actuators
    q = ca.SX.sym("q", n)
    T, J = model.symbolic.fk_jacobian(q, ca.DM(model.geometry))
    p = ca.vertcat(T[3], T[7], T[11])
    return ca.Function("ccik_fkp_eval", [q], [ca.densify(p), ca.densify(J[0:3 * n])], {"cse": True})



def _carray(values, per_line: int = 4) -> str:
    items = [literal(float(v)) for v in np.ravel(values)]
    rows = [", ".join(items[i:i + per_line]) for i in range(0, len(items), per_line)]
    return "{\n    " + ",\n    ".join(rows) + "\n}"


def _robot_data(model: Model) -> dict:
    robot = model.robot
    bounds = robot.feasible_length_bounds
    A, b = robot.sum_constraints()
    affine = all(a is None or a.is_affine for a in robot.actuators)
    slopes = robot.pressure_slopes(robot.rest_lengths) if robot.has_pressure.any() else np.zeros(robot.n_actuators)
    gain = np.zeros(robot.n_actuators)
    for j, a in enumerate(robot.actuators):  # per muscle
        if a is not None and a.is_affine:
            gain[j] = a.gain
    # every actuator map gives the section's rest length at its reference pressure
    p_ref = np.array([0.0 if a is None else a.reference_pressure for a in robot.actuators])
    return {
        "rest_lengths": robot.rest_lengths,
        "length_min": bounds[:, 0], "length_max": bounds[:, 1],
        "length_rate": robot.length_rate_limits,
        "pressure_rate": robot.pressure_rate_limits,
        "pressure_min": robot.pressure_limits[:, 0], "pressure_max": robot.pressure_limits[:, 1],
        "has_pressure": robot.has_pressure.astype(float),
        "pressure_slope": slopes,  # dp/dl [Pa/m], exact for affine actuators
        "pressure_at_rest": p_ref, "length_per_pressure": gain,
        "inextensible": [0 if s.extensible else 1 for s in robot.sections],
        "sum_rows": A, "sum_rhs": b, "affine": affine,
        # a robot of another layout (m ≠ 3, angles, radii, routing): its equality rows in general
        # form (Robot.sum_constraints: inextensible arc lengths, then the consistency rows)
        "general_rows": not robot.standard_layout and len(b) > 0,
    }


_STANDARD_EQ_SETUP = """\
  for (s = 0; s < CCIK_N_SECTIONS; ++s) {
    if (!ccik_inextensible[s]) continue;
    for (i = 0; i < CCIK_NQ; ++i) ws->A_eq[m * CCIK_NQ + i] = (i / 3 == s) ? (ccik_real)1 : (ccik_real)0;
    ws->b_eq[m++] = (ccik_real)3 * ccik_rest_lengths[3 * s];
  }"""
_GENERAL_EQ_SETUP = """\
  for (s = 0; s < CCIK_N_EQ_ROWS; ++s) { /* the general equality rows of ccik_model.c */
    for (i = 0; i < CCIK_NQ; ++i) ws->A_eq[s * CCIK_NQ + i] = ccik_eq_rows[s * CCIK_NQ + i];
    ws->b_eq[m++] = ccik_eq_rhs[s];
  }"""


def _equality_text(model: Model, data: dict) -> dict:
    """The header's and ccik_model.c's equality-row macros, declarations and tables, and the IK's
    setup of its rows: a standard robot's inextensible sums (0/1 groups of three), or the general
    rows (A q = b, Robot.sum_constraints) of a robot with m ≠ 3 actuators, angles, radii or
    routed tendons, which the IK and the controller take as general equality rows."""
    robot = model.robot
    k = len(data["sum_rhs"])
    general = data["general_rows"]
    n_inext = sum(data["inextensible"])
    defines = [f"#define CCIK_N_EQ {k}         /* equality rows A q = b the IK and the controller keep */",
               f"#define CCIK_N_SUM_GROUPS {0 if general else k} /* of them, 0/1 sums of three lengths */",
               f"#define CCIK_N_EQ_ROWS {k if general else 0}    /* of them, general rows (ccik_eq_rows) */"]
    decls, tables, note = "", "", ""
    if general:
        decls = ("/* The equality rows A q = b (row-major, CCIK_N_EQ_ROWS x CCIK_NQ): inextensible arc lengths\n"
                 " * and the consistency rows of sections with more than three actuators or routed tendons. */\n"
                 "extern const ccik_real ccik_eq_rows[CCIK_N_EQ_ROWS * CCIK_NQ];\n"
                 "extern const ccik_real ccik_eq_rhs[CCIK_N_EQ_ROWS];\n")
        tables = ("/* equality rows A q = b: inextensible arc lengths, then consistency rows (row-major) */\n"
                  f"const ccik_real ccik_eq_rows[CCIK_N_EQ_ROWS * CCIK_NQ] = {_carray(data['sum_rows'], per_line=robot.n_actuators)};"
                  f"\n/* [m] */\nconst ccik_real ccik_eq_rhs[CCIK_N_EQ_ROWS] = {_carray(data['sum_rhs'])};")
        note = (f"\n * Equality rows (ccik_eq_rows, A q = b): {k}, of which {n_inext} fix the inextensible sections'\n"
                " * arc lengths and the rest are the consistency rows of constant curvature (docs/conventions.md).")
    return {"defines": "\n".join(defines), "decls": decls, "tables": tables, "note": note,
            "setup": _GENERAL_EQ_SETUP if general else _STANDARD_EQ_SETUP}


def _layout_text(robot) -> tuple[str, str]:
    """(q's layout sentence, the per-section count) for the header."""
    if robot.standard_layout:
        return ("q[3*s + k] = actuator k of section s, at angle offset + k*2*pi/3 from the section base "
                "frame's +x axis", "3 per section")
    counts = robot.actuators_per_section
    routed = any(s.tendon_routing == "base" for s in robot.sections)
    text = (f"{', '.join(map(str, counts))} actuators per section; see the table for each actuator's section"
            + ("; a tendon routed from the base has its whole length from the base" if routed else ""))
    return text, "+".join(map(str, counts))


def pressure_map_c(robot) -> str:
    """C definition of ccik_pressures_from_lengths: each actuator's own map, as
    `robot.pressures_from_lengths` evaluates it (affine: p_ref + (l - L0)/gain; polynomial: the
    same bracketed Newton inverse), 0 for length-controlled (tendon) actuators."""
    from ..actuators import AffineActuator, PolynomialActuator

    L0 = robot.rest_lengths
    tables, lines, poly_ids = [], [], {}
    for j, a in enumerate(robot.actuators):
        x = f"(q[{j}] - {literal(float(L0[j]))})"
        if a is None:
            lines.append(f"  p[{j}] = 0; /* length-controlled (tendon): no pressure */")
        elif isinstance(a, AffineActuator):
            lines.append(f"  p[{j}] = {literal(a.reference_pressure)} + {x} / {literal(a.gain)};")
        elif isinstance(a, PolynomialActuator):
            if a not in poly_ids:
                k = poly_ids[a] = len(poly_ids)
                d = a._poly.deriv().coef
                tables.append(f"static const ccik_real poly{k}_c[{len(a.coefficients)}] = "
                              f"{{{', '.join(literal(c) for c in a.coefficients)}}};\n"
                              f"static const ccik_real poly{k}_d[{len(d)}] = {{{', '.join(literal(float(v)) for v in d)}}};")
            k = poly_ids[a]
            lo, hi = a.pressure_limits
            lines.append(f"  p[{j}] = poly_pressure(poly{k}_c, poly{k}_d, {len(a.coefficients)}, "
                         f"{literal(a.reference_pressure)}, {literal(lo)}, {literal(hi)}, {x});")
        else:  # a new actuator model: refuse rather than emit a wrong map
            raise ValueError(f"actuator {j} of robot '{robot.name}': no C translation of {type(a).__name__}")
    head = ((TEMPLATES / "poly_pressure.c.in").read_text().strip() + "\n\n" + "\n".join(tables) + "\n\n") \
        if poly_ids else ""
    lines.insert(0, "  if (q == NULL || p == NULL) return; /* nothing to read or write */")
    return render("pressure_map.c.in", HEAD=head, LINES="\n".join(lines)).rstrip("\n")


def _controller_defaults(model: Model) -> str:
    """The Python controller's default weights, read from ResolvedRateController itself (dt = 1 s,
    so its gain is gain·dt) and baked in for ccik_controller_init."""
    from ..control import ResolvedRateController

    w = ResolvedRateController(model, 1.0).tuning
    rows = [("GAIN_DT", w.gain, "K_p·dt (ccik_controller_init sets K_p = this / dt)"),
            ("ORIENTATION_GAIN_DT", w.orientation_gain, "K_o·dt"),
            ("POSITION_WEIGHT", w.position_weight, "w_p [1/m^2]"),
            ("ORIENTATION_WEIGHT", w.orientation_weight, "w_o [1/rad^2]"),
            ("DAMPING", w.damping, "lambda [1/m^2]"), ("REST_WEIGHT", w.rest_weight, "mu [1/m^2]"),
            ("POSTURE_GAIN", w.posture_gain, "K_r [1/s] of the posture stage")]
    lines = ["/* Defaults of ccik.control.ResolvedRateController, used by ccik_controller_init. */"]
    lines += [f"#define CCIK_CTRL_DEFAULT_{k} {literal(float(v))} /* {c} */" for k, v, c in rows]
    return "\n".join(lines)


def data_affine(model: Model) -> bool:
    return all(a is None or a.is_affine for a in model.robot.actuators)


def _table(model: Model, data: dict) -> str:
    lines = [" *   i  section  L0 [m]   d [m]   psi0 [rad]  length [min, max] [m]   rate [m/s]   "
             "pressure [min, max] [Pa]   rate [Pa/s]"]
    robot = model.robot
    offsets = model.geometry.reshape(robot.n_sections, -1)[:, 2]  # (L0, d, psi0, n_disks)
    owner = np.repeat(np.arange(robot.n_sections), robot.actuators_per_section)
    for i in range(model.n_actuators):
        k = int(owner[i])
        s = robot.sections[k]
        d = float(s.radii[i - robot.section_slice(k).start])
        lines.append(
            f" *  {i:2d}  {k:3d}     {s.rest_length:.4f}  {d:.4f}  {offsets[k]:+.4f}     "
            f"[{data['length_min'][i]:.6f}, {data['length_max'][i]:.6f}]  {data['length_rate'][i]:8.4g}   "
            f"[{data['pressure_min'][i]:.6g}, {data['pressure_max'][i]:.6g}]   {data['pressure_rate'][i]:8.4g}"
        )
    return "\n".join(lines)


def qp_max_iter(n: int, m_eq: int, m_in: int = 0) -> int:
    """ccik_qp_default_max_iter (ccik/csrc/ccik_qp.c), for the header; a test checks the two agree."""
    return 50 + 10 * (n + m_eq + m_in)


def _bounds_text(model: Model, parts, n_sum_rows: int) -> str:
    """The header's ITERATION BOUNDS paragraph, with this robot's numbers."""
    qp = qp_max_iter(model.n_actuators, n_sum_rows)
    sentences = ["ITERATION BOUNDS (this robot). ccik_fk / ccik_jacobian / ccik_fk_jacobian: straight-line "
                 "code, no loops over iterations."]
    if "controller" in parts:
        sentences.append(f"ccik_controller_step: one QP of at most {qp} active-set steps (cfg.max_iter <= 0; "
                         "else cfg.max_iter).")
    if "ik" in parts:
        if n_sum_rows == 0:
            step = (f"the direct step (at most 6 working-set guesses and 40 solves), then if needed one QP of "
                    f"at most {qp} steps")
        else:
            step = f"one QP of at most {qp} steps, plus one projection QP of at most {qp} steps at the start"
        sentences.append("ccik_ik_solve_robot: at most opt->max_iter (default 100) LM iterations, each one FK + "
                         f"Jacobian (position targets: the position rows only) and {step}.")
    return "\n".join(" * " + line for sentence in sentences for line in textwrap.wrap(sentence, 94))


def example_motion(model: Model) -> tuple[float, np.ndarray]:
    """main.c's tip speed [m/s] (5 % of the arm's rest length per second) and its start: each
    section bent a little within the feasible box (first actuator longer; the lengths stay within
    the box whatever the bending plane), its length sum kept if inextensible."""
    robot = model.robot
    lo, hi = robot.feasible_length_bounds.T
    if not robot.standard_layout:  # a consistent start: each section bent a little (an exact arc)
        q = _consistent_bent_start(robot)
        return 0.05 * float(sum(s.rest_length for s in robot.sections)), q
    q = lo + np.tile([0.6, 0.3, 0.3], robot.n_sections) * (hi - lo)
    for i, sec in enumerate(robot.sections):
        if not sec.extensible:
            k = slice(3 * i, 3 * i + 3)
            q[k] = robot.rest_lengths[k] + 0.1 * (hi[k] - lo[k]).min() * np.array([2.0, -1.0, -1.0]) / 2
    return 0.05 * float(sum(s.rest_length for s in robot.sections)), np.clip(q, lo, hi)


def _consistent_bent_start(robot) -> np.ndarray:
    """The lengths of one constant-curvature arc per section (s = L0, bent towards its first
    actuator by a tenth of what its length limits allow), within the limits: on every equality
    row of a robot with m ≠ 3 actuators, angles, radii or routed tendons."""
    b = robot.feasible_length_bounds
    for fraction in (0.1, 0.05, 0.02, 0.0):
        arcs = []
        for i, s in enumerate(robot.sections):
            rows = robot.section_slice(i)
            span = 0.5 * float(np.min(b[rows, 1] - b[rows, 0]))
            reach = i + 1 if s.tendon_routing == "base" else 1
            arcs.append((s.rest_length, fraction * span / (reach * float(np.max(s.radii))),
                         float(s.actuator_angles[0] - s.offset)))
        q = robot.lengths_from_arcs(arcs)
        if np.all((q >= b[:, 0]) & (q <= b[:, 1])):
            return q
    return np.clip(robot.rest_lengths, b[:, 0], b[:, 1])


def _readme_precision(parts, precision: str) -> str:
    other = "double" if precision == "float" else "float"
    return f"    make CPPFLAGS=-DCCIK_REAL={other}   # {other} precision instead of {precision}"


def _readme_parts(parts, example=None, precision: str = "double") -> str:
    """README sections for the controller and the IK, when generated. example: (IK target
    position [m], start q0 or None for the rest lengths), from `ik_example`. precision: the
    folder's ccik_real (float: the snippet's constants carry `f`, clean under -Wdouble-promotion
    -Wconversion)."""
    out = []

    def num(v) -> str:  # a C floating constant in the folder's precision
        t = _decimal(v)
        if precision != "float":
            return t
        return (t if any(c in t for c in ".e") else t + ".0") + "f"
    if "controller" in parts:
        out.append("""
## Controller (`ccik_controller.h`)

One resolved-rate step per call (`ccik_rr_step`, ccik_rr.c), the default
`ccik.control.ResolvedRateController`'s two stages (agreement ≤ 1e-9 m per step): a task QP, then a
posture QP that keeps the task motion, q_next within the length, pressure and rate limits.

    static ccik_controller ctrl;             /* one per controller (ccik_controller_sizeof() bytes) */
    ccik_controller_init(&ctrl, 0.01);       /* dt [s]; defaults of the Python controller */
    ccik_reference ref = {0};                /* position [m], velocity [m/s], optional pose */
    ccik_controller_result res;
    rc = ccik_controller_step(&ctrl, q, &ref, q_next, &res);

Return codes (`enum ccik_controller_status`): 0 solved; 1 QP step limit (its iterate, projected
onto the limits); 2 QP infeasible, 3 QP error, 4 FK/Jacobian not finite at q: each falls back
to the projection of dq = 0 (hold, or move back into the limits); 5 bad input (NaN/inf or
non-positive q, a non-finite reference, an orientation that is not a rotation, a bad
configuration, NULL): nothing written. `main.c` tracks a circle about the base axis with it.
""")
    if "ik" in parts:
        p, q0 = example
        start = "NULL" if q0 is None else "q0"
        start_decl = "" if q0 is None else (
            "\n    /* a bent start: the model is singular when straight */\n    static const ccik_real q0[CCIK_NQ] = {"
            + ", ".join(num(v) for v in q0) + "};")
        where = "from the rest lengths" if q0 is None else "from q0"
        out.append(f"""
## Inverse kinematics (`ccik_ik.h`, declared in `ccik.h`)

One Levenberg–Marquardt run with a box (+ sum) QP per iteration, every iterate within the
limits; the same algorithm as `ccik.solve_ik` (which adds random restarts on failure).

    static ccik_ik_workspace ws;             /* ccik_ik_workspace_sizeof() bytes, one per thread */
    ccik_real p[3] = {{{', '.join(num(v) for v in p)}}}, q[CCIK_NQ];{start_decl}
    ccik_ik_info info;
    int rc = ccik_ik_solve_position(p, {start}, q, &info, &ws);   /* {where} */

This robot reaches that target (it is the tip of an in-limit configuration, computed when the
folder was generated): rc is 0 and info.position_error is below 1e-6 m.

Pose and pointing targets: `ccik_ik_solve_robot` with a `ccik_ik_target`. Return codes
(`enum ccik_ik_status`): 0 converged (1e-6 m, 1e-6 rad by default); 1 iteration limit; 2 stalled
(a local minimum: the target may be unreachable; `q` is the closest point found); 3 FK failed
at the start; 4 inconsistent limits; 5 a QP failed; 6 bad input (NULL, non-finite numbers, a
start q0 with a length that is not positive or outside `ccik_length_min/max`, a rotation that is
not one, a zero direction, non-positive weight or tolerances). `q` is always within the limits.
""")
    return "".join(out)


EMBEDDED_FIGURES = Path(__file__).resolve().parent / "embedded_figures.json"


def _embedded_figures(model: Model) -> str:
    """The README's measured Cortex-M4F costs: the table `ccik bench embedded` measured for this
    robot (ccik/codegen/embedded_figures.json, written by `python -m ccik.bench.embedded --write`),
    when it is the robot and model measured; else how to measure them."""
    how = ("`ccik bench embedded --robot NAME` (needs arm-none-eabi-gcc and qemu-system-arm; it\n"
           "links each entry point alone into a bare-metal program and runs it under\n"
           "`qemu-system-arm -M mps2-an386 -icount shift=0`).")
    try:
        data = json.loads(EMBEDDED_FIGURES.read_text())
        rows = [r for r in data["rows"] if r["robot"] == model.robot.name]
    except (OSError, ValueError, KeyError, TypeError):
        rows = []
    if not rows or model.name != "allen":
        return f"\nMeasure text size, worst stack and instructions per call of each entry point: {how}\n"
    flags = " ".join(data.get("flags", []))
    lines = [f"\n### Measured on an emulated Cortex-M4F (robot {model.robot.name}, model allen)\n",
             f"arm-none-eabi-gcc `{flags}`,",
             "each entry point linked alone (`--gc-sections`). Text: the code and constants it adds;",
             "stack: its worst stack (painted); instructions per call (counts, not cycles: qemu has",
             "no cycle model; multiply by your core's cycles per instruction). Measured by",
             how + "\n",
             "| precision | entry point | text [B] | stack [B] | instructions / call | software double |",
             "|---|---|---:|---:|---:|---|"]
    for r in rows:
        lines.append(f"| {r['precision']} | `ccik_{r['entry']}` | {r['text_bytes']} | {r['stack_bytes']} | "
                     f"{r['instructions']:.0f} | {'yes' if r['soft_double'] else 'no'} |")
    sets = [x for x in data.get("ik_sets", []) if x.get("robot") == model.robot.name]
    if sets:
        lines += ["", "The IK row is one target (the README's example). Its cost depends on the target: over "
                  f"{sets[0]['targets']} seeded random reachable", "targets (tips of uniform in-limit "
                  "configurations), each solved once from the same start:", ""]
        for x in sets:
            lines.append(f"- {x['precision']}: {x['converged']}/{x['targets']} converged, instructions median "
                         f"{x['median_instructions']:.0f} and largest {x['max_instructions']:.0f}, worst stack "
                         f"{x['worst_stack_bytes']} B, largest error "
                         + ("below 1e-9 m" if x['max_position_error'] == 0 else f"{x['max_position_error']:.1e} m")
                         + " (its own FK, to 1e-9 m).")
    return "\n".join(lines) + "\n"


def _decimal(v: float) -> str:
    """A length [m] to the nanometre, as C and Python read it back (no -0, no 1e-17)."""
    return f"{round(float(v), 9) + 0.0:.9g}"


def ik_example(model: Model) -> tuple[np.ndarray, np.ndarray | None]:
    """A position target for the README's IK snippet that this robot reaches from the snippet's
    start: the tip of a configuration between the rest lengths and main.c's bent start, printed
    to 9 digits, and checked with the numpy twin of the C solver (ccik.ik.lm, one run, as
    ccik_ik_solve_position does). The start is the rest lengths (NULL in C) unless the model is
    singular there (Jones, Walker–Frazelle when straight): then main.c's bent start."""
    from ..ik import lm
    from ..ik.context import context

    robot = model.robot
    ctx = context(model)
    fkj = ctx.fkj(model)
    rest = robot.rest_lengths
    _, bent = example_motion(model)
    starts = [None, bent] if fkj(rest) is not None else [bent]
    for scale in (0.5, 0.25, 0.1, 0.02):
        q_target = rest + scale * (bent - rest)
        try:
            p = model.fk(q_target)[:3, 3]
        except Exception:  # noqa: BLE001 - a singular model at this blend: try the next one
            continue
        p = np.array([float(_decimal(v)) for v in p])
        for q0 in starts:
            pb = lm.Problem(ctx.lb, ctx.ub, ctx.A, ctx.b, rest, 0, p, np.eye(3), np.zeros(3), 0.0)
            _, info = lm.solve_one(fkj, pb, rest if q0 is None else q0, lm.LMOptions())
            if info.status == lm.CONVERGED:
                return p, q0
    # Last resort (never needed by the bundled robots; e.g. an inextensible section whose limits
    # allow only its rest lengths): the rest tip from the rest lengths, else the bent start's.
    if starts[0] is None:
        return np.array([float(_decimal(v)) for v in model.fk(rest)[:3, 3]]), None
    return np.array([float(_decimal(v)) for v in model.fk(bent, allow_outside_limits=True)[:3, 3]]), bent



def generate(model: Model, out_dir, what=("fk", "jacobian"), precision: str = "double",
             force: bool = False, prefix: str = "ccik", controller=None) -> Generated:
    """Write C99 sources, ccik.h, Makefile, main.c and README.md for `model` into `out_dir`.

    controller: a ResolvedRateController built with tasks= (and constraints=) for `model`: the
    folder is then its task controller (ccik.codegen.tasks): prefix applies; precision must be
    "double" and `what` its default (refused by name otherwise).

    what: parts to include, any of "fk", "jacobian", "ik", "controller" (comma string or
    sequence); fk and jacobian are always included. precision: "double" or "float" (the
    default of CCIK_REAL in the generated header; the sources build in either).
    prefix: the C identifier every exported function, type, macro and file carries
    (`<prefix>_fk`, `<prefix>_real`, `<PREFIX>_NQ`, `<prefix>.h`), so that several folders link
    into one program.
    force: write even into a folder that holds files ccik did not write (see
    `ccik.codegen.folder`: by default only a missing or empty folder, or one ccik generated
    before, is written; its stale ccik files and build products are removed). Nothing is
    written before every check has passed.
    """
    if not isinstance(model, Model):
        raise ValueError(f"model must be a ccik Model (from make_model), got {type(model).__name__}")
    if controller is not None:
        if controller.model is not model:
            raise ValueError("controller: built for another model than `model`")
        return generate_task_controller(controller, out_dir, force=force, prefix=prefix, precision=precision,
                                        what=what)
    parts = _checked_parts(model, what, precision, prefix)
    out = folder.check_out_dir(out_dir)
    folder.plan(out, {}, (), force=force)  # refuse a foreign folder before the slow part

    fk, fkj = baked_functions(model)
    data = _robot_data(model)
    eq = _equality_text(model, data)
    robot = model.robot
    opts = ", ".join(f"{k}={v!r}" for k, v in model.options.items()) or "none"
    common = dict(
        ROBOT=robot.name, MODEL=model.name, OPTIONS=opts, NQ=model.n_actuators, NS=robot.n_sections,
        PRECISION=precision, CFLAGS=STRICT_CFLAGS,
    )
    files: dict[str, bytes] = {}  # name → content, written together once everything is rendered
    model_c = _model_source(model, common, fk, fkj, data, eq)
    files["ccik.h"] = _header(model, parts, precision, common, data, eq).encode()
    files["ccik_real.h"] = (CSRC / "ccik_real.h").read_text().replace(
        "#define CCIK_REAL double", f"#define CCIK_REAL {precision}").encode()
    files["ccik_model.c"] = model_c.encode()
    sources, copies = _part_sources(model, parts, common, fkj, eq, files)
    files["main.c"] = _example_main(model, parts, common).encode()
    files.update(_build_and_readme(model, parts, precision, prefix, common, sources, copies))
    files = apply_prefix(files, prefix)
    sources = [next(iter(apply_prefix({name: b""}, prefix))) for name in sources]
    manifest = {
        "generator": "ccik.codegen", "prefix": prefix, "robot": robot.name, "model": model.name, "options": model.options,
        "n_actuators": model.n_actuators, "n_sections": robot.n_sections, "what": list(parts), "precision": precision,
        "sources": sources, "geometry": model.geometry.tolist(), "rest_lengths": robot.rest_lengths.tolist(),
        "fk_instructions": fk.n_instructions(), "fk_jacobian_instructions": fkj.n_instructions(),
        **({} if robot.standard_layout else {"bent_start": _consistent_bent_start(robot).tolist()}),
        "files": {name: folder.sha256(data) for name, data in files.items()},
    }
    files[MANIFEST] = json.dumps(manifest, indent=2).encode()
    stale, products = folder.plan(out, files, sources, force=force, prefix=prefix)
    removed = folder.write(out, files, stale, products)
    return Generated(out, tuple(sources), parts, precision, model.n_actuators, tuple(files), tuple(removed))


def _checked_parts(model: Model, what, precision: str, prefix: str) -> tuple[str, ...]:
    """The parts `what` names (fk and jacobian always), after checking precision, prefix, that
    each part's C source ships with ccik, and that a controller's actuator maps are affine."""
    if precision not in ("double", "float"):
        raise ValueError(f"precision must be 'double' or 'float', got {precision!r}")
    parts = parse_what(what)
    check_prefix(prefix)
    missing = [p for p in ("ik", "controller") if p in parts and not (CSRC / f"ccik_{'ik' if p == 'ik' else 'controller'}.c").exists()]
    if missing:
        raise ValueError(f"part(s) {', '.join(missing)} are not available in this version of ccik")
    if "controller" in parts and not data_affine(model):
        raise ValueError("the C controller step needs affine actuator maps (or none); "
                         f"robot '{model.robot.name}' has a nonlinear one")
    return parts


def _indent(body: str) -> str:
    return "\n".join("  " + line for line in body.splitlines())


def _model_source(model: Model, common: dict, fk: ca.Function, fkj: ca.Function, data: dict, eq: dict) -> str:
    """ccik_model.c: the FK and FK + Jacobian bodies CasADi's instructions print, the robot's
    limits and equality rows as const tables, and the pressure map."""
    fk_body, used1 = function_body(fk, finite_flag="*finite")
    fkj_body, used2 = function_body(fkj, finite_flag="*finite")
    arrays = []
    for key, comment in (("rest_lengths", "rest length L0 of each actuator's section [m]"),
                         ("length_min", "feasible length lower bound (length limits ∩ pressure-limit image) [m]"),
                         ("length_max", "feasible length upper bound [m]"),
                         ("length_rate", "max |dl/dt| [m/s] (INFINITY: none)"),
                         ("pressure_min", "pressure lower limit [Pa] (-INFINITY: no pressure model)"),
                         ("pressure_max", "pressure upper limit [Pa]"),
                         ("pressure_rate", "max |dp/dt| [Pa/s] (INFINITY: none)"),
                         ("pressure_slope", "dp/dl [Pa/m] of the actuator map at rest (exact when affine)"),
                         ("pressure_at_rest", "pressure at the rest length [Pa]"),
                         ("length_per_pressure", "dl/dp [m/Pa] of affine actuator maps (0: none)")):
        arrays.append(f"/* {comment} */\nconst ccik_real ccik_{key}[CCIK_NQ] = {_carray(data[key])};")
    arrays.append("/* 1 for sections whose arc length is fixed (standard layout: l1 + l2 + l3 = 3 L0) */\n"
                  f"const int ccik_inextensible[CCIK_N_SECTIONS] = {{{', '.join(map(str, data['inextensible']))}}};")
    if eq["tables"]:
        arrays.append(eq["tables"])
    return render(
        "ccik_model.c.in", **common,
        MATH=math_helpers(used1 | used2),
        FK_BODY=_indent(fk_body), FKJ_BODY=_indent(fkj_body),
        FK_OPS=fk.n_instructions(), FKJ_OPS=fkj.n_instructions(),
        ROBOT_DATA="\n\n".join(arrays),
        SUM_ROWS=len(data["sum_rhs"]), PRESSURE_MAP=pressure_map_c(model.robot),
    )


def _header(model: Model, parts, precision: str, common: dict, data: dict, eq: dict) -> str:
    """ccik.h: the robot's table, sizes and bounds, and the declarations of the parts."""
    robot = model.robot
    # One definition of ccik_real for the whole folder (ccik_real.h, with this folder's default),
    # included by ccik.h and ccik_qp.h alike: no source compiled alone can pick another precision.
    real_block = '#include "ccik_real.h" /* ccik_real = CCIK_REAL, default ' + precision + ' in this folder */'
    if "controller" in parts or "ik" in parts:
        real_block += '\n#include "ccik_qp.h"'
    includes = []
    if "ik" in parts:
        weight = float(sum(sec.rest_length for sec in robot.sections))
        includes.append(render("ik_api.h.in", IK_WEIGHT=repr(weight)).strip())
    if "controller" in parts:
        includes.append(_controller_defaults(model) + '\n#include "ccik_controller.h"')
    return render(
        "ccik.h.in", **common, TABLE=_table(model, data), REAL_BLOCK=real_block,
        REAL_DEFAULT="float" if precision == "float" else "double",
        PRECISION_NOTE=(" * Single-precision results stay within |dT| <= 1e-5 and |dJ| <= 1e-4 max|J| of double; the\n"
                        " * IK and the controller step in float: see README.md, Accuracy."),
        BOUNDS=_bounds_text(model, parts, len(data["sum_rhs"])),
        PART_INCLUDES="\n".join(includes) or "/* (no IK / controller in this build) */",
        INEXTENSIBLE=sum(data["inextensible"]), EQ_NOTE=eq["note"], EQ_DEFINES=eq["defines"], EQ_DECLS=eq["decls"],
        LAYOUT=_layout_text(robot)[0], PER_SECTION=_layout_text(robot)[1],
    )


def _part_sources(model: Model, parts, common: dict, fkj: ca.Function, eq: dict, files: dict) -> tuple[list, list]:
    """(the folder's C sources, the ccik/csrc files it copies): the IK's robot file (position
    FK and the equality setup) and the copies of the QP, IK and controller C, added to `files`."""
    sources = ["ccik_model.c"]
    copies = []
    if "controller" in parts or "ik" in parts:
        copies += ["ccik_qp.h", "ccik_qp.c", "ccik_so3.h"]
    if "ik" in parts:
        copies += ["ccik_ik.h", "ccik_ik.c"]
        fkp = position_function(model)
        fkp_body, used_p = function_body(fkp, finite_flag="*finite")
        files["ccik_ik_robot.c"] = render(
            "ccik_ik_robot.c.in", **common, MATH=math_helpers(used_p), FKP_BODY=_indent(fkp_body), EQ_SETUP=eq["setup"],
            FKP_OPS=fkp.n_instructions(), FKJ_OPS=fkj.n_instructions()).encode()
        sources.append("ccik_ik_robot.c")
    if "controller" in parts:
        copies += ["ccik_rr.h", "ccik_rr.c", "ccik_controller.h", "ccik_controller.c"]
    for name in copies:
        files[name] = (CSRC / name).read_bytes()
        if name.endswith(".c"):
            sources.append(name)
    return sources, copies


def _example_main(model: Model, parts, common: dict) -> str:
    """main.c: the FK example, or with the controller a tracked tip motion from example_motion,
    reporting the pressures of the pressure actuators."""
    example = "main_controller.c.in" if "controller" in parts else "main_fk.c.in"
    speed, q_start = example_motion(model)
    has_p = model.robot.has_pressure
    if has_p.all():
        report = ('printf(" m; pressures in [");\n  print_sci(p_min, 4);\n  printf(", ");\n  print_sci(p_max, 4);\n'
                  '  printf("] Pa\\n");')
    elif has_p.any():
        report = ('printf(" m; pressures in [");\n  print_sci(p_min, 4);\n  printf(", ");\n  print_sci(p_max, 4);\n'
                  '  printf("] Pa (pressure actuators only; the others are tendons)\\n");')
    else:  # tendons only: the pressure outputs are placeholders, not pressures
        report = 'printf(" m (tendon-driven: no pressure actuators)\\n");\n  (void)p_min;\n  (void)p_max;'
    mask = "{" + ", ".join("1" if h else "0" for h in has_p) + "}"
    return render(example, **common, HELPERS=(TEMPLATES / "main_helpers.c.in").read_text(),
                  EXAMPLE_SPEED=f"{speed:.4g}", PRESSURE_REPORT=report,
                  PRESSURE_ACTUATOR=mask,
                  EXAMPLE_Q0=_carray(q_start, per_line=3))


def _build_and_readme(model: Model, parts, precision: str, prefix: str, common: dict, sources, copies) -> dict:
    """{name: bytes} of the Makefile, CMakeLists.txt and README.md."""
    real_flag = "-DCCIK_REAL=float" if precision == "float" else ""
    headers = ["ccik.h", "ccik_real.h"] + [c for c in copies if c.endswith(".h")]
    return {
        "Makefile": render("Makefile.in", **common, SOURCES=" ".join(sources), REAL_FLAG=real_flag,
                           HEADERS=" ".join(headers), WARNFLAGS=WARN_CFLAGS).encode(),
        "CMakeLists.txt": render("CMakeLists.txt.in", **common, SOURCES=" ".join(sources), PREFIX=prefix,
                                 PREFIX_UPPER=prefix.upper(), WARNFLAGS=WARN_CFLAGS).encode(),
        "README.md": render("README.md.in", **common, PARTS=", ".join(parts), PREFIX=prefix,
                            PRECISION_BUILD=_readme_precision(parts, precision), WARNFLAGS=WARN_CFLAGS,
                            EMBEDDED_FIGURES=_embedded_figures(model),
                            PART_SECTIONS=_readme_parts(parts, ik_example(model) if "ik" in parts else None, precision)
                            ).encode(),
    }
