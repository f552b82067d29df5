"""Emit straight-line C99 from a CasADi SX Function's instruction list.

CasADi's own code generator writes a generic calling convention (arg/res/iw/w/mem pointers) and
helpers that trip `-Wextra -pedantic`. Here the same algorithm CasADi evaluates, instruction by
instruction, is printed as one static function with fixed-size array arguments and local
scalars, in a precision-neutral form: every constant is written `(ccik_real)<17 digits>`, every
math call goes through a `ccik_<fn>` inline that picks the float or double libm function. So one
source builds in double (default) or single precision (-DCCIK_REAL=float) and the numbers are
exactly CasADi's (same operations, same order) in double.
"""

from __future__ import annotations

import re
from pathlib import Path

import casadi as ca

# Opcode → C template; {0}, {1} are the operands. Comparisons give 0/1 like CasADi.
_BINARY = {
    "OP_ADD": "{0} + {1}", "OP_SUB": "{0} - {1}", "OP_MUL": "{0} * {1}", "OP_DIV": "{0} / {1}",
    "OP_LT": "(ccik_real)({0} < {1})", "OP_LE": "(ccik_real)({0} <= {1})",
    "OP_EQ": "(ccik_real)({0} == {1})", "OP_NE": "(ccik_real)({0} != {1})",
    "OP_AND": "(ccik_real)({0} != 0 && {1} != 0)", "OP_OR": "(ccik_real)({0} != 0 || {1} != 0)",
    "OP_IF_ELSE_ZERO": "({0} != 0 ? {1} : (ccik_real)0)",  # != 0: no float→bool conversion
    "OP_POW": "ccik_pow({0}, {1})", "OP_CONSTPOW": "ccik_pow({0}, {1})",
    "OP_ATAN2": "ccik_atan2({0}, {1})", "OP_FMIN": "ccik_fmin({0}, {1})", "OP_FMAX": "ccik_fmax({0}, {1})",
    "OP_FMOD": "ccik_fmod({0}, {1})", "OP_COPYSIGN": "ccik_copysign({0}, {1})",
    "OP_HYPOT": "ccik_hypot({0}, {1})",
}
_UNARY = {
    "OP_NEG": "-{0}", "OP_SQ": "{0} * {0}", "OP_TWICE": "{0} + {0}", "OP_INV": "(ccik_real)1 / {0}",
    "OP_NOT": "(ccik_real)({0} == 0)", "OP_ASSIGN": "{0}",
    "OP_SQRT": "ccik_sqrt({0})", "OP_SIN": "ccik_sin({0})", "OP_COS": "ccik_cos({0})",
    "OP_TAN": "ccik_tan({0})", "OP_ASIN": "ccik_asin({0})", "OP_ACOS": "ccik_acos({0})",
    "OP_ATAN": "ccik_atan({0})", "OP_EXP": "ccik_exp({0})", "OP_LOG": "ccik_log({0})",
    "OP_FABS": "ccik_fabs({0})", "OP_FLOOR": "ccik_floor({0})", "OP_CEIL": "ccik_ceil({0})",
    "OP_SINH": "ccik_sinh({0})", "OP_COSH": "ccik_cosh({0})", "OP_TANH": "ccik_tanh({0})",
    "OP_SIGN": "(ccik_real)(({0} > 0) - ({0} < 0))",
}
_NAMES = {getattr(ca, k): k for k in dir(ca) if k.startswith("OP_") and isinstance(getattr(ca, k), int)}

# Math wrappers used by the emitted code; `sizeof` is a compile-time constant, so the unused
# branch folds away and the float build never touches double precision libm.
MATH_PRELUDE = r"""
#define CCIK_IS_FLOAT_ (sizeof(ccik_real) == sizeof(float))
#define CCIK_MATH1_(name) static ccik_real ccik_##name(ccik_real x) { \
    return CCIK_IS_FLOAT_ ? (ccik_real)name##f((float)x) : (ccik_real)name((double)x); }
#define CCIK_MATH2_(name) static ccik_real ccik_##name(ccik_real x, ccik_real y) { \
    return CCIK_IS_FLOAT_ ? (ccik_real)name##f((float)x, (float)y) : (ccik_real)name((double)x, (double)y); }
"""


def literal(value: float) -> str:
    if value != value:
        return "(ccik_real)NAN"
    if value in (float("inf"), float("-inf")):
        return "(ccik_real)INFINITY" if value > 0 else "(-(ccik_real)INFINITY)"
    if value == int(value) and abs(value) < 2**31:
        return f"(ccik_real){int(value)}"
    return f"(ccik_real){value!r}"


