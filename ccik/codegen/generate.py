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
import re
import textwrap
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from ..model import Model
from . import folder
from .emit import function_body, literal, math_helpers

CSRC = Path(__file__).resolve().parent.parent / "csrc"
TEMPLATES = Path(__file__).resolve().parent / "templates"
PARTS = ("fk", "jacobian", "ik", "controller")
STRICT_CFLAGS = "-std=c99 -O2 -Wall -Wextra -Werror -pedantic"
# The warnings every generated and copied file (main.c included) is clean under, in both
# precisions, on gcc and clang: the folder's Makefile and CMake build use them.
WARN_CFLAGS = ("-std=c99 -Wall -Wextra -Werror -pedantic -Wconversion -Wsign-conversion -Wdouble-promotion "
               "-Wshadow")
MANIFEST = folder.MANIFEST
# Single precision (CCIK_REAL=float) against the double-precision Python model, over random
# in-limit configurations of the bundled robots: max |ΔT| (m for positions, 1 for rotations) and
# max |ΔJ| / max |J|. Measured (octarm): Allen 2.9e-6 / 2.1e-6, Godage 1.2e-6 / 1.1e-6, Jones
# 1.4e-6 / 2.0e-5, Walker–Frazelle 2.1e-6 / 1.6e-5 (Jones's √g and Walker–Frazelle's ratio lose
# more digits); the bounds below leave a factor ≥ 3. Part of it is rounding q itself to float.
FLOAT_TOLERANCE = {"T": 1e-5, "J": 1e-4}


@dataclass(frozen=True)
class Generated:
    """What `generate` wrote: the folder, its C sources, and the parts included."""

    out_dir: Path
    sources: tuple[str, ...]
    what: tuple[str, ...]
    precision: str
    n_actuators: int
    files: tuple[str, ...] = ()    # every file ccik wrote (the manifest last)
    removed: tuple[str, ...] = ()  # its stale files and old build products, removed

    def manifest(self) -> dict:
        return json.loads((self.out_dir / MANIFEST).read_text())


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


def _parse_what(what) -> tuple[str, ...]:
    """Part names, case-insensitive; repeats are allowed (a set); unknown names are named."""
    if isinstance(what, str):
        what = [w.strip() for w in what.split(",") if w.strip()]
    try:
        what = tuple(what)
    except TypeError:
        raise ValueError(f"what must be a comma list or a sequence of {', '.join(PARTS)}, got {what!r}") from None
    bad = [w for w in what if not isinstance(w, str) or w.strip().lower() not in PARTS]
    if bad:
        raise ValueError(f"what: unknown part{'s' if len(bad) > 1 else ''} {', '.join(map(repr, bad))}; "
                         f"the parts are {', '.join(PARTS)} (case-insensitive, comma-separated)")
    if not what:
        raise ValueError(f"what must name at least one of {', '.join(PARTS)}")
    need = {w.strip().lower() for w in what} | {"fk", "jacobian"}  # IK and controller call both
    return tuple(p for p in PARTS if p in need)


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
    return _render("pressure_map.c.in", HEAD=head, LINES="\n".join(lines)).rstrip("\n")


def _controller_defaults(model: Model) -> str:
    """The Python controller's default weights, read from ResolvedRateController itself (dt = 1 s,
    so its gain is gain·dt) and baked in for ccik_controller_init."""
    from ..control import ResolvedRateController

    w = ResolvedRateController(model, 1.0).weights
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


def _example_motion(model: Model) -> tuple[float, np.ndarray]:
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

One resolved-rate step per call, the same C function (`ccik_rr_step`, ccik_rr.c) as the default
`ccik.control.ResolvedRateController` step (agreement ≤ 1e-9 m per step): a task QP, then a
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
    _, bent = _example_motion(model)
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


PREFIX_PATTERN = re.compile(r"[A-Za-z][A-Za-z0-9]*(_[A-Za-z0-9]+)*")
_C_KEYWORDS = frozenset("""auto break case char const continue default do double else enum extern float for goto if
    inline int long register restrict return short signed sizeof static struct switch typedef union unsigned void
    volatile while asm fortran""".split())
