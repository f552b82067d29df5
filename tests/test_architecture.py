"""The shape of the code base: the import graph (no circle, no upward import, no private name
across packages), one home per concept (C in csrc/ and codegen/templates/, one SO(3) log), tests
named by subject, no machine paths or tracker references, no function over 100 lines.

Read from the source text (ast), nothing is imported. KNOWN_PENDING lists what still breaks a rule
in files being changed elsewhere at the same time; each entry says why it is there and goes when
that file is reworked.
"""

from __future__ import annotations

import ast
import re
from functools import lru_cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "ccik"
TESTS = ROOT / "tests"

# Lowest first. A module may import from its own layer or a lower one. The name is the first
# component under ccik ("ccik" itself is the package's __init__, the public facade).
LAYERS = (
    {"errors", "units", "inputs", "machine", "so3"},          # plain helpers
    {"actuators", "outputs", "bundled"},                       # actuator maps, files written, bundled data
    {"robot", "robot_file"},                                   # the robot description
    {"models"},                                                # the symbolic kinematic models
    {"compiled", "model", "rod_model", "truth", "ccik"},  # models as callables; ground truth
    {"ik"},                                                    # inverse kinematics
    {"batch"},                                                 # IK, FK and workspaces at scale
    {"control", "calibrate", "compare"},                       # controller, calibration, the comparison
    {"codegen", "view"},                                       # C code of models and controllers; the viewer
    {"bench", "demo"},                                         # benchmarks; the demo job
    {"cli", "__main__"},                                       # the command line
)

# (rule, subject) pairs that still break a rule, in files owned by work in progress elsewhere:
# none today.
KNOWN_PENDING: set[tuple[str, str]] = set()