def function_body(f: ca.Function, finite_flag: str | None = None) -> tuple[str, set[str]]:
    """C statements evaluating `f` (inputs `in<i>[k]`, outputs `out<i>[k]`) and the math helpers used.

    Every output must be dense (callers densify): CasADi writes only structural nonzeros.
    finite_flag: name of an int set to 1 if every output is finite, and to 0 if one is not or
    (finite outputs summing past the double range, which callers must allow for by scanning) the
    sum overflows. Each output is added to one of four accumulators as it is produced: a NaN or
    ±inf output makes the sum NaN or ±inf, and s − s == 0 fails for exactly those. Cheap,
    independent work, where a compare-and-branch loop over the stored outputs afterwards cost
    ~90 ns of a 285 ns FK + Jacobian (octarm), and w·0 per output (no false alarms) 7 ns more.
    """
    if not f.is_a("SXFunction"):
        raise ValueError(f"{f.name()} is not an SX Function")
    for i in range(f.n_out()):
        if not f.sparsity_out(i).is_dense():
            raise ValueError(f"output {i} of {f.name()} is not dense; densify it first")
    lines, used = [], set()
    n_w = f.sz_w()
    n_out = 0
    for k in range(f.n_instructions()):
        op = _NAMES.get(f.instruction_id(k), str(f.instruction_id(k)))
        ins, outs = f.instruction_input(k), f.instruction_output(k)
        if op == "OP_CONST":
            lines.append(f"w{outs[0]} = {literal(f.instruction_constant(k))};")
        elif op == "OP_INPUT":
            lines.append(f"w{outs[0]} = in{ins[0]}[{ins[1]}];")
        elif op == "OP_OUTPUT":
            lines.append(f"out{outs[0]}[{outs[1]}] = w{ins[0]};")
            if finite_flag:
                lines.append(f"chk{n_out % 4} += w{ins[0]};")
                n_out += 1
        elif op in _UNARY:
            expr = _UNARY[op].format(f"w{ins[0]}")
            lines.append(f"w{outs[0]} = {expr};")
            _note(expr, used)
        elif op in _BINARY:
            expr = _BINARY[op].format(f"w{ins[0]}", f"w{ins[1]}")
            lines.append(f"w{outs[0]} = {expr};")
            _note(expr, used)
        else:
            raise NotImplementedError(f"CasADi operation {op} in {f.name()} has no C translation")
    used_w = sorted({int(t[1:]) for line in lines for t in _tokens(line) if t[0] == "w" and t[1:].isdigit()})
    decl = []
    names = [f"w{i}" for i in used_w]
    for start in range(0, len(names), 12):
        decl.append("ccik_real " + ", ".join(names[start:start + 12]) + ";")
    assert not used_w or used_w[-1] < n_w
    if finite_flag:
        decl.append("ccik_real chk0 = 0, chk1 = 0, chk2 = 0, chk3 = 0;")
        lines.append(f"chk0 = (chk0 + chk1) + (chk2 + chk3);\n{finite_flag} = chk0 - chk0 == 0;")
    return "\n".join(decl + lines), used


def _tokens(line: str):
    word = ""
    for ch in line:
        if ch.isalnum() or ch == "_":
            word += ch
        else:
            if word:
                yield word
            word = ""
    if word:
        yield word


def _note(expr: str, used: set[str]):
    for t in _tokens(expr):
        if t.startswith("ccik_") and t != "ccik_real":
            used.add(t[5:])


# fmax/fmin inline with C99's NaN rule (a NaN argument is ignored): a libm call would make the
# compiler spill every live floating-point register around it (all are caller-saved).
# One definition per line in templates/math_inline.c.in, keyed by the function after ccik_.
_INLINE = {re.match(r"static ccik_real ccik_(\w+)\(", line).group(1): line
           for line in (Path(__file__).resolve().parent / "templates" / "math_inline.c.in").read_text().splitlines()
           if line.startswith("static ")}


def math_helpers(used: set[str]) -> str:
    """Definitions of the ccik_<fn> wrappers named in `used`."""
    two = {"pow", "atan2", "fmin", "fmax", "fmod", "copysign", "hypot"}
    out = [MATH_PRELUDE.strip()]
    for name in sorted(used):
        out.append(_INLINE.get(name) or f"CCIK_MATH{2 if name in two else 1}_({name})")
    return "\n".join(out)