# Not keywords in C99/C11 but macros of standard headers (keywords from C23 on for some): a
# program including the header would have the prefix replaced wherever it appears alone.
_C_HEADER_MACROS = {
    "bool": "<stdbool.h>", "true": "<stdbool.h>", "false": "<stdbool.h>", "complex": "<complex.h>",
    "imaginary": "<complex.h>", "alignas": "<stdalign.h>", "alignof": "<stdalign.h>",
    "noreturn": "<stdnoreturn.h>", "static_assert": "<assert.h>", "thread_local": "<threads.h>",
}
_C23_KEYWORDS = frozenset("bool true false alignas alignof static_assert thread_local".split())
# Names a prefix would collide with in a C build: the stems of the C standard and common POSIX
# headers (a prefix `math` writes math.h), the C runtime's libraries (`m` writes libm.a, which
# -lm would then pick), and the targets Make and CMake reserve or this folder's Makefile defines.
_C_HEADERS = frozenset("""assert complex ctype errno fenv float inttypes iso646 limits locale math setjmp signal
    stdalign stdarg stdatomic stdbool stddef stdint stdio stdlib stdnoreturn string tgmath threads time uchar
    wchar wctype unistd fcntl pthread sched semaphore strings syslog termios dirent dlfcn poll alloca malloc
    memory endian features errno""".split())
# Headers of newlib (the C library of arm-none-eabi-gcc) beyond the standard and POSIX ones above.
_NEWLIB_HEADERS = frozenset("""ar argz cpio devctl elf envlock envz fastmath fnmatch getopt glob grp iconv ieeefp
    langinfo libgen ndbm newlib paths pwd reent regdef regex search spawn stdio_ext tar unctrl utime utmp
    wordexp""".split())
# Headers firmware projects commonly hold or include: a folder's header of that name would hide
# theirs (on case-insensitive file systems too: FreeRTOS.h).
_FIRMWARE_HEADERS = {
    "main": "STM32Cube projects' main.h", "arm_math": "CMSIS-DSP's arm_math.h",
    "arm_const_structs": "CMSIS-DSP's arm_const_structs.h", "cmsis_os": "CMSIS-RTOS's cmsis_os.h",
    "cmsis_os2": "CMSIS-RTOS2's cmsis_os2.h", "cmsis_compiler": "CMSIS-Core's cmsis_compiler.h",
    "freertos": "FreeRTOS.h", "task": "FreeRTOS's task.h", "queue": "FreeRTOS's queue.h",
    "semphr": "FreeRTOS's semphr.h",
}
# The C runtime's libraries, host and newlib (-lrdimon: semihosting, -lc_nano: newlib-nano).
_SYSTEM_LIBRARIES = frozenset("""c m rt dl g gcc gcc_s nosys pthread util crypt resolv nsl stdc atomic ssp rdimon
    rdimon_nano rdpmon c_nano g_nano semihost""".split())
_BUILD_TARGETS = frozenset("""all clean help install test lib run example depend package package_source
    edit_cache rebuild_cache list_install_components install_strip""".split())
# A segment X after the first in a prefix P = Q_X_... would make a name of folder P equal one of
# folder Q when Q's names include ccik_X_Y and ccik_Y both: only `fk` (ccik_fk_jacobian and
# ccik_jacobian). Header guards and file names are kept apart otherwise (the main header's guard
# ends in _H_INCLUDED; the other files are named <prefix>-<stem>). A test derives this set again
# from a folder with every part.
COLLIDING_SEGMENTS = frozenset({"fk"})