def _rel(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def _modules() -> dict[str, tuple[Path, bool]]:
    """Dotted module name -> (file, is a package's __init__)."""
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        if path.relative_to(PACKAGE).parts[:2] == ("bundled", "data"):  # the bundled problem files
            continue
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        if is_pkg:
            parts = parts[:-1]
        out[".".join(parts)] = (path, is_pkg)
    return out


@lru_cache(maxsize=None)
def _source(path: Path) -> str:
    return path.read_text(encoding="utf-8")


@lru_cache(maxsize=None)
def _tree(path: Path) -> ast.Module:
    return ast.parse(_source(path), filename=str(path))


def _absolute(module: str | None, level: int, importer: str, is_pkg: bool) -> str:
    if level == 0:
        return module or ""
    base = importer.split(".")
    if not is_pkg:
        base = base[:-1]
    if level > 1:
        base = base[: len(base) - (level - 1)]
    return ".".join(base + ([module] if module else []))


@lru_cache(maxsize=None)
def _imports() -> dict[str, list[tuple[str, str | None]]]:
    """Module -> [(imported module, imported name or None)], every import (also inside functions:
    a circle hidden in a function is still a circle)."""
    mods = _modules()
    out = {}
    for mod, (path, is_pkg) in mods.items():
        found = []
        for node in ast.walk(_tree(path)):
            if isinstance(node, ast.ImportFrom):
                target = _absolute(node.module, node.level, mod, is_pkg)
                for alias in node.names:
                    sub = f"{target}.{alias.name}"
                    found.append((sub, None) if sub in mods else (target, alias.name))
            elif isinstance(node, ast.Import):
                found.extend((alias.name, None) for alias in node.names)
        out[mod] = [(m, n) for m, n in found if m in mods and m != mod]
    return out


def _layer(module: str) -> int:
    parts = module.split(".")
    name = parts[1] if len(parts) > 1 else "ccik"
    for k, layer in enumerate(LAYERS):
        if name in layer:
            return k
    raise AssertionError(f"{module}: its package '{name}' is in no layer of LAYERS (add it)")


def _pending(rule: str, found: set[str]) -> list[str]:
    """The findings not in KNOWN_PENDING, sorted (the assertion message lists them)."""
    return sorted(s for s in found if (rule, s) not in KNOWN_PENDING)


def _circles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan, iterative)."""
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]

    def visit(root):
        work = [(root, iter(sorted(edges[root])))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(edges[w]))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def test_circle_finder_finds_a_circle_and_only_circles():
    assert _circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _circles({"a": {"b"}, "b": set()}) == []


def test_the_import_graph_has_no_circle():
    edges = {m: {t for t, _ in imps} for m, imps in _imports().items()}
    found = {" <-> ".join(c) for c in _circles(edges)}
    assert not _pending("circle", found), "import circles (every import counts, also inside functions)"


def test_no_module_imports_from_a_higher_layer():
    found = {f"{m} -> {t}" for m, imps in _imports().items() for t, _ in imps if _layer(t) > _layer(m)}
    assert not _pending("upward", found), f"upward imports (layers, lowest first: {LAYERS})"


def _package(module: str, is_pkg: bool) -> str:
    return module if is_pkg else module.rpartition(".")[0]


def test_no_private_name_is_imported_across_packages():
    mods = _modules()
    found = set()
    for m, imps in _imports().items():
        for target, name in imps:
            hidden = name if name is not None else target.rpartition(".")[2]
            if hidden.startswith("_") and not hidden.startswith("__"):
                if _package(m, mods[m][1]) != _package(target, mods[target][1]):
                    found.add(f"{m}: {target}" + (f".{name}" if name else ""))
    assert not _pending("private", found)


# A C function definition inside a Python string (a generated one-line declaration or #include is
# data, a function body is source).
C_SOURCE = re.compile(r"^[ \t]*(static[ \t]+)?(inline[ \t]+)?(const[ \t]+)?(void|int|long|double|float|ccik_real|casadi_real)"
                      r"[ \t]+\*?\w+[ \t]*\([^;{]*\)[ \t\n]*\{", re.MULTILINE)


def _c_in_strings(path: Path) -> bool:
    return any(isinstance(n, ast.Constant) and isinstance(n.value, str) and C_SOURCE.search(n.value)
               for n in ast.walk(_tree(path)))


def test_c_source_detector():
    assert C_SOURCE.search("static double f(const double *x) {\n  return x[0];\n}")
    assert C_SOURCE.search("int main(int argc, char **argv)\n{\n  return 0;\n}")
    assert not C_SOURCE.search('#include "ccik_qp.h"\nint ccik_qp_solve(const double *x);')
    assert not C_SOURCE.search("the C loop (void) releases the GIL {see csrc}")


def test_no_python_file_holds_c_source():
    found = {_rel(p) for p, _ in _modules().values() if _c_in_strings(p)}
    assert not _pending("c_source", found), "C belongs in ccik/csrc/ or ccik/codegen/templates/"


# The SO(3) log: the rotation vector from R's antisymmetric part and an inverse trig function.
SO3_LOG = re.compile(r"\[2,\s*1\]\s*-\s*\w+\[1,\s*2\]")


def _defines_so3_log(path: Path) -> bool:
    text = _source(path)
    if not SO3_LOG.search(text):  # most files: no function body to look at
        return False
    lines = text.splitlines()
    for node in ast.walk(_tree(path)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            body = "\n".join(lines[node.lineno - 1:node.end_lineno])  # line slice: get_source_segment is quadratic
            if SO3_LOG.search(body) and re.search(r"\b(atan2|arccos|acos|arctan2)\b", body):
                return True
    return False


def test_the_so3_log_has_one_home():
    found = {_rel(p) for p, _ in _modules().values() if _defines_so3_log(p)}
    assert "ccik/so3.py" in found  # the detector sees the real one
    assert not _pending("so3_log", found - {"ccik/so3.py"}), "use ccik.so3.log / log_angle"


# A path built to the csrc folder: a string "csrc" next to a Path of the package.
CSRC_PATH = re.compile(r"""/\s*["']csrc["']""")


def test_the_csrc_path_has_one_home():
    found = {_rel(p) for p, _ in _modules().values() if CSRC_PATH.search(_source(p))}
    assert "ccik/compiled.py" in found  # the detector sees the real one
    assert not _pending("csrc_path", found - {"ccik/compiled.py"}), "use ccik.compiled.CSRC"


def test_test_files_are_named_by_subject():
    found = {p.name for p in TESTS.glob("test_*.py") if re.search(r"_(review|reviews|fixes|fix)\.py$", p.name)}
    assert not found


def _code_and_tests() -> list[Path]:
    files = [p for p, _ in _modules().values()] + sorted(TESTS.rglob("*.py"))
    files += sorted((PACKAGE / "csrc").rglob("*.[ch]")) + sorted((PACKAGE / "codegen" / "templates").glob("*"))
    return [p for p in files if p.is_file()]


# Built from pieces so that this file does not match itself.
MACHINE_PATH = re.compile("/" + "tmp/")
TRACKER = re.compile(r"\b" + "issue" + r"s?\s+#?\d+", re.IGNORECASE)


def test_the_reference_patterns_match_what_they_should():
    word = "Issue"
    assert TRACKER.search(f"see {word} 12") and TRACKER.search(f"{word.lower()} #3")
    assert not TRACKER.search(f"an {word.lower()} with x")
    assert MACHINE_PATH.search("open('/" + "tmp/x')") and not MACHINE_PATH.search("tmp_path / 'x'")


def test_no_machine_paths_or_tracker_references():
    found = set()
    for path in _code_and_tests():
        text = path.read_text(encoding="utf-8", errors="replace")
        for k, line in enumerate(text.splitlines(), 1):
            if MACHINE_PATH.search(line) or TRACKER.search(line):
                found.add(f"{_rel(path)}:{k}")
    assert not sorted(f for f in found if ("reference", f.rsplit(":", 1)[0]) not in KNOWN_PENDING)


MAX_LINES = 100
# Functions allowed to be longer, with the reason.
LONG_FUNCTIONS = {
    # The active-set QP's one loop: its steps share the factorisation's state; split, each piece
    # would take a dozen pointers.
    "ccik/csrc/ccik_qp.c:ccik_qp_solve_ex",
    # The solver core's warm start: one direct solve on a working set (Cholesky of H_FF, QR of
    # the rows, the optimality checks) over the same factorisation state.
    "ccik/csrc/ccik_qp.c:qp_direct",
}


def _python_functions(path: Path):
    for node in ast.walk(_tree(path)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield node.name, node.end_lineno - node.lineno + 1


C_FUNCTION = re.compile(r"^(?:[\w\*]+[ \*]+)*(\w+)\s*\([^;]*$")


def _c_functions(text: str):
    """(name, lines) of the top-level functions of C source: a header line at column 0 with '(',
    the body from the next '{' at the end of a line to the next '}' at column 0."""
    lines = text.splitlines()
    k = 0
    while k < len(lines):
        m = C_FUNCTION.match(lines[k])
        if m and not lines[k].startswith(("#", "typedef", "struct", "enum", "static const", "return")):
            j = k
            while j < len(lines) and not lines[j].rstrip().endswith("{") and not lines[j].rstrip().endswith(";"):
                j += 1
            if j < len(lines) and lines[j].rstrip().endswith("{"):
                e = j
                while e < len(lines) and lines[e] != "}":
                    e += 1
                yield m.group(1), e - k + 1
                k = e
        k += 1


def test_c_function_lengths_are_measured():
    src = "static int\nf(int a,\n  int b)\n{\n  return a;\n}\n\nvoid g(void) {\n}\n"
    assert list(_c_functions(src)) == [("f", 5), ("g", 2)]  # from the name's line to the closing brace


def test_no_function_is_over_100_lines():
    found = set()
    for path, _ in _modules().values():
        found |= {f"{_rel(path)}:{name}" for name, n in _python_functions(path) if n > MAX_LINES}
    # Generated code (codegen's output, and kernels CasADi writes) is not read by people.
    for path in sorted((PACKAGE / "csrc").rglob("*.c")):
        found |= {f"{_rel(path)}:{name}" for name, n in _c_functions(path.read_text(encoding="utf-8"))
                  if n > MAX_LINES}
    assert not _pending("long", found - LONG_FUNCTIONS)


@pytest.mark.parametrize("layer", LAYERS)
def test_layers_name_existing_packages(layer):
    names = {m.split(".")[1] if "." in m else "ccik" for m in _modules()}
    assert layer & names, f"a layer naming no package: {layer}"