def check_prefix(prefix, name: str = "prefix") -> str:
    """prefix as given, or ValueError naming `name` (the field: `--prefix` on the command line).

    A C identifier of lower-case letters, digits and single inner underscores (no leading,
    trailing or double underscore: those names are reserved), at most 24 characters; not a C
    keyword, a macro of a standard header (`bool`, `complex`), the stem of a C standard, POSIX,
    newlib or common firmware header (`main`, `arm_math`), a C runtime library (`m` → libm.a), a Make
    or CMake target, a name C reserves for its library (is*, to*, str*, mem*, wcs* then a
    lower-case letter), nor `ccik_...` (the default folder's names). Lower case because the macros
    carry it upper-cased: two prefixes differing only in case would share every macro (and, on
    case-insensitive file systems, every file)."""
    if not isinstance(prefix, str) or not PREFIX_PATTERN.fullmatch(prefix) or len(prefix) > 24 \
            or prefix in _C_KEYWORDS:
        raise ValueError(f"{name} must be a C identifier (a letter, then letters, digits and single inner "
                         f"underscores; at most 24 characters; not a C keyword), got {prefix!r}")
    if prefix != prefix.lower():
        raise ValueError(f"{name} must be lower case (its macros are {prefix.upper()}_*: prefixes differing only "
                         f"in case would share them, and their files on case-insensitive file systems), got "
                         f"{prefix!r}; use {prefix.lower()!r}")
    why = None
    if prefix in _C_HEADER_MACROS:
        why = (f"'{prefix}' is a macro of {_C_HEADER_MACROS[prefix]}, which a program including that header "
               f"would expand wherever the prefix stands alone" + (" (and a keyword from C23 on)"
                                                                    if prefix in _C23_KEYWORDS else ""))
    elif prefix in _C_HEADERS:
        why = f"its header {prefix}.h would hide the system header <{prefix}.h>"
    elif prefix in _NEWLIB_HEADERS:
        why = f"its header {prefix}.h would hide newlib's <{prefix}.h> (the C library of arm-none-eabi-gcc)"
    elif prefix in _FIRMWARE_HEADERS:
        why = f"its header {prefix}.h would hide {_FIRMWARE_HEADERS[prefix]}"
    elif prefix in _SYSTEM_LIBRARIES:
        why = f"its library lib{prefix}.a would be taken for the system's (-l{prefix})"
    elif prefix in _BUILD_TARGETS:
        why = f"'{prefix}' is a Make/CMake target name (the folder's CMake target carries the prefix)"
    elif re.match(r"(is|to|str|mem|wcs)[a-z]", prefix):
        why = (f"C reserves external names beginning with {re.match(r'is|to|str|mem|wcs', prefix).group()} and a "
               f"lower-case letter for its library ({prefix}_fk would be one)")
    elif prefix.startswith("ccik_"):
        why = "names ccik_* are those of a folder generated with the default prefix ccik"
    else:
        bad = [seg for seg in prefix.split("_")[1:] if seg in COLLIDING_SEGMENTS]
        if bad:
            head = prefix[:prefix.index("_" + bad[0])]
            why = (f"its names would collide with those of a folder prefixed {head!r} "
                   f"({prefix}_jacobian is {head}_fk_jacobian); use another segment than '{bad[0]}'")
    if why:
        raise ValueError(f"{name} {prefix!r} is refused: {why}")
    return prefix


def apply_prefix(files: dict[str, bytes], prefix: str) -> dict[str, bytes]:
    """The folder's files with every exported name carrying `prefix`: identifiers `ccik_*` →
    `<prefix>_*`, macros `CCIK_*` → `<PREFIX>_*` (also after -D), `ccik.h` → `<prefix>.h`,
    `libccik.a` → `lib<prefix>.a`, and the other files `ccik_<stem>.c/.h` → `<prefix>-<stem>.c/.h`:
    the hyphen, which no prefix holds, keeps them apart from the main header of a folder prefixed
    `<prefix>_<stem>` (folders `arm` and `arm_ik` share one program). The one place the prefix is
    applied (the sources in ccik/csrc keep `ccik_`, which the Python extensions compile); the
    manifest's name stays ccik_codegen.json."""
    if prefix == "ccik":
        return dict(files)
    upper = prefix.upper()
    rules = [(re.compile(r"(?<![A-Za-z0-9_])ccik_(?!codegen\.json)(\w+)\.([ch])\b"), prefix + r"-\1.\2"),
             (re.compile(r"(?<![A-Za-z0-9_])ccik_(?!codegen\.json)"), prefix + "_"),
             (re.compile(r"(?:(?<![A-Za-z0-9_])|(?<=-D))CCIK_"), upper + "_"),
             (re.compile(r"(?<![A-Za-z0-9_])ccik\.h\b"), prefix + ".h"),
             (re.compile(r"(?<![A-Za-z0-9_])libccik\.a\b"), f"lib{prefix}.a")]

    def rename(text: str) -> str:
        for pattern, repl in rules:
            text = pattern.sub(repl, text)
        return text

    return {rename(name): rename(data.decode()).encode() for name, data in files.items()}


def _render(name: str, **values) -> str:
    text = (TEMPLATES / name).read_text()
    for key, value in values.items():
        text = text.replace("@" + key + "@", str(value))
    leftover = re.findall(r"@[A-Z][A-Z_]*@", text)
    if leftover:  # a template placeholder with no value: a bug here, not in user input
        raise RuntimeError(f"template {name}: unfilled placeholder(s) {leftover}")
    return text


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
        from .tasks import generate_task_controller

        if controller.model is not model:
            raise ValueError("controller: built for another model than `model`")
        return generate_task_controller(controller, out_dir, force=force, prefix=prefix, precision=precision,
                                        what=what)
    if precision not in ("double", "float"):
        raise ValueError(f"precision must be 'double' or 'float', got {precision!r}")
    parts = _parse_what(what)
    check_prefix(prefix)
    missing = [p for p in ("ik", "controller") if p in parts and not (CSRC / f"ccik_{'ik' if p == 'ik' else 'controller'}.c").exists()]
    if missing:
        raise ValueError(f"part(s) {', '.join(missing)} are not available in this version of ccik")
    if "controller" in parts and not data_affine(model):
        raise ValueError("the C controller step needs affine actuator maps (or none); "
                         f"robot '{model.robot.name}' has a nonlinear one")
    out = folder.check_out_dir(out_dir)
    folder.plan(out, {}, (), force=force)  # refuse a foreign folder before the slow part
    files: dict[str, bytes] = {}  # name → content, written together once everything is rendered

    n = model.n_actuators
    fk, fkj = baked_functions(model)
    fk_body, used1 = function_body(fk, finite_flag="*finite")
    fkj_body, used2 = function_body(fkj, finite_flag="*finite")
    data = _robot_data(model)
    uses_qp = "controller" in parts or "ik" in parts
    robot = model.robot
    opts = ", ".join(f"{k}={v!r}" for k, v in model.options.items()) or "none"
    common = dict(
        ROBOT=robot.name, MODEL=model.name, OPTIONS=opts, NQ=n, NS=robot.n_sections,
        PRECISION=precision, CFLAGS=STRICT_CFLAGS,
    )

    def indent(body: str) -> str:
        return "\n".join("  " + line for line in body.splitlines())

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
    eq = _equality_text(model, data)
    if eq["tables"]:
        arrays.append(eq["tables"])
    model_c = _render(
        "ccik_model.c.in", **common,
        MATH=math_helpers(used1 | used2),
        FK_BODY=indent(fk_body), FKJ_BODY=indent(fkj_body),
        FK_OPS=fk.n_instructions(), FKJ_OPS=fkj.n_instructions(),
        ROBOT_DATA="\n\n".join(arrays),
        SUM_ROWS=len(data["sum_rhs"]), PRESSURE_MAP=pressure_map_c(robot),
    )
    # One definition of ccik_real for the whole folder (ccik_real.h, with this folder's default),
    # included by ccik.h and ccik_qp.h alike: no source compiled alone can pick another precision.
    real_block = '#include "ccik_real.h" /* ccik_real = CCIK_REAL, default ' + precision + ' in this folder */'
    if uses_qp:
        real_block += '\n#include "ccik_qp.h"'
    includes = []
    if "ik" in parts:
        weight = float(sum(sec.rest_length for sec in robot.sections))
        includes.append(_render("ik_api.h.in", IK_WEIGHT=repr(weight)).strip())
    if "controller" in parts:
        includes.append(_controller_defaults(model) + '\n#include "ccik_controller.h"')
    header = _render(
        "ccik.h.in", **common, TABLE=_table(model, data), REAL_BLOCK=real_block,
        REAL_DEFAULT="float" if precision == "float" else "double",
        PRECISION_NOTE=(" * Single-precision results stay within |dT| <= 1e-5 and |dJ| <= 1e-4 max|J| of double; the\n"
                        " * IK and the controller step in float: see README.md, Accuracy."),
        BOUNDS=_bounds_text(model, parts, len(data["sum_rhs"])),
        PART_INCLUDES="\n".join(includes) or "/* (no IK / controller in this build) */",
        INEXTENSIBLE=sum(data["inextensible"]), EQ_NOTE=eq["note"], EQ_DEFINES=eq["defines"], EQ_DECLS=eq["decls"],
        LAYOUT=_layout_text(robot)[0], PER_SECTION=_layout_text(robot)[1],
    )
    files["ccik.h"] = header.encode()
    files["ccik_real.h"] = (CSRC / "ccik_real.h").read_text().replace(
        "#define CCIK_REAL double", f"#define CCIK_REAL {precision}").encode()
    files["ccik_model.c"] = model_c.encode()
    sources = ["ccik_model.c"]
    copies = []
    if uses_qp:
        copies += ["ccik_qp.h", "ccik_qp.c"]
    if "ik" in parts:
        copies += ["ccik_ik.h", "ccik_ik.c"]
        fkp = position_function(model)
        fkp_body, used_p = function_body(fkp, finite_flag="*finite")
        files["ccik_ik_robot.c"] = _render(
            "ccik_ik_robot.c.in", **common, MATH=math_helpers(used_p), FKP_BODY=indent(fkp_body), EQ_SETUP=eq["setup"],
            FKP_OPS=fkp.n_instructions(), FKJ_OPS=fkj.n_instructions()).encode()
        sources.append("ccik_ik_robot.c")
    if "controller" in parts:
        copies += ["ccik_rr.h", "ccik_rr.c", "ccik_controller.h", "ccik_controller.c"]
    for name in copies:
        files[name] = (CSRC / name).read_bytes()
        if name.endswith(".c"):
            sources.append(name)
    example = "main_controller.c.in" if "controller" in parts else "main_fk.c.in"
    speed, q_start = _example_motion(model)
    has_p = robot.has_pressure
    if has_p.all():
        report = ('printf(" m; pressures in [");\n  print_sci(p_min, 4);\n  printf(", ");\n  print_sci(p_max, 4);\n'
                  '  printf("] Pa\\n");')
    elif has_p.any():
        report = ('printf(" m; pressures in [");\n  print_sci(p_min, 4);\n  printf(", ");\n  print_sci(p_max, 4);\n'
                  '  printf("] Pa (pressure actuators only; the others are tendons)\\n");')
    else:  # tendons only: the pressure outputs are placeholders, not pressures
        report = 'printf(" m (tendon-driven: no pressure actuators)\\n");\n  (void)p_min;\n  (void)p_max;'
    mask = "{" + ", ".join("1" if h else "0" for h in has_p) + "}"
    files["main.c"] = _render(example, **common, HELPERS=(TEMPLATES / "main_helpers.c.in").read_text(),
                              EXAMPLE_SPEED=f"{speed:.4g}", PRESSURE_REPORT=report,
                              PRESSURE_ACTUATOR=mask,
                              EXAMPLE_Q0=_carray(q_start, per_line=3)).encode()
    real_flag = "-DCCIK_REAL=float" if precision == "float" else ""
    headers = ["ccik.h", "ccik_real.h"] + [c for c in copies if c.endswith(".h")]
    files["Makefile"] = _render("Makefile.in", **common, SOURCES=" ".join(sources), REAL_FLAG=real_flag,
                                HEADERS=" ".join(headers), WARNFLAGS=WARN_CFLAGS).encode()
    files["CMakeLists.txt"] = _render("CMakeLists.txt.in", **common, SOURCES=" ".join(sources), PREFIX=prefix,
                                      PREFIX_UPPER=prefix.upper(), WARNFLAGS=WARN_CFLAGS).encode()
    files["README.md"] = _render("README.md.in", **common, PARTS=", ".join(parts), PREFIX=prefix,
                                 PRECISION_BUILD=_readme_precision(parts, precision), WARNFLAGS=WARN_CFLAGS,
                                 EMBEDDED_FIGURES=_embedded_figures(model),
                                 PART_SECTIONS=_readme_parts(parts, ik_example(model) if "ik" in parts else None, precision)
                                 ).encode()
    files = apply_prefix(files, prefix)
    sources = [next(iter(apply_prefix({name: b""}, prefix))) for name in sources]
    manifest = {
        "generator": "ccik.codegen", "prefix": prefix, "robot": robot.name, "model": model.name, "options": model.options,
        "n_actuators": n, "n_sections": robot.n_sections, "what": list(parts), "precision": precision,
        "sources": sources, "geometry": model.geometry.tolist(), "rest_lengths": robot.rest_lengths.tolist(),
        "fk_instructions": fk.n_instructions(), "fk_jacobian_instructions": fkj.n_instructions(),
        **({} if robot.standard_layout else {"bent_start": _consistent_bent_start(robot).tolist()}),
        "files": {name: folder.sha256(data) for name, data in files.items()},
    }
    files[MANIFEST] = json.dumps(manifest, indent=2).encode()
    stale, products = folder.plan(out, files, sources, force=force, prefix=prefix)
    removed = folder.write(out, files, stale, products)
    return Generated(out, tuple(sources), parts, precision, n, tuple(files), tuple(removed))
